"""The losses of Baek et al. (CVPR 2020), Eq. 1-5, with per-sample domain masks.

Every supervised term is computed per sample and averaged over the samples that carry it
(``masked_mean``); a sample without the label contributes exactly zero value and zero gradient
(its target is replaced by the detached prediction, so no NaN or garbage label can leak in).

* Eq. 1, L_Heat: ``||h - h_GT||^2`` per CPM stage, for the heatmaps of x, x' and x'' (Sec. 3.4);
  per stage and image we take the mean over joints of the per-joint sum of squares.
* Eq. 4, L_Pos: joints y of g_MR(g_FPE(x)) and of g_MR(g_FPE(x')) against the labels: 3D in cm^2
  (mean over joints of the squared distance) and, from the same joints projected through K, 2D
  in (percent of the crop)^2 / 100.
* Eq. 2, L_Img: adversarial terms of d1 and d2 on x' and x'' (every sample), and L1 of x', x''
  to the masked hand-only target (hand-only and paired samples).
* Eq. 3, L_d: d1 real = masked hand-only images, fake = x'' (detached); d2 hand-only = masked
  hand-only images, HOI = x * s_HOI. Discriminator outputs are PatchGAN logits; every log-term is
  a binary cross-entropy with logits averaged over patches.
* The twin term (``w_twin``, not in the paper): L_Heat and L_Pos of x against the model's own,
  detached prediction on the paired hand-only twin x_* (:func:`twin_loss`).
* The parameter prior (``w_pose_prior``, ``w_shape_prior``, not in the paper): the mean squares of
  g_HME's articulation and shape entries in p, for x and x', every sample (:func:`param_prior`).
* The aligned 3D term (``w_pos3d_aligned``, not in the paper, part of "pos"): Eq. 4's 3D error
  after the rigid fit of the prediction onto the label (:func:`aligned_pose_loss`).
* Eq. 5: L = L_Heat + L_Pos + L_Img + L_d, each weighted by the config; the generator side steps on
  the first three, the discriminators on L_d.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ...geometry.alignment import orthogonal_procrustes
from ...geometry.camera import project
from ...nn.heatmaps import gaussian_heatmaps
from ...nn.reductions import masked_mean
from .batch import DABatch
from .config import DAPoseConfig
from .model import DAPoseOutput, HandMesh, ParamLayout

__all__ = [
    "masked_mean", "heatmap_targets", "heatmap_loss", "pose_loss", "aligned_pose_loss", "image_l1", "silhouette_terms", "twin_loss", "param_prior",
    "generator_adversarial", "discriminator_terms", "GeneratorLosses", "DiscriminatorLosses", "generator_losses", "discriminator_losses",
]


def heatmap_targets(joints_2d: Tensor, cfg: DAPoseConfig) -> Tensor:
    """h_GT: (B, 21, s, s) Gaussian heatmaps of the 2D joints (pixels) at the CPM's stride."""
    s = cfg.map_size
    return gaussian_heatmaps(joints_2d, (s, s), cfg.downsample, cfg.heatmap_sigma)


def heatmap_loss(stages: Sequence[Tensor], target: Tensor, mask: Tensor) -> Tensor:
    """Eq. 1 summed over CPM stages: per sample ``sum_t mean_j sum_pixels (h_t - h_GT)^2``, masked mean.

    Args:
        stages: per stage (B, J, s, s) heatmaps.
        target: (B, J, s, s) h_GT.
        mask: (B,) samples with 2D labels.
    """
    per = sum(((h - target) ** 2).sum((2, 3)).mean(1) for h in stages)
    return masked_mean(per, mask)


def pose_loss(mesh: HandMesh, b: DABatch, cfg: DAPoseConfig) -> tuple[Tensor, Tensor]:
    """Eq. 4 for the joints ``mesh.joints`` of one image: ``(3D term cm^2, 2D term)``, masked means."""
    y = mesh.joints
    t3 = torch.where(b.pose3d[:, None, None], b.joints_3d, y.detach())
    if cfg.pos3d_root_relative:
        d3 = (y - y[:, :1]) - (t3 - t3[:, :1])
    else:
        d3 = y - t3
    l3 = masked_mean((100.0 * d3).pow(2).sum(-1).mean(-1), b.pose3d)
    uv = project(y, b.K)
    t2 = torch.where(b.pose[:, None, None], b.joints_2d, uv.detach())
    d2 = (uv - t2) * (100.0 / cfg.image_size)
    l2 = masked_mean(d2.pow(2).sum(-1).mean(-1) / 100.0, b.pose)
    return l3, l2


