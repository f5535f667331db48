"""Detected keypoints -> a posed, shaped HandModel in the camera frame (metric, through K).

For each hand, pose ``theta`` (48, axis-angle), shape ``beta`` and translation ``t`` minimise

    E = w_2d  mean_j |pi_K(J_j) - u_j|^2                          (pixels^2)
      + w_dir mean_b |d_b(J) - R_ray d_b(W)|^2                     (unit bone directions)
      + w_size (log s(J) - log s(W))^2                             (hand size, relative)
      + w_limits |limit violation|^2 + w_pose |c(theta)|^2 + w_shape |beta|^2

where ``J`` are the model's 21 joints, ``u`` the detected keypoints, ``W`` MediaPipe's metric
world landmarks, ``d_b`` the unit direction of finger bone b (the 15 bones whose parent is not the
wrist: MediaPipe's palm keypoints sit elsewhere on the palm than the model's, so the palm is left
to the 2D term), ``s`` the summed length of the 20 bones, ``c`` the pose's coefficients in the
model's PCA pose space (a Gaussian pose prior; the built-in model's components are scaled by their
standard deviations) and the limit violation that of :mod:`hoikit.hand.limits` (the
SMPLify-style energy of Bogo et al., ECCV 2016, with a hand's terms).

Roles: the 2D term dominates, so the reprojection stays within the detector's own accuracy
(1.5 px mean on the 224 px development crops); the direction term supplies what one view cannot,
which way each bone leans in depth; size and shape set the metric depth, since a hand of the
fitted size must sit where it spans the detected pixels. MediaPipe's metric scale scatters by
about 15 % between photos of adult hands (measured on the crops: 0.9-1.4 times the model's mean
hand), more than adult hands do, so the shape prior outweighs it (about 30 % measurement, 70 %
prior on the log size with the defaults); a world size outside :attr:`ReconstructConfig.size_range`
is ignored. The limit penalty keeps the fingers anatomical; the PCA prior is weak because real
poses lie many of the built-in PCA space's standard deviations out. The weights were chosen on the
development crops, looking at the 3D poses from the side as well as at the overlays.

``R_ray`` is the rotation taking the optical axis onto the ray through the hand's centre: the
landmark network sees a crop centred on the hand and predicts the world landmarks as seen along
that ray (the perspective correction of off-centre crops, cf. Kissos et al., "Beyond Weak
Perspective for Monocular 3D Human Pose Estimation", ECCV-W 2020).

Initialisation: :func:`hoikit.hand.fitting.fit_to_keypoints` on the root-relative, ray-corrected
world landmarks (its Procrustes palm rotation and finger IK; ``init_steps`` LM iterations more on
request), then the translation solved linearly from the projection equations; then
Levenberg-Marquardt (:func:`hoikit.geometry.optim.levenberg_marquardt`) on E. Every energy
evaluation needs only the 21 joints, so it runs a copy of the model cut down to its five fingertip
vertices, in float64, on one thread.

When ``K`` is not given it comes from :data:`DEFAULT_FOV_DEG`, a horizontal field of view typical
of phone and webcam main cameras; the 2D fit does not depend on it, the metric depth does.
"""

from __future__ import annotations

import contextlib
import copy
import time
import weakref
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor

from ..geometry.camera import intrinsics_from_fov, project
from ..geometry.optim import levenberg_marquardt
from ..hand.fitting import KeypointFitConfig, fit_to_keypoints
from ..hand.joints import KEYPOINT_PARENTS
from ..hand.limits import joint_limits, pose_to_local
from ..hand.model import HandModel
from .mediapipe_hands import HandDetection

__all__ = [
    "ReconstructConfig", "HandReconstruction", "FittedHands", "fit_hands", "reconstruct_hand",
    "default_intrinsics", "as_intrinsics", "DEFAULT_FOV_DEG", "hand_model",
]

