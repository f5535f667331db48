"""``DAPosePipeline``: Baek et al. (CVPR 2020) as the shared trainer drives it (see ``hoikit.train.pipeline``).

Modules ``net`` (g_FPE, g_HME, g_Tex, g_NR, g_GAN), ``d1`` and ``d2``; optimisers ``generator``
(``net``) and ``discriminator`` (``d1``, ``d2``). Phases (Sec. 3.4):

1. ``pretrain`` (``cfg.pretrain_steps``): the generator on L_Heat + L_Pos of x only (g_FPE and
   g_HME; the paper's first 30 epochs). Samples without pose labels supervise nothing here and are
   dropped before the forward pass.
2. ``joint``: every step the generator on L_Heat + L_Pos + L_Img, then the discriminators on
   L_d (Eq. 5). The discriminator step reuses the x'' of the generator's pass of the same step
   (detached), as CycleGAN-style training does, instead of a second full forward.

With ``cfg.occluder_prob > 0`` (not in the paper) a share of the labelled hand-only images of x
gets an object cut from ``cfg.occluder_data`` pasted near the hand, in either phase
(:mod:`.occluders`); L_Img's target for them stays the clean image.

Losses logged besides the optimised ones: ``mpjpe_mm`` (joints of x, labelled samples) and the
unweighted terms of L_d.
"""

from __future__ import annotations

import contextlib
import dataclasses
from typing import Any, Iterator

import torch
from torch import nn

from ...metrics.pose import THRESHOLDS_3D_20_50_MM, auc, pck_curve, per_joint_errors
from .._phases import PhaseSpec
from .batch import HAND, HOI, collate, prepare_batch
from .config import DAPoseConfig
from .losses import discriminator_losses, generator_losses
from .model import DAPoseNet, build_discriminators
from .occluders import occluder_bank, paste_occluders
from .refine import infer
from .synthetic import RandomHOIDataset

__all__ = ["DAPosePipeline", "PhaseSpec", "make_pipeline", "resolve_dataset"]

GENERATOR_LOSSES = ("heat", "pos", "img_adv", "img_l1", "sil", "twin", "prior")


DataSpec = Any  # a Dataset, a zero-argument callable returning one, or a string (see resolve_dataset)


def resolve_dataset(spec: DataSpec, cfg: DAPoseConfig, seed_offset: int = 0, balanced: bool = False):
    """The dataset a spec names.

    Args:
        spec: a map-style ``Dataset`` (used as is), a zero-argument callable returning one, ``""``
            (none), ``"random:N"`` (:class:`~hoikit.pipelines.da_pose.synthetic.RandomHOIDataset`
            of N samples at the config's size, seeded by ``data_seed + seed_offset``) or dataset
            folders by domain, ``"hand=DIR,hoi=DIR,paired=DIR"`` (:mod:`.data`).
        cfg: the pipeline config.
        seed_offset: added to ``data_seed`` for random data (the evaluation set uses 1).
        balanced: for string specs, a :class:`~hoikit.pipelines.da_pose.data.BalancedDomains` of
            the labelled (hand-only) and weak (HOI, paired) samples instead of their concatenation
            (``random:N``: N hand-only and N HOI / paired samples).

    Returns:
        The dataset, or None for ``""``.

    Raises:
        ValueError: a malformed ``random:N`` or data spec, or folders unfit for the model (see :mod:`.data`).
    """
    if spec is None or (isinstance(spec, str) and not spec.strip()):
        return None
    if isinstance(spec, torch.utils.data.Dataset):
        return spec
    if callable(spec):
        return spec()
    if not isinstance(spec, str):
        raise ValueError(f"a data spec is a Dataset, a callable or a string, got {type(spec).__name__}")
    if spec.startswith("random:"):
        try:
            n = int(spec.split(":", 1)[1])
        except ValueError:
            raise ValueError(f"random data is 'random:N' with an integer N, got {spec!r}") from None
        seed = cfg.data_seed + seed_offset
        if balanced:
            from .data import BalancedDomains

            return BalancedDomains(RandomHOIDataset(n, cfg.image_size, seed=seed, domains=(0,)),
                                   RandomHOIDataset(n, cfg.image_size, seed=seed + 1000, domains=(1, 2)))
        return RandomHOIDataset(n, cfg.image_size, seed=seed)
    from .data import balanced_dataset, mixed_dataset

    return balanced_dataset(spec, cfg.image_size) if balanced else mixed_dataset(spec, cfg.image_size)


