"""The offline stage of Qu et al. (ICCV 2023; Sec. 3.1, Eq. 5, A.6) as a pipeline of the shared trainer.

One model per run: a neural hand (:class:`~.fields.HandField`, or the A-NeRF-style density
baseline) trained on the multi-view images of one hand, or a neural object
(:class:`~.fields.ObjectField`) on those of one object. Each step renders a random batch of rays
(those that meet the field's box in the training views) with NeuS and takes

- ``rgb``: L1 between the rendered colour (on black) and the image masked by the instance mask;
- ``mask``: binary cross-entropy of the rendered opacity against the instance mask;
- ``eikonal``: ``(|grad f| - 1)^2`` at points drawn uniformly in the field's box (NeuS Eq. 10;
  not for the density hand);
- ``vgg``: LPIPS-VGG (:class:`hoikit.metrics.image.LPIPS`) between a rendered patch and the image
  patch, only when the user supplies the VGG weights (none can be downloaded; without them the term
  is off and a warning says so);
- ``pose_reg``: the squared per-sample pose offsets (A.6 refines ``theta_hand``, ``R_o``, ``T_o``
  jointly with the networks through learnable offsets; the bone lengths stay fixed).

Evaluation renders the held-out views and reports PSNR / SSIM (:mod:`hoikit.metrics.image`) on
the full view against the masked image (``psnr``, ``ssim``) and PSNR over the foreground pixels
only (``psnr_fg``); pixels the ViewSet ignores (the other instance of a hand-object view) are
blacked out in both.
"""

from __future__ import annotations

import logging
import pickle
import warnings
import zipfile
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as Fn
from torch import Tensor, nn

from ...geometry.rotations import rotation_6d_to_matrix
from ...metrics.image import psnr, ssim
from ...render.volume import camera_rays
from .._config import config_from_dict
from .._phases import PhaseSpec
from .config import SparseViewConfig
from .fields import DensityHandField, HandField, ObjectField
from .offline_data import RayTable, ViewSet, hand_boxes, load_views
from .scene import HandPose, HOIScene, ObjectPose, render_views

__all__ = ["SparseViewPipeline", "PoseOffsets", "PhaseSpec", "make_pipeline", "build_scene", "load_scene", "SHIPPED"]

#: Models that ship with hoikit (``load_scene("shipped:hand")``), all ``cpu`` preset; commands and
#: metrics in docs/results.md:
#:
#: - ``hand`` / ``object``: 96x96 views of one synthetic hand (400 steps) and one torus (600 steps),
#:   lit from world-fixed lights;
#: - ``seq0-hand`` / ``seq0-object``: the hand (1200 steps, on the object-free twin views) and the mug
#:   (3000 steps, hand pixels ignored) of ``hoikit data generate --preset sequence --num 16 --seed 0
#:   --set paired=true --set image_size=192``, trained on its even frames: the models the online
#:   stage fits to the odd frames.
SHIPPED = {"hand": "hand_cpu.pt", "object": "object_cpu.pt", "seq0-hand": "seq0_hand_cpu.pt", "seq0-object": "seq0_object_cpu.pt"}

LOG = logging.getLogger("hoikit.sparse_view")
LOSSES = ("rgb", "mask", "eikonal", "vgg", "pose_reg")


class PoseOffsets(nn.Module):
    """Per-sample learnable pose offsets of A.6: ``delta theta (S, 36)``, ``delta rot6d (S, 6)``, ``delta T (S, 3)``."""

    def __init__(self, n: int):
        super().__init__()
        self.theta = nn.Parameter(torch.zeros(n, 36))
        self.rot6d = nn.Parameter(torch.zeros(n, 6))
        self.T = nn.Parameter(torch.zeros(n, 3))

    def penalty(self) -> Tensor:
        """Mean squared offset; translations in centimetres so all terms are of order one."""
        return (self.theta.pow(2).mean() + self.rot6d.pow(2).mean() + (100 * self.T).pow(2).mean())


def build_scene(cfg: SparseViewConfig, content: str, obj_bbox: Tensor | None = None, obj_radius: float = 0.06) -> HOIScene:
    """The untrained scene of a config: a hand (SDF or density) or an object field."""
    kw = dict(width=cfg.width, depth=cfg.depth, colour_width=cfg.colour_width, colour_depth=cfg.colour_depth,
              feature_dim=cfg.feature_dim)
    if content == "hand":
        if cfg.density_hand:
            return HOIScene(DensityHandField(n_freq_v=cfg.n_freq_v, n_freq_r=cfg.n_freq_r, cutoff_k=cfg.cutoff_k, **kw))
        return HOIScene(HandField(n_freq_v=cfg.n_freq_v, n_freq_r=cfg.n_freq_r, cutoff_k=cfg.cutoff_k, init_inv_s=cfg.init_inv_s, **kw))
    bbox = obj_bbox.tolist() if obj_bbox is not None else None
    return HOIScene(obj=ObjectField(n_freq_x=cfg.n_freq_x, radius=max(obj_radius, 1e-3), bbox=bbox, init_inv_s=cfg.init_inv_s, **kw))


