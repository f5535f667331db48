"""Online pose fitting of Qu et al. (ICCV 2023; supplement A.6, A.7): hand theta (36) and object pose (9) per frame.

With the scene's hand and object models fixed, ``fit_frame`` optimises the 36 hand parameters of
:mod:`hoikit.hand.kinematics` (6D palm rotation, root translation, 27 angles; the bone lengths L
stay fixed, A.4/A.6) and the 9 object parameters (6D rotation + translation, A.5) with Adam on

    L = L_render + L_pose + L_interact (+ w_limits * anatomical limit penalty)

(:mod:`.fit_losses`): ``L_render`` over ``rays_per_step`` rays drawn from the observed views per
step, ``L_pose`` towards the initialisation's joints and object vertices, ``L_interact`` on query
points near both surfaces. ``fit_video`` (:mod:`.video`) adds the smoothness and stable-contact
losses with A.7's sliding windows.

The scene is anything with the three methods of :class:`FitScene` — the neural ``HOIScene`` of
:mod:`.scene` or the analytic :class:`.analytic.AnalyticHOIScene`; an ``object_points`` attribute
(P, 3), points on the object's surface in its own frame (Qu et al.'s fixed ``V_o``), is used when
present (else see :func:`object_points_of`).
"""

from __future__ import annotations

import math
import time
import weakref
from dataclasses import dataclass, field
from typing import Callable, Protocol, runtime_checkable

import numpy as np
import torch
from torch import Tensor

from ...geometry.rotations import rotation_6d_to_matrix
from ...hand.kinematics import forward_kinematics, param_limit_penalty
from ...render.volume import VolumeRenderOutput
from .fit_losses import interaction_loss, pose_loss, render_loss, sample_near_surfaces
from .scene import HandPose, ObjectPose
from .views import ObservedViews, sample_rays

__all__ = ["FitScene", "FitConfig", "FitResult", "FrameParams", "fit_frame", "frame_objective", "StepCallback",
           "object_points_of", "fallback_object_points"]

#: ``on_step(steps_done, total_steps, terms)``: called after every optimisation step of
#: :func:`fit_frame` and :func:`.video.fit_video` (``terms``: that step's loss terms as floats).
StepCallback = Callable[[int, int, dict], None]


@runtime_checkable
class FitScene(Protocol):
    """What the fitting needs of a scene (the neural ``HOIScene`` and ``AnalyticHOIScene`` both have it)."""

    def render(self, rays_o: Tensor, rays_d: Tensor, hand_pose: HandPose, object_pose: ObjectPose,
               **kw) -> VolumeRenderOutput: ...

    def hand_sdf(self, x: Tensor, hand_pose: HandPose) -> Tensor: ...

    def object_sdf(self, x: Tensor, object_pose: ObjectPose) -> Tensor: ...