#: Horizontal field of view (degrees) assumed when no intrinsics are given: about that of phone
#: main cameras and webcams (a 26-28 mm equivalent lens spans 65-69 degrees across a 4:3 frame's
#: long side; webcams 60-78).
DEFAULT_FOV_DEG = 65.0

_BONES = tuple(range(1, 21))
_PARENTS = tuple(KEYPOINT_PARENTS[c] for c in _BONES)
#: Bones of the direction term: the fingers' (parent not the wrist); the palm's five wrist bones are
#: left to the 2D term, because MediaPipe's palm keypoints sit elsewhere on the palm than the model's.
_DIR_BONES = tuple(c for c in _BONES if KEYPOINT_PARENTS[c] != 0)
_DIR_PARENTS = tuple(KEYPOINT_PARENTS[c] for c in _DIR_BONES)


@dataclass
class ReconstructConfig:
    """Settings of :func:`fit_hands` / :func:`reconstruct_hand`."""

    fov_deg: float = DEFAULT_FOV_DEG
    """Horizontal field of view used when K is not given, degrees."""
    steps: int = 15
    """Levenberg-Marquardt iterations of the full fit."""
    init_steps: int = 0
    """LM iterations of the root-relative 3D initialisation on the world landmarks (0: its
    Procrustes + finger IK start alone, which the full fit refines as well)."""
    w_2d: float = 1.0
    """Weight of the mean squared reprojection error, pixels^2."""
    w_dir: float = 10.0
    """Weight of the mean squared difference of unit bone directions (model vs world landmarks)."""
    w_size: float = 25.0
    """Weight of the squared log ratio of the hand sizes (model vs world landmarks)."""
    size_range: tuple[float, float] = (0.75, 1.35)
    """The world landmarks' size is used only when its ratio to the mean hand lies in this range
    (MediaPipe's metric scale fails on strongly foreshortened hands); else the shape prior alone
    sets the size."""
    w_limits: float = 30.0
    """Weight of the squared anatomical limit violation, radians^2."""
    w_pose_prior: float = 0.0005
    """Weight of the squared PCA pose coefficients (standard deviations)."""
    w_shape_prior: float = 0.2
    """Weight of the squared shape coefficients."""
    ray_correction: bool = True
    """Rotate the world landmarks from the hand's viewing ray to the optical axis (see module doc)."""


@dataclass
class FittedHands:
    """Result of :func:`fit_hands` for B hands of one side.

    Attributes:
        pose: (B, 48) axis-angle (MANO layout). shape: (B, S). trans: (B, 3) metres.
        joints: (B, 21, 3) camera frame, metres. joints_2d: (B, 21, 2) their projection, pixels.
        vertices: (B, V, 3) camera frame, metres.
        reprojection_px: (B,) mean distance of ``joints_2d`` to the target keypoints, pixels.
        history: mean energy after each LM iteration.
    """

    pose: Tensor
    shape: Tensor
    trans: Tensor
    joints: Tensor
    joints_2d: Tensor
    vertices: Tensor
    reprojection_px: Tensor
    history: list[float] = field(default_factory=list)


