"""Online pose fitting of a video (Qu et al., ICCV 2023, Sec. 3.2.3, supplement A.7): sliding windows.

Every frame has its own hand (36) and object (9) parameters. The loss of a window of frames is the
mean of their frame losses (:func:`.fit.frame_objective`: render + pose + interaction + limits)
plus

- ``w_smooth * L_smooth`` over the window's joints and object vertices, with the frames just
  before and after the window included as fixed neighbours so windows join smoothly;
- ``w_stable * L_stable``: the hand's SDF at the object's vertices (fixed in object coordinates)
  keeps its value at contact vertices from frame to frame (:func:`.fit_losses.stable_contact_loss`).

A.7's divide-and-conquer scheme: "we select a sliding window with four adjacent frames, and
optimize the pose of each frame in the sliding window ... continued to be optimized for four times.
Then the optimization switches to the next time window. After ... the end of the video ... we
return to the first time window ... the optimization will iterate over the entire sequence for 5
times." Here: windows of ``cfg.window`` frames starting every ``cfg.window_stride`` frames (the
last one ending at the last frame); each visit runs ``cfg.window_repeats`` optimisations of
``cfg.window_steps`` Adam steps (a fresh Adam each), and the whole pass repeats ``cfg.sweeps``
times with the learning rate decaying over the passes. Optionally each frame first gets
``cfg.video_init_iterations`` steps of :func:`.fit.fit_frame`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Sequence

import torch
from torch import Tensor

from ...hand.kinematics import forward_kinematics
from .fit import (FitConfig, FitResult, FitScene, FrameParams, StepCallback, _object_world, fit_frame, frame_objective,
                  make_result, object_points_of)
from .fit_losses import smoothness_loss, stable_contact_loss
from .scene import HandPose, ObjectPose
from .views import ObservedViews

__all__ = ["VideoFitResult", "fit_video", "window_starts"]


@dataclass
class VideoFitResult:
    """Result of :func:`fit_video` for T frames (world frame, metres).

    Attributes:
        frames: per frame a :class:`.fit.FitResult` (its ``history`` is the per-frame start's).
        theta: (T, 36). object: (T, 9). joints: (T, 21, 3).
        history: per window step ``{"sweep", "start", "total", "frames", "smooth", "stable"}``.
        seconds: wall time.
    """

    frames: list[FitResult]
    theta: Tensor
    object: Tensor
    joints: Tensor
    history: list[dict] = field(default_factory=list)
    seconds: float = 0.0


def window_starts(T: int, window: int, stride: int) -> list[int]:
    """First frames of the sliding windows over ``T`` frames; the last window ends at frame T - 1."""
    if T < 1 or window < 1 or stride < 1:
        raise ValueError(f"need T, window, stride >= 1, got {T}, {window}, {stride}")
    if T <= window:
        return [0]
    starts = list(range(0, T - window + 1, stride))
    if starts[-1] + window < T:
        starts.append(T - window)
    return starts


def fit_video(scene: FitScene, frames: Sequence[ObservedViews], inits: Sequence[tuple[HandPose, ObjectPose]],
              cfg: FitConfig | None = None, on_step: StepCallback | None = None) -> VideoFitResult:
    """Fit the hand and object poses of a sequence of frames jointly (Qu et al., A.7).

    Args:
        scene: a :class:`.fit.FitScene`.
        frames: T frames' fitting views.
        inits: T ``(HandPose, ObjectPose)`` initialisations (the pose loss's anchors).
        cfg: :class:`.fit.FitConfig` (its video fields).
        on_step: :data:`.fit.StepCallback`, after every window step (``video_init_iterations``'
            per-frame steps are not counted).

    Returns:
        :class:`VideoFitResult`.
    """
    cfg = cfg or FitConfig()
    T = len(frames)
    if T < 1 or len(inits) != T:
        raise ValueError(f"need one init per frame and at least one frame, got {T} frames and {len(inits)} inits")
    t0 = time.perf_counter()
    dt, dev = frames[0].K.dtype, frames[0].K.device
    pts = object_points_of(scene, dt, dev)
    starts_hp = []
    for i in range(T):
        if cfg.video_init_iterations > 0:
            r = fit_frame(scene, frames[i], inits[i][0], inits[i][1], replace(cfg, iterations=cfg.video_init_iterations, seed=cfg.seed + i))
            starts_hp.append((r.hand_pose, r.object_pose, r.history))
        else:
            starts_hp.append((inits[i][0], inits[i][1], []))
    params = [FrameParams(h, o, cfg) for h, o, _ in starts_hp]
    with torch.no_grad():
        J0 = [forward_kinematics(h.theta.detach()[None], h.L.detach()[None]).joints[0] for h, _ in inits]
        V0 = [_object_world(pts, o.rot6d.detach(), o.T.detach()) for _, o in inits]
    gen = torch.Generator().manual_seed(cfg.seed)
    history: list[dict] = []
    starts = window_starts(T, cfg.window, cfg.window_stride)
    total_visits = max(cfg.sweeps * len(starts) * cfg.window_repeats * cfg.window_steps, 1)
    visit = 0
    for sweep in range(cfg.sweeps):
        for s in starts:
            idx = list(range(s, min(s + cfg.window, T)))
            ctx = ([s - 1] if s > 0 else []) + idx + ([idx[-1] + 1] if idx[-1] + 1 < T else [])
            for _ in range(cfg.window_repeats):
                groups = [g for i in idx for g in params[i].groups(cfg)]
                if not groups or cfg.window_steps == 0:
                    continue
                opt = torch.optim.Adam(groups)
                base = [g["lr"] for g in opt.param_groups]
                for _ in range(cfg.window_steps):
                    f = cfg.lr_decay ** (visit / total_visits)
                    for g, b in zip(opt.param_groups, base):
                        g["lr"] = b * f
                    visit += 1
                    opt.zero_grad(set_to_none=True)
                    loss, terms = _window_loss(scene, frames, params, idx, ctx, J0, V0, pts, cfg, gen)
                    loss.backward()
                    opt.step()
                    history.append({"sweep": sweep, "start": s, **terms})
                    if on_step is not None:
                        on_step(visit, total_visits, terms)
    results = [make_result(params[i], inits[i][0], inits[i][1], starts_hp[i][2], t0) for i in range(T)]
    return VideoFitResult(frames=results, theta=torch.stack([r.theta for r in results]),
                          object=torch.stack([r.object for r in results]), joints=torch.stack([r.joints for r in results]),
                          history=history, seconds=time.perf_counter() - t0)


def _window_loss(scene, frames, params, idx, ctx, J0, V0, pts, cfg: FitConfig, gen) -> tuple[Tensor, dict]:
    """Loss of one window (module docstring); neighbours in ``ctx`` outside ``idx`` are fixed."""
    frame_terms = []
    Js, Vs = {}, {}
    total = 0.0
    for i in idx:
        li, terms, J, V = frame_objective(scene, frames[i], params[i], J0[i], V0[i], pts, cfg, gen)
        total = total + li / len(idx)
        frame_terms.append(terms["total"])
        Js[i], Vs[i] = J, V
    for i in ctx:
        if i not in Js:
            with torch.no_grad():
                hp = params[i].hand()
                Js[i] = forward_kinematics(hp.theta[None], hp.L[None]).joints[0]
                Vs[i] = _object_world(pts, params[i].orot, params[i].otrans)
    smooth = stable = torch.zeros(())
    if len(ctx) > cfg.smooth_order and cfg.w_smooth > 0:
        smooth = smoothness_loss(torch.stack([Js[i] for i in ctx]), torch.stack([Vs[i] for i in ctx]), cfg.smooth_order)
        total = total + cfg.w_smooth * smooth
    if len(ctx) >= 2 and cfg.w_stable > 0:
        sd = []
        for i in ctx:
            hp = params[i].hand()
            if i in idx:
                sd.append(scene.hand_sdf(Vs[i], hp))
            else:
                with torch.no_grad():
                    sd.append(scene.hand_sdf(Vs[i], HandPose(theta=hp.theta.detach(), L=hp.L)))
        stable = stable_contact_loss(torch.stack(sd), cfg.stable_tau)
        total = total + cfg.w_stable * stable
    return total, {"total": float(total.detach()), "frames": sum(frame_terms) / len(frame_terms),
                   "smooth": float(smooth.detach()), "stable": float(stable.detach())}