@dataclass
class FitConfig:
    """Settings of :func:`fit_frame` and :func:`hoikit.pipelines.sparse_view.video.fit_video`."""

    iterations: int = 100
    """Adam steps per frame (fit_frame; fit_video's per-frame start)."""
    rays_per_step: int = 512
    """Rays drawn from the observed views per step (spread evenly over the views)."""
    fg_fraction: float = 0.75
    """Share of the rays drawn inside the grown foreground box of each view."""
    lr: float = 0.05
    """Adam learning rate of the rotations (6D) and angles (radians)."""
    lr_translation: float = 0.002
    """Adam learning rate of the hand's root and the object's translation (metres)."""
    lr_decay: float = 0.1
    """The learning rates decay exponentially to ``lr * lr_decay`` over the steps."""
    w_color: float = 1.0
    """Weight of the L1 colour term."""
    w_mask: float = 0.5
    """Weight of the mask term."""
    mask_loss: str = "bce"
    """'bce' or 'l1'."""
    field_masks: bool = True
    """Compare the hand's and the object's rendered opacity with their own visible masks too."""
    background: str = "observed"
    """Colour behind the scene: 'observed' (the observed pixel: background rays cost nothing unless
    the scene covers them) or 'black'."""
    w_pose_hand: float = 20.0
    """Weight of the mean squared joint offset from the initialisation, per m^2."""
    w_pose_object: float = 20.0
    """Weight of the mean squared object-vertex offset from the initialisation, per m^2."""
    w_contact: float = 1.0
    """Weight of the contact term (metres)."""
    w_penetration: float = 1000.0
    """Weight of the penetration term (metres)."""
    contact_threshold: float = 0.004
    """Query points with ``|sdf_h| + |sdf_o|`` below this are in contact, metres."""
    interaction_points: int = 512
    """Query points of the interaction loss per step."""
    interaction_sigma: float = 0.012
    """Spread of the query points around the bones and the object surface, metres."""
    w_limits: float = 0.05
    """Weight of the anatomical limit penalty of the 27 angles (radians^2)."""
    fit_hand: bool = True
    """Optimise theta_hand."""
    fit_object: bool = True
    """Optimise theta_object."""
    seed: int = 0
    """Seed of the ray and query-point draws (same seed, same result)."""
    # ---- video (A.7)
    w_smooth: float = 300.0
    """Weight of the smoothness loss over neighbouring frames, per m^2 (fit_video)."""
    smooth_order: int = 2
    """1: squared velocities of joints / object vertices (penalises real motion too: on the synthetic
    approach-grasp-move sequences it dragged the hand away from the object); 2: squared
    accelerations (a constant velocity is free)."""
    w_stable: float = 1.0
    """Weight of the stable-contact loss, per metre (fit_video)."""
    stable_tau: float = 0.005
    """Contact distance scale of the stable-contact loss, metres."""
    window: int = 4
    """Frames per sliding window (A.7: 4)."""
    window_stride: int = 4
    """Frames between consecutive windows (4: the next window starts after this one)."""
    window_repeats: int = 4
    """Times each window is optimised before moving on (A.7: 4)."""
    window_steps: int = 5
    """Adam steps of one window optimisation."""
    sweeps: int = 5
    """Passes over the whole sequence (A.7: 5)."""
    video_init_iterations: int = 0
    """Per-frame fit_frame steps before the windows (0: start the windows at the initialisation)."""

    def __post_init__(self) -> None:
        for name in ("iterations", "window_steps", "sweeps", "video_init_iterations"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("rays_per_step", "window", "window_stride", "window_repeats", "interaction_points"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.background not in ("observed", "black"):
            raise ValueError(f"background must be 'observed' or 'black', got {self.background!r}")
        if self.smooth_order not in (1, 2):
            raise ValueError(f"smooth_order must be 1 or 2, got {self.smooth_order}")


@dataclass
class FitResult:
    """Result of :func:`fit_frame` (world frame, metres).

    Attributes:
        theta: (36,) fitted hand parameters. L: (20,) bone lengths (fixed).
        object: (9,) fitted object pose, 6D rotation then translation.
        hand_pose, object_pose: the same as the scene's pose types.
        joints: (21, 3) fitted joints. object_R: (3, 3), object_t: (3,) object-to-world.
        init_theta: (36,), init_object: (9,) the initialisation.
        history: per step ``{"total", "color", "mask", "pose", "interact", "limits"}`` floats.
        seconds: wall time.
    """

    theta: Tensor
    L: Tensor
    object: Tensor
    hand_pose: HandPose
    object_pose: ObjectPose
    joints: Tensor
    object_R: Tensor
    object_t: Tensor
    init_theta: Tensor
    init_object: Tensor
    history: list[dict] = field(default_factory=list)
    seconds: float = 0.0


def fallback_object_points(dtype=torch.float32, device=None, radius: float = 0.03, n: int = 200) -> Tensor:
    """(n, 3) points of a Fibonacci sphere of ``radius`` metres (object frame): a stand-in for ``V_o``."""
    i = torch.arange(n, dtype=torch.float64) + 0.5
    phi = torch.acos(1 - 2 * i / n)
    th = math.pi * (1 + 5 ** 0.5) * i
    u = torch.stack([torch.cos(th) * torch.sin(phi), torch.sin(th) * torch.sin(phi), torch.cos(phi)], -1)
    return (radius * u).to(dtype=dtype, device=device)


_POINTS_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def object_points_of(scene, dtype=torch.float32, device=None, max_points: int = 1000) -> Tensor:
    """Points on the object's surface in its own frame (Qu et al.'s fixed ``V_o``), (P, 3).

    The scene's ``object_points`` when it has them; else, for a scene with ``object_bounds(pose)``
    (the neural ``HOIScene``), the vertices of the zero level set of ``object_sdf`` at the identity
    pose by marching cubes (cached per scene, at most ``max_points``); else
    :func:`fallback_object_points`.
    """
    p = getattr(scene, "object_points", None)
    if isinstance(p, Tensor) and p.dim() == 2 and p.shape[1] == 3 and len(p):
        return p.detach().to(dtype=dtype, device=device)
    try:
        cached = _POINTS_CACHE.get(scene)
    except TypeError:  # not weak-referenceable
        cached = None
    if cached is None and callable(getattr(scene, "object_bounds", None)):
        from .fit_eval import extract_mesh

        ident = ObjectPose(rot6d=torch.tensor([1.0, 0.0, 0.0, 0.0, 1.0, 0.0]), T=torch.zeros(3))
        try:
            box = scene.object_bounds(ident).detach().cpu()
            v, _ = extract_mesh(lambda x: scene.object_sdf(x, ident), box[0], box[1], 48)
        except (ValueError, AttributeError, RuntimeError):
            v = np.zeros((0, 3))
        if len(v):  # keep true zero crossings (not the box's faces, where the padding closes the mesh)
            with torch.no_grad():
                sd = scene.object_sdf(torch.as_tensor(v, dtype=torch.float32), ident).abs().double().numpy()
            v = v[sd < 0.5 * float((box[1] - box[0]).max()) / 47]
        if len(v):
            idx = np.linspace(0, len(v) - 1, min(max_points, len(v))).round().astype(np.int64)
            cached = torch.as_tensor(v[idx])
            _POINTS_CACHE[scene] = cached
    if cached is not None:
        return cached.to(dtype=dtype, device=device)
    return fallback_object_points(dtype, device)


class FrameParams:
    """Optimisable copy of one frame's poses, split into Adam parameter groups."""

    def __init__(self, hand: HandPose, obj: ObjectPose, cfg: FitConfig):
        th = hand.theta.detach()
        self.L = hand.L.detach()
        self.rot = th[0:6].clone().requires_grad_(cfg.fit_hand)
        self.trans = th[6:9].clone().requires_grad_(cfg.fit_hand)
        self.ang = th[9:].clone().requires_grad_(cfg.fit_hand)
        self.orot = obj.rot6d.detach().clone().requires_grad_(cfg.fit_object)
        self.otrans = obj.T.detach().clone().requires_grad_(cfg.fit_object)

    def groups(self, cfg: FitConfig) -> list[dict]:
        g = []
        if cfg.fit_hand:
            g += [{"params": [self.rot, self.ang], "lr": cfg.lr}, {"params": [self.trans], "lr": cfg.lr_translation}]
        if cfg.fit_object:
            g += [{"params": [self.orot], "lr": cfg.lr}, {"params": [self.otrans], "lr": cfg.lr_translation}]
        return g

    def theta(self) -> Tensor:
        return torch.cat([self.rot, self.trans, self.ang])

    def hand(self) -> HandPose:
        return HandPose(theta=self.theta(), L=self.L)

    def obj(self) -> ObjectPose:
        return ObjectPose(rot6d=self.orot, T=self.otrans)


def _object_world(points: Tensor, rot6d: Tensor, T: Tensor) -> Tensor:
    R = rotation_6d_to_matrix(rot6d[None])[0]
    return points @ R.T + T


def frame_objective(scene: FitScene, views: ObservedViews, params: FrameParams, init_joints: Tensor,
                    init_verts: Tensor, obj_points: Tensor, cfg: FitConfig, gen: torch.Generator
                    ) -> tuple[Tensor, dict, Tensor, Tensor]:
    """One step's loss of a frame (render + pose + interaction + limits).

    Returns:
        ``(total, terms, joints (21, 3), object vertices (P, 3))``; ``terms`` holds floats.
    """
    hp, op = params.hand(), params.obj()
    rays = sample_rays(views, cfg.rays_per_step, gen, cfg.fg_fraction)
    bg = rays.rgb if cfg.background == "observed" else torch.zeros_like(rays.rgb)
    out = scene.render(rays.rays_o, rays.rays_d, hp, op, background=bg, generator=gen)
    fo = fm = None
    if cfg.field_masks and out.field_opacity is not None and out.field_opacity.shape[1] >= 2:
        fo = out.field_opacity[:, :2]
        fm = torch.stack([rays.mask_hand, rays.mask_object], -1)
    rl = render_loss(out.rgb, out.opacity, rays.rgb, rays.mask, w_color=cfg.w_color, w_mask=cfg.w_mask,
                     mask_loss=cfg.mask_loss, pred_field_opacity=fo, obs_field_masks=fm)
    J = forward_kinematics(hp.theta[None], hp.L[None]).joints[0]
    V = _object_world(obj_points, op.rot6d, op.T)
    lp = pose_loss(J, init_joints, V, init_verts, cfg.w_pose_hand, cfg.w_pose_object)
    total = rl.total + lp
    li = torch.zeros((), dtype=J.dtype)
    if cfg.w_contact > 0 or cfg.w_penetration > 0:
        q = sample_near_surfaces(J, V, cfg.interaction_points, cfg.interaction_sigma, gen)
        li = interaction_loss(scene.hand_sdf(q, hp), scene.object_sdf(q, op), cfg.w_contact, cfg.w_penetration,
                              cfg.contact_threshold)
        total = total + li
    lim = param_limit_penalty(hp.theta[None])[0]
    total = total + cfg.w_limits * lim
    terms = {k: float(v.detach()) for k, v in (("total", total), ("color", rl.color), ("mask", rl.mask), ("pose", lp),
                                               ("interact", li), ("limits", lim))}
    return total, terms, J, V


def _check_inputs(views: ObservedViews, hand: HandPose, obj: ObjectPose) -> None:
    if not isinstance(views, ObservedViews):
        raise ValueError(f"views must be ObservedViews, got {type(views).__name__}")
    if hand.theta.shape != (36,) or hand.L.shape != (20,):
        raise ValueError(f"init_hand must hold theta (36,) and L (20,), got {tuple(hand.theta.shape)} and {tuple(hand.L.shape)}")
    if obj.rot6d.shape != (6,) or obj.T.shape != (3,):
        raise ValueError(f"init_object must hold rot6d (6,) and T (3,), got {tuple(obj.rot6d.shape)} and {tuple(obj.T.shape)}")


def schedule(opt: torch.optim.Optimizer, base: list[float], step: int, total: int, decay: float) -> None:
    """Exponential learning-rate decay: ``lr = base * decay^(step / total)``."""
    f = decay ** (step / max(total, 1))
    for g, b in zip(opt.param_groups, base):
        g["lr"] = b * f


def make_result(params: FrameParams, init_hand: HandPose, init_object: ObjectPose, history: list, t0: float) -> FitResult:
    """Detached :class:`FitResult` of a frame's parameters."""
    with torch.no_grad():
        th = params.theta().detach().clone()
        L = params.L.clone()
        ob = torch.cat([params.orot, params.otrans]).detach().clone()
        J = forward_kinematics(th[None], L[None]).joints[0]
        R = rotation_6d_to_matrix(ob[None, :6])[0]
    return FitResult(theta=th, L=L, object=ob, hand_pose=HandPose(theta=th, L=L), object_pose=ObjectPose(rot6d=ob[:6], T=ob[6:]),
                     joints=J, object_R=R, object_t=ob[6:].clone(), init_theta=init_hand.theta.detach().clone(),
                     init_object=torch.cat([init_object.rot6d, init_object.T]).detach().clone(), history=history,
                     seconds=time.perf_counter() - t0)


def fit_frame(scene: FitScene, views: ObservedViews, init_hand: HandPose, init_object: ObjectPose,
              cfg: FitConfig | None = None, on_step: StepCallback | None = None) -> FitResult:
    """Fit one frame's hand and object poses to its observed views (Qu et al., A.6, online stage).

    Args:
        scene: a :class:`FitScene` (its models are not changed).
        views: the fitting views (e.g. 3 of a rig's 8, :func:`.views.split_views`).
        init_hand: initial :class:`HandPose` (theta (36,), L (20,) kept fixed).
        init_object: initial :class:`ObjectPose` (rot6d (6,), T (3,)).
        cfg: :class:`FitConfig`.
        on_step: called after every step as ``on_step(steps_done, total_steps, terms)`` (a
            progress bar; ``terms`` are the step's loss terms as floats).

    Returns:
        :class:`FitResult`.
    """
    cfg = cfg or FitConfig()
    _check_inputs(views, init_hand, init_object)
    t0 = time.perf_counter()
    gen = torch.Generator().manual_seed(cfg.seed)
    params = FrameParams(init_hand, init_object, cfg)
    pts = object_points_of(scene, views.K.dtype, views.K.device)
    with torch.no_grad():
        J0 = forward_kinematics(init_hand.theta.detach()[None], init_hand.L.detach()[None]).joints[0]
        V0 = _object_world(pts, init_object.rot6d.detach(), init_object.T.detach())
    history: list[dict] = []
    groups = params.groups(cfg)
    if not groups or cfg.iterations == 0:
        return make_result(params, init_hand, init_object, history, t0)
    opt = torch.optim.Adam(groups)
    base = [g["lr"] for g in opt.param_groups]
    for it in range(cfg.iterations):
        schedule(opt, base, it, cfg.iterations, cfg.lr_decay)
        opt.zero_grad(set_to_none=True)
        total, terms, _, _ = frame_objective(scene, views, params, J0, V0, pts, cfg, gen)
        total.backward()
        opt.step()
        history.append(terms)
        if on_step is not None:
            on_step(it + 1, cfg.iterations, terms)
    return make_result(params, init_hand, init_object, history, t0)
