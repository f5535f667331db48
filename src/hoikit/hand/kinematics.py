"""HALO-style skeleton kinematics: 21 joints <-> (pose parameters theta (36,), bone lengths L (20,)).

Follows Qu et al. (ICCV 2023: "Novel-view synthesis and pose estimation for hand-object interaction
from sparse views", supplementary A.3-A.5), which follows HALO (Karunratanakul et al., 3DV 2021).
All joints are in hoikit's keypoint order (wrist; thumb CMC, MCP, IP, tip; index MCP, PIP, DIP, tip;
middle; ring; little) and belong to a right hand (``side="left"`` mirrors a left hand through the
plane x = 0 of its frame on the way in and out).

Structure (Qu et al., Fig. C): 20 bones, bone ``c - 1`` ends at joint ``c``. Level 0: wrist -> the
five finger roots (thumb CMC, index/middle/ring/little MCP), numbered b1..b5 thumb to little as in
the paper; levels 1-3: the phalanges (for the thumb: the metacarpal, proximal and distal phalanx).
The palm is split into four planes, each through the wrist and two neighbouring finger roots,
with normals ``n_p = normalise(b_p x b_p+1)`` (p = thumb|index, index|middle, middle|ring,
ring|little); on a right hand they point out of the palm.

Root-aligned frame (A.4): the wrist at the origin, b3 (wrist -> middle MCP) along -Y, the plane of
b2 and b3 (index, middle) on the X-O-Y plane with the index on the +X side. ``R_palm`` maps it to
the world: ``J = J_aligned @ R_palm.T + T_palm``.

The 36 pose parameters (A.5), radians unless stated:

======  ===========================================================================================
index   meaning
======  ===========================================================================================
0-5     palm rotation ``R_palm`` as the 6D representation (Zhou et al. 2019): its first two columns
6-8     root translation ``T_palm`` (the wrist position), metres
9       signed angle from n(thumb|index) to n(index|middle) about the index bone b2; + cups the
        thumb side of the palm
10      signed angle from n(index|middle) to n(middle|ring) about b3
11      signed angle from n(middle|ring) to n(ring|little) about the ring bone b4
12-15   angles between adjacent level-0 bones: thumb-index, index-middle, middle-ring, ring-little
16-25   level-1 bones, thumb..little, (flexion, abduction) pairs: flexion = rotation towards the
        palm about the bone frame's x axis (+ curls), abduction = out of the flexion plane, the
        ``asin`` of the direction's x component in the parent frame (+ towards +x = y x z)
26-35   level-2 and level-3 flexion, thumb..little, (level 2, level 3) pairs; these joints have no
        abduction (A.5), so any sideways component of a measured skeleton is projected away
======  ===========================================================================================

Bone frames: a level-0 bone's frame has z = the bone, y = the finger's palm normal made orthogonal
to z (thumb: n(thumb|index); index: n(index|middle); middle and ring: the mean of their two planes'
normals; little: n(ring|little)), x = y x z. A child bone's direction in its parent's frame is
``(sin a, cos a sin f, cos a cos f)`` (a: abduction, f: flexion) and its own frame is the parent's
rotated by ``R_x(-f) R_y(a)``, so flexion can pass 90 degrees without a singularity (only |a| = 90
degrees, anatomically impossible, is singular). Positive abduction moves a bone towards +x of its
parent frame (x = y x z).

Representation error (measured, ``tests/hand/test_kinematics.py`` and
``benchmarks/bm_kinematics.py``): skeletons made by :func:`forward_kinematics` come back exactly
(< 1e-6 m, float64). hoikit's built-in HandModel has DOFs this parameterisation lacks (twist of
every joint, small sideways bends at PIP/DIP and the thumb's MCP/IP); its skeletons come back as
the nearest representable one with a mean joint error of 1.4 mm (95th percentile of the per-hand
mean 2.3 mm) over poses uniform in its joint-limit box, and 0.9 mm over the grasp-synergy poses of
its PCA space; the palm (wrist and the five finger roots) is always exact. Without the LM
refinement (``refine_steps=0``) the errors are 2.1 mm and 1.3 mm.

``forward_kinematics`` returns, besides the joints, the canonical joints ``T`` (the same bone
lengths in the canonical pose: flat palm, fixed level-0 spread :data:`CANONICAL_LEVEL0_DEG`,
straight fingers, root-aligned frame) and ``B^-1 (21, 4, 4)`` (A.3): ``B^-1_j`` is the rigid
transform carrying the frame of the bone that ends at joint ``j`` from the posed hand (world
coordinates) to the canonical pose, ``B^-1 = B_l B_g``; ``B^-1_0 = B_g`` is the root alignment.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from ..geometry.optim import levenberg_marquardt
from ..geometry.rotations import matrix_to_rotation_6d, rotation_6d_to_matrix
from ..geometry.transforms import unit

__all__ = [
    "KinematicsOutput",
    "forward_kinematics",
    "joints_to_params",
    "global_transform",
    "local_transforms",
    "param_limits",
    "param_limit_penalty",
    "PARAM_NAMES",
    "PARAM_LIMITS_DEG",
    "CANONICAL_LEVEL0_DEG",
    "BONE_LEVELS",
    "BONE_PARENT_JOINT",
    "SPARSE_VIEW_CUTOFF",
    "canonical_params",
]

N_PARAMS = 36
N_BONES = 20
#: Parent joint of each bone (bone c - 1 ends at joint c), hoikit keypoint order.
BONE_PARENT_JOINT: tuple[int, ...] = (0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 0, 13, 14, 15, 0, 17, 18, 19)
#: Level (0-3) of each bone.
BONE_LEVELS: tuple[int, ...] = tuple(i % 4 for i in range(20))

#: Qu et al., A.2: the cutoff radius of each of the 21 joints for the neural hand model's bone-
#: relative embedding (metres), found there by clustering the bone lengths; keypoint order.
SPARSE_VIEW_CUTOFF: tuple[float, ...] = (
    0.08, 0.03, 0.03, 0.02, 0.02, 0.03, 0.02, 0.02, 0.02, 0.03, 0.02, 0.02, 0.02,
    0.03, 0.02, 0.02, 0.02, 0.03, 0.02, 0.02, 0.02,
)

#: Level-0 angles of the canonical pose (thumb-index, index-middle, middle-ring, ring-little),
#: degrees: those of hoikit's built-in hand at rest.
CANONICAL_LEVEL0_DEG: tuple[float, float, float, float] = (23.0, 13.0, 12.0, 13.0)

#: Fixed twist (degrees) of each finger's level-0 frame about its bone, thumb..little: turns the
#: frame so that the flexion plane of the finger's levels 2-3 (which have no abduction) matches
#: the anatomy; fitted once to minimise the representation error of hoikit's built-in hand over
#: random poses inside its joint limits (see tests/hand/test_kinematics.py).
FINGER_TWIST_DEG: tuple[float, float, float, float, float] = (-21.0, 6.0, 0.0, -6.0, -6.0)

_FINGERS = ("thumb", "index", "middle", "ring", "little")
PARAM_NAMES: tuple[str, ...] = (
    ("rot6d_0", "rot6d_1", "rot6d_2", "rot6d_3", "rot6d_4", "rot6d_5", "trans_x", "trans_y", "trans_z",
     "palm_normal_thumb_index__index_middle", "palm_normal_index_middle__middle_ring", "palm_normal_middle_ring__ring_little",
     "level0_thumb_index", "level0_index_middle", "level0_middle_ring", "level0_ring_little")
    + tuple(f"{f}_level1_{k}" for f in _FINGERS for k in ("flexion", "abduction"))
    + tuple(f"{f}_level{l}_flexion" for f in _FINGERS for l in (2, 3))
)

#: (low, high) degrees of parameters 9..35 (the angles), in order. Ranges cover the anatomical
#: motion of the built-in HandModel inside its joint limits (hoikit.hand.limits) with margin; the
#: palm ranges allow cupping and a slight hyper-extension of the palm arch.
PARAM_LIMITS_DEG: tuple[tuple[float, float], ...] = (
    (-10.0, 70.0), (-25.0, 30.0), (-25.0, 35.0),                     # palm normals
    (8.0, 75.0), (3.0, 28.0), (3.0, 28.0), (3.0, 30.0),               # level-0 spreads
    (-75.0, 80.0), (-70.0, 70.0),                                     # thumb level 1 (CMC)
    (-35.0, 100.0), (-30.0, 35.0),                                    # index level 1 (MCP)
    (-35.0, 100.0), (-30.0, 30.0),                                    # middle
    (-35.0, 100.0), (-30.0, 30.0),                                    # ring
    (-35.0, 100.0), (-40.0, 30.0),                                    # little
    (-25.0, 75.0), (-30.0, 110.0),                                    # thumb levels 2-3 (MCP, IP)
    (-15.0, 115.0), (-20.0, 95.0),                                    # index (PIP, DIP)
    (-15.0, 115.0), (-20.0, 95.0),                                    # middle
    (-15.0, 115.0), (-20.0, 95.0),                                    # ring
    (-15.0, 115.0), (-20.0, 95.0),                                    # little
)


@dataclass
class KinematicsOutput:
    """Result of :func:`forward_kinematics`.

    Attributes:
        joints: (B, 21, 3) posed joints, world frame, metres.
        bone_transforms_inv: (B, 21, 4, 4) ``B^-1``: world -> canonical pose, per joint's bone.
        canonical_joints: (B, 21, 3) ``T``: the same skeleton in the canonical pose.
        palm_rotation: (B, 3, 3) ``R_palm``.
    """

    joints: Tensor
    bone_transforms_inv: Tensor
    canonical_joints: Tensor
    palm_rotation: Tensor


# ----------------------------------------------------------------------------- small helpers
def _dot(a: Tensor, b: Tensor) -> Tensor:
    return (a * b).sum(-1)


def _rotate(v: Tensor, k: Tensor, ang: Tensor) -> Tensor:
    """Rotate v about the unit axis k by ang (Rodrigues); v, k (..., 3), ang (...)."""
    c, s = torch.cos(ang)[..., None], torch.sin(ang)[..., None]
    return v * c + torch.cross(k, v, dim=-1) * s + k * _dot(k, v)[..., None] * (1 - c)


def _signed_angle(a: Tensor, b: Tensor, axis: Tensor) -> Tensor:
    """Signed angle from a to b about axis (a, b orthogonal to axis)."""
    return torch.atan2(_dot(torch.cross(a, b, dim=-1), axis), _dot(a, b))


def _angle(a: Tensor, b: Tensor) -> Tensor:
    return torch.atan2(torch.cross(a, b, dim=-1).norm(dim=-1), _dot(a, b))


def _frame(z: Tensor, n: Tensor) -> Tensor:
    """(..., 3, 3) frame with columns (x, y, z): z given, y = n made orthogonal to z, x = y x z."""
    y = unit(n - _dot(n, z)[..., None] * z)
    x = torch.cross(y, z, dim=-1)
    return torch.stack([x, y, z], dim=-1)


def _rx(ang: Tensor) -> Tensor:
    c, s = torch.cos(ang), torch.sin(ang)
    o, i = torch.zeros_like(ang), torch.ones_like(ang)
    return torch.stack([i, o, o, o, c, -s, o, s, c], -1).reshape(*ang.shape, 3, 3)


def _ry(ang: Tensor) -> Tensor:
    c, s = torch.cos(ang), torch.sin(ang)
    o, i = torch.zeros_like(ang), torch.ones_like(ang)
    return torch.stack([c, o, s, o, i, o, -s, o, c], -1).reshape(*ang.shape, 3, 3)


def _mirror(x: Tensor) -> Tensor:
    return x * torch.tensor([-1.0, 1.0, 1.0], dtype=x.dtype, device=x.device)


def _check_joints(J: Tensor) -> None:
    if not isinstance(J, Tensor):
        raise TypeError(f"joints must be a torch.Tensor, got {type(J).__name__}")
    if J.dim() != 3 or J.shape[1:] != (21, 3):
        raise ValueError(f"joints must have shape (B, 21, 3) in hoikit's keypoint order, got {tuple(J.shape)}")
    if not torch.isfinite(J).all():
        raise ValueError("joints contain NaN or inf")


# ----------------------------------------------------------------------------- frames
def _finger_refs(d: Tensor, n: Tensor) -> Tensor:
    """Reference normals (B, 5, 3) of the fingers' level-0 frames from the level-0 directions
    d (B, 5, 3) and palm normals n (B, 4, 3), each turned about its bone by FINGER_TWIST_DEG."""
    ref = torch.stack([n[:, 0], n[:, 1], unit(n[:, 1] + n[:, 2]), unit(n[:, 2] + n[:, 3]), n[:, 3]], 1)
    tw = torch.deg2rad(torch.tensor(FINGER_TWIST_DEG, dtype=d.dtype, device=d.device)).expand(d.shape[0], 5)
    return _rotate(ref, d, tw)


def _level0_dirs_and_normals(d: Tensor) -> tuple[Tensor, Tensor]:
    """Palm normals n (B, 4, 3) and the finger reference normals (B, 5, 3) from level-0 dirs (B, 5, 3)."""
    n = unit(torch.cross(d[:, :-1], d[:, 1:], dim=-1))
    return n, _finger_refs(d, n)


def global_transform(J: Tensor, side: str = "right") -> Tensor:
    """Root alignment ``B_g`` (B, 4, 4) of Qu et al., A.4: world -> root-aligned frame.

    The wrist goes to the origin, b3 (wrist -> middle MCP) to -Y, the plane of b2 and b3 (index,
    middle) to X-O-Y with the index on +X.

    Args:
        J: (B, 21, 3) joints, keypoint order, metres.
        side: "right" or "left" (mirrored first).
    """
    _check_joints(J)
    R, t = _palm_pose(_mirror(J) if side == "left" else J)
    Rt = R.transpose(1, 2)
    out = torch.zeros(J.shape[0], 4, 4, dtype=J.dtype, device=J.device)
    out[:, :3, :3] = Rt
    out[:, :3, 3] = -(Rt @ t[..., None])[..., 0]
    out[:, 3, 3] = 1
    return out


def _palm_pose(J: Tensor) -> tuple[Tensor, Tensor]:
    t = J[:, 0]
    ey = -unit(J[:, 9] - t)
    di = unit(J[:, 5] - t)
    ex = unit(di - _dot(di, ey)[..., None] * ey)
    ez = torch.cross(ex, ey, dim=-1)
    return torch.stack([ex, ey, ez], -1), t


def local_transforms(J: Tensor, side: str = "right") -> Tensor:
    """Per-bone local frames in the root-aligned frame, (B, 21, 4, 4).

    Entry ``j`` is the frame of the bone ending at joint ``j`` (columns x, y, z = bone direction,
    origin at the bone's parent joint), as the module docstring defines; entry 0 is the identity.
    """
    _check_joints(J)
    Jr = _mirror(J) if side == "left" else J
    R, t = _palm_pose(Jr)
    Ja = (Jr - t[:, None]) @ R
    frames = _bone_frames_from_joints(Ja)
    out = torch.zeros(J.shape[0], 21, 4, 4, dtype=J.dtype, device=J.device)
    out[:, 0] = torch.eye(4, dtype=J.dtype, device=J.device)
    out[:, 1:, :3, :3] = frames
    out[:, 1:, :3, 3] = Ja[:, list(BONE_PARENT_JOINT)]
    out[:, 1:, 3, 3] = 1
    return out


def _read_fingers(Ja: Tensor, d0: Tensor, ref: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Finger angles and bone frames of root-aligned joints, following the FK construction.

    Returns:
        ``(level1 (B, 10) as (flexion, abduction) per finger, level23 (B, 10), frames (B, 20, 3, 3))``.
    """
    l1, l23, frames = [], [], []
    for k in range(5):
        F = _frame(d0[:, k], ref[:, k])
        frames.append(F)
        for lvl in (1, 2, 3):
            c = 1 + 4 * k + lvl
            d = unit(Ja[:, c] - Ja[:, c - 1])
            dl = (F.transpose(1, 2) @ d[..., None])[..., 0]
            f = torch.atan2(dl[:, 1], dl[:, 2])
            if lvl == 1:
                a = torch.asin(dl[:, 0].clamp(-1.0, 1.0))
                l1 += [f, a]
                F = F @ _rx(-f) @ _ry(a)
            else:
                l23.append(f)
                F = F @ _rx(-f)
            frames.append(F)
    return torch.stack(l1, 1), torch.stack(l23, 1), torch.stack(frames, 1)


def _bone_frames_from_joints(Ja: Tensor) -> Tensor:
    """(B, 20, 3, 3) frames of the bones of root-aligned joints."""
    d0 = unit(Ja[:, 1::4] - Ja[:, :1])
    _, ref = _level0_dirs_and_normals(d0)
    return _read_fingers(Ja, d0, ref)[2]


# ----------------------------------------------------------------------------- inverse
def joints_to_params(J: Tensor, side: str = "right", min_bone: float = 1e-4, refine_steps: int = 15) -> tuple[Tensor, Tensor]:
    """Decouple 21 joints into pose parameters and bone lengths (Qu et al., A.3).

    The analytic inverse reads every angle off the skeleton (exact for representable skeletons).
    A skeleton that the parameterisation cannot represent exactly (sideways bends at levels 2-3,
    twisted fingers) then goes to its nearest representable skeleton with the same palm:
    ``refine_steps`` of Levenberg-Marquardt on the 20 finger angles (16..35; palm, level-0 bones
    and bone lengths stay as read) minimise the summed squared joint distance. The refinement runs without autograd; gradients with respect to ``J`` flow
    through the analytic estimate (straight-through).

    Args:
        J: (B, 21, 3) joints, keypoint order, metres.
        side: "right" or "left".
        min_bone: shortest bone (metres) and smallest sine between adjacent level-0 bones accepted.
        refine_steps: Levenberg-Marquardt iterations (0: the analytic inverse alone).

    Returns:
        ``(theta (B, 36), L (B, 20))``.

    Raises:
        ValueError: wrong shape, NaN, coincident joints or collinear level-0 bones.
    """
    _check_joints(J)
    if side not in ("right", "left"):
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")
    Jr = _mirror(J) if side == "left" else J
    par = list(BONE_PARENT_JOINT)
    L = (Jr[:, 1:] - Jr[:, par]).norm(dim=-1)
    if (L < min_bone).any():
        b, i = (L < min_bone).nonzero()[0].tolist()
        raise ValueError(f"joints {par[i]} and {i + 1} of hand {b} coincide (bone length {L[b, i].item():.2e} m < {min_bone} m)")
    d_raw = unit(Jr[:, 1::4] - Jr[:, :1])
    s = torch.cross(d_raw[:, :-1], d_raw[:, 1:], dim=-1).norm(dim=-1)
    if (s < min_bone).any():
        b, p = (s < min_bone).nonzero()[0].tolist()
        raise ValueError(f"level-0 bones of fingers {_FINGERS[p]} and {_FINGERS[p + 1]} of hand {b} are collinear; the palm planes are undefined")
    R, t = _palm_pose(Jr)
    Ja = (Jr - t[:, None]) @ R
    d0 = unit(Ja[:, 1::4])
    n, ref = _level0_dirs_and_normals(d0)
    gam = torch.stack([
        _signed_angle(n[:, 0], n[:, 1], d0[:, 1]),
        _signed_angle(n[:, 1], n[:, 2], d0[:, 2]),
        _signed_angle(n[:, 2], n[:, 3], d0[:, 3]),
    ], 1)
    beta = _angle(d0[:, :-1], d0[:, 1:])
    l1, l23, _ = _read_fingers(Ja, d0, ref)
    theta = torch.cat([matrix_to_rotation_6d(R), t, gam, beta, l1, l23], 1)
    if refine_steps > 0:
        with torch.no_grad():
            refined = _refine(theta.detach().double(), L.detach().double(), Jr.detach().double(), refine_steps)
        theta = theta + (refined.to(theta.dtype) - theta).detach()
    return theta, L


def _world_joints(theta: Tensor, L: Tensor) -> Tensor:
    R = rotation_6d_to_matrix(theta[:, :6])
    Ja, _ = _fk_aligned(theta, L)
    return Ja @ R.transpose(1, 2) + theta[:, None, 6:9]


def _refine(theta: Tensor, L: Tensor, target: Tensor, steps: int, h: float = 1e-6) -> Tensor:
    """Levenberg-Marquardt on the finger angles of theta (B, 36) so FK(theta, L) nears target (B, 21, 3)."""
    B = theta.shape[0]
    # Only the finger angles (16..35) move: the palm and the level-0 bones are read off exactly, so
    # the palm parameters keep their anatomical meaning.
    free = torch.zeros(N_PARAMS, dtype=theta.dtype, device=theta.device)
    free[16:] = 1.0

    def residual(th):
        n = th.shape[0] // B
        return (_world_joints(th, L.repeat_interleave(n, 0)) - target.repeat_interleave(n, 0)).reshape(th.shape[0], -1)

    return levenberg_marquardt(residual, theta, steps, free=free, h=h, up=10.0, ridge=1e-9)


# ----------------------------------------------------------------------------- forward
def _check_params(theta: Tensor, L: Tensor) -> None:
    if theta.dim() != 2 or theta.shape[1] != N_PARAMS:
        raise ValueError(f"theta must have shape (B, 36), got {tuple(theta.shape)}")
    if L.dim() != 2 or L.shape[1] != N_BONES or L.shape[0] != theta.shape[0]:
        raise ValueError(f"L must have shape (B, 20) with B={theta.shape[0]}, got {tuple(L.shape)}")
    if not (torch.isfinite(theta).all() and torch.isfinite(L).all()):
        raise ValueError("theta or L contains NaN or inf")
    if (L <= 0).any():
        raise ValueError("bone lengths L must be positive")
    if (theta[:, 0:3].norm(dim=-1) < 1e-8).any() or (theta[:, 3:6].norm(dim=-1) < 1e-8).any():
        raise ValueError("theta[:, 0:6] is not a valid 6D rotation (a zero column)")


def _fk_aligned(theta: Tensor, L: Tensor) -> tuple[Tensor, Tensor]:
    """Root-aligned joints (B, 21, 3) and bone frames (B, 20, 3, 3) from parameters."""
    B = theta.shape[0]
    dt, dev = theta.dtype, theta.device
    gam, beta = theta[:, 9:12], theta[:, 12:16]
    ey = torch.tensor([0.0, -1.0, 0.0], dtype=dt, device=dev).expand(B, 3)
    ez = torch.tensor([0.0, 0.0, -1.0], dtype=dt, device=dev).expand(B, 3)
    dm, n1 = ey, ez
    di = _rotate(dm, n1, -beta[:, 1])
    n2 = _rotate(n1, dm, gam[:, 1])
    dr = _rotate(dm, n2, beta[:, 2])
    n3 = _rotate(n2, dr, gam[:, 2])
    dl = _rotate(dr, n3, beta[:, 3])
    n0 = _rotate(n1, di, -gam[:, 0])
    dtb = _rotate(di, n0, -beta[:, 0])
    d0 = torch.stack([dtb, di, dm, dr, dl], 1)
    ref = _finger_refs(d0, torch.stack([n0, n1, n2, n3], 1))
    joints = [torch.zeros(B, 3, dtype=dt, device=dev)] + [None] * 20
    frames = [None] * 20
    l1 = theta[:, 16:26].view(B, 5, 2)
    l23 = theta[:, 26:36].view(B, 5, 2)
    for k in range(5):
        r = 1 + 4 * k
        F = _frame(d0[:, k], ref[:, k])
        joints[r] = L[:, r - 1, None] * d0[:, k]
        frames[r - 1] = F
        for lvl in (1, 2, 3):
            if lvl == 1:
                f, a = l1[:, k, 0], l1[:, k, 1]
                F = F @ _rx(-f) @ _ry(a)
            else:
                F = F @ _rx(-l23[:, k, lvl - 2])
            c = r + lvl
            joints[c] = joints[c - 1] + L[:, c - 1, None] * F[..., 2]
            frames[c - 1] = F
    return torch.stack(joints, 1), torch.stack(frames, 1)


def canonical_params(batch: int = 1, dtype=torch.float32, device=None) -> Tensor:
    """(batch, 36) parameters of the canonical pose: identity palm at the origin, flat palm, the
    level-0 spread :data:`CANONICAL_LEVEL0_DEG`, straight fingers."""
    th = torch.zeros(batch, N_PARAMS, dtype=dtype, device=device)
    th[:, 0] = 1.0
    th[:, 4] = 1.0
    th[:, 12:16] = torch.deg2rad(torch.tensor(CANONICAL_LEVEL0_DEG, dtype=dtype, device=device))
    return th


def forward_kinematics(theta: Tensor, L: Tensor, side: str = "right") -> KinematicsOutput:
    """``H(theta, L) -> (J, B^-1, T)`` of Qu et al., A.3/A.6, batched and differentiable.

    Args:
        theta: (B, 36) pose parameters (see the module docstring).
        L: (B, 20) bone lengths, metres (bone c - 1 ends at joint c).
        side: "right" or "left" (the mirrored right hand).

    Returns:
        :class:`KinematicsOutput`.
    """
    _check_params(theta, L)
    if side not in ("right", "left"):
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")
    B = theta.shape[0]
    R = rotation_6d_to_matrix(theta[:, :6])
    t = theta[:, 6:9]
    Ja, Fa = _fk_aligned(theta, L)
    J = Ja @ R.transpose(1, 2) + t[:, None]
    can = canonical_params(B, theta.dtype, theta.device)
    Tj, Tf = _fk_aligned(can, L)
    # B^-1_j: world -> aligned (R^T (x - t)), then the bone frame's aligned pose -> canonical pose.
    par = list(BONE_PARENT_JOINT)
    Rl = Tf @ Fa.transpose(-1, -2)  # (B, 20, 3, 3)
    Rw = Rl @ R.transpose(1, 2)[:, None]
    tw = Tj[:, par] - (Rl @ Ja[:, par, :, None])[..., 0] - (Rw @ t[:, None, :, None])[..., 0]
    Binv = torch.zeros(B, 21, 4, 4, dtype=theta.dtype, device=theta.device)
    Binv[:, 0, :3, :3] = R.transpose(1, 2)
    Binv[:, 0, :3, 3] = -(R.transpose(1, 2) @ t[..., None])[..., 0]
    Binv[:, 1:, :3, :3] = Rw
    Binv[:, 1:, :3, 3] = tw
    Binv[:, :, 3, 3] = 1.0
    if side == "left":
        M = torch.diag(torch.tensor([-1.0, 1.0, 1.0, 1.0], dtype=theta.dtype, device=theta.device))
        J = _mirror(J)
        Tj = _mirror(Tj)
        Binv = M @ Binv @ M
        R = M[:3, :3] @ R @ M[:3, :3]
    return KinematicsOutput(joints=J, bone_transforms_inv=Binv, canonical_joints=Tj, palm_rotation=R)


# ----------------------------------------------------------------------------- limits
def param_limits(dtype=torch.float32, device=None) -> Tensor:
    """(27, 2) radians: (low, high) of parameters 9..35."""
    return torch.deg2rad(torch.tensor(PARAM_LIMITS_DEG, dtype=torch.float64)).to(dtype=dtype, device=device)


def param_limit_penalty(theta: Tensor) -> Tensor:
    """(B,) ``sum relu(lo - x)^2 + relu(x - hi)^2`` over the 27 angles (radians^2), differentiable."""
    if theta.dim() != 2 or theta.shape[1] != N_PARAMS:
        raise ValueError(f"theta must have shape (B, 36), got {tuple(theta.shape)}")
    lim = param_limits(theta.dtype, theta.device)
    x = theta[:, 9:]
    lo = torch.relu(lim[:, 0] - x)
    hi = torch.relu(x - lim[:, 1])
    return (lo * lo + hi * hi).sum(-1)