def aligned_pose_loss(mesh: HandMesh, b: DABatch) -> Tensor:
    """The term of ``w_pos3d_aligned``: squared 3D joint error (cm^2, mean over joints) after rigid
    alignment, masked mean over samples with 3D labels.

    Per sample, the rotation R and translation that best map the predicted joints y onto the
    label (Kabsch 1976: SVD of the centred cross-covariance, determinant corrected so R is a
    rotation) are solved without gradient; the loss is ``mean_j |(y_j - mean(y)) R + mean(t) - t_j|^2``.
    Its gradient moves the joints relative to one another only as far as the aligned error asks,
    not towards a global rotation that the camera-frame term of Eq. 4 also asks for.

    Args:
        mesh: ``mesh.joints`` (B, 21, 3), metres.
        b: the batch (``joints_3d``, ``pose3d``).

    Returns:
        scalar tensor (0 when no sample has 3D labels).
    """
    y = mesh.joints
    t = torch.where(b.pose3d[:, None, None], b.joints_3d, y.detach())
    yc = y - y.mean(1, keepdim=True)
    tc = t - t.mean(1, keepdim=True)
    with torch.no_grad():  # the rotation is a constant of the term: no gradient through the SVD
        R = orthogonal_procrustes(yc.double(), tc.double())[0].to(y.dtype)  # yc @ R.T ~ tc
    d3 = yc @ R.transpose(1, 2) - tc
    return masked_mean((100.0 * d3).pow(2).sum(-1).mean(-1), b.pose3d)


def image_l1(x_hat: Tensor, target: Tensor, mask: Tensor) -> Tensor:
    """L1 terms of Eq. 2: per sample mean ``|x_hat - target|``, masked mean over samples with a target."""
    tgt = torch.where(mask[:, None, None, None], target, x_hat.detach())
    return masked_mean((x_hat - tgt).abs().mean((1, 2, 3)), mask)


def silhouette_terms(sil: Tensor, b: DABatch) -> tuple[Tensor, Tensor]:
    """The silhouette term of ``w_silhouette`` (see :class:`~hoikit.pipelines.da_pose.config.DAPoseConfig`).

    Args:
        sil: (B, 1, s, s) soft silhouette of the mesh of x, at the batch's resolution or an integer
            fraction of it (the masks are area-averaged down to it).
        b: the batch (``hand_silhouette``, ``has_silhouette``, ``mask_hoi``, ``has_hoi``).

    Returns:
        ``(iou, outside)``: the masked means over samples of the soft IoU loss
        ``1 - sum(a t) / sum(a + t - a t)`` (Kato et al., CVPR 2018) against the full hand mask, and
        over HOI samples without one of the share of the silhouette outside s_HOI,
        ``sum(a (1 - s_HOI)) / sum(a)``.
    """
    s = sil.shape[-1]
    t = F.adaptive_avg_pool2d(b.hand_silhouette.to(sil.dtype), s)
    fg = F.adaptive_avg_pool2d(b.mask_hoi.to(sil.dtype), s)
    inter = (sil * t).sum((1, 2, 3))
    union = (sil + t - sil * t).sum((1, 2, 3))
    iou = masked_mean(1.0 - inter / union.clamp_min(1e-6), b.has_silhouette)
    outside = (sil * (1.0 - fg)).sum((1, 2, 3)) / sil.sum((1, 2, 3)).clamp_min(1e-6)
    return iou, masked_mean(outside, b.has_hoi & ~b.has_silhouette)


def twin_loss(out: DAPoseOutput, teacher_stages: Tensor, teacher_joints: Tensor, b: DABatch, cfg: DAPoseConfig) -> Tensor:
    """The twin term of ``w_twin`` (see :class:`~hoikit.pipelines.da_pose.config.DAPoseConfig`), unweighted
    by ``w_twin``: per paired sample, L_Heat (Eq. 1) of each CPM stage of x against the same stage
    on the twin x_*, plus L_Pos (Eq. 4, 3D cm^2 and 2D through K, with ``w_pos3d`` / ``w_pos2d``) of
    the mesh of x against the twin's joints; masked mean over ``b.has_twin``. Zero when x = x_*.

    Args:
        out: the pass on x (``out.fpe.stages``, ``out.mesh.joints``).
        teacher_stages: (T, B, 21, s, s) g_FPE's heatmaps of x_*, every stage (detached; rows
            without a twin are ignored).
        teacher_joints: (B, 21, 3) m, the joints of g_MR on x_* (detached; likewise).
        b: the batch (``has_twin``, ``K``).
    """
    m = b.has_twin
    if teacher_stages.shape[0] != len(out.fpe.stages):
        raise ValueError(f"teacher_stages has {teacher_stages.shape[0]} stages, the CPM {len(out.fpe.stages)}")
    mh = m[:, None, None, None]
    per = sum(((h - torch.where(mh, t.detach(), h.detach())) ** 2).sum((2, 3)).mean(1)
              for h, t in zip(out.fpe.stages, teacher_stages))
    heat = masked_mean(per, m)
    y = out.mesh.joints
    ty = torch.where(m[:, None, None], teacher_joints.detach(), y.detach())
    l3 = masked_mean((100.0 * (y - ty)).pow(2).sum(-1).mean(-1), m)
    d2 = (project(y, b.K) - project(ty, b.K)) * (100.0 / cfg.image_size)
    l2 = masked_mean(d2.pow(2).sum(-1).mean(-1) / 100.0, m)
    return cfg.w_heat * heat + cfg.w_pos3d * l3 + cfg.w_pos2d * l2


