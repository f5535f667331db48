"""Configuration of the ``rgbd_recon`` pipeline (the Sensors 2026 RGB-D method) and its named presets.

Presets: ``cpu-tiny`` (64x64 crops, a few channels: the 2-step tests), ``cpu`` (128x128, for a
training set of tens of thousands of generated frames read by one persistent loader worker: its
8000 steps of batch 8 take about 1.8 h on two cores, two threads), ``paper`` (256x256
crops and the paper's sizes where it gives them: Adam 1e-4, batch 32, 1000 SDF points per object;
widths chosen so the dense-mesh network has about Table 1's 9.59 M parameters; for a GPU).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ...nn.conv import NORMS

__all__ = ["RGBDReconConfig", "INPUT_MODES", "OCCLUSION_MASKS", "OCCLUSION_LABELS"]

#: Input variants of the RGB-D paper's Table 6: RGB only, depth only, RGB-D with plain fusion, RGB-D
#: with the adaptive feature fusion (spatial attention + occlusion soft mask; the full model).
INPUT_MODES = ("rgb", "depth", "rgbd", "rgbd_aff")
#: the form of the adaptive fusion's soft RGB mask: one weight per image (Eq. 3) or one per pixel.
OCCLUSION_MASKS = ("image", "pixel")
#: what the occlusion predictor learns: any occluded joint (the data's visibility) or only those the object hides.
OCCLUSION_LABELS = ("any", "object")


@dataclass
class RGBDReconConfig:
    """Model, loss, augmentation and data settings of the RGB-D paper's hand-object reconstruction.

    The defaults are the ``cpu-tiny`` sizes (a forward/backward in about a second on one core).
    """

    # ------------------------------------------------------------------ input and ablations
    image_size: int = 64
    """Side of the square input crop, pixels (the RGB-D paper, Sec. 4.3: 256); divisible by
    4 * 2 ** hg_depth. Data at another size is resized (intrinsics scaled accordingly)."""
    input_mode: str = "rgbd_aff"
    """One of :data:`INPUT_MODES` (Table 6)."""
    use_pom: bool = True
    """The physical optimisation module: the 29-node GCN refining the coarse 2D pose (Sec. 3.1.2; Table 5 "w/o POM")."""
    use_mam: bool = True
    """Dense mutual attention after each mesh stage (Sec. 3.2.2; Table 5 "w/o MAM")."""
    use_scm: bool = True
    """The surface constraint module: hand / object SDF decoders and L_surface (Sec. 3.3; Table 5 "w/o SCM")."""
    depth_scale_m: float = 0.1
    """Depth network input: (depth - reference depth) / depth_scale_m, clamped to +-3 (invalid pixels: +3)."""
    hand_extent_m: float = 0.18
    """RGB-only reference depth: the depth at which a hand this size spans crop_fill of the crop."""
    crop_fill: float = 0.7
    """RGB-only reference depth: the fraction of the crop the hand spans (the data engine: 0.55-0.85)."""

    # ------------------------------------------------------------------ feature extraction (Sec. 3.1.1)
    hg_channels: int = 32
    """Channels of each stacked hourglass (RGB and depth streams are identical in structure)."""
    hg_stacks: int = 1
    """Hourglasses per stream."""
    hg_depth: int = 2
    """Poolings per hourglass."""
    norm: str = "group"
    """Normalisation of the convolutional blocks: group, batch, instance or none."""
    attention_kernel: int = 7
    """Kernel of the spatial attention's convolution (Eq. 1: 7)."""
    occlusion_mask: str = "image"
    """One of :data:`OCCLUSION_MASKS`. ``"image"`` (the default, the paper's Eq. 3): a per-joint
    occlusion predictor whose expected count of occluded joints gives one RGB weight per image.
    ``"pixel"`` (hoikit's variant, not in the paper): the predictor outputs an occlusion logit per
    feature-map pixel, trained by the same BCE at the labelled joints' pixels, and the RGB features
    are weighted per pixel by ``1 - sigmoid(logit)``, meant to hide RGB only where the hand is
    hidden; ``occlusion_threshold`` and ``occlusion_sharpness`` do not apply. Measured (1000 steps,
    any-occluder labels; docs/experiments.md, 2026-12-15): better than ``"image"`` with the same
    labels, level with the defaults (``"image"``, object-only labels) but for a worse SDF object
    Chamfer (+2.8 cm²), and it learns a spatial gate (weights 0.66 / 0.59 / 0.74 on hand / object /
    background pixels) rather than an occlusion map."""
    occlusion_label: str = "object"
    """One of :data:`OCCLUSION_LABELS`: the occlusion predictor's target. ``"any"``: the data's
    visibility (a joint is occluded when the rendered depth at its pixel is more than 30 mm in front
    of it, whatever covers it: on hoikit's data mostly the hand itself, median 8 occluded joints per
    frame, 76-79 % of frames above Eq. 3's five). ``"object"``: only joints the object hides
    (:func:`~hoikit.pipelines.rgbd_recon.batch.object_occluded_joints`; the RGB-D paper's Sec. 3.1.1
    speaks of "hand occlusion by the operating object"; median 1 per frame, 13-15 % of frames above
    five; the default). Needs ``mask_object`` in the data. With ``"any"`` the gate of Eq. 3 closes
    on most frames or (with the mask gradient) is learnt as a free gate; with ``"object"`` and
    ``occlusion_mask_grad=False`` it closes on the few heavily occluded frames. Measured at 1000
    steps (docs/experiments.md, 2026-12-15, "What the occlusion labels count"): with training seed 0
    better than ``"any"`` with the mask gradient on every mesh metric (GCN CDo -2.9 cm², Eo
    -0.52 cm), with seed 1 level with it, so the gain is within the run-to-run spread."""
    occlusion_threshold: float = 5.5
    """Eq. 3: the RGB weight is 1 - sigmoid(sharpness * (expected occluded joints - threshold)), so it
    tends to 0 with more than five occluded joints and to 1 otherwise."""
    occlusion_sharpness: float = 3.0
    """Steepness of that soft mask, per joint."""
    occlusion_mask_grad: bool = False
    """Let the reconstruction losses reach the occlusion predictor through Eq. 3's soft mask (True),
    or train the predictor on its labels only (False, the default: the mask uses the detached
    estimate, so the gate does what the labels say). Measured with ``occlusion_label="any"``: with
    True the predictor learns little (held-out accuracy 0.62, it says "visible" almost everywhere)
    and the mask keeps RGB on (weight 0.92). With False it learns more (0.69) and, since 76 % of the
    held-out frames have more than five occluded joints, switches RGB off (weight 0.05), and the
    meshes get worse (1000 steps, 50 paired samples: CDh +2.8 cm², CDo +9.4 cm², Eh +0.30 cm;
    docs/experiments.md, 2026-12-14, "The occlusion gate")."""

    # ------------------------------------------------------------------ 2D pose and POM (Sec. 3.1.2)
    pom_channels: int = 32
    """Channels of the 3x3 convolutions of the hand-joint maps and of the box-corner branch."""
    pom_pool: int = 4
    """Side of the grid the box-corner branch pools to before its fully connected layers."""
    pom_hidden: int = 128
    """Hidden width of the fully connected box-corner regressor."""
    gcn_channels: int = 64
    """Width of the three-layer GCN over the 29 nodes."""
    sample_channels: int = 16
    """Channels each sampled feature map is projected to before bilinear sampling at the nodes."""
    node_embedding: int = 8
    """Width of a learned per-node identity embedding added to sparse node features."""

    # ------------------------------------------------------------------ 3D pose (Sec. 3.1.3)
    z_range_m: float = 0.2
    """Bound (tanh) of each node's depth offset from the reference depth, metres."""
    refine_hidden: tuple[int, ...] = (128,)
    """Hidden widths of the MLP correcting the coarse 3D pose from texture features."""
    refine_range_m: float = 0.05
    """Bound (tanh) of that 3D correction per coordinate, metres."""

    # ------------------------------------------------------------------ dense meshes and MAM (Sec. 3.2)
    global_channels: int = 64
    """Width of the global image feature shared by node features and SDF decoders."""
    mesh_channels: tuple[int, int, int] = (64, 48, 32)
    """GCN widths of the three stages (112, 445, 1778 nodes)."""
    sparse_channels: int = 64
    """Width of the 29 sparse node features unpooled into the first stage."""
    attn_channels: int = 0
    """Width of the mutual attention's queries / keys (0: the stage width)."""
    offset_scale_m: float = 0.02
    """Scale of the per-vertex offsets a stage regresses, metres."""
    unit_m: float = 0.1
    """Length unit of positions fed to the networks (relative to the predicted wrist), metres."""

    # ------------------------------------------------------------------ SDF decoders (Sec. 3.3)
    sdf_feature_dim: int = 256
    """Width of the image feature of each query point (Sec. 3.3: 256)."""
    sdf_hidden: tuple[int, ...] = (128, 128, 128)
    """Hidden widths of each SDF decoder; the input is re-concatenated at the middle layer (DeepSDF)."""
    sdf_points: int = 128
    """SDF samples per image and step during training (the RGB-D paper, Sec. 4.3: 1000 per object)."""

    # ------------------------------------------------------------------ losses (Sec. 3.4, Eq. 9-12)
    w_2d: float = 1.0
    """L_2D (Eq. 10) of the refined 2D nodes: L1 in percent of the crop side."""
    w_2d_coarse: float = 0.5
    """L_2D of the coarse (pre-GCN) 2D nodes."""
    w_3d: float = 1.0
    """L_3D (Eq. 10) of the corrected 3D nodes: L1, cm."""
    w_3d_coarse: float = 0.5
    """L_3D of the coarse (back-projected) 3D nodes."""
    w_occlusion: float = 1.0
    """Binary cross-entropy of the per-joint occlusion predictor against the visibility labels."""
    w_vertex: float = 1.0
    """L_vert (Eq. 11): vertex L1, cm, hand and object."""
    w_vertex_coarse: float = 0.5
    """Vertex L1 of the first two stages against the ground truth at their nodes."""
    w_normal: float = 1.0
    """L_normal (Eq. 11): |<predicted edge direction, ground-truth face normal>|."""
    w_edge: float = 1.0
    """L_edge (Eq. 11): L1 of predicted vs ground-truth edge lengths, cm."""
    w_sdf: float = 1.0
    """L_rec (Eq. 12): L1 of the delta-clamped SDFs, cm, hand and object."""
    w_penetration: float = 1.0
    """L_inter (Eq. 12): sum |f| over sample points inside both predicted surfaces, cm."""
    w_contact: float = 1.0
    """L_cont (Eq. 12): |f_h| + |f_o| over sample points with f_h + f_o < contact_eps, cm."""
    w_mesh_penetration: float = 1.0
    """Hand vertices inside the predicted object SDF and object vertices inside the hand SDF, cm
    (the SCM acting on the dense meshes; decoders frozen for this term)."""
    interaction_warmup_steps: int = 0
    """Steps at the start during which penetration, contact and mesh_penetration are logged but not
    optimised: the SDF decoders start near 0 everywhere, where the contact term (which pulls every
    point with |f_h| + |f_o| < eps to 0) would cancel the reconstruction term."""
    sdf_delta_m: float = 0.01
    """delta of the SDF clamp (Eq. 12: 10 mm)."""
    contact_eps_m: float = 0.005
    """epsilon of the contact indicator (Eq. 12: 0.005; metres here)."""

    # ------------------------------------------------------------------ augmentation (Sec. 4.3)
    rotate_deg: float = 20.0
    """Random in-plane rotation of training crops about the principal point, +- degrees (0: none)."""
    color_jitter: float = 0.2
    """Strength of the random brightness / contrast / saturation jitter of training crops (0: none)."""

    # ------------------------------------------------------------------ data
    train_data: str = ""
    """Training set: a dataset folder made with ``hoikit data generate --preset rgbd``."""
    eval_data: str = ""
    """Evaluation set, same form (empty: no evaluation)."""

    def __post_init__(self) -> None:
        m = 4 * 2 ** self.hg_depth
        if self.image_size < m or self.image_size % m:
            raise ValueError(f"image_size must be a positive multiple of 4 * 2 ** hg_depth = {m}, got {self.image_size}")
        if self.input_mode not in INPUT_MODES:
            raise ValueError(f"input_mode must be one of {INPUT_MODES}, got {self.input_mode!r}")
        if self.occlusion_mask not in OCCLUSION_MASKS:
            raise ValueError(f"occlusion_mask must be one of {OCCLUSION_MASKS}, got {self.occlusion_mask!r}")
        if self.occlusion_label not in OCCLUSION_LABELS:
            raise ValueError(f"occlusion_label must be one of {OCCLUSION_LABELS}, got {self.occlusion_label!r}")
        if self.norm not in NORMS:
            raise ValueError(f"norm must be one of {NORMS}, got {self.norm!r}")
        if len(self.mesh_channels) != 3:
            raise ValueError(f"mesh_channels needs 3 stage widths, got {self.mesh_channels}")
        if self.attention_kernel % 2 == 0:
            raise ValueError(f"attention_kernel must be odd, got {self.attention_kernel}")
        for name in ("depth_scale_m", "hand_extent_m", "crop_fill", "z_range_m", "refine_range_m", "offset_scale_m",
                     "unit_m", "sdf_delta_m", "contact_eps_m", "occlusion_sharpness"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.interaction_warmup_steps < 0:
            raise ValueError(f"interaction_warmup_steps must be >= 0, got {self.interaction_warmup_steps}")
        if self.sdf_points < 1 or self.rotate_deg < 0 or self.color_jitter < 0:
            raise ValueError(f"need sdf_points >= 1, rotate_deg >= 0, color_jitter >= 0, got "
                             f"{self.sdf_points}, {self.rotate_deg}, {self.color_jitter}")

    @property
    def uses_rgb(self) -> bool:
        return self.input_mode != "depth"

    @property
    def uses_depth(self) -> bool:
        return self.input_mode != "rgb"

    def replace(self, **changes) -> "RGBDReconConfig":
        return dataclasses.replace(self, **changes)


def _cpu_tiny() -> RGBDReconConfig:
    return RGBDReconConfig()


def _cpu() -> RGBDReconConfig:
    return RGBDReconConfig(
        image_size=128, hg_channels=48, hg_stacks=1, hg_depth=3, pom_channels=48, pom_hidden=256, gcn_channels=96,
        sample_channels=24, refine_hidden=(256,), global_channels=128, mesh_channels=(128, 64, 32),
        sparse_channels=96, sdf_hidden=(256, 256, 256, 256), sdf_points=256, interaction_warmup_steps=1000,
    )


def _paper() -> RGBDReconConfig:
    return RGBDReconConfig(
        image_size=256, hg_channels=128, hg_stacks=2, hg_depth=4, pom_channels=128, pom_pool=8, pom_hidden=512,
        gcn_channels=256, sample_channels=64, node_embedding=16, refine_hidden=(512, 256), global_channels=256,
        mesh_channels=(512, 384, 256), sparse_channels=256, sdf_hidden=(512,) * 8, sdf_points=1000,
        interaction_warmup_steps=20000,
    )


# The model configs of the named presets; the one public table is :data:`hoikit.pipelines.rgbd_recon.PRESETS`
# (the trainer fields, with this config as ``pipeline``).
_MODEL_PRESETS = {"cpu-tiny": _cpu_tiny, "cpu": _cpu, "paper": _paper}
