"""Configuration of the ``sparse_view`` offline stage (Qu et al., ICCV 2023, Sec. 3.1, A.2, A.6) and its presets.

Presets: ``cpu-tiny`` (tiny networks and few rays: the 2-step tests), ``cpu`` (96x96 views, small
networks and a reduced embedding — 4 and 2 octaves instead of 10 and 7 — so that a model trains on
a 2-core CPU in about an hour), ``paper`` (Qu et al., A.2: shape MLP 8 x 256 with the skip in the
middle, colour MLP 4 x 256, 10 / 7 octaves, 64 + 64 samples in 4 up-sampling steps, 300k
iterations with the VGG term from iteration 90k; for a GPU).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

__all__ = ["SparseViewConfig"]


@dataclass
class SparseViewConfig:
    """Offline training of a neural hand or object model on multi-view images (defaults: cpu-tiny)."""

    # ------------------------------------------------------------------ data
    train_data: str = ""
    """Dataset folder (a hoikit store of ``multiview`` or ``sequence`` samples: ``--set content=hand`` or ``content=object``)."""
    content: str = "auto"
    """Which model to build: ``hand``, ``object`` or ``auto`` (from the dataset's fields)."""
    samples: tuple[int, ...] = (0,)
    """Sample indices to train on (one hand / object identity; ``()``: all samples, e.g. every frame of a sequence)."""
    eval_views: tuple[int, ...] = (1, 5)
    """Views of every sample held out for evaluation (novel views); the others train."""
    image_size: int = 0
    """Resize views to this side, pixels (0: as stored)."""
    hand_images: str = "auto"
    """A hand model from a hand-object store: ``hand_only`` (the object-free twin of a ``paired`` store),
    ``hoi`` (the HOI views, object pixels ignored) or ``auto`` (the twin when there is one)."""

    # ------------------------------------------------------------------ hand / object networks (A.2)
    width: int = 32
    """Shape MLP width (Qu et al.: 256)."""
    depth: int = 4
    """Shape MLP linear layers, the input concatenated again at the middle one (Qu et al.: 8)."""
    colour_width: int = 32
    """Colour MLP width (Qu et al.: 256)."""
    colour_depth: int = 2
    """Colour MLP linear layers (Qu et al.: 4)."""
    feature_dim: int = 16
    """Width of the shape feature passed to the colour MLP (256 in the paper preset)."""
    n_freq_v: int = 2
    """Octaves of the bone distance v (Qu et al.: 10)."""
    n_freq_r: int = 1
    """Octaves of the bone direction r (Qu et al.: 7)."""
    n_freq_x: int = 4
    """Octaves of the object-frame position (NeuS: 6)."""
    cutoff_k: float = 200.0
    """Sharpness of the soft cutoff h = 1 - sigmoid(k (v - c)), 1/m (Qu et al.: 200)."""
    density_hand: bool = False
    """Train the A-NeRF-style density hand (the baseline of Qu et al.'s Table A) instead of the SDF hand."""
    init_inv_s: float = 200.0
    """Initial NeuS s (learnt), per metre."""

    # ------------------------------------------------------------------ rendering
    n_samples: int = 16
    """Coarse samples per ray inside the fields' boxes (Qu et al.: 64)."""
    n_importance: int = 16
    """Up-sampled points per ray (Qu et al.: 64)."""
    up_steps: int = 2
    """NeuS up-sampling rounds (Qu et al.: 4)."""
    up_inv_s: float = 640.0
    """s of the first up-sampling round, per metre (doubling each round)."""
    eval_chunk: int = 2048
    """Rays per renderer call when rendering evaluation views."""

    # ------------------------------------------------------------------ losses (Eq. 5) and pose refinement (A.6)
    w_rgb: float = 1.0
    """Weight of the L1 colour loss over foreground rays."""
    w_mask: float = 0.1
    """Weight of the mask BCE (rendered opacity vs the instance mask)."""
    w_eikonal: float = 0.1
    """Weight of the eikonal loss (|grad sdf| - 1)^2 on points drawn in the field's box."""
    eikonal_points: int = 256
    """Points per step for the eikonal loss."""
    vgg_weight: float = 0.0
    """Weight of the perceptual term (LPIPS-VGG on rendered patches); needs the two weight files below."""
    vgg_backbone_weights: str = ""
    """torchvision ``vgg16-397923af.pth`` (supplied by the user; nothing is downloaded)."""
    vgg_linear_weights: str = ""
    """the lpips package's ``weights/v0.1/vgg.pth`` (supplied by the user)."""
    vgg_start: int = 0
    """Step from which the perceptual term is on (Qu et al.: 90,000)."""
    patch_size: int = 32
    """Side of the rendered patch of the perceptual term, pixels."""
    refine_pose: bool = True
    """Learn per-sample pose offsets (Qu et al., A.6: delta theta_hand, delta R_o, delta T_o); bone
    lengths stay fixed."""
    pose_lr: float = 2e-4
    """Learning rate of the pose offsets."""
    w_pose_reg: float = 1.0
    """Weight of the squared-offset penalty that keeps the refined poses near their estimates."""

    def replace(self, **kw) -> SparseViewConfig:
        return dataclasses.replace(self, **kw)

    def __post_init__(self) -> None:
        if self.content not in ("auto", "hand", "object"):
            raise ValueError(f"content must be 'auto', 'hand' or 'object', got {self.content!r}")
        for name in ("width", "depth", "colour_width", "colour_depth", "n_samples"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.vgg_weight < 0 or self.w_rgb < 0 or self.w_mask < 0 or self.w_eikonal < 0:
            raise ValueError("loss weights must be >= 0")
        self.samples, self.eval_views = tuple(self.samples), tuple(self.eval_views)


# The model configs of the named presets; the one public table is :data:`hoikit.pipelines.sparse_view.PRESETS`
# (the trainer fields, with this config as ``pipeline``).
_MODEL_PRESETS = {
    "cpu-tiny": lambda: SparseViewConfig(),
    "cpu": lambda: SparseViewConfig(width=64, depth=4, colour_width=64, colour_depth=3, feature_dim=32, n_freq_v=4,
                                    n_freq_r=2, n_freq_x=6, n_samples=24, n_importance=24, up_steps=2, image_size=96),
    "paper": lambda: SparseViewConfig(width=256, depth=8, colour_width=256, colour_depth=4, feature_dim=256, n_freq_v=10,
                                      n_freq_r=7, n_freq_x=6, n_samples=64, n_importance=64, up_steps=4,
                                      vgg_start=90_000, eikonal_points=1024),
}
