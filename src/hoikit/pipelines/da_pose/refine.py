"""Inference of Baek et al. (CVPR 2020, Sec. 3.5) and its test-time refinement (Eq. 6).

Inference follows the training graph without supervision::

    x -> (f, h) -> x' -> (f', h') -> x'' = g_GAN(f, h, f', h') -> (f'', h'') = g_FPE(x'')
      -> p(0) = g_HME(f'', h'') -> p(T) by Eq. 6 -> mesh m'', joints y, final render z

Eq. 6 is plain steepest descent on ``E(p) = || [y(p)]_XY - j ||_2^2``, ``j`` the 2D joints read
from the heatmaps h'' (sub-pixel argmax, :func:`hoikit.nn.heatmap_argmax`), ``[y]_XY`` the joints
projected through the crop's K, T = 50 steps of size gamma = 0.01. The paper leaves the unit of the
2D joints open; we measure them in units of the crop side (``pixels / S``), the reading under which
a 0.01 step is stable (``hoikit.hand.KeypointFitConfig.baek2020_refinement`` makes the same choice for a
256-pixel crop). It is implemented here directly with autograd over our parameter vector p (the
camera part included) rather than through ``hoikit.hand.fit_to_keypoints``, whose variables are the
hand model's raw pose, shape and metric translation: Eq. 6 is a descent on p itself, and the
step's meaning depends on that parametrisation. Every sample descends independently (batched).
``DAPoseConfig.refine_depth = False`` holds p's depth entry fixed during the descent (not in the
paper; see that field for why).

Not in the paper: ``DAPoseConfig.refine_optimizer = "adam"`` runs the same energy with Adam
(Kingma & Ba 2015; gamma is then its learning rate), and ``refine_confidence`` weights each joint
by its heatmap peak (normalised to mean 1 per sample). Steepest descent with a step that is
stable for every sample moves p little in 50 steps; Adam's per-entry step sizes reach the heatmap
peaks' 2D positions much further (docs/experiments.md, 2026-12-24, the ``adam`` refinement).
``refine_optimizer = "lm"`` (not in the paper) minimises the same energy plus
``refine_prox |p - p(0)|^2`` by a few Levenberg-Marquardt iterations: about the accuracy of the
``adam`` recipe at a third of its time (docs/benchmarks.md). ``refine_prox_articulation`` gives
the finger articulation and shape entries their own, stronger proximal weight (the ``lm-fingers``
recipe), so the 2D energy mostly turns and places the hand and the network's fingers stay.
``refine_starts = n > 1`` (not in the paper) also starts the same refinement from p(0) with its
global rotation turned by the first n - 1 non-identity rotations of the cube
(:func:`rotated_starts`) and keeps, per sample, the start of least final energy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from ...geometry.camera import project
from ...geometry.rotations import (axis_angle_to_matrix, cube_rotations, matrix_to_axis_angle,
                                   matrix_to_rotation_6d, rotation_6d_to_matrix)
from ...nn.heatmaps import heatmap_argmax
from .config import REFINE_OPTIMIZERS, REFINEMENTS
from .model import DAPoseNet, HandMeshEstimator, check_inputs

__all__ = ["REFINE_OPTIMIZERS", "REFINEMENTS", "RefineResult", "refine_params", "rotated_starts", "refine_weights",
           "refine_to_heatmaps", "DAPosePrediction", "infer"]


@dataclass
class RefineResult:
    """Result of :func:`refine_params`.

    Attributes:
        params: (B, P) p(T).
        energy: (T + 1, B) E(p(t)) per step, crop-side units squared (``energy[0]`` at p(0), or at
            the kept start's p).
        start: (B,) long, the kept start (an index into :func:`hoikit.geometry.cube_rotations`;
            0 is p(0) itself, and every entry is 0 with a single start).
    """

    params: Tensor
    energy: Tensor
    start: Tensor | None = None


def reprojection_energy(hme: HandMeshEstimator, p: Tensor, target: Tensor, K: Tensor, image_size: int,
                        weights: Tensor | None = None) -> Tensor:
    """(B,) ``E(p) = sum_j w_j |project(y_j(p)) / S - target_j / S|^2`` (Eq. 6's energy; w = 1 by default)."""
    uv = project(hme.decode(p, K, image_size).joints, K)
    e = ((uv - target) / float(image_size)).pow(2).sum(-1)
    if weights is not None:
        e = e * weights
    return e.sum(-1)


def rotated_starts(hme: HandMeshEstimator, p: Tensor, rotations: Tensor) -> Tensor:
    """(B, P) parameters, (H, 3, 3) rotations Q -> (B, H, P): ``p`` with its global rotation R
    replaced by ``Q_h R``, which turns the decoded hand by ``Q_h`` in the camera frame about the anchor
    joint (the camera entries place that joint; articulation and shape are kept). Works for the
    axis-angle and the 6D rotation entries of :class:`ParamLayout`."""
    B, H = p.shape[0], rotations.shape[0]
    if rotations.shape[1:] != (3, 3):
        raise ValueError(f"rotations must be (H, 3, 3), got {tuple(rotations.shape)}")
    n = hme.layout.rotation
    rot = p[:, :n].to(torch.float64)
    Q = rotations.to(torch.float64)
    if n == 6:
        eye6 = torch.tensor([1.0, 0, 0, 0, 1.0, 0], dtype=torch.float64, device=p.device)
        turned = matrix_to_rotation_6d(Q[None] @ rotation_6d_to_matrix(rot + eye6)[:, None]) - eye6
    else:
        turned = matrix_to_axis_angle(Q[None] @ axis_angle_to_matrix(rot)[:, None])
    out = p[:, None].expand(B, H, p.shape[1]).clone()
    out[..., :n] = turned.to(p.dtype)
    return out


def refine_params(hme: HandMeshEstimator, p0: Tensor, target: Tensor, K: Tensor, image_size: int, steps: int = 50,
                  gamma: float = 0.01, weights: Tensor | None = None, hold_depth: bool = False,
                  optimizer: str = "gd", starts: int = 1, prox: float = 1e-3,
                  prox_articulation: float | None = None) -> RefineResult:
    """Eq. 6: ``p(t + 1) = p(t) - gamma * grad_p E(p(t))`` for ``steps`` iterations from ``p0``
    (``optimizer="gd"``), or ``steps`` Adam updates of learning rate ``gamma`` on the same energy
    (``"adam"``, default betas; not in the paper).

    Args:
        hme: the mesh estimator whose :meth:`~HandMeshEstimator.decode` maps p to joints.
        p0: (B, P) initial parameters (detached inside).
        target: (B, 21, 2) 2D joints j, pixels.
        K: (B, 3, 3) intrinsics.
        image_size: crop side S.
        steps: T.
        gamma: step size.
        weights: optional (B, 21) per-joint weights (Eq. 6 has none).
        hold_depth: keep the camera's log-depth offset (``hme.layout.depth_index``) at p0's; Eq. 6
            moves every entry (``DAPoseConfig.refine_depth``).
        optimizer: one of :data:`REFINE_OPTIMIZERS`. Every sample's descent is independent of the
            others' under each (Adam's moments are per entry). ``"lm"``: ``steps`` iterations of
            Levenberg-Marquardt on the same energy (not in the paper; ``gamma`` unused); its
            ``energy`` holds the first and the last value only.
        prox: weight of ``|p - p0|^2`` under ``"lm"`` (the others ignore it).
        prox_articulation: under ``"lm"``, the weight of that term on the articulation and shape
            entries instead (None: ``prox``).
        starts: 1 (from p0 alone), or up to 24: also from p0 turned by the next ``starts - 1``
            rotations of :func:`~hoikit.geometry.cube_rotations` (:func:`rotated_starts`); every start
            is refined alike, and per sample the one of least final energy is kept (ties: the
            earlier start, p0 first; a start whose energy is not finite is never kept unless all are).

    Returns:
        :class:`RefineResult`. Runs with gradients enabled even under ``torch.no_grad()``; the
        network's parameters receive no gradient.
    """
    B = p0.shape[0]
    if target.shape != (B, 21, 2) or K.shape != (B, 3, 3):
        raise ValueError(f"expected target (B, 21, 2) and K (B, 3, 3) with B={B}, got {tuple(target.shape)}, {tuple(K.shape)}")
    if steps < 0 or gamma < 0:
        raise ValueError(f"need steps >= 0 and gamma >= 0, got {steps}, {gamma}")
    if optimizer not in REFINE_OPTIMIZERS:
        raise ValueError(f"optimizer must be one of {REFINE_OPTIMIZERS}, got {optimizer!r}")
    for name, v in (("prox", prox), ("prox_articulation", prox_articulation)):
        if v is not None and not (math.isfinite(v) and v >= 0):
            raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    if weights is not None and (weights.shape != (B, 21) or not torch.isfinite(weights).all() or (weights < 0).any()):
        raise ValueError(f"weights must be (B, 21) = ({B}, 21), finite and >= 0, got {tuple(weights.shape)}")
    if not 1 <= starts <= 24:
        raise ValueError(f"starts must be in 1..24 (the rotations of the cube), got {starts}")
    if starts > 1:
        starts_p = rotated_starts(hme, p0.detach(), cube_rotations(torch.float64, p0.device)[:starts])
        rep = lambda t: None if t is None else t.repeat_interleave(starts, 0)  # noqa: E731
        res = refine_params(hme, starts_p.reshape(B * starts, -1), rep(target), rep(K), image_size, steps, gamma,
                            rep(weights), hold_depth, optimizer, prox=prox, prox_articulation=prox_articulation)
        final = torch.nan_to_num(res.energy[-1].view(B, starts), nan=float("inf"))
        best = final.argmin(1)  # the first minimum: the earlier start wins ties
        pick = torch.arange(B, device=p0.device) * starts + best
        return RefineResult(params=res.params[pick], energy=res.energy[:, pick], start=best)
    target, K = target.detach(), K.detach()
    moves = torch.ones((p0.shape[1],), dtype=p0.dtype, device=p0.device)
    if hold_depth:
        moves[hme.layout.depth_index] = 0.0
    if optimizer == "lm":
        proxes = torch.full_like(moves, prox)
        if prox_articulation is not None:
            lay = hme.layout
            proxes[lay.rotation:lay.rotation + lay.articulation + lay.shape] = prox_articulation
        return _refine_lm(hme, p0.detach(), target, K, image_size, steps, weights, moves, proxes)
    history = []
    with torch.enable_grad():
        p = p0.detach().clone().requires_grad_(True)
        opt = torch.optim.Adam([p], lr=gamma) if optimizer == "adam" else None
        for _ in range(steps):
            e = reprojection_energy(hme, p, target, K, image_size, weights)
            (g,) = torch.autograd.grad(e.sum(), p)
            history.append(e.detach())
            if opt is None:
                p = (p - gamma * moves * g).detach().requires_grad_(True)
            else:  # a held entry's gradient is 0, so its Adam moments and updates stay 0
                p.grad = g * moves
                opt.step()
        p = p.detach()
        with torch.no_grad():
            history.append(reprojection_energy(hme, p, target, K, image_size, weights))
    return RefineResult(params=p.detach(), energy=torch.stack(history),
                        start=torch.zeros(B, dtype=torch.long, device=p0.device))


def _refine_lm(hme: HandMeshEstimator, p0: Tensor, target: Tensor, K: Tensor, image_size: int, steps: int,
               weights: Tensor | None, moves: Tensor, prox: Tensor) -> RefineResult:
    """Levenberg-Marquardt (:func:`hoikit.geometry.optim.levenberg_marquardt`) on Eq. 6's energy plus
    a proximal term, ``|r|^2 + sum_i prox_i (p_i - p0_i)^2`` (``prox`` (P,) per entry) with ``r_j = sqrt(w_j) (project(y_j(p)) - target_j) / S``
    (without it the 2D energy pulls articulation and shape far off: their mean squares reached 280
    and 3200 on the validation sets); forward-difference Jacobians in the hand model's float32
    (step 1e-3 on p's entries)."""
    from ...geometry.optim import levenberg_marquardt

    B, S = p0.shape[0], float(image_size)
    sw = None if weights is None else weights.detach().clamp_min(0).sqrt()

    def residual(p: Tensor) -> Tensor:
        n = p.shape[0] // B
        Kn, tn = K.repeat_interleave(n, 0), target.repeat_interleave(n, 0)
        r = (project(hme.decode(p, Kn, image_size).joints, Kn) - tn) / S
        if sw is not None:
            r = r * sw.repeat_interleave(n, 0)[..., None]
        return torch.cat([r.reshape(p.shape[0], -1), prox.sqrt() * (p - p0.repeat_interleave(n, 0)) * moves], 1)

    history: list[float] = []
    with torch.no_grad():
        e0 = reprojection_energy(hme, p0, target, K, image_size, weights)
        p = levenberg_marquardt(residual, p0.clone(), steps, free=moves, h=1e-3, up=5.0, ridge=1e-6, history=history)
        e1 = reprojection_energy(hme, p, target, K, image_size, weights)
    return RefineResult(params=p, energy=torch.stack([e0, e1]), start=torch.zeros(B, dtype=torch.long, device=p0.device))


def refine_weights(confidence: Tensor) -> Tensor:
    """(B, 21) heatmap peak values -> (B, 21) per-joint weights of mean 1 per sample (negative peaks
    count 0; a sample whose peaks are all <= 0 gets uniform weights). Not in the paper."""
    c = confidence.clamp(min=0)
    total = c.sum(-1, keepdim=True)
    uniform = torch.ones_like(c)
    return torch.where(total > 0, c * c.shape[-1] / total.clamp(min=torch.finfo(c.dtype).tiny), uniform)


@dataclass
class DAPosePrediction:
    """Result of :func:`infer` (Sec. 3.5).

    Attributes:
        x_prime: (B, 3, S, S) x', the mesh render from x.
        x_dprime: (B, 3, S, S) x'', the GAN's hand-only image.
        z: (B, 3, S, S) the final mesh m'' rendered with the texture of (f'', h'').
        params: (B, P) the final parameters p(T) (p(0) without refinement).
        params_init: (B, P) p(0) = g_HME(f'', h'').
        vertices: (B, 778, 3) the final mesh m'', camera frame, metres.
        joints: (B, 21, 3) the final joints y, camera frame, metres.
        joints_2d: (B, 21, 2) y projected, pixels.
        joints_norefine: (B, 21, 3) the joints of p(0) ("wo/ test refine." of Fig. 4).
        joints_x: (B, 21, 3) the joints of the mesh m estimated from x ("init. mesh est." of Fig. 4).
        params_x: (B, P) the parameters of that mesh, g_HME(f, h).
        heatmap_joints: (B, 21, 2) j, the sub-pixel peaks of h'', pixels.
        heatmap_confidence: (B, 21) the peaks' heatmap values.
        heatmap_joints_x: (B, 21, 2) the sub-pixel peaks of h (g_FPE on x), pixels.
        heatmap_confidence_x: (B, 21) their heatmap values.
        energy: (T + 1, B) Eq. 6's energy along the refinement (one row without refinement).
    """

    x_prime: Tensor
    x_dprime: Tensor
    z: Tensor
    params: Tensor
    params_init: Tensor
    vertices: Tensor
    joints: Tensor
    joints_2d: Tensor
    joints_norefine: Tensor
    joints_x: Tensor
    params_x: Tensor
    heatmap_joints: Tensor
    heatmap_confidence: Tensor
    heatmap_joints_x: Tensor
    heatmap_confidence_x: Tensor
    energy: Tensor


@torch.no_grad()
def infer(net: DAPoseNet, x: Tensor, K: Tensor, refine: bool = True, steps: int | None = None,
          gamma: float | None = None) -> DAPosePrediction:
    """Baek et al.'s test-time pipeline on a batch of crops.

    Args:
        net: the trained generator side.
        x: (B, 3, S, S) input crops in [0, 1].
        K: (B, 3, 3) intrinsics of the crops.
        refine: run Eq. 6 (``cfg.refine_optimizer``, ``refine_confidence`` and ``refine_depth`` choose
            the variant).
        steps, gamma: override the config's T and gamma.

    Returns:
        :class:`DAPosePrediction`.
    """
    cfg = net.cfg
    check_inputs(x, K, cfg.image_size)
    S = cfg.image_size
    fpe = net.fpe(x)
    mesh_x, _, render = net.mesh_renderer(fpe, K)
    fpe_p = net.fpe(render.rgb)
    x2 = net.gan(fpe.features, fpe.heatmaps, fpe_p.features, fpe_p.heatmaps)
    fpe_pp = net.fpe(x2)
    p0 = net.hme(fpe_pp.features, fpe_pp.heatmaps)
    peaks = heatmap_argmax(fpe_pp.heatmaps, cfg.downsample)
    peaks_x = heatmap_argmax(fpe.heatmaps, cfg.downsample)
    mesh0 = net.hme.decode(p0, K, S)
    if refine and (steps if steps is not None else cfg.refine_steps) > 0:
        res = refine_to_heatmaps(net, p0, peaks.points, peaks.confidence, K, steps, gamma)
        p, energy = res.params, res.energy
        mesh = net.hme.decode(p, K, S)
    else:
        p, mesh = p0, mesh0
        weights = refine_weights(peaks.confidence) if cfg.refine_confidence else None
        energy = reprojection_energy(net.hme, p0, peaks.points, K, S, weights)[None]
    colors = net.tex(fpe_pp.features, fpe_pp.heatmaps)
    z = net.nr(mesh.vertices, colors, K).rgb
    return DAPosePrediction(
        x_prime=render.rgb, x_dprime=x2, z=z, params=p, params_init=p0, vertices=mesh.vertices, joints=mesh.joints,
        joints_2d=project(mesh.joints, K), joints_norefine=mesh0.joints, joints_x=mesh_x.joints, params_x=mesh_x.params,
        heatmap_joints=peaks.points, heatmap_confidence=peaks.confidence, heatmap_joints_x=peaks_x.points,
        heatmap_confidence_x=peaks_x.confidence, energy=energy)


def refine_to_heatmaps(net: DAPoseNet, p0: Tensor, points: Tensor, confidence: Tensor, K: Tensor,
                       steps: int | None = None, gamma: float | None = None) -> RefineResult:
    """The configured refinement (``net.cfg``'s optimiser, T, step, weights, depth rule) of ``p0`` (B, P)
    towards heatmap peaks ``points`` (B, 21, 2, pixels) of values ``confidence`` (B, 21); ``steps`` and
    ``gamma`` override T and the step. :func:`infer` refines p(0) on the peaks of h''; the evaluation
    also refines the x path's p on the peaks of h (``init_refined``), which any estimator has."""
    cfg = net.cfg
    weights = refine_weights(confidence) if cfg.refine_confidence else None
    return refine_params(net.hme, p0, points, K, cfg.image_size, cfg.refine_steps if steps is None else steps,
                         cfg.refine_gamma if gamma is None else gamma, weights=weights,
                         hold_depth=not cfg.refine_depth, optimizer=cfg.refine_optimizer, starts=cfg.refine_starts,
                         prox=cfg.refine_prox, prox_articulation=cfg.refine_prox_articulation)