@dataclass
class HandReconstruction:
    """One reconstructed hand (camera frame, metres, pixels).

    Attributes:
        detection: the :class:`HandDetection` it was fitted to.
        side: "right" or "left" (the model used; a left hand is the mirrored right model).
        pose: (48,) axis-angle. shape: (S,). trans: (3,) metres.
        vertices: (V, 3) mesh vertices, camera frame. faces: (F, 3) the model's faces.
        joints_3d: (21, 3) camera frame, metres. joints_2d: (21, 2) reprojected, pixels.
        K: (3, 3) intrinsics used.
        reprojection_px: mean distance of ``joints_2d`` to the detected keypoints, pixels.
        fit_ms: wall time of the fit, milliseconds (its share when hands were fitted together).
    """

    detection: HandDetection
    side: str
    pose: Tensor
    shape: Tensor
    trans: Tensor
    vertices: Tensor
    faces: Tensor
    joints_3d: Tensor
    joints_2d: Tensor
    K: Tensor
    reprojection_px: float
    fit_ms: float

    def to_dict(self) -> dict:
        """JSON-ready record (the fields the CLI writes)."""
        d = self.detection
        return {
            "side": self.side, "joints_2d": self.joints_2d.tolist(), "joints_3d": self.joints_3d.tolist(),
            "detected_2d": d.keypoints_2d.tolist(), "world_landmarks": d.world_landmarks.tolist(),
            "pose": self.pose.tolist(), "shape": self.shape.tolist(), "trans": self.trans.tolist(),
            "K": self.K.tolist(), "reprojection_px": self.reprojection_px, "fit_ms": self.fit_ms,
            "detection": {"attempt": d.attempt, "score": d.score, "handedness_score": d.handedness_score},
            "units": {"joints_2d": "px", "joints_3d": "m (camera frame, OpenCV axes)", "trans": "m", "pose": "rad (axis-angle, MANO layout)"},
        }


# ----------------------------------------------------------------------------- models
_MODELS: dict = {}
_JOINT_MODELS: "weakref.WeakKeyDictionary[HandModel, dict]" = weakref.WeakKeyDictionary()


def hand_model(side: str) -> HandModel:
    """The built-in HandModel of ``side`` (cached; float32)."""
    if side not in ("right", "left"):
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")
    if side not in _MODELS:
        _MODELS[side] = HandModel(side=side)
    return _MODELS[side]


def _joints_model(model: HandModel, dtype: torch.dtype) -> HandModel:
    """A copy of ``model`` whose mesh is its five fingertip vertices: same 21 joints, ~100x less skinning."""
    cache = _JOINT_MODELS.setdefault(model, {})
    if dtype in cache:
        return cache[dtype]
    m = copy.deepcopy(model)
    tips = model.tip_vertex_ids
    S = model.num_betas
    m.v_template = model.v_template[tips].clone()
    m.shapedirs = model.shapedirs.view(S, -1, 3)[:, tips].reshape(S, 15).clone()
    m.weights = model.weights[tips].clone()
    if model.posedirs is not None:
        m.posedirs = model.posedirs.view(model.posedirs.shape[0], -1, 3)[:, tips].reshape(-1, 15).clone()
    m.J_regressor = model.J_regressor[:, tips].clone()
    m.part_labels = model.part_labels[tips].clone()
    m.faces = torch.zeros(0, 3, dtype=torch.int64)
    m.tip_vertex_ids = torch.arange(5)
    m = m.to(dtype)
    cache[dtype] = m
    return m


def default_intrinsics(size: tuple[int, int], fov_deg: float = DEFAULT_FOV_DEG) -> Tensor:
    """(3, 3) float64 intrinsics of an (H, W) image with the horizontal FOV ``fov_deg``, centred."""
    if not 1.0 < fov_deg < 179.0:
        raise ValueError(f"fov_deg must be in (1, 179) degrees, got {fov_deg}")
    return intrinsics_from_fov(fov_deg, size, dtype=torch.float64)[0]


# ----------------------------------------------------------------------------- maths
def _bone_dirs(J: Tensor) -> Tensor:
    d = J[:, list(_DIR_BONES)] - J[:, list(_DIR_PARENTS)]
    return d / d.norm(dim=-1, keepdim=True).clamp_min(1e-9)


def _hand_size(J: Tensor) -> Tensor:
    return (J[:, list(_BONES)] - J[:, list(_PARENTS)]).norm(dim=-1).sum(-1)


