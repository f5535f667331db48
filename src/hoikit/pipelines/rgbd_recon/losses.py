"""The training losses of the Sensors 2026 RGB-D paper (Sec. 3.4, Eq. 9-12), each term named and
weighted in the config.

``L = L_sparse + L_dense + L_surface`` (Eq. 9):

* ``L_sparse`` (Eq. 10): ``pose2d`` (L1 of the refined 2D nodes, percent of the crop side; and
  ``pose2d_coarse`` of the coarse ones), ``pose3d`` (L1 of the corrected 3D nodes, cm; and
  ``pose3d_coarse`` of the back-projected ones), plus ``occlusion``, the binary cross-entropy of
  the occlusion predictor of Sec. 3.1.1 against the visibility labels (with the per-pixel mask: its
  logit map read at the labelled 2D joints).
* ``L_dense`` (Eq. 11, following Wang et al. 2023 / Pose2Mesh, Choi et al. 2020): ``vertex`` (L1 of
  the dense vertices, cm, hand + object; ``vertex_coarse`` for the first two stages against the
  ground truth at their nodes), ``normal`` (``|<unit predicted edge, ground-truth face normal>|``
  over the three edges of every face) and ``edge`` (L1 of predicted vs ground-truth edge lengths,
  cm).
* ``L_surface`` (Eq. 12, after Grasping Field, Karunratanakul et al. 2020): ``sdf`` (L1 of the SDFs
  clamped to ``[-delta, delta]``, delta = 1 cm, cm; see :func:`clamped_sdf_l1` for its gradient), ``penetration`` (``|f_h| + |f_o|`` over points
  predicted inside both), ``contact`` (``|f_h| + |f_o|`` over points with ``|f_h| + |f_o| < eps``,
  eps = 0.005; we read Eq. 12's ``f(x) . 1`` with absolute values, since with signed values the
  indicator would select every point deep inside either part), and ``mesh_penetration``: the
  predicted dense hand vertices inside the object's predicted SDF and vice versa (decoders frozen),
  which is how the SCM acts on the GCN meshes.

Per-point and per-vertex terms are means (so their size does not depend on the sample counts);
samples without a label (``has_*`` False) are left out of that label's terms.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor
from torch.nn import functional as F

from ...geometry.camera import project
from ...geometry.mesh import face_normals
from ...nn.reductions import masked_mean
from .batch import RGBDBatch
from .config import RGBDReconConfig
from .fusion import sample_at

__all__ = ["LOSS_WEIGHTS", "INTERACTION_TERMS", "RGBDLosses", "masked_mean", "occlusion_target", "clamped_sdf_l1", "interpenetration", "contact_loss",
           "normal_loss", "edge_length_loss", "vertex_l1", "sparse_losses", "dense_losses", "surface_losses",
           "total_loss"]

M_TO_CM = 100.0

#: The hand-object interaction terms (held back by ``cfg.interaction_warmup_steps``).
INTERACTION_TERMS = ("penetration", "contact", "mesh_penetration")

#: Config weight of each loss term.
LOSS_WEIGHTS = {
    "pose2d": "w_2d", "pose2d_coarse": "w_2d_coarse", "pose3d": "w_3d", "pose3d_coarse": "w_3d_coarse",
    "occlusion": "w_occlusion", "vertex": "w_vertex", "vertex_coarse": "w_vertex_coarse", "normal": "w_normal",
    "edge": "w_edge", "sdf": "w_sdf", "penetration": "w_penetration", "contact": "w_contact",
    "mesh_penetration": "w_mesh_penetration",
}


@dataclass
class RGBDLosses:
    """Unweighted terms by name (see the module docstring) and their weighted sum ``total``."""

    terms: dict[str, Tensor]
    total: Tensor


def clamped_sdf_l1(pred: Tensor, gt: Tensor, delta: float) -> Tensor:
    """Eq. 12's reconstruction term per sample: ``mean_x |clamp(pred, -d, d) - clamp(gt, -d, d)|``.

    The value is exactly Eq. 12's. Its gradient is the clamp's (1 inside the band, 0 where the
    prediction is saturated at the target's own bound) except where the prediction is saturated
    at the other bound than the target, where a plain clamp would give no gradient and the point
    could never come back into the band; there the gradient passes straight through (as if
    unclamped).

    Args:
        pred, gt: (B, N) signed distances (any length unit; ``delta`` in the same).

    Returns:
        (B,).
    """
    pc, gc = pred.clamp(-delta, delta), gt.clamp(-delta, delta)
    settled = (pred.abs() >= delta) & (pc == gc)
    pc = torch.where(settled, pc, pred + (pc - pred).detach())
    return (pc - gc).abs().mean(-1)


def interpenetration(f_hand: Tensor, f_obj: Tensor) -> Tensor:
    """Eq. 12's interpenetration term per sample: ``mean_x [f_h < 0 and f_o < 0] (|f_h| + |f_o|)``. (B,)."""
    inside = (f_hand < 0) & (f_obj < 0)
    return ((f_hand.abs() + f_obj.abs()) * inside).mean(-1)


def contact_loss(f_hand: Tensor, f_obj: Tensor, eps: float) -> Tensor:
    """Eq. 12's contact term per sample: ``mean_x [|f_h| + |f_o| < eps] (|f_h| + |f_o|)``. (B,)."""
    s = f_hand.abs() + f_obj.abs()
    return (s * (s < eps)).mean(-1)


def vertex_l1(pred: Tensor, gt: Tensor) -> Tensor:
    """Mean over vertices of the L1 norm of the error, per sample: (B, V, 3) -> (B,)."""
    return (pred - gt).abs().sum(-1).mean(-1)


def normal_loss(pred: Tensor, gt: Tensor, faces: Tensor) -> Tensor:
    """``mean_f mean_{(i, j) in f} |<(p_i - p_j) / |p_i - p_j|, n_f>|`` with ``n_f`` the ground truth's
    face normal (Pose2Mesh Eq. 6). (B, V, 3) x2, (F, 3) -> (B,)."""
    n = face_normals(gt, faces)  # (B, F, 3)
    total = 0.0
    for a, b in ((0, 1), (1, 2), (2, 0)):
        e = F.normalize(pred[:, faces[:, a]] - pred[:, faces[:, b]], dim=-1, eps=1e-12)
        total = total + (e * n).sum(-1).abs()
    return (total / 3.0).mean(-1)


def edge_length_loss(pred: Tensor, gt: Tensor, edges: Tensor) -> Tensor:
    """``mean_e | |p_i - p_j| - |g_i - g_j| |`` (Pose2Mesh Eq. 7), input units. (B,)."""
    lp = (pred[:, edges[:, 0]] - pred[:, edges[:, 1]]).norm(dim=-1)
    lg = (gt[:, edges[:, 0]] - gt[:, edges[:, 1]]).norm(dim=-1)
    return (lp - lg).abs().mean(-1)


def occlusion_target(b: RGBDBatch, cfg: RGBDReconConfig) -> tuple[Tensor, Tensor]:
    """The occlusion predictor's labels for ``cfg.occlusion_label``: ``(occluded (B, 21) bool,
    labelled (B,) bool)``; ``"object"`` counts only joints the object hides."""
    if cfg.occlusion_label == "object":
        has = b.has_visibility & (b.has_object_occlusion if b.has_object_occlusion is not None
                                  else torch.zeros_like(b.has_visibility))
        occ = b.joint_obj_occluded if b.joint_obj_occluded is not None else torch.zeros_like(b.joint_visible)
        return occ, has
    return ~b.joint_visible, b.has_visibility


def sparse_losses(out, b: RGBDBatch, cfg: RGBDReconConfig) -> dict[str, Tensor]:
    """``pose2d``, ``pose2d_coarse``, ``pose3d``, ``pose3d_coarse`` and (adaptive fusion) ``occlusion``."""
    S = cfg.image_size
    uv_gt = torch.cat([b.joints_2d, project(b.corners_3d, b.K)], 1)
    xyz_gt = b.nodes_3d
    all_ = torch.ones(b.size, dtype=torch.bool, device=b.rgb.device)
    l2 = lambda uv: masked_mean((uv - uv_gt).abs().sum(-1).mean(-1) * (100.0 / S), all_)  # noqa: E731
    l3 = lambda x: masked_mean((x - xyz_gt).abs().sum(-1).mean(-1) * M_TO_CM, all_)  # noqa: E731
    terms = {"pose2d": l2(out.uv), "pose2d_coarse": l2(out.uv_coarse), "pose3d": l3(out.xyz), "pose3d_coarse": l3(out.xyz_coarse)}
    occ_map = getattr(out, "occlusion_map", None)
    if occ_map is not None:  # per-pixel mask: its logits at the labelled joints' pixels (stride 4, see fusion.py)
        logits = sample_at(occ_map, b.joints_2d, S // occ_map.shape[-1])[..., 0]
    else:
        logits = out.occlusion_logits
    if logits is not None:
        target, labelled = occlusion_target(b, cfg)
        bce = F.binary_cross_entropy_with_logits(logits, target.to(logits.dtype), reduction="none").mean(-1)
        terms["occlusion"] = masked_mean(bce, labelled)
    return terms


def dense_losses(out, b: RGBDBatch, hierarchies, hand_faces: Tensor, object_faces: Tensor) -> dict[str, Tensor]:
    """``vertex``, ``vertex_coarse``, ``normal`` and ``edge`` for the hand and the object meshes (summed)."""
    terms = {k: 0.0 for k in ("vertex", "vertex_coarse", "normal", "edge")}
    for stages, gt, has, h, faces in ((out.hand_stages, b.hand_vertices, b.has_hand_mesh, hierarchies[0], hand_faces),
                                      (out.object_stages, b.object_vertices, b.has_object_mesh, hierarchies[1], object_faces)):
        pred = stages[-1]
        edges = h.edges[-1].to(pred.device)
        terms["vertex"] = terms["vertex"] + masked_mean(vertex_l1(pred, gt) * M_TO_CM, has)
        coarse = sum(vertex_l1(stages[lvl], h.downsample(gt, lvl)) for lvl in range(len(stages) - 1)) / (len(stages) - 1)
        terms["vertex_coarse"] = terms["vertex_coarse"] + masked_mean(coarse * M_TO_CM, has)
        terms["normal"] = terms["normal"] + masked_mean(normal_loss(pred, gt, faces), has)
        terms["edge"] = terms["edge"] + masked_mean(edge_length_loss(pred, gt, edges) * M_TO_CM, has)
    return terms


def surface_losses(model, out, b: RGBDBatch, cfg: RGBDReconConfig) -> dict[str, Tensor]:
    """``sdf``, ``penetration``, ``contact`` (at the batch's SDF samples) and ``mesh_penetration``.

    Returns an empty dict when the batch has no SDF samples.
    """
    if b.sdf_points is None:
        return {}
    f = model.sdf(b.sdf_points, out)
    fh, fo = f.hand * M_TO_CM, f.object * M_TO_CM
    gh, go = b.sdf_hand * M_TO_CM, b.sdf_object * M_TO_CM
    d = cfg.sdf_delta_m * M_TO_CM
    terms = {
        "sdf": masked_mean(clamped_sdf_l1(fh, gh, d) + clamped_sdf_l1(fo, go, d), b.has_sdf),
        "penetration": masked_mean(interpenetration(fh, fo), b.has_sdf),
        "contact": masked_mean(contact_loss(fh, fo, cfg.contact_eps_m * M_TO_CM), b.has_sdf),
    }
    fo_at_hand = model.sdf(out.hand_vertices, out, frozen=True, which="object").object
    fh_at_obj = model.sdf(out.object_vertices, out, frozen=True, which="hand").hand
    all_ = torch.ones(b.size, dtype=torch.bool, device=fh.device)
    terms["mesh_penetration"] = masked_mean((F.relu(-fo_at_hand).mean(-1) + F.relu(-fh_at_obj).mean(-1)) * M_TO_CM, all_)
    return terms


def total_loss(terms: dict[str, Tensor], cfg: RGBDReconConfig) -> RGBDLosses:
    """The weighted sum of the terms present (weights: :data:`LOSS_WEIGHTS` fields of the config)."""
    unknown = set(terms) - set(LOSS_WEIGHTS)
    if unknown:
        raise ValueError(f"unknown loss terms {sorted(unknown)}; known: {sorted(LOSS_WEIGHTS)}")
    terms = {k: v if isinstance(v, Tensor) else torch.tensor(float(v)) for k, v in terms.items()}
    total = sum(getattr(cfg, LOSS_WEIGHTS[k]) * v for k, v in terms.items())
    return RGBDLosses(terms, total)
