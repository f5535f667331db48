"""Fit a HandModel (pose, shape, translation) to 3D or 2D keypoints by gradient descent.

Energy: ``w_kp * E_kp + w_limits * limit_penalty + w_pose * |c|^2 + w_shape * |beta|^2`` where
``E_kp`` is the mean squared 3D joint distance (mm^2, optionally root-relative) or the mean squared
reprojection error (in units of ``pixel_scale`` pixels, so both read as "error^2" at the scale
a user thinks in), ``c`` are the pose's coefficients in the
model's PCA pose space (a Gaussian pose prior for the built-in model, whose components are scaled by
their standard deviation) and ``beta`` the shape coefficients.

Initialisation without ``init``: the global rotation and translation come from the palm (wrist and
the five finger roots) by orthogonal Procrustes (3D), or by the best of a fixed set of candidate
rotations with the translation solved linearly from the projection equations, refined by a rigid
fit of the palm (2D); several 2D hypotheses are then fitted in parallel and the best kept.

The test-time refinement of Baek et al. (CVPR 2020, Sec. 3.5, Eq. 6) is
:meth:`KeypointFitConfig.baek2020_refinement`: plain
steepest descent, 50 steps of size 0.01 on the squared 2D reprojection error, from the network's
estimate, with no priors.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import Tensor

from ..geometry.alignment import kabsch_umeyama
from ..geometry.camera import project
from ..geometry.optim import levenberg_marquardt
from ..geometry.rotations import axis_angle_to_matrix, matrix_to_axis_angle, quaternion_to_matrix
from .model import HandModel

__all__ = ["KeypointFitConfig", "HandFit", "fit_to_keypoints", "PALM_KEYPOINTS"]

#: Keypoints that move rigidly with the palm: wrist and the five finger roots.
PALM_KEYPOINTS = (0, 1, 5, 9, 13, 17)


@dataclass
class KeypointFitConfig:
    """Settings of :func:`fit_to_keypoints`."""

    steps: int = 40
    """Optimiser iterations of the full fit (LM converges in tens; Adam needs hundreds)."""
    lr: float = 0.05
    """Learning rate (Adam) or step size (plain gradient descent); unused by LM."""
    optimizer: str = "lm"
    """"lm" (Levenberg-Marquardt, finite-difference Jacobian in float64), "adam", or "gd"
    (steepest descent, as Baek et al. 2020, Eq. 6)."""
    w_keypoints: float = 1.0
    """Weight of the keypoint term."""
    w_limits: float = 10.0
    """Weight of the anatomical limit penalty (radians^2)."""
    w_pose_prior: float = 1e-6
    """Weight of the PCA pose prior (squared standard deviations of the model's pose space)."""
    w_shape_prior: float = 1e-4
    """Weight of the shape prior."""
    lr_decay: float = 0.05
    """Adam: the learning rate decays exponentially to ``lr * lr_decay`` over the steps."""
    fit_shape: bool = True
    """Optimise the shape coefficients."""
    root_relative: bool = False
    """3D: compare root-relative joints (the translation is then not fitted)."""
    pixel_scale: float = 1.0
    """2D: pixels per error unit (256 reads errors as coordinates normalised by a 256-pixel crop)."""
    rigid_steps: int = 60
    """Steps of the rigid palm fit that precedes the full fit when no init is given."""
    n_hypotheses: int = 6
    """2D without init: number of rigid hypotheses fitted in full in parallel."""
    n_rotation_candidates: int = 256
    """2D without init: candidate global rotations scored on the palm."""
    seed: int = 0
    """Seed of the candidate rotations."""

    @classmethod
    def baek2020_refinement(cls) -> "KeypointFitConfig":
        """Baek et al. (CVPR 2020) Sec. 3.5, Eq. 6: T = 50 steps of steepest descent, gamma = 0.01, on the plain sum
        of squared 2D errors, no priors. The paper does not state the unit of its 2D joints; we read
        them as coordinates normalised by the 256-pixel input crop (``pixel_scale = 256``), the
        reading under which a 0.01 step is stable and yields the few-percent gains it reports
        (larger units make the fixed step diverge)."""
        return cls(steps=50, lr=0.01, optimizer="gd", w_limits=0.0, w_pose_prior=0.0, w_shape_prior=0.0,
                   pixel_scale=256.0, fit_shape=True)


@dataclass
class HandFit:
    """Result of :func:`fit_to_keypoints`.

    Attributes:
        pose: (B, 48) axis-angle pose (full, MANO layout; the model's mean already added).
        shape: (B, num_betas).
        trans: (B, 3) metres.
        joints: (B, 21, 3) fitted joints.
        joint_error: (B, 21) final per-joint error: metres (3D) or pixels (2D).
        iterations: optimiser iterations used in the full fit.
        history: mean energy after each iteration.
    """

    pose: Tensor
    shape: Tensor
    trans: Tensor
    joints: Tensor
    joint_error: Tensor
    iterations: int
    history: list[float] = field(default_factory=list)


def _solve_translation(X: Tensor, uv: Tensor, K: Tensor) -> Tensor:
    """Translation t (B, 3) minimising the linearised reprojection error of X + t (B, N, 3) onto uv."""
    fx, fy, cx, cy = K[:, 0, 0, None], K[:, 1, 1, None], K[:, 0, 2, None], K[:, 1, 2, None]
    u, v = uv[..., 0], uv[..., 1]
    zero = torch.zeros_like(u)
    # fx (x + tx) + (cx - u)(z + tz) = 0 ;  fy (y + ty) + (cy - v)(z + tz) = 0
    A = torch.cat([torch.stack([fx.expand_as(u), zero, cx - u], -1), torch.stack([zero, fy.expand_as(v), cy - v], -1)], 1)
    b = torch.cat([-(fx * X[..., 0] + (cx - u) * X[..., 2]), -(fy * X[..., 1] + (cy - v) * X[..., 2])], 1)
    return torch.linalg.lstsq(A, b[..., None]).solution[..., 0]


def _candidate_rotations(n: int, seed: int, dtype, device) -> Tensor:
    g = torch.Generator().manual_seed(seed)
    q = torch.randn(n, 4, generator=g, dtype=torch.float64)
    return quaternion_to_matrix(q).to(dtype=dtype, device=device)


def _check(model: HandModel, kp3: Tensor | None, kp2: Tensor | None, K: Tensor | None) -> int:
    if (kp3 is None) == (kp2 is None):
        raise ValueError("give exactly one of keypoints_3d (B, 21, 3) and keypoints_2d (B, 21, 2)")
    kp = kp3 if kp3 is not None else kp2
    D = 3 if kp3 is not None else 2
    if kp.dim() != 3 or kp.shape[1:] != (21, D):
        raise ValueError(f"keypoints_{D}d must have shape (B, 21, {D}) in hoikit's keypoint order, got {tuple(kp.shape)}")
    if not torch.isfinite(kp).all():
        raise ValueError(f"keypoints_{D}d contain NaN or inf; mask missing joints with `weights` instead")
    if kp2 is not None:
        if K is None:
            raise ValueError("2D fitting needs camera intrinsics K (B, 3, 3)")
        if K.shape not in ((kp.shape[0], 3, 3), (1, 3, 3)):
            raise ValueError(f"K must have shape (B, 3, 3) with B={kp.shape[0]}, got {tuple(K.shape)}")
    return kp.shape[0]


def fit_to_keypoints(
    model: HandModel,
    keypoints_3d: Tensor | None = None,
    keypoints_2d: Tensor | None = None,
    K: Tensor | None = None,
    init: dict[str, Tensor] | None = None,
    weights: Tensor | None = None,
    config: KeypointFitConfig | None = None,
) -> HandFit:
    """Recover pose, shape and translation of ``model`` from keypoints.

    Args:
        model: a :class:`HandModel` (its dtype and device are used).
        keypoints_3d: (B, 21, 3) target joints, metres, camera or world frame.
        keypoints_2d: (B, 21, 2) target pixels (with ``K``).
        K: (B, 3, 3) intrinsics for 2D fitting.
        init: optional ``{"pose": (B, 48), "shape": (B, S), "trans": (B, 3)}`` starting point.
        weights: optional (B, 21) per-joint confidences (0 ignores a joint).
        config: :class:`KeypointFitConfig`.

    Returns:
        :class:`HandFit`.
    """
    cfg = config or KeypointFitConfig()
    B = _check(model, keypoints_3d, keypoints_2d, K)
    dt = model.v_template.dtype
    dev = model.v_template.device
    target = (keypoints_3d if keypoints_3d is not None else keypoints_2d).to(dt)
    w = torch.ones(B, 21, dtype=dt, device=dev) if weights is None else weights.to(dt)
    if w.shape != (B, 21):
        raise ValueError(f"weights must have shape (B, 21), got {tuple(w.shape)}")
    is2d = keypoints_2d is not None
    Kd = None if K is None else K.to(dt).expand(B, 3, 3)
    S = model.num_betas

    if init is not None:
        pose0 = init["pose"].to(dt).clone()
        shape0 = init.get("shape", torch.zeros(B, S, dtype=dt, device=dev)).to(dt).clone()
        trans0 = init.get("trans", torch.zeros(B, 3, dtype=dt, device=dev)).to(dt).clone()
        reps = 1
    else:
        pose0, shape0, trans0, reps = _initialise(model, target, w, Kd, is2d, cfg)
        target, w = target.repeat_interleave(reps, 0), w.repeat_interleave(reps, 0)
        Kd = None if Kd is None else Kd.repeat_interleave(reps, 0)

    if cfg.optimizer not in ("lm", "adam", "gd"):
        raise ValueError(f"optimizer must be 'lm', 'adam' or 'gd', got {cfg.optimizer!r}")
    fit_trans = not (cfg.root_relative and not is2d)
    res = _Residuals(model, target, w, Kd, is2d, cfg)
    history: list[float] = []
    if cfg.optimizer == "lm":
        pose, shape, trans = _levenberg_marquardt(res, pose0, shape0, trans0, cfg, fit_trans, history)
    else:
        pose = pose0.clone().requires_grad_(True)
        shape = shape0.clone().requires_grad_(cfg.fit_shape)
        trans = trans0.clone().requires_grad_(fit_trans)
        params = [pose] + ([shape] if cfg.fit_shape else []) + ([trans] if fit_trans else [])
        opt = torch.optim.Adam(params, lr=cfg.lr) if cfg.optimizer == "adam" else torch.optim.SGD(params, lr=cfg.lr)
        sched = None
        if cfg.optimizer == "adam" and cfg.steps > 0:
            sched = torch.optim.lr_scheduler.ExponentialLR(opt, gamma=cfg.lr_decay ** (1.0 / cfg.steps))
        for _ in range(cfg.steps):
            opt.zero_grad(set_to_none=True)
            e = res.energy(pose, shape, trans)
            e.sum().backward()
            opt.step()
            if sched is not None:
                sched.step()
            history.append(float(e.detach().mean()))
        pose, shape, trans = pose.detach(), shape.detach(), trans.detach()

    with torch.no_grad():
        out = model(pose, shape, trans)
        err = _joint_error(out.joints, target, Kd, is2d, cfg)
        if reps > 1:  # keep the best hypothesis of each hand
            score = (err * w).sum(-1).view(B, reps)
            best = score.argmin(1) + torch.arange(B, device=dev) * reps
        else:
            best = torch.arange(B, device=dev)
    return HandFit(pose=pose[best], shape=shape[best], trans=trans[best],
                   joints=out.joints[best], joint_error=err[best], iterations=cfg.steps, history=history)


class _Residuals:
    """Residual vector r (B, R) of the fitting energy, ``E = sum(r^2)``."""

    def __init__(self, model, target, w, K, is2d, cfg):
        self.model, self.target, self.w, self.K, self.is2d, self.cfg = model, target, w, K, is2d, cfg
        dt = model.v_template.dtype
        self.comps_pinv = torch.linalg.pinv(model.hands_components.to(torch.float64)).to(dt)
        self.mean = model.hands_mean.to(dt)
        from .limits import joint_limits

        self.lim = joint_limits(dt, model.v_template.device)

    def __call__(self, pose, shape, trans, model=None):
        m = model or self.model
        cfg = self.cfg
        out = m(pose, shape, trans)
        joints = out.joints
        tgt, w = self.target.to(joints.dtype), self.w.to(joints.dtype)
        if self.is2d:
            d = (project(joints, self.K.to(joints.dtype)) - tgt) / cfg.pixel_scale
        elif cfg.root_relative:
            d = ((joints - joints[:, :1]) - (tgt - tgt[:, :1])) * 1000.0
        else:
            d = (joints - tgt) * 1000.0
        # Eq. 6 (gd) is the plain sum of squares; otherwise the weighted mean over joints.
        scale = w if cfg.optimizer == "gd" else w / w.sum(-1, keepdim=True).clamp_min(1e-9)
        parts = [(d * scale.sqrt()[..., None]).reshape(d.shape[0], -1) * cfg.w_keypoints ** 0.5]
        if cfg.w_limits:
            from .limits import pose_to_local

            loc = pose_to_local(pose, m.joint_frames.to(pose.dtype))
            lim = self.lim.to(pose.dtype)
            viol = torch.relu(lim[..., 0] - loc) + torch.relu(loc - lim[..., 1])
            parts.append(viol.reshape(pose.shape[0], -1) * cfg.w_limits ** 0.5)
        if cfg.w_pose_prior:
            c = (pose[:, 3:] - self.mean.to(pose.dtype)) @ self.comps_pinv.to(pose.dtype)
            parts.append(c * cfg.w_pose_prior ** 0.5)
        if cfg.w_shape_prior and cfg.fit_shape:
            parts.append(shape * cfg.w_shape_prior ** 0.5)
        return torch.cat(parts, -1)

    def energy(self, pose, shape, trans):
        r = self(pose, shape, trans)
        return (r * r).sum(-1)


def _levenberg_marquardt(res: _Residuals, pose, shape, trans, cfg: KeypointFitConfig, fit_trans: bool, history: list):
    """Batched LM over (pose 48, shape S, trans 3) with a forward-difference Jacobian in float64."""
    import copy

    model64 = copy.deepcopy(res.model).to(torch.float64)
    dt = pose.dtype
    B, S = pose.shape[0], shape.shape[1]
    x = torch.cat([pose, shape, trans], 1).to(torch.float64)
    P = x.shape[1]
    free = torch.ones(P, dtype=torch.float64, device=x.device)
    if not cfg.fit_shape:
        free[48:48 + S] = 0
    if not fit_trans:
        free[48 + S:] = 0

    def r_of(xx):
        n = xx.shape[0] // B
        sub = _Residuals.__new__(_Residuals)
        sub.__dict__.update(res.__dict__)
        sub.target = res.target.repeat_interleave(n, 0)
        sub.w = res.w.repeat_interleave(n, 0)
        sub.K = None if res.K is None else res.K.repeat_interleave(n, 0)
        return sub(xx[:, :48], xx[:, 48:48 + S], xx[:, 48 + S:], model=model64)

    x = levenberg_marquardt(r_of, x, cfg.steps, free=free, h=1e-6, up=5.0, ridge=1e-6, history=history)
    x = x.to(dt)
    return x[:, :48], x[:, 48:48 + S], x[:, 48 + S:]


def _joint_error(joints, target, K, is2d, cfg):
    if is2d:
        return (project(joints, K) - target).norm(dim=-1)
    if cfg.root_relative:
        return ((joints - joints[:, :1]) - (target - target[:, :1])).norm(dim=-1)
    return (joints - target).norm(dim=-1)


def _ik_finger_init(model, target: Tensor, R: Tensor) -> Tensor:
    """(B, 48) pose: the global rotation R, then for each finger joint the smallest rotation that
    turns its rest bone onto the target bone's direction (swing only; the fit adds the twist)."""
    from .joints import SKELETON_PARENTS, SKELETON_TO_KEYPOINT

    B = target.shape[0]
    dt = target.dtype
    kp_of = {sk: pos for pos, sk in enumerate(SKELETON_TO_KEYPOINT)}  # skeleton/tip index -> keypoint
    Jr = model.J_template.to(dt)
    tips = model.v_template[model.tip_vertex_ids].to(dt)
    rest = torch.cat([Jr, tips], 0)  # MANO order + tips (16..20: thumb, index, middle, ring, little)
    child = {}
    for j in range(1, 16):
        kids = [c for c, p in enumerate(SKELETON_PARENTS) if p == j]
        child[j] = kids[0] if kids else {3: 17, 6: 18, 9: 20, 12: 19, 15: 16}[j]
    G = [None] * 16
    G[0] = R
    pose = torch.zeros(B, 48, dtype=dt, device=target.device)
    pose[:, :3] = matrix_to_axis_angle(R)
    for j in range(1, 16):
        Gp = G[SKELETON_PARENTS[j]]
        a = rest[child[j]] - rest[j]
        a = (a / a.norm()).expand(B, 3)
        b = target[:, kp_of[child[j]]] - target[:, kp_of[j]]
        b = (Gp.transpose(1, 2) @ b[..., None])[..., 0]
        b = b / b.norm(dim=-1, keepdim=True).clamp_min(1e-12)
        axis = torch.cross(a, b, dim=-1)
        sin = axis.norm(dim=-1, keepdim=True)
        ang = torch.atan2(sin, (a * b).sum(-1, keepdim=True))
        aa = axis / sin.clamp_min(1e-12) * ang
        pose[:, 3 * j:3 * j + 3] = aa
        G[j] = Gp @ axis_angle_to_matrix(aa)
    return pose


def _initialise(model, target, w, K, is2d, cfg):
    B = target.shape[0]
    dt, dev = target.dtype, target.device
    S = model.num_betas
    with torch.no_grad():
        rest = model(torch.zeros(1, 48, dtype=dt, device=dev)).joints[0]  # flat hand, wrist near 0
    palm = list(PALM_KEYPOINTS)
    P = rest[palm]
    J0 = model.J_template[0].to(dt)
    if not is2d:
        R = kabsch_umeyama(P.expand(B, -1, -1), target[:, palm]).rotation
        # The model rotates about its root joint J0: x = R (x_rest - J0) + J0 + t.
        t = target[:, palm].mean(1) - ((P.mean(0, keepdim=True) - J0) @ R.transpose(1, 2))[:, 0] - J0
        pose = _ik_finger_init(model, target, R)
        return pose, torch.zeros(B, S, dtype=dt, device=dev), t, 1
    # 2D: score candidate rotations on the palm with the linear translation, keep the best few.
    C = cfg.n_rotation_candidates
    Rc = _candidate_rotations(C, cfg.seed, dt, dev)  # (C, 3, 3)
    Xc = (P - J0) @ Rc.transpose(1, 2) + J0  # (C, 6, 3) palm of the rotated rest hand
    Xb = Xc[None].expand(B, C, -1, -1).reshape(B * C, len(palm), 3)
    uv = target[:, palm].repeat_interleave(C, 0)
    Kb = K.repeat_interleave(C, 0)
    t = _solve_translation(Xb, uv, Kb)
    front = (Xb[..., 2] + t[:, None, 2]).min(1).values > 1e-3
    err = (project(Xb + t[:, None], Kb) - uv).norm(dim=-1).mean(1)
    err = torch.where(front, err, torch.full_like(err, float("inf"))).view(B, C)
    H = min(cfg.n_hypotheses, C)
    top = err.topk(H, dim=1, largest=False).indices  # (B, H)
    R0 = Rc[top].reshape(B * H, 3, 3)
    t0 = t.view(B, C, 3)[torch.arange(B)[:, None], top].reshape(B * H, 3)
    pose = torch.zeros(B * H, 48, dtype=dt, device=dev)
    pose[:, :3] = matrix_to_axis_angle(R0)
    # Rigid refinement of the palm alone (global rotation and translation).
    g = pose[:, :3].clone().requires_grad_(True)
    tr = t0.clone().requires_grad_(True)
    opt = torch.optim.Adam([g, tr], lr=0.02)
    tgt = target[:, palm].repeat_interleave(H, 0)
    KH = K.repeat_interleave(H, 0)
    for _ in range(cfg.rigid_steps):
        opt.zero_grad(set_to_none=True)
        Xr = (P - J0) @ axis_angle_to_matrix(g).transpose(1, 2) + J0 + tr[:, None]
        loss = (((project(Xr, KH) - tgt) / max(cfg.pixel_scale, 1.0)) ** 2).sum(-1).mean(-1).sum()
        loss.backward()
        opt.step()
    pose = pose.clone()
    pose[:, :3] = g.detach()
    return pose, torch.zeros(B * H, S, dtype=dt, device=dev), tr.detach(), H