def param_prior(params: Tensor, layout: ParamLayout) -> tuple[Tensor, Tensor]:
    """The L2 prior on a parameter vector's articulation and shape, ``(articulation term, shape
    term)``, means over the batch. MANO-parameter regressors regularise ``||theta||^2`` and
    ``||beta||^2`` (e.g. Boukhayma et al., CVPR 2019); here each is a per-entry mean, so the
    weights do not scale with the entry counts.

    Args:
        params: (B, P) parameter vectors p of g_HME.
        layout: where the articulation and shape entries are in p.

    Returns:
        Two () tensors; the shape term is 0 when the layout has no shape entries.
    """
    _, art, beta, _ = layout.split(params)
    pose = art.pow(2).mean(1).mean()
    shape = beta.pow(2).mean(1).mean() if beta.shape[1] else params.sum() * 0.0
    return pose, shape


def _bce(logits: Tensor, label: float) -> Tensor:
    """(B,) patch-mean binary cross-entropy of (B, 1, h, w) logits against a constant label."""
    return F.binary_cross_entropy_with_logits(logits, torch.full_like(logits, label), reduction="none").mean((1, 2, 3))


def generator_adversarial(logits: Tensor, mode: str = "nonsaturating") -> Tensor:
    """(B,) generator term of Eq. 2 for the logits of one discriminator on generated images.

    ``minimax``: ``log(1 - d(x))`` as printed (minimised); ``nonsaturating``: ``-log d(x)``, the
    same fixed point with useful gradients while the discriminator wins (Goodfellow et al. 2014).
    """
    if mode == "minimax":
        return -F.softplus(logits).mean((1, 2, 3))  # log(1 - sigmoid(l)) = -softplus(l)
    if mode == "nonsaturating":
        return _bce(logits, 1.0)
    raise ValueError(f"adversarial mode must be 'nonsaturating' or 'minimax', got {mode!r}")


@dataclass
class GeneratorLosses:
    """Weighted generator-side losses (scalars) and unweighted diagnostics (detached).

    Attributes:
        heat: w_heat * L_Heat over x (and x', x'' in a full pass).
        pos: L_Pos over x (and x'), 3D and 2D parts weighted.
        img_adv: w_img_adv * adversarial terms of L_Img (0 in a warm-up pass).
        img_l1: w_img_l1 * L1 terms of L_Img (0 in a warm-up pass).
        diagnostics: {name: () detached tensor}, e.g. ``mpjpe_mm`` of y on labelled samples.
        sil: w_silhouette * (IoU loss + outside share), None unless the pass has a silhouette.
        twin: w_twin * :func:`twin_loss`, None unless the pass has the twin's prediction.
        prior: w_pose_prior and w_shape_prior times :func:`param_prior` of the meshes of x and x',
            None when both weights are 0.
    """

    heat: Tensor
    pos: Tensor
    img_adv: Tensor
    img_l1: Tensor
    diagnostics: dict[str, Tensor]
    sil: Tensor | None = None
    twin: Tensor | None = None
    prior: Tensor | None = None

    def as_dict(self) -> dict[str, Tensor]:
        extra = {k: v for k, v in (("sil", self.sil), ("twin", self.twin), ("prior", self.prior)) if v is not None}
        return {"heat": self.heat, "pos": self.pos, "img_adv": self.img_adv, "img_l1": self.img_l1, **extra, **self.diagnostics}