class SparseViewPipeline:
    """Qu et al.'s offline model training (module docstring).

    Args:
        cfg: :class:`SparseViewConfig`.
        views: a loaded :class:`ViewSet` (overrides ``cfg.train_data``).
    """

    def __init__(self, cfg: SparseViewConfig | None = None, views: ViewSet | None = None):
        self.cfg = cfg or SparseViewConfig()
        if not isinstance(self.cfg, SparseViewConfig):
            raise ValueError(f"SparseViewPipeline needs a SparseViewConfig, got {type(self.cfg).__name__}")
        if views is None:
            if not self.cfg.train_data:
                raise ValueError("no training data: set pipeline.train_data to a multiview store folder")
            views = load_views(self.cfg.train_data, self.cfg.samples, self.cfg.eval_views, self.cfg.content, self.cfg.image_size,
                               self.cfg.hand_images)
        self.views = views
        self.content = views.content
        self.scene = build_scene(self.cfg, self.content, views.obj_bbox, views.obj_radius)
        self.poses = PoseOffsets(views.rgb.shape[0])
        self.rays = RayTable(views, self._boxes())
        self.lpips = None
        if self.cfg.vgg_weight > 0 and self.cfg.vgg_backbone_weights and self.cfg.vgg_linear_weights:
            from ...metrics.image import LPIPS

            self.lpips = LPIPS("vgg", self.cfg.vgg_backbone_weights, self.cfg.vgg_linear_weights)
        else:
            msg = ("sparse_view: the perceptual (VGG) term is off: "
                   + ("vgg_weight is 0" if self.cfg.vgg_weight == 0 else "no VGG weight files were given "
                      "(pipeline.vgg_backbone_weights, pipeline.vgg_linear_weights); nothing can be downloaded"))
            LOG.warning(msg)
            if self.cfg.vgg_weight > 0:
                warnings.warn(msg, stacklevel=2)

    # -- poses ------------------------------------------------------------------------------------
    def _boxes(self) -> Tensor:
        v = self.views
        with torch.no_grad():
            if self.content == "hand":
                return hand_boxes(v.theta, v.L, self.scene.hand_margin)
            return torch.stack([self.scene.obj.world_bounds(rotation_6d_to_matrix(v.obj_rot6d[s:s + 1])[0], v.obj_T[s],
                                                            self.scene.object_margin) for s in range(v.rgb.shape[0])])

    def pose_of(self, s: int, refined: bool = True) -> tuple[HandPose | None, ObjectPose | None]:
        """The (refined) pose of sample ``s``."""
        v, p = self.views, self.poses
        use = refined and self.cfg.refine_pose
        if self.content == "hand":
            th = v.theta[s].to(p.theta.device) + (p.theta[s] if use else 0)
            return HandPose(th, v.L.to(p.theta.device)), None
        r6 = v.obj_rot6d[s].to(p.T.device) + (p.rot6d[s] if use else 0)
        T = v.obj_T[s].to(p.T.device) + (p.T[s] if use else 0)
        return None, ObjectPose(r6, T)

    # -- what the trainer asks for ----------------------------------------------------------------
    def modules(self) -> dict[str, nn.Module]:
        return {"scene": self.scene, "poses": self.poses}

    def optimizers(self) -> dict[str, list[dict]]:
        groups = [{"params": list(self.scene.parameters())}]
        if self.cfg.refine_pose:
            groups.append({"params": list(self.poses.parameters()), "lr": self.cfg.pose_lr})
        return {"model": groups}

    def phases(self) -> list[PhaseSpec]:
        return [PhaseSpec("train", None, ("model",), LOSSES)]

    def train_dataset(self) -> RayTable:
        return self.rays

    def eval_dataset(self):
        v = self.views
        return [(s, e) for s in range(v.rgb.shape[0]) for e in v.eval_views] or None

    def collate(self, items):
        if items and isinstance(items[0], tuple):
            return items
        return self.rays.gather(items)

    def _render_kw(self, generator=None) -> dict:
        c = self.cfg
        return dict(n_samples=c.n_samples, n_importance=c.n_importance, up_steps=c.up_steps, up_inv_s=c.up_inv_s,
                    generator=generator)

    def _field_sdf(self, x: Tensor, hp, op) -> Tensor:
        return self.scene.hand_sdf(x, hp) if hp is not None else self.scene.object_sdf(x, op)

    def training_step(self, batch: dict, ctx: Any) -> dict[str, Tensor]:
        """Losses of one ray batch (module docstring); also the diagnostic ``psnr_batch`` and ``inv_s``."""
        dev = batch["o"].device
        gen = torch.Generator(device="cpu").manual_seed(int(torch.randint(0, 2**31 - 1, (1,))))
        gen = gen if dev.type == "cpu" else torch.Generator(device=dev).manual_seed(int(torch.randint(0, 2**31 - 1, (1,))))
        rgb = torch.zeros_like(batch["rgb"])
        op = torch.zeros_like(batch["mask"])
        eik = []
        for s in batch["sample"].unique().tolist():
            sel = batch["sample"] == s
            hp, obp = self.pose_of(s)
            out = self.scene.render(batch["o"][sel], batch["d"][sel], hp, obp, **self._render_kw(gen))
            rgb = rgb.index_put((sel.nonzero()[:, 0],), out.rgb)
            op = op.index_put((sel.nonzero()[:, 0],), out.opacity)
            if self.cfg.w_eikonal > 0 and not self.scene.hand_is_density:
                box = self.scene.hand_bounds(hp) if hp is not None else self.scene.object_bounds(obp)
                n = max(1, self.cfg.eikonal_points // len(batch["sample"].unique()))
                x = box[0] + (box[1] - box[0]) * torch.rand(n, 3, device=dev, generator=gen if dev.type == "cpu" else None)
                x.requires_grad_(True)
                (g,) = torch.autograd.grad(self._field_sdf(x, hp, obp).sum(), x, create_graph=True)
                eik.append(((g.norm(dim=-1) - 1.0) ** 2).mean())
        m = batch["mask"]
        target = batch["rgb"] * m[:, None]
        losses = {
            "rgb": self.cfg.w_rgb * (rgb - target).abs().mean(),
            "mask": self.cfg.w_mask * Fn.binary_cross_entropy(op.clamp(1e-4, 1 - 1e-4), m),
            "eikonal": self.cfg.w_eikonal * torch.stack(eik).mean() if eik else rgb.sum() * 0,
            "pose_reg": self.cfg.w_pose_reg * self.poses.penalty() if self.cfg.refine_pose else rgb.sum() * 0,
            "vgg": self._vgg_loss(ctx, gen) if self._vgg_on(ctx) else rgb.sum() * 0,
        }
        with torch.no_grad():
            mse = (rgb.clamp(0, 1) - target).pow(2).mean().clamp_min(1e-10)
            losses["psnr_batch"] = -10 * torch.log10(mse)
            field = self.scene.hand if self.scene.hand is not None else self.scene.obj
            losses["inv_s"] = field.inv_s.detach() if hasattr(field, "inv_s") else torch.zeros((), device=dev)
        return losses

    def _vgg_on(self, ctx) -> bool:
        return self.lpips is not None and ctx.step >= self.cfg.vgg_start

    def _vgg_loss(self, ctx, gen) -> Tensor:
        """LPIPS-VGG between a rendered ``patch_size`` patch and the image (random sample, training view, position)."""
        v, P = self.views, self.cfg.patch_size
        H, W = v.rgb.shape[-2:]
        s = int(torch.randint(0, v.rgb.shape[0], (1,), generator=gen))
        view = v.train_views[int(torch.randint(0, len(v.train_views), (1,), generator=gen))]
        ys, xs = v.mask[s, view, 0].nonzero(as_tuple=True)
        cy = int(ys.float().mean()) if len(ys) else H // 2
        cx = int(xs.float().mean()) if len(xs) else W // 2
        y0, x0 = max(0, min(H - P, cy - P // 2)), max(0, min(W - P, cx - P // 2))
        dev = self.poses.T.device
        o, d = camera_rays(v.K[s, view].to(dev), v.c2w[s, view].to(dev), H, W)
        pix = (torch.arange(y0, y0 + P, device=dev)[:, None] * W + torch.arange(x0, x0 + P, device=dev)[None]).reshape(-1)
        hp, obp = self.pose_of(s)
        out = self.scene.render(o[pix], d[pix], hp, obp, **self._render_kw(gen))
        pred = out.rgb.clamp(0, 1).T.reshape(1, 3, P, P)
        gt = (v.rgb[s, view] * v.mask[s, view])[:, y0:y0 + P, x0:x0 + P][None].to(dev)
        self.lpips.to(dev)
        return self.cfg.vgg_weight * self.lpips(pred, gt).mean()

    # -- evaluation -------------------------------------------------------------------------------
    def render_sample_view(self, s: int, view: int, refined: bool = True):
        """:class:`~.scene.RenderedViews` of sample ``s`` seen from its camera ``view``."""
        v = self.views
        H, W = v.rgb.shape[-2:]
        dev = self.poses.T.device
        hp, op = self.pose_of(s, refined)
        return render_views(self.scene, hp, op, v.K[s, view].to(dev), v.c2w[s, view].to(dev), H, W, chunk=self.cfg.eval_chunk,
                            n_samples=self.cfg.n_samples, n_importance=self.cfg.n_importance, up_steps=self.cfg.up_steps,
                            up_inv_s=self.cfg.up_inv_s)

    def evaluate(self, loader, ctx: Any = None) -> dict[str, float]:
        """PSNR / SSIM of the held-out views (module docstring)."""
        vals = {"psnr": [], "ssim": [], "psnr_fg": []}
        for items in loader:
            for s, view in items:
                r = self.render_sample_view(int(s), int(view))
                pred = r.rgb
                gt = (self.views.rgb[s, view] * self.views.mask[s, view])[None].to(pred.device)
                m = self.views.mask[s, view][None].to(pred.device)
                if self.views.ignore is not None:  # the other instance's pixels: no evidence, not scored
                    keep = 1.0 - self.views.ignore[s, view][None].to(pred.device)
                    gt, pred = gt * keep, pred * keep
                vals["psnr"].append(psnr(pred, gt).item())
                vals["ssim"].append(ssim(pred, gt).item())
                if m.sum() > 0:
                    vals["psnr_fg"].append(psnr(pred, gt, m).item())
        return {k: sum(x) / len(x) for k, x in vals.items() if x}


def make_pipeline(cfg: Any) -> SparseViewPipeline:
    """The trainer's factory: ``cfg.pipeline`` is a :class:`SparseViewConfig` (None: the defaults)."""
    pc = getattr(cfg, "pipeline", None)
    return SparseViewPipeline(pc if pc is not None else SparseViewConfig())


def load_scene(path: str | Path, map_location: str = "cpu") -> tuple[HOIScene, SparseViewConfig, dict]:
    """A trained scene from a trainer checkpoint of this pipeline.

    ``path`` may also be ``shipped:NAME`` for a model that ships with hoikit (:data:`SHIPPED`:
    ``hand``, ``object``, ``seq0-hand``, ``seq0-object``; commands and metrics in docs/results.md).

    Returns:
        ``(scene, config, extra)`` where ``extra`` holds ``content`` and, for objects, ``bbox`` /
        ``radius`` (the scene is in eval mode).

    Raises:
        FileNotFoundError: no such file.
        ValueError: an unknown shipped name, or a file that is not a readable checkpoint of this
            pipeline.
    """
    import json

    if str(path).startswith("shipped:"):
        name = str(path)[len("shipped:"):]
        if name not in SHIPPED:
            raise ValueError(f"no shipped sparse_view model {name!r}; there are {sorted(SHIPPED)}")
        path = Path(__file__).parent / "shipped" / SHIPPED[name]
    if not Path(path).is_file():
        raise FileNotFoundError(f"no sparse_view checkpoint at {path}")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)  # hoikit.train's format (plain tensors)
    except (RuntimeError, EOFError, OSError, pickle.UnpicklingError, zipfile.BadZipFile, ValueError, KeyError,
            IndexError, TypeError, AttributeError, UnicodeDecodeError) as e:  # a text file, a truncated file, ...
        first = str(e).splitlines()[0][:200] if str(e) else ""
        raise ValueError(f"{path} is not a readable checkpoint ({Path(path).stat().st_size} bytes; "
                         f"{type(e).__name__}{': ' + first if first else ''}); give a checkpoint of "
                         "`hoikit train sparse-view`") from None
    if not isinstance(ckpt, dict) or not isinstance(ckpt.get("modules"), dict) or "scene" not in ckpt["modules"]:
        raise ValueError(f"{path} is not a checkpoint of the sparse_view pipeline (no modules['scene'])")
    try:
        pc = json.loads(ckpt["config"]).get("pipeline") or {}
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        raise ValueError(f"{path} holds no readable config ({type(e).__name__}); give a checkpoint of "
                         "`hoikit train sparse-view`") from None
    cfg = config_from_dict(SparseViewConfig, pc)
    state = ckpt["modules"]["scene"]
    content = "hand" if any(k.startswith("hand.") for k in state) else "object"
    bbox = state.get("obj.bbox")
    radius = float(state["obj.radius"]) if "obj.radius" in state else 0.06
    scene = build_scene(cfg, content, bbox, radius)
    scene.load_state_dict(state)
    scene.eval()
    return scene, cfg, {"content": content, "bbox": bbox, "radius": radius}
