"""Losses of the online pose fitting of Qu et al. (ICCV 2023; supplement A.6, A.7; main paper Sec. 3.2).

Every function is pure: tensors in, a scalar tensor (or a small dataclass of them) out, on the
input's device and dtype. Distances are metres, so the squared terms are metres^2; the weights of
:class:`hoikit.pipelines.sparse_view.fit.FitConfig` bring them to comparable magnitudes.

- :func:`render_loss`: L1 colour + mask BCE (or L1) over sampled rays of the observed views, the
  render loss of the online stage (A.6: "optimizing the online stage loss ... with respect to
  theta_hand and theta_object" with the offline models fixed).
- :func:`pose_loss`: keep the estimate near its initialisation's joints and object vertices
  ``V = R_o V_o + T_o`` (A.6).
- :func:`contact_loss`, :func:`penetration_loss`, :func:`interaction_loss`: the interaction loss
  (A.6 / Sec. 3.2.2): query points near both surfaces (``|sdf_h| + |sdf_o|`` small) are pulled onto
  both surfaces; points inside both are pushed out. :func:`sample_near_surfaces` draws the query
  points.
- :func:`smoothness_loss`: joints and object vertices of neighbouring frames stay close (A.7).
- :func:`stable_contact_loss`: contact points on the object, in object coordinates, persist
  between frames (A.6: the object vertices ``V_o`` are fixed, so vertex ``v`` names the same object
  point in every frame; Fig. F(b)).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from ...hand.kinematics import BONE_PARENT_JOINT

__all__ = [
    "RenderLoss", "render_loss", "pose_loss", "contact_loss", "penetration_loss", "interaction_loss",
    "sample_near_surfaces", "smoothness_loss", "stable_contact_loss", "BONES",
]

#: (parent, child) joint pairs of the 20 bones, hoikit keypoint order.
BONES: tuple[tuple[int, int], ...] = tuple((p, c + 1) for c, p in enumerate(BONE_PARENT_JOINT))


def _check_rows(x: Tensor, name: str, cols: int | None) -> None:
    if not isinstance(x, Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if cols is None:
        if x.dim() != 1:
            raise ValueError(f"{name} must have shape (N,), got {tuple(x.shape)}")
    elif x.dim() != 2 or x.shape[1] != cols:
        raise ValueError(f"{name} must have shape (N, {cols}), got {tuple(x.shape)}")


@dataclass
class RenderLoss:
    """Terms of :func:`render_loss` (scalars): ``total = w_color * color + w_mask * mask``."""

    total: Tensor
    color: Tensor
    mask: Tensor


def render_loss(
    pred_rgb: Tensor,
    pred_opacity: Tensor,
    obs_rgb: Tensor,
    obs_mask: Tensor,
    *,
    w_color: float = 1.0,
    w_mask: float = 1.0,
    mask_loss: str = "bce",
    pred_field_opacity: Tensor | None = None,
    obs_field_masks: Tensor | None = None,
    color_weight: Tensor | None = None,
    eps: float = 1e-4,
) -> RenderLoss:
    """Render loss of the online fitting (Qu et al., A.6): L1 colour + mask term over sampled rays.

    ``color = sum_r c_r |rgb_r - obs_r|_1 / (3 sum_r c_r)`` (``c_r = color_weight``, default 1).
    ``mask``: binary cross-entropy ``-(m log o + (1 - m) log(1 - o))`` of the rendered opacity ``o``
    (clamped to ``[eps, 1 - eps]``) against the observed foreground ``m``, or ``|o - m|`` with
    ``mask_loss="l1"``; with per-field opacities and masks (hand, object) the term is averaged over
    the union mask and every field's mask, so the two silhouettes are told apart.

    Args:
        pred_rgb: (N, 3) rendered colour (composited over the background the caller chose).
        pred_opacity: (N,) accumulated weight of each ray, in [0, 1].
        obs_rgb: (N, 3) observed colour in [0, 1].
        obs_mask: (N,) observed foreground (hand or object) in {0, 1}.
        w_color, w_mask: weights.
        mask_loss: "bce" or "l1".
        pred_field_opacity: optional (N, F) per-field opacity (hand, object, ...).
        obs_field_masks: optional (N, F) observed visible mask of each field.
        color_weight: optional (N,) non-negative weight of each ray in the colour term.
        eps: clamp of the opacity inside the logarithms.

    Returns:
        :class:`RenderLoss`.
    """
    _check_rows(pred_rgb, "pred_rgb", 3)
    _check_rows(obs_rgb, "obs_rgb", 3)
    _check_rows(pred_opacity, "pred_opacity", None)
    _check_rows(obs_mask, "obs_mask", None)
    n = pred_rgb.shape[0]
    for name, t in (("obs_rgb", obs_rgb), ("pred_opacity", pred_opacity), ("obs_mask", obs_mask)):
        if t.shape[0] != n:
            raise ValueError(f"{name} has {t.shape[0]} rays, pred_rgb has {n}")
    if mask_loss not in ("bce", "l1"):
        raise ValueError(f"mask_loss must be 'bce' or 'l1', got {mask_loss!r}")
    if (pred_field_opacity is None) != (obs_field_masks is None):
        raise ValueError("pred_field_opacity and obs_field_masks must be given together")
    l1 = (pred_rgb - obs_rgb).abs().sum(-1)
    if color_weight is None:
        color = l1.mean() / 3.0
    else:
        if color_weight.shape != (n,):
            raise ValueError(f"color_weight must have shape ({n},), got {tuple(color_weight.shape)}")
        color = (color_weight * l1).sum() / (3.0 * color_weight.sum().clamp_min(1e-12))

    def mterm(o: Tensor, m: Tensor) -> Tensor:
        if mask_loss == "l1":
            return (o - m).abs().mean()
        o = o.clamp(eps, 1.0 - eps)
        return -(m * torch.log(o) + (1.0 - m) * torch.log(1.0 - o)).mean()

    mask = mterm(pred_opacity, obs_mask.to(pred_opacity))
    if pred_field_opacity is not None:
        if pred_field_opacity.shape != obs_field_masks.shape or pred_field_opacity.shape[0] != n:
            raise ValueError(f"pred_field_opacity {tuple(pred_field_opacity.shape)} and obs_field_masks "
                             f"{tuple(obs_field_masks.shape)} must both be (N={n}, F)")
        F = pred_field_opacity.shape[1]
        per = [mterm(pred_field_opacity[:, f], obs_field_masks[:, f].to(pred_opacity)) for f in range(F)]
        mask = (mask + sum(per)) / (1 + F)
    return RenderLoss(total=w_color * color + w_mask * mask, color=color, mask=mask)


def pose_loss(
    joints: Tensor, joints_init: Tensor, object_vertices: Tensor | None = None,
    object_vertices_init: Tensor | None = None, w_hand: float = 1.0, w_object: float = 1.0,
) -> Tensor:
    """Pose loss (Qu et al., A.6): stay near the initialisation.

    ``w_hand mean_j |J_j - J0_j|^2 + w_object mean_v |V_v - V0_v|^2`` (metres^2), where ``V = R_o V_o
    + T_o`` are the object's vertices under the current pose and ``V0`` under the initial one.

    Args:
        joints: (..., 21, 3) current joints. joints_init: same shape, the initialisation's.
        object_vertices: optional (..., V, 3) current object vertices. object_vertices_init: same.
        w_hand, w_object: weights.

    Returns:
        scalar tensor.
    """
    if joints.shape != joints_init.shape or joints.shape[-2:] != (21, 3):
        raise ValueError(f"joints and joints_init must both be (..., 21, 3), got {tuple(joints.shape)} and {tuple(joints_init.shape)}")
    loss = w_hand * ((joints - joints_init) ** 2).sum(-1).mean()
    if (object_vertices is None) != (object_vertices_init is None):
        raise ValueError("object_vertices and object_vertices_init must be given together")
    if object_vertices is not None:
        if object_vertices.shape != object_vertices_init.shape or object_vertices.shape[-1] != 3:
            raise ValueError(f"object_vertices {tuple(object_vertices.shape)} and object_vertices_init "
                             f"{tuple(object_vertices_init.shape)} must both be (..., V, 3)")
        loss = loss + w_object * ((object_vertices - object_vertices_init) ** 2).sum(-1).mean()
    return loss


def contact_loss(sdf_hand: Tensor, sdf_object: Tensor, threshold: float = 0.005) -> Tensor:
    """Contact term of the interaction loss (Qu et al., Sec. 3.2.2, A.6).

    Query points ``x`` with ``|sdf_h(x)| + |sdf_o(x)| < threshold`` lie near both surfaces; the loss
    ``mean_{x in C} (|sdf_h(x)| + |sdf_o(x)|)`` pulls each of them onto both surfaces (for a point
    outside both, ``sdf_h + sdf_o`` is at least the gap between the surfaces, so the loss is zero
    only where the surfaces touch). The set ``C`` is chosen without gradient; 0 when it is empty.

    Args:
        sdf_hand: (M,) hand SDF at the query points, metres (negative inside).
        sdf_object: (M,) object SDF at the same points.
        threshold: contact distance, metres.

    Returns:
        scalar tensor (metres).
    """
    _check_rows(sdf_hand, "sdf_hand", None)
    if sdf_object.shape != sdf_hand.shape:
        raise ValueError(f"sdf_object must have shape {tuple(sdf_hand.shape)}, got {tuple(sdf_object.shape)}")
    s = sdf_hand.abs() + sdf_object.abs()
    sel = (s < threshold).detach()
    if not bool(sel.any()):
        return (s * 0.0).sum()
    return s[sel].mean()


def penetration_loss(sdf_hand: Tensor, sdf_object: Tensor) -> Tensor:
    """Penetration term of the interaction loss (Qu et al., Sec. 3.2.2, A.6).

    ``mean_x min(relu(-sdf_h(x)), relu(-sdf_o(x)))`` over all query points: a point inside both
    shapes is pushed out of the one it is least deep in. Zero iff no query point lies inside both;
    for uniformly drawn points it is proportional to the intersection volume times its mean depth.

    Args:
        sdf_hand, sdf_object: (M,) SDFs at the query points, metres.

    Returns:
        scalar tensor (metres).
    """
    _check_rows(sdf_hand, "sdf_hand", None)
    if sdf_object.shape != sdf_hand.shape:
        raise ValueError(f"sdf_object must have shape {tuple(sdf_hand.shape)}, got {tuple(sdf_object.shape)}")
    return torch.minimum(torch.relu(-sdf_hand), torch.relu(-sdf_object)).mean()


def interaction_loss(sdf_hand: Tensor, sdf_object: Tensor, w_contact: float = 1.0, w_penetration: float = 1.0,
                     threshold: float = 0.005) -> Tensor:
    """Interaction loss ``w_contact * contact + w_penetration * penetration`` (Qu et al., A.6), metres."""
    return (w_contact * contact_loss(sdf_hand, sdf_object, threshold)
            + w_penetration * penetration_loss(sdf_hand, sdf_object))


def sample_near_surfaces(joints: Tensor, object_points: Tensor, n: int, sigma: float = 0.01,
                         generator: torch.Generator | None = None) -> Tensor:
    """Query points of the interaction loss near the hand and object surfaces.

    Half the points lie on the 20 bones (uniform bone, uniform position along it), half on the
    given object surface points, each moved by isotropic Gaussian noise of ``sigma`` metres (the
    hand's surface lies about a finger radius from its bones).

    Args:
        joints: (21, 3) hand joints, metres.
        object_points: (P, 3) points on the object surface, world frame.
        n: number of points (half hand, half object).
        sigma: noise, metres.
        generator: torch generator (reproducible draws).

    Returns:
        (n, 3) points, detached from ``joints`` and ``object_points``.
    """
    if joints.shape != (21, 3):
        raise ValueError(f"joints must have shape (21, 3), got {tuple(joints.shape)}")
    _check_rows(object_points, "object_points", 3)
    if n < 2:
        raise ValueError(f"n must be >= 2, got {n}")
    j = joints.detach()
    op = object_points.detach()
    kw = dict(dtype=j.dtype, device="cpu")
    nh = n // 2
    no = n - nh
    b = torch.randint(0, 20, (nh,), generator=generator)
    u = torch.rand(nh, 1, generator=generator, **kw)
    par = torch.tensor([p for p, _ in BONES])[b]
    chi = torch.tensor([c for _, c in BONES])[b]
    ph = j[par] + u.to(j.device) * (j[chi] - j[par])
    po = op[torch.randint(0, op.shape[0], (no,), generator=generator).to(op.device)]
    noise = torch.randn(n, 3, generator=generator, **kw).to(j.device) * sigma
    return torch.cat([ph, po.to(j)], 0) + noise


def smoothness_loss(joints: Tensor, object_vertices: Tensor | None = None, order: int = 1,
                    w_hand: float = 1.0, w_object: float = 1.0) -> Tensor:
    """Smoothness loss over neighbouring frames (Qu et al., Sec. 3.2.3, A.7).

    ``order=1``: ``mean_t mean_j |J_{t+1} - J_t|^2`` (plus the same for the object vertices);
    ``order=2``: squared accelerations ``|J_{t+1} - 2 J_t + J_{t-1}|^2``, which leave a constant
    velocity free. Metres^2.

    Args:
        joints: (T, 21, 3) joints of T consecutive frames (T > order).
        object_vertices: optional (T, V, 3) object vertices of the same frames.
        order: 1 (velocity) or 2 (acceleration).
        w_hand, w_object: weights.

    Returns:
        scalar tensor.
    """
    if order not in (1, 2):
        raise ValueError(f"order must be 1 or 2, got {order}")
    if joints.dim() != 3 or joints.shape[1:] != (21, 3):
        raise ValueError(f"joints must have shape (T, 21, 3), got {tuple(joints.shape)}")
    if joints.shape[0] <= order:
        raise ValueError(f"smoothness of order {order} needs at least {order + 1} frames, got {joints.shape[0]}")

    def diff(x: Tensor) -> Tensor:
        d = x[1:] - x[:-1]
        return d[1:] - d[:-1] if order == 2 else d

    loss = w_hand * (diff(joints) ** 2).sum(-1).mean()
    if object_vertices is not None:
        if object_vertices.dim() != 3 or object_vertices.shape[0] != joints.shape[0] or object_vertices.shape[2] != 3:
            raise ValueError(f"object_vertices must have shape (T={joints.shape[0]}, V, 3), got {tuple(object_vertices.shape)}")
        loss = loss + w_object * (diff(object_vertices) ** 2).sum(-1).mean()
    return loss


def stable_contact_loss(hand_sdf_at_object: Tensor, tau: float = 0.005) -> Tensor:
    """Stable-contact loss (Qu et al., Sec. 3.2.3, A.6, Fig. F(b)): contacts persist between frames.

    ``hand_sdf_at_object[t, v]`` is the hand's SDF at object vertex ``v`` (fixed in object
    coordinates, ``V_t = R_o,t V_o + T_o,t``) in frame ``t``. A vertex is in contact in a frame when
    that distance is small; its weight ``w = max(k_t, k_{t+1})``, ``k = exp(-(s / tau)^2)``, is taken
    without gradient (so breaking a contact cannot lower the loss), and

        ``L = sum_t sum_v w_tv |s_{t+1, v} - s_{t, v}| / sum_t sum_v w_tv``   (metres)

    is zero when every contact vertex keeps its distance to the hand from one frame to the next,
    i.e. the hand does not slide over (or lift off) the object's contact region.

    Args:
        hand_sdf_at_object: (T, V) hand SDF at the object's vertices, T >= 2 frames, metres.
        tau: contact distance scale, metres.

    Returns:
        scalar tensor (metres); 0 when no vertex is near the hand in any frame.
    """
    s = hand_sdf_at_object
    if s.dim() != 2 or s.shape[0] < 2:
        raise ValueError(f"hand_sdf_at_object must have shape (T >= 2, V), got {tuple(s.shape)}")
    if not tau > 0:
        raise ValueError(f"tau must be positive, got {tau}")
    with torch.no_grad():
        k = torch.exp(-(s / tau) ** 2)
        w = torch.maximum(k[1:], k[:-1])
    d = (s[1:] - s[:-1]).abs()
    return (w * d).sum() / w.sum().clamp_min(1e-12)