def generator_losses(out: DAPoseOutput, b: DABatch, d1: nn.Module | None, d2: nn.Module | None, cfg: DAPoseConfig,
                     twin: tuple[Tensor, Tensor] | None = None) -> GeneratorLosses:
    """L_Heat (Eq. 1), L_Pos (Eq. 4) and, when ``out`` has the x' / x'' branches, L_Img (Eq. 2).

    Args:
        out: a training pass of :class:`~hoikit.pipelines.da_pose.model.DAPoseNet`.
        b: the prepared batch.
        d1, d2: the discriminators (their parameters should not require grad during this step).
        cfg: weights and modes.
        twin: ``(stages (T, B, 21, s, s), joints (B, 21, 3))`` of the model on ``b.twin`` (detached):
            adds the twin term (:func:`twin_loss`, times ``cfg.w_twin``).
    """
    target = heatmap_targets(b.joints_2d, cfg)
    fpes = [out.fpe] + [f for f in (out.fpe_prime, out.fpe_dprime) if f is not None]
    heat = sum(heatmap_loss(f.stages, target, b.pose) for f in fpes)
    pos, prior = [], None
    meshes = [out.mesh] + ([out.mesh_prime] if out.mesh_prime is not None else [])
    for mesh in meshes:
        l3, l2 = pose_loss(mesh, b, cfg)
        pos.append(cfg.w_pos3d * l3 + cfg.w_pos2d * l2)
        if cfg.w_pos3d_aligned > 0:
            pos.append(cfg.w_pos3d_aligned * aligned_pose_loss(mesh, b))
    if cfg.w_pose_prior > 0 or cfg.w_shape_prior > 0:
        layout = ParamLayout.from_config(cfg)
        terms = [param_prior(m.params, layout) for m in meshes]
        prior = sum(cfg.w_pose_prior * pt + cfg.w_shape_prior * st for pt, st in terms)
    zero = out.fpe.heatmaps.sum() * 0.0
    adv, l1 = zero, zero
    if out.x_dprime is not None:
        x1, x2 = out.x_prime, out.x_dprime
        l1 = image_l1(x2, b.hand_target, b.has_target) + image_l1(x1, b.hand_target, b.has_target)
        if d1 is not None and d2 is not None:
            both = torch.cat([x2, x1])
            adv = sum(generator_adversarial(d(both), cfg.adv_loss).mean() * 2.0 for d in (d1, d2))
    sil = None
    with torch.no_grad():
        err = (out.mesh.joints - b.joints_3d).norm(dim=-1).mean(-1) * 1000.0
        diag = {"mpjpe_mm": masked_mean(err, b.pose3d)}
    if out.silhouette is not None:
        iou, outside = silhouette_terms(out.silhouette, b)
        sil = cfg.w_silhouette * (iou + outside)
        diag.update(sil_iou_loss=iou.detach(), sil_outside=outside.detach())
    tw = None
    if twin is not None:
        tw = cfg.w_twin * twin_loss(out, twin[0], twin[1], b, cfg)
    return GeneratorLosses(heat=cfg.w_heat * heat, pos=sum(pos), img_adv=cfg.w_img_adv * adv,
                           img_l1=cfg.w_img_l1 * l1, diagnostics=diag, sil=sil, twin=tw, prior=prior)


@dataclass
class DiscriminatorLosses:
    """L_d (Eq. 3, weighted) and its four (five) unweighted terms (detached)."""

    d: Tensor
    terms: dict[str, Tensor]


def discriminator_terms(d1: nn.Module, d2: nn.Module, b: DABatch, x_dprime: Tensor, d2_on_generated: bool = False) -> dict[str, Tensor]:
    """The terms of Eq. 3 as scalars (masked means of patch-mean BCEs):

    ``d1_real = -E log d1(x s_Hand)``, ``d1_fake = -E log(1 - d1(x''))``,
    ``d2_hand = -E log d2(x s_Hand)``, ``d2_hoi = -E log(1 - d2(x s_HOI))``
    (+ ``d2_fake = -E log(1 - d2(x''))`` with ``d2_on_generated``).
    """
    B = b.size
    fake = x_dprime.detach()
    everyone = torch.ones(B, dtype=torch.bool, device=fake.device)
    l1 = d1(torch.cat([b.hand_target, fake]))
    terms = {"d1_real": masked_mean(_bce(l1[:B], 1.0), b.has_target), "d1_fake": masked_mean(_bce(l1[B:], 0.0), everyone)}
    imgs = [b.hand_target, b.hoi_real] + ([fake] if d2_on_generated else [])
    l2 = d2(torch.cat(imgs))
    terms["d2_hand"] = masked_mean(_bce(l2[:B], 1.0), b.has_target)
    terms["d2_hoi"] = masked_mean(_bce(l2[B:2 * B], 0.0), b.has_hoi)
    if d2_on_generated:
        terms["d2_fake"] = masked_mean(_bce(l2[2 * B:], 0.0), everyone)
    return terms


def discriminator_losses(d1: nn.Module, d2: nn.Module, b: DABatch, x_dprime: Tensor, cfg: DAPoseConfig) -> DiscriminatorLosses:
    """Eq. 3 weighted by ``cfg.w_d``, with the terms for logging."""
    terms = discriminator_terms(d1, d2, b, x_dprime, cfg.d2_on_generated)
    total = sum(terms.values())
    return DiscriminatorLosses(d=cfg.w_d * total, terms={k: v.detach() for k, v in terms.items()})
