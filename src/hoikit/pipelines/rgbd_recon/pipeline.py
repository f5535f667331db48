"""``RGBDReconPipeline``: the Sensors 2026 RGB-D method as the shared trainer drives it (see
``hoikit.train.pipeline``).

One module ``net`` (:class:`~.model.RGBDReconNet`), one optimiser ``net``; trained end to end on the
weighted loss terms of :mod:`.losses` (Sec. 3.4), after an optional warm-up
(``cfg.interaction_warmup_steps``) in which the penetration and contact terms are logged only. Each training step resizes
the batch to the model's crop size, keeps ``cfg.sdf_points`` random SDF samples per image and
augments it (random rotation, colour jitter; Sec. 4.3) with the global torch RNG, which the
trainer checkpoints, so a resumed run is identical. Logged besides the optimised terms:
``joint_err_cm`` and ``corner_err_cm`` of the batch.

:meth:`RGBDReconPipeline.evaluate` reports the sparse metrics (hand joint error Eh, box corner
and object centre error Eo, 2D errors, occlusion accuracy) and the GCN meshes' vertex errors; the
mesh metrics of Tables 2-4 on the SDF meshes come from :mod:`.evaluate` with a mesher over
:meth:`RGBDReconNet.sdf_fn`.
"""

from __future__ import annotations

from typing import Any

import torch

from ...geometry.camera import project
from ...metrics.mesh import box_corner_error_cm, joint_error_cm, object_center_error_cm
from .._phases import PhaseSpec
from .batch import RGBDDataset, augment, collate, prepare_batch
from .config import RGBDReconConfig
from .losses import INTERACTION_TERMS, LOSS_WEIGHTS, dense_losses, occlusion_target, sparse_losses, surface_losses, total_loss
from .model import RGBDReconNet

__all__ = ["RGBDReconPipeline", "PhaseSpec", "make_pipeline", "resolve_dataset", "compute_losses"]


def resolve_dataset(spec: Any):
    """A dataset from a spec: a map-style Dataset (as is), a zero-argument callable returning one,
    ``""`` / None (none) or a dataset folder (:class:`~.batch.RGBDDataset`)."""
    if spec is None or (isinstance(spec, str) and not spec.strip()):
        return None
    if isinstance(spec, torch.utils.data.Dataset):
        return spec
    if callable(spec):
        return spec()
    if not isinstance(spec, str):
        raise ValueError(f"a data spec is a Dataset, a callable or a folder path, got {type(spec).__name__}")
    return RGBDDataset(spec)


def compute_losses(net: RGBDReconNet, b, cfg: RGBDReconConfig):
    """Forward ``b`` (an :class:`~.batch.RGBDBatch`) and return ``(output, RGBDLosses)``; terms with
    weight 0 are not computed."""
    out = net(b.rgb, b.depth, b.K)
    terms = sparse_losses(out, b, cfg)
    terms.update(dense_losses(out, b, net.hierarchies, net.hand_faces, net.object_faces))
    if net.scm is not None:
        terms.update(surface_losses(net, out, b, cfg))
    terms = {k: v for k, v in terms.items() if getattr(cfg, LOSS_WEIGHTS[k]) != 0}
    return out, total_loss(terms, cfg)