def _ray_rotation(uv: Tensor, K: Tensor) -> Tensor:
    """(B, 3, 3) smallest rotation taking the optical axis z onto the ray through pixel uv (B, 2)."""
    ones = torch.ones_like(uv[:, :1])
    ray = torch.cat([uv, ones], -1)[..., None]
    d = (torch.linalg.inv(K) @ ray)[..., 0]
    d = d / d.norm(dim=-1, keepdim=True)
    z = torch.zeros_like(d)
    z[:, 2] = 1.0
    v = torch.linalg.cross(z, d, dim=-1)
    c = (z * d).sum(-1)
    vx = torch.zeros(uv.shape[0], 3, 3, dtype=uv.dtype, device=uv.device)
    vx[:, 0, 1], vx[:, 0, 2], vx[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    vx = vx - vx.transpose(1, 2)
    eye = torch.eye(3, dtype=uv.dtype, device=uv.device).expand_as(vx)
    return eye + vx + vx @ vx / (1.0 + c)[:, None, None]  # Rodrigues for unit vectors (c > -1 here)


def _linear_translation(X: Tensor, uv: Tensor, K: Tensor) -> Tensor:
    """(B, 3) t minimising the algebraic reprojection error of X + t (B, N, 3) onto uv (B, N, 2).

    From ``u (z + tz) = fx (x + tx) + cx (z + tz)`` (and likewise v), linear in t (skew ignored).
    """
    fx, fy, cx, cy = K[:, 0, 0, None], K[:, 1, 1, None], K[:, 0, 2, None], K[:, 1, 2, None]
    du, dv = uv[..., 0] - cx, uv[..., 1] - cy
    zero = torch.zeros_like(du)
    A = torch.cat([torch.stack([fx.expand_as(du), zero, -du], -1), torch.stack([zero, fy.expand_as(dv), -dv], -1)], 1)
    b = torch.cat([du * X[..., 2] - fx * X[..., 0], dv * X[..., 2] - fy * X[..., 1]], 1)
    return torch.linalg.lstsq(A, b[..., None]).solution[..., 0]


def _check_inputs(kp2: Tensor, world: Tensor, K: Tensor) -> int:
    if kp2.dim() != 3 or kp2.shape[1:] != (21, 2):
        raise ValueError(f"keypoints_2d must be (B, 21, 2) pixels in hoikit's keypoint order, got {tuple(kp2.shape)}")
    B = kp2.shape[0]
    if world is not None and tuple(world.shape) != (B, 21, 3):
        raise ValueError(f"world_landmarks must be (B, 21, 3) metres with B={B}, got {tuple(world.shape)}")
    if K.dim() != 3 or K.shape[1:] != (3, 3) or K.shape[0] not in (1, B):
        raise ValueError(f"K must be (B, 3, 3) or (1, 3, 3) with B={B}, got {tuple(K.shape)}")
    for name, t in (("keypoints_2d", kp2), ("world_landmarks", world), ("K", K)):
        if t is not None and not torch.isfinite(t).all():
            raise ValueError(f"{name} contains NaN or inf")
    if (K[:, 0, 0] <= 0).any() or (K[:, 1, 1] <= 0).any():
        raise ValueError(f"K must have positive focal lengths, got fx={K[:, 0, 0].tolist()}, fy={K[:, 1, 1].tolist()}")
    return B


def fit_hands(
    model: HandModel,
    keypoints_2d: Tensor,
    world_landmarks: Tensor | None,
    K: Tensor,
    config: ReconstructConfig | None = None,
    init: tuple[Tensor, Tensor, Tensor] | None = None,
    fixed_shape: Tensor | None = None,
    steps: int | None = None,
) -> FittedHands:
    """Fit ``model`` to B hands' 2D keypoints through K and to their world landmarks (module doc).

    Args:
        model: a :class:`HandModel` of the hands' side.
        keypoints_2d: (B, 21, 2) pixels, hoikit keypoint order.
        world_landmarks: (B, 21, 3) metres, root-relative, camera-aligned axes (MediaPipe's), or
            None: the model's mean hand stands in for them (2D, limits and priors only).
        K: (B, 3, 3) or (1, 3, 3) intrinsics.
        config: :class:`ReconstructConfig`.
        init: optional (pose (B, 48), shape (B, S), trans (B, 3)) starting point, e.g. the previous
            frame's fit of a tracked hand: it replaces the initialisation from the world landmarks.
        fixed_shape: optional (B, S) or (S,) shape held fixed (a tracked hand's shape); the fit then
            moves pose and translation only.
        steps: Levenberg-Marquardt iterations (default ``config.steps``).

    Returns:
        :class:`FittedHands` (in the model's dtype).
    """
    cfg = config or ReconstructConfig()
    B = _check_inputs(keypoints_2d, world_landmarks, K)
    S = model.num_betas
    if init is not None:
        if len(init) != 3:
            raise ValueError("init must be (pose (B, 48), shape (B, S), trans (B, 3))")
        for name, t, n in zip(("pose", "shape", "trans"), init, (48, S, 3)):
            if tuple(t.shape) != (B, n) or not torch.isfinite(t).all():
                raise ValueError(f"init {name} must be a finite ({B}, {n}) tensor, got {tuple(t.shape)}")
    if fixed_shape is not None:
        fixed_shape = torch.as_tensor(fixed_shape).reshape(-1, S).expand(B, S)
        if not torch.isfinite(fixed_shape).all():
            raise ValueError("fixed_shape holds NaN or inf")
    with _one_thread():
        return _fit(model, keypoints_2d, world_landmarks, K, cfg, B, init, fixed_shape,
                    cfg.steps if steps is None else int(steps))


@contextlib.contextmanager
def _one_thread():
    """Run on one intra-op thread: the fit's tensors are tiny ((61 + 1) x 21 joints per hand), so
    more threads only add synchronisation, which costs 10-20x on a loaded 2-core machine."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


def _world_in_camera(world_landmarks: Tensor | None, uv: Tensor, Kd: Tensor, cfg: ReconstructConfig) -> Tensor | None:
    """(B, 21, 3) root-relative world landmarks, ray-corrected (module doc), float64; or None."""
    if world_landmarks is None:
        return None
    W = world_landmarks.to(torch.float64)
    W = W - W[:, :1]
    if cfg.ray_correction:
        W = W @ _ray_rotation(uv.mean(1), Kd).transpose(1, 2)
    return W


def _fit(model, keypoints_2d, world_landmarks, K, cfg: ReconstructConfig, B: int, start=None, fixed_shape=None,
         steps: int = 15) -> FittedHands:
    dt = torch.float64
    m = _joints_model(model, dt)
    uv = keypoints_2d.to(dt)
    Kd = K.to(dt).expand(B, 3, 3).contiguous()
    S = model.num_betas
    # no world landmarks: a flat mean hand facing the camera, rotated in-plane by the palm
    W = _world_in_camera(world_landmarks, uv, Kd, cfg)
    if start is not None:
        return _refine(model, m, uv, W, Kd, cfg, B, tuple(t.to(dt) for t in start), fixed_shape, steps)

    # 1. Pose (and orientation) from the world landmarks' shape, root-relative.
    if W is not None:
        init = fit_to_keypoints(m, keypoints_3d=W, config=KeypointFitConfig(steps=cfg.init_steps, root_relative=True, fit_shape=False))
        pose0 = init.pose
    else:
        init = fit_to_keypoints(m, keypoints_2d=uv, K=Kd, config=KeypointFitConfig(steps=cfg.init_steps, fit_shape=False, n_hypotheses=4, rigid_steps=30))
        pose0 = init.pose
    shape0 = torch.zeros(B, S, dtype=dt) if fixed_shape is None else fixed_shape.to(dt)
    # 2. Translation from the projection equations, the hand at the fitted pose.
    with torch.no_grad():
        J0 = m(pose0, shape0).joints
    trans0 = _linear_translation(J0, uv, Kd)
    bad = trans0[:, 2] < 0.05  # degenerate: the hand's centre 0.5 m ahead, on the keypoints' ray
    if bad.any():
        c = torch.cat([uv[bad].mean(1), torch.ones_like(uv[bad][:, 0, :1])], -1)
        ray = (torch.linalg.inv(Kd[bad]) @ c[..., None])[..., 0]
        trans0[bad] = ray * (0.5 / ray[:, 2:]) - J0[bad].mean(1)

    # 3. The full fit.
    return _refine(model, m, uv, W, Kd, cfg, B, (pose0, shape0, trans0), fixed_shape, steps)


def _refine(model, m, uv, W, Kd, cfg, B, start, fixed_shape, steps) -> FittedHands:
    """Levenberg-Marquardt on E from ``start`` = (pose, shape, trans); the shape held at
    ``fixed_shape`` when given."""
    dt, S = torch.float64, model.num_betas
    pose0, shape0, trans0 = start
    free = None
    if fixed_shape is not None:
        shape0 = fixed_shape.to(dt)
        free = torch.ones(48 + S + 3, dtype=dt)
        free[48:48 + S] = 0
    residual = _energy_residual(m, uv, W, Kd, cfg)
    history: list[float] = []
    x0 = torch.cat([pose0, shape0, trans0], 1)
    x = levenberg_marquardt(residual, x0, steps, free=free, h=1e-6, up=5.0, ridge=1e-6, history=history)
    pose, shape, trans = x[:, :48], x[:, 48:48 + S], x[:, 48 + S:]
    odt = model.v_template.dtype
    with torch.no_grad():
        out = model(pose.to(odt), shape.to(odt), trans.to(odt))
        j2 = project(out.joints.to(dt), Kd)
    return FittedHands(pose=pose.to(odt), shape=shape.to(odt), trans=trans.to(odt), joints=out.joints,
                       joints_2d=j2.to(odt), vertices=out.vertices,
                       reprojection_px=(j2 - uv).norm(dim=-1).mean(-1).to(odt), history=history)


def _energy_residual(m: HandModel, uv: Tensor, W: Tensor | None, Kd: Tensor, cfg: ReconstructConfig):
    """The residual r(x) of E (module doc), ``E = |r|^2``, for x = (pose 48, shape S, trans 3) rows;
    B = ``uv.shape[0]`` hands, rows of ``x`` grouped per hand as :func:`levenberg_marquardt` asks."""
    B, S, dt = uv.shape[0], m.num_betas, uv.dtype
    with torch.no_grad():
        mean_size = _hand_size(m(torch.zeros(1, 48, dtype=dt)).joints)[0]
    if W is not None:
        dW = _bone_dirs(W)
        ratio = _hand_size(W) / mean_size
        use_size = ((ratio > cfg.size_range[0]) & (ratio < cfg.size_range[1])).to(dt)
        log_sW = torch.log(_hand_size(W))
    lim = joint_limits(dt)
    comps_pinv = torch.linalg.pinv(m.hands_components.to(dt))
    mean_pose = m.hands_mean.to(dt)
    frames = m.joint_frames.to(dt)
    inv21, inv20 = 1.0 / 21 ** 0.5, 1.0 / len(_DIR_BONES) ** 0.5

    def residual(x: Tensor) -> Tensor:
        n = x.shape[0] // B
        pose, shape, trans = x[:, :48], x[:, 48:48 + S], x[:, 48 + S:]
        J = m(pose, shape, trans).joints
        parts = [((project(J, Kd.repeat_interleave(n, 0)) - uv.repeat_interleave(n, 0)) * (cfg.w_2d ** 0.5 * inv21)).reshape(x.shape[0], -1)]
        if W is not None:
            parts.append(((_bone_dirs(J) - dW.repeat_interleave(n, 0)) * (cfg.w_dir ** 0.5 * inv20)).reshape(x.shape[0], -1))
            size_r = (torch.log(_hand_size(J)) - log_sW.repeat_interleave(n, 0)) * use_size.repeat_interleave(n, 0)
            parts.append(size_r[:, None] * cfg.w_size ** 0.5)
        loc = pose_to_local(pose, frames)
        viol = torch.relu(lim[..., 0] - loc) + torch.relu(loc - lim[..., 1])
        parts.append(viol.reshape(x.shape[0], -1) * cfg.w_limits ** 0.5)
        parts.append(((pose[:, 3:] - mean_pose) @ comps_pinv) * cfg.w_pose_prior ** 0.5)
        parts.append(shape * cfg.w_shape_prior ** 0.5)
        return torch.cat(parts, -1)

    return residual


def as_intrinsics(K, size: tuple[int, int], fov_deg: float = DEFAULT_FOV_DEG) -> Tensor:
    """(3, 3) float64 intrinsics from a (3, 3) / (1, 3, 3) matrix or (fx, fy, cx, cy), numpy or
    torch; None gives :func:`default_intrinsics` of an (H, W) image."""
    if K is None:
        return default_intrinsics(size, fov_deg)
    t = torch.as_tensor(np.asarray(K.detach().cpu() if isinstance(K, Tensor) else K, dtype=np.float64))
    if t.shape == (1, 3, 3):
        t = t[0]
    if t.shape == (4,):  # fx, fy, cx, cy
        fx, fy, cx, cy = t.tolist()
        t = torch.tensor([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=torch.float64)
    if t.shape != (3, 3):
        raise ValueError(f"K must be a (3, 3) matrix or (fx, fy, cx, cy), got shape {tuple(t.shape)}")
    if not torch.isfinite(t).all() or t[0, 0] <= 0 or t[1, 1] <= 0:
        raise ValueError(f"K must be finite with positive focal lengths, got {t.tolist()}")
    return t


def reconstruct_hand(
    image,
    K=None,
    bbox=None,
    max_hands: int = 2,
    detections: list[HandDetection] | None = None,
    config: ReconstructConfig | None = None,
) -> list[HandReconstruction]:
    """Detect hands in a photo and fit the HandModel to each: 3D meshes in the camera frame.

    Args:
        image: (H, W, 3) uint8 RGB (anything :func:`hoikit.detect.detect_hands` takes).
        K: (3, 3) intrinsics or (fx, fy, cx, cy), pixels; default: :data:`DEFAULT_FOV_DEG`
            horizontally, principal point at the centre.
        bbox: optional (x, y, w, h) of the hand, pixels.
        max_hands: at most this many hands.
        detections: skip detection and fit these (from :func:`detect_hands`).
        config: :class:`ReconstructConfig`.

    Returns:
        One :class:`HandReconstruction` per detected hand (empty when none was found).
    """
    from .image import as_rgb_array
    from .mediapipe_hands import detect_hands

    cfg = config or ReconstructConfig()
    if detections is None:
        rgb = as_rgb_array(image)
        size = rgb.shape[:2]
        detections = detect_hands(rgb, bbox=bbox, max_hands=max_hands)
    else:
        size = detections[0].image_size if len(detections) else (0, 0)
    if not len(detections):
        return []
    Km = as_intrinsics(K, size, cfg.fov_deg)
    out: list[HandReconstruction | None] = [None] * len(detections)
    for side in ("right", "left"):
        idx = [i for i, d in enumerate(detections) if d.side == side]
        if not idx:
            continue
        model = hand_model(side)
        t0 = time.perf_counter()
        fit = fit_hands(model, torch.stack([detections[i].keypoints_2d for i in idx]).double(),
                        torch.stack([detections[i].world_landmarks for i in idx]).double(), Km[None], cfg)
        ms = (time.perf_counter() - t0) * 1000.0 / len(idx)
        for k, i in enumerate(idx):
            out[i] = HandReconstruction(
                detection=detections[i], side=side, pose=fit.pose[k], shape=fit.shape[k], trans=fit.trans[k],
                vertices=fit.vertices[k], faces=model.faces, joints_3d=fit.joints[k], joints_2d=fit.joints_2d[k],
                K=Km.to(torch.float32), reprojection_px=float(fit.reprojection_px[k]), fit_ms=ms)
    return [o for o in out if o is not None]