@contextlib.contextmanager
def _frozen(*modules: nn.Module) -> Iterator[None]:
    """Parameters of ``modules`` do not require grad inside (gradients still flow through them)."""
    saved = [(p, p.requires_grad) for m in modules for p in m.parameters()]
    for p, _ in saved:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p, r in saved:
            p.requires_grad_(r)


class DAPosePipeline:
    """Baek et al.'s weakly-supervised domain adaptation for 3D hand pose, as a trainer pipeline.

    Args:
        cfg: :class:`DAPoseConfig`.
        train_data: the training set (overrides ``cfg.train_data``; see :func:`resolve_dataset`).
        eval_data: the evaluation set (overrides ``cfg.eval_data``).
    """

    def __init__(self, cfg: DAPoseConfig | None = None, train_data: DataSpec = None, eval_data: DataSpec = None):
        self.cfg = cfg or DAPoseConfig()
        if not isinstance(self.cfg, DAPoseConfig):
            raise ValueError(f"DAPosePipeline needs a DAPoseConfig, got {type(self.cfg).__name__}")
        self.net = DAPoseNet(self.cfg)
        self.d1, self.d2 = build_discriminators(self.cfg)
        self._train_spec = train_data if train_data is not None else self.cfg.train_data
        self._eval_spec = eval_data if eval_data is not None else self.cfg.eval_data
        self._fake: tuple[int, int, torch.Tensor] | None = None
        self._occluded: tuple[int, int, torch.Tensor] | None = None
        self._bank = None  # the occluder sprites, cut on first use

    # -- what the trainer asks for ----------------------------------------------------------------
    def modules(self) -> dict[str, nn.Module]:
        return {"net": self.net, "d1": self.d1, "d2": self.d2}

    def optimizers(self) -> dict[str, list[dict]]:
        g = {"params": list(self.net.parameters())}
        d = {"params": list(self.d1.parameters()) + list(self.d2.parameters())}
        if self.cfg.gen_lr:
            g["lr"] = self.cfg.gen_lr
        if self.cfg.disc_lr:
            d["lr"] = self.cfg.disc_lr
        return {"generator": [g], "discriminator": [d]}

    def phases(self) -> list[PhaseSpec]:
        joint = PhaseSpec("joint", None, ("generator", "discriminator"), GENERATOR_LOSSES + ("d",))
        if not self.cfg.pretrain_steps:
            return [joint]
        return [PhaseSpec("pretrain", self.cfg.pretrain_steps, ("generator",), ("heat", "pos", "prior")), joint]

    def train_dataset(self):
        ds = resolve_dataset(self._train_spec, self.cfg, 0, balanced=self.cfg.balanced_batches)
        if ds is None:
            raise ValueError("no training data: set pipeline.train_data (a dataset folder or random:N) "
                             "or pass train_data to DAPosePipeline")
        return ds

    def eval_dataset(self):
        return resolve_dataset(self._eval_spec, self.cfg, 1)

    def collate(self, samples):
        return collate(samples)

    # -- one step ---------------------------------------------------------------------------------
    def training_step(self, batch: dict, ctx: Any) -> dict[str, torch.Tensor]:
        """Losses for ``ctx.optimizer``: ``generator`` -> heat, pos (+ img_adv, img_l1 in the joint
        phase) and the diagnostic ``mpjpe_mm``; ``discriminator`` -> d and its terms."""
        b = prepare_batch(batch, self.cfg.image_size, self.cfg.use_hoi_pose_labels)
        key = (int(ctx.step), id(batch))
        if self.cfg.occluder_prob > 0:
            b = self._occlude(b, key)
        if ctx.losses is not None and not any(k in ctx.losses for k in ("img_adv", "img_l1", "d")):
            # warm-up: only labelled samples carry L_Heat / L_Pos, so the rest is not run at all
            labelled = b.pose | b.pose3d
            if labelled.any() and not labelled.all():
                b = b.select(labelled)
        if ctx.optimizer == "discriminator":
            fake = self._fake[2] if self._fake is not None and self._fake[:2] == key else None
            self._fake = None
            if fake is None:
                with torch.no_grad():
                    fake = self.net(b.rgb, b.K, full=True).x_dprime
            dl = discriminator_losses(self.d1, self.d2, b, fake, self.cfg)
            return {"d": dl.d} if ctx.losses is None else {"d": dl.d, **dl.terms}
        full = ctx.losses is None or any(k in ctx.losses for k in ("img_adv", "img_l1"))
        twin = self._twin_targets(b) if full and self.cfg.w_twin > 0 and b.has_twin.any() else None
        with _frozen(self.d1, self.d2):
            out = self.net(b.rgb, b.K, full=full)
            gl = generator_losses(out, b, self.d1 if full else None, self.d2 if full else None, self.cfg, twin=twin)
        self._fake = (*key, out.x_dprime.detach()) if full else None
        losses = gl.as_dict()
        if not full:
            losses.pop("img_adv")
            losses.pop("img_l1")
            losses.pop("sil", None)
            losses.pop("twin", None)
        if ctx.losses is None:  # every returned loss would be optimised: no diagnostics
            losses = {k: v for k, v in losses.items() if k in GENERATOR_LOSSES}
        return losses

    @torch.no_grad()
    def _occlude(self, b, key: tuple) -> Any:
        """``b`` with objects pasted onto a ``cfg.occluder_prob`` share of its labelled hand-only
        images (:func:`~hoikit.pipelines.da_pose.occluders.paste_occluders`, global torch RNG, which
        checkpoints keep); only x changes, so L_Img's target stays the unoccluded hand. Every
        optimiser's call of one step gets the same images."""
        if self._occluded is not None and self._occluded[:2] == key:
            rgb = self._occluded[2]
        else:
            if self._bank is None:
                if not self.cfg.occluder_data:
                    raise ValueError("pipeline.occluder_prob > 0 needs pipeline.occluder_data, an HOI folder to cut "
                                     "the objects from (`hoikit data generate --preset hoi`)")
                self._bank = occluder_bank(self.cfg.occluder_data, self.cfg.image_size)
            draw = torch.rand(b.size) < self.cfg.occluder_prob
            apply = draw.to(b.domain.device) & b.pose & (b.domain == HAND)
            rgb = paste_occluders(b.rgb, b.joints_2d, apply, self._bank, self.cfg.occluder_scale)[0]
            self._occluded = (*key, rgb)
        b = dataclasses.replace(b, rgb=rgb)
        return b

    @torch.no_grad()
    def _twin_targets(self, b) -> tuple[torch.Tensor, torch.Tensor]:
        """The twin term's labels: g_FPE's heatmaps (every stage, (T, B, 21, s, s)) and g_MR's joints
        ((B, 21, 3)) on the paired twins x_* (rows without a twin: zeros, masked out by the loss)."""
        sel = b.has_twin
        fpe = self.net.fpe(b.twin[sel])
        mesh = self.net.hme.decode(self.net.hme(fpe.features, fpe.heatmaps), b.K[sel], self.cfg.image_size)
        s = self.cfg.map_size
        heat = b.twin.new_zeros(len(fpe.stages), b.size, fpe.heatmaps.shape[1], s, s)
        joints = b.twin.new_zeros(b.size, mesh.joints.shape[1], 3)
        # under bf16 autocast the stages come back in bfloat16: the labels keep the batch's dtype
        heat[:, sel], joints[sel] = torch.stack(fpe.stages).to(heat.dtype), mesh.joints.to(joints.dtype)
        return heat, joints

    # -- evaluation -------------------------------------------------------------------------------
    def evaluate(self, loader, ctx: Any) -> dict[str, Any]:
        """Sec. 3.5 inference on the evaluation set; errors on every sample with ``has_pose``.

        Metrics: ``mpjpe_mm`` (final, refined if ``cfg.eval_refine``), ``mpjpe_mm_norefine``
        (p(0)), ``mpjpe_mm_init`` (the mesh of x), ``mpjpe_root_mm`` (root-relative, final),
        ``auc_20_50`` / ``auc_20_50_norefine`` (3D PCK over 20-50 mm), ``err2d_px`` (final,
        projected), ``mpjpe_mm_hand`` / ``mpjpe_mm_hoi`` (final, by domain), ``samples``; under
        ``per_sample`` the four mean joint errors of each labelled sample (the trainer writes them
        to ``out_dir/eval/`` for ``hoikit eval compare``).
        """
        finals, norefs, inits, gts, j2p, j2g, doms = [], [], [], [], [], [], []
        n = 0
        for batch in loader:
            b = prepare_batch(batch, self.cfg.image_size, use_hoi_pose_labels=True)
            n += b.size
            pred = infer(self.net, b.rgb, b.K, refine=self.cfg.eval_refine)
            keep = b.pose3d
            if not keep.any():
                continue
            finals.append(pred.joints[keep])
            norefs.append(pred.joints_norefine[keep])
            inits.append(pred.joints_x[keep])
            gts.append(b.joints_3d[keep])
            j2p.append(pred.joints_2d[keep])
            j2g.append(b.joints_2d[keep])
            doms.append(b.domain[keep])
        out = {"samples": float(n)}
        if not gts:
            return out
        gt, dom = torch.cat(gts), torch.cat(doms)
        err = {k: per_joint_errors(torch.cat(v), gt) for k, v in (("final", finals), ("noref", norefs), ("init", inits))}
        thr = THRESHOLDS_3D_20_50_MM
        out.update({
            "labelled": float(len(gt)),
            "mpjpe_mm": float(err["final"].mean()), "mpjpe_mm_norefine": float(err["noref"].mean()),
            "mpjpe_mm_init": float(err["init"].mean()),
            "mpjpe_root_mm": float(per_joint_errors(torch.cat(finals), gt, align="root").mean()),
            "auc_20_50": auc(pck_curve(err["final"], thr), thr), "auc_20_50_norefine": auc(pck_curve(err["noref"], thr), thr),
            "err2d_px": float((torch.cat(j2p) - torch.cat(j2g)).norm(dim=-1).mean()),
        })
        for name, code in (("hand", HAND), ("hoi", HOI)):
            sel = dom == code
            if sel.any():
                out[f"mpjpe_mm_{name}"] = float(err["final"][sel].mean())
        out["per_sample"] = {"mpjpe_mm": err["final"].mean(-1).tolist(), "mpjpe_mm_norefine": err["noref"].mean(-1).tolist(),
                             "mpjpe_mm_init": err["init"].mean(-1).tolist(),
                             "mpjpe_root_mm": per_joint_errors(torch.cat(finals), gt, align="root").mean(-1).tolist()}
        return out


def make_pipeline(cfg: Any) -> DAPosePipeline:
    """The trainer's factory: ``cfg`` is a ``hoikit.train.TrainConfig`` whose ``pipeline`` is a
    :class:`DAPoseConfig` (None: the defaults)."""
    pc = getattr(cfg, "pipeline", None)
    return DAPosePipeline(pc if pc is not None else DAPoseConfig())