class RGBDReconPipeline:
    """The RGB-D paper's hand-object reconstruction as a trainer pipeline.

    Args:
        cfg: :class:`RGBDReconConfig`.
        train_data: the training set (overrides ``cfg.train_data``; see :func:`resolve_dataset`).
        eval_data: the evaluation set (overrides ``cfg.eval_data``).
    """

    def __init__(self, cfg: RGBDReconConfig | None = None, train_data: Any = None, eval_data: Any = None):
        self.cfg = cfg or RGBDReconConfig()
        if not isinstance(self.cfg, RGBDReconConfig):
            raise ValueError(f"RGBDReconPipeline needs an RGBDReconConfig, got {type(self.cfg).__name__}")
        self.net = RGBDReconNet(self.cfg)
        self._train_spec = train_data if train_data is not None else self.cfg.train_data
        self._eval_spec = eval_data if eval_data is not None else self.cfg.eval_data

    # -- what the trainer asks for ----------------------------------------------------------------
    def modules(self) -> dict[str, torch.nn.Module]:
        return {"net": self.net}

    def optimizers(self) -> dict[str, list[dict]]:
        return {"net": [{"params": list(self.net.parameters())}]}

    def phases(self) -> list[PhaseSpec]:
        """``warmup`` (``cfg.interaction_warmup_steps``, without the interaction terms), then ``train``."""
        train = PhaseSpec("train", None, ("net",), tuple(LOSS_WEIGHTS))
        if not self.cfg.interaction_warmup_steps:
            return [train]
        warm = tuple(k for k in LOSS_WEIGHTS if k not in INTERACTION_TERMS)
        return [PhaseSpec("warmup", self.cfg.interaction_warmup_steps, ("net",), warm), train]

    def train_dataset(self):
        ds = resolve_dataset(self._train_spec)
        if ds is None:
            raise ValueError("no training data: set pipeline.train_data to a folder made with "
                             "`hoikit data generate --preset rgbd --out DIR --num N` or pass train_data")
        cfg = self.cfg
        fields = getattr(ds, "fields", None)
        if cfg.input_mode == "rgbd_aff" and cfg.occlusion_label == "object" and fields is not None and "mask_object" not in fields:
            raise ValueError(f"occlusion_label='object' needs the object masks, and {getattr(ds, 'root', 'the training data')} "
                             "has no mask_object field: regenerate it with `hoikit data generate --preset rgbd` or set "
                             "pipeline.occlusion_label=any")
        return ds

    def eval_dataset(self):
        return resolve_dataset(self._eval_spec)

    def collate(self, samples):
        return collate(samples)

    # -- one step ---------------------------------------------------------------------------------
    def training_step(self, batch: dict, ctx: Any) -> dict[str, torch.Tensor]:
        """The weighted loss terms (names of :data:`~.losses.LOSS_WEIGHTS`) and two diagnostics."""
        cfg = self.cfg
        b = prepare_batch(batch, cfg.image_size, cfg.sdf_points)
        b = augment(b, cfg.rotate_deg, cfg.color_jitter)
        out, losses = compute_losses(self.net, b, cfg)
        res = {k: getattr(cfg, LOSS_WEIGHTS[k]) * v for k, v in losses.terms.items()}
        if ctx is not None and ctx.losses is not None:  # logged only (the phase optimises the terms)
            with torch.no_grad():
                res["joint_err_cm"] = (out.joints - b.joints_3d).norm(dim=-1).mean() * 100
                res["corner_err_cm"] = (out.corners - b.corners_3d).norm(dim=-1).mean() * 100
        return res

    # -- evaluation -------------------------------------------------------------------------------
    def evaluate(self, loader, ctx: Any = None) -> dict[str, Any]:
        """Sparse metrics and GCN-mesh vertex errors over the evaluation set (no augmentation).

        Metrics: ``hand_joint_err_cm`` (Eh, camera frame, no alignment), ``hand_joint_err_rr_cm``
        (wrist-aligned), ``corner_err_cm``, ``object_center_err_cm`` (Eo: centre of the box
        corners), ``joints2d_err_px`` / ``corners2d_err_px``, ``hand_vertex_err_cm`` /
        ``object_vertex_err_cm`` (mean vertex distance of the GCN meshes; the object against its
        shrink-wrapped ground truth), ``occlusion_acc`` and ``rgb_weight`` (adaptive fusion),
        ``sdf_l1_cm`` (clamped SDF error at the samples, with the SCM), ``samples``; and under
        ``per_sample`` each evaluation frame's value of the errors (NaN where a frame has no
        label), which the trainer writes to ``out_dir/eval/`` for ``hoikit eval compare``.
        """
        cfg = self.cfg
        acc: dict[str, list[torch.Tensor]] = {}

        def add(k: str, v: torch.Tensor) -> None:
            acc.setdefault(k, []).append(v.detach().cpu().double())

        for batch in loader:
            b = prepare_batch(batch, cfg.image_size, None)
            with torch.no_grad():
                out = self.net(b.rgb, b.depth, b.K)
                add("joints", out.joints), add("joints_gt", b.joints_3d)
                add("corners", out.corners), add("corners_gt", b.corners_3d)
                add("j2d", (out.uv[:, :21] - b.joints_2d).norm(dim=-1).mean(-1))
                add("c2d", (out.uv[:, 21:] - project(b.corners_3d, b.K)).norm(dim=-1).mean(-1))
                # per frame, NaN where the frame has no such label
                add("hv", torch.where(b.has_hand_mesh, (out.hand_vertices - b.hand_vertices).norm(dim=-1).mean(-1), torch.nan))
                add("ov", torch.where(b.has_object_mesh, (out.object_vertices - b.object_vertices).norm(dim=-1).mean(-1),
                                      torch.nan))
                if out.occlusion_logits is not None:
                    add("rgbw", out.rgb_weight)
                    target, labelled = occlusion_target(b, cfg)
                    if labelled.any():
                        hit = ((out.occlusion_logits > 0) == target).float().mean(-1)
                        add("occ", hit[labelled])
                if self.net.scm is not None and b.sdf_points is not None and b.has_sdf.any():
                    f = self.net.sdf(b.sdf_points, out)
                    d = cfg.sdf_delta_m
                    err = ((f.hand.clamp(-d, d) - b.sdf_hand.clamp(-d, d)).abs().mean(-1)
                           + (f.object.clamp(-d, d) - b.sdf_object.clamp(-d, d)).abs().mean(-1)) / 2
                    add("sdf", torch.where(b.has_sdf, err * 100, torch.nan))
                elif self.net.scm is not None:
                    add("sdf", torch.full((len(out.joints),), torch.nan))
        if "joints" not in acc:
            return {"samples": 0.0}
        cat = {k: torch.cat(v) for k, v in acc.items()}
        j, jg, c, cg = cat["joints"], cat["joints_gt"], cat["corners"], cat["corners_gt"]
        res = {
            "samples": float(len(j)),
            "hand_joint_err_cm": joint_error_cm(j, jg),
            "hand_joint_err_rr_cm": joint_error_cm(j - j[:, :1], jg - jg[:, :1]),
            "corner_err_cm": box_corner_error_cm(c, cg),
            "object_center_err_cm": object_center_error_cm(c.mean(1), cg.mean(1)),
            "joints2d_err_px": float(cat["j2d"].mean()), "corners2d_err_px": float(cat["c2d"].mean()),
        }
        for key, name, scale in (("hv", "hand_vertex_err_cm", 100), ("ov", "object_vertex_err_cm", 100),
                                 ("occ", "occlusion_acc", 1), ("rgbw", "rgb_weight", 1), ("sdf", "sdf_l1_cm", 1)):
            if key in cat and not cat[key].isnan().all():
                res[name] = float(cat[key].nanmean() * scale)
        per = {"hand_joint_err_cm": 100 * (j - jg).norm(dim=-1).mean(-1),
               "hand_joint_err_rr_cm": 100 * ((j - j[:, :1]) - (jg - jg[:, :1])).norm(dim=-1).mean(-1),
               "corner_err_cm": 100 * (c - cg).norm(dim=-1).mean(-1),
               "object_center_err_cm": 100 * (c.mean(1) - cg.mean(1)).norm(dim=-1),
               "joints2d_err_px": cat["j2d"], "corners2d_err_px": cat["c2d"],
               "hand_vertex_err_cm": 100 * cat["hv"], "object_vertex_err_cm": 100 * cat["ov"]}
        if "sdf" in cat:
            per["sdf_l1_cm"] = cat["sdf"]
        res["per_sample"] = {k: v.tolist() for k, v in per.items()}
        return res


def make_pipeline(cfg: Any) -> RGBDReconPipeline:
    """The trainer's factory: ``cfg`` is a ``hoikit.train.TrainConfig`` whose ``pipeline`` is an
    :class:`RGBDReconConfig` (None: the defaults)."""
    pc = getattr(cfg, "pipeline", None)
    return RGBDReconPipeline(pc if pc is not None else RGBDReconConfig())
