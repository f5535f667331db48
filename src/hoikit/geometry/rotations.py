"""Rotation representations and conversions.

All functions are batched over leading dimensions, differentiable, and keep the input's device and
dtype. Conventions: rotation matrices act on column vectors (``R @ v``; for row-vector points use
``x @ R.T``), quaternions are ``(w, x, y, z)`` with ``w >= 0`` on output, axis-angle vectors are the
rotation axis scaled by the angle in radians.
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = [
    "axis_angle_to_matrix",
    "matrix_to_axis_angle",
    "quaternion_to_matrix",
    "matrix_to_quaternion",
    "axis_angle_to_quaternion",
    "quaternion_to_axis_angle",
    "rotation_6d_to_matrix",
    "matrix_to_rotation_6d",
    "skew",
    "cube_rotations",
    "euler_to_matrix",
    "matrix_to_euler",
    "EULER_ORDERS",
]


def _check_last(x: Tensor, shape: tuple[int, ...], name: str) -> None:
    if not isinstance(x, Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if tuple(x.shape[x.dim() - len(shape):]) != shape or x.dim() < len(shape):
        raise ValueError(f"{name} must have shape (..., {', '.join(map(str, shape))}), got {tuple(x.shape)}")


def skew(v: Tensor) -> Tensor:
    """Cross-product matrix ``[v]_x`` with ``[v]_x @ u == v x u``.

    Args:
        v: (..., 3) vectors.

    Returns:
        (..., 3, 3) skew-symmetric matrices.
    """
    _check_last(v, (3,), "v")
    o = torch.zeros_like(v[..., 0])
    x, y, z = v.unbind(-1)
    return torch.stack([o, -z, y, z, o, -x, -y, x, o], dim=-1).reshape(*v.shape[:-1], 3, 3)


def axis_angle_to_matrix(aa: Tensor) -> Tensor:
    """Rodrigues' formula, ``R = I + sin(t)/t [a]_x + (1 - cos(t))/t^2 [a]_x^2``.

    Uses Taylor expansions of the two coefficients for small angles, so it is exact and smooth
    (finite gradients) at the identity, unlike the ``eps``-padded norm used by MANO/smplx.

    Args:
        aa: (..., 3) axis-angle vectors, radians.

    Returns:
        (..., 3, 3) rotation matrices.
    """
    _check_last(aa, (3,), "aa")
    t2 = (aa * aa).sum(-1)
    small = t2 < 1e-6
    t2s = torch.where(small, torch.ones_like(t2), t2)
    t = t2s.sqrt()
    a = torch.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, torch.sin(t) / t)
    b = torch.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, (1.0 - torch.cos(t)) / t2s)
    k = skew(aa)
    eye = torch.eye(3, dtype=aa.dtype, device=aa.device).expand(k.shape)
    return eye + a[..., None, None] * k + b[..., None, None] * (k @ k)


def quaternion_to_matrix(q: Tensor) -> Tensor:
    """Unit quaternion ``(w, x, y, z)`` to rotation matrix (the input is normalised first).

    Args:
        q: (..., 4) quaternions.

    Returns:
        (..., 3, 3) rotation matrices.
    """
    _check_last(q, (4,), "q")
    q = q / q.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    ).reshape(*q.shape[:-1], 3, 3)


def matrix_to_quaternion(R: Tensor) -> Tensor:
    """Rotation matrix to unit quaternion ``(w, x, y, z)``, ``w >= 0``.

    Shepperd's method: each of the four candidate formulas is evaluated and the one with the
    largest denominator is picked per element, which is numerically stable for every rotation.

    Args:
        R: (..., 3, 3) rotation matrices.

    Returns:
        (..., 4) quaternions.
    """
    _check_last(R, (3, 3), "R")
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = torch.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    d = (tr.clamp_min(0.0) + 1e-12).sqrt() * 2.0  # 4 * (component with that index)
    r21, r12 = R[..., 2, 1], R[..., 1, 2]
    r02, r20 = R[..., 0, 2], R[..., 2, 0]
    r10, r01 = R[..., 1, 0], R[..., 0, 1]
    cands = torch.stack(
        [
            torch.stack([d[..., 0] / 4, (r21 - r12) / d[..., 0], (r02 - r20) / d[..., 0], (r10 - r01) / d[..., 0]], -1),
            torch.stack([(r21 - r12) / d[..., 1], d[..., 1] / 4, (r01 + r10) / d[..., 1], (r02 + r20) / d[..., 1]], -1),
            torch.stack([(r02 - r20) / d[..., 2], (r01 + r10) / d[..., 2], d[..., 2] / 4, (r12 + r21) / d[..., 2]], -1),
            torch.stack([(r10 - r01) / d[..., 3], (r02 + r20) / d[..., 3], (r12 + r21) / d[..., 3], d[..., 3] / 4], -1),
        ],
        dim=-2,
    )
    idx = tr.argmax(-1)
    q = torch.gather(cands, -2, idx[..., None, None].expand(*idx.shape, 1, 4)).squeeze(-2)
    q = q / q.norm(dim=-1, keepdim=True)
    return torch.where(q[..., :1] < 0, -q, q)


def axis_angle_to_quaternion(aa: Tensor) -> Tensor:
    """Axis-angle to unit quaternion ``(cos(t/2), sin(t/2) a)`` (stable at zero angle).

    Args:
        aa: (..., 3) axis-angle vectors, radians.

    Returns:
        (..., 4) quaternions.
    """
    _check_last(aa, (3,), "aa")
    t2 = (aa * aa).sum(-1, keepdim=True)
    small = t2 < 1e-6
    t = torch.where(small, torch.ones_like(t2), t2).sqrt()
    s = torch.where(small, 0.5 - t2 / 48.0, torch.sin(t / 2) / t)
    c = torch.where(small, 1.0 - t2 / 8.0, torch.cos(t / 2))
    return torch.cat([c, s * aa], -1)


def quaternion_to_axis_angle(q: Tensor) -> Tensor:
    """Unit quaternion to axis-angle with angle in [0, pi].

    Args:
        q: (..., 4) quaternions ``(w, x, y, z)``.

    Returns:
        (..., 3) axis-angle vectors.
    """
    _check_last(q, (4,), "q")
    q = q / q.norm(dim=-1, keepdim=True)
    q = torch.where(q[..., :1] < 0, -q, q)
    v = q[..., 1:]
    s2 = (v * v).sum(-1, keepdim=True)
    small = s2 < 1e-10
    s = torch.where(small, torch.ones_like(s2), s2).sqrt()
    ang = 2.0 * torch.atan2(s, q[..., :1])
    # For small s: 2 atan2(s, w) / s ~ 2 / w (1 - s^2 / (3 w^2)).
    w = q[..., :1]
    k = torch.where(small, 2.0 / w * (1 - s2 / (3 * w * w)), ang / s)
    return k * v


def matrix_to_axis_angle(R: Tensor) -> Tensor:
    """Rotation matrix to axis-angle (through the stable quaternion), angle in [0, pi].

    Args:
        R: (..., 3, 3) rotation matrices.

    Returns:
        (..., 3) axis-angle vectors, radians.
    """
    return quaternion_to_axis_angle(matrix_to_quaternion(R))


def rotation_6d_to_matrix(d6: Tensor) -> Tensor:
    """The continuous 6D representation of Zhou et al. (CVPR 2019), used by Qu et al. (ICCV 2023).

    The 6 numbers are the first two columns ``(a1, a2)`` of the matrix; Gram-Schmidt gives
    ``b1 = a1/|a1|``, ``b2 = normalise(a2 - (b1.a2) b1)``, ``b3 = b1 x b2``, and ``R = [b1 b2 b3]``
    (columns).

    Args:
        d6: (..., 6) as ``(a1x, a1y, a1z, a2x, a2y, a2z)``.

    Returns:
        (..., 3, 3) rotation matrices.
    """
    _check_last(d6, (6,), "d6")
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = a1 / a1.norm(dim=-1, keepdim=True)
    a2 = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    b2 = a2 / a2.norm(dim=-1, keepdim=True)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def matrix_to_rotation_6d(R: Tensor) -> Tensor:
    """Inverse of :func:`rotation_6d_to_matrix`: the first two columns, flattened.

    Args:
        R: (..., 3, 3) rotation matrices.

    Returns:
        (..., 6).
    """
    _check_last(R, (3, 3), "R")
    return torch.cat([R[..., :, 0], R[..., :, 1]], dim=-1)


def cube_rotations(dtype: torch.dtype = torch.float32, device: torch.device | str | None = None) -> Tensor:
    """The 24 rotations of the cube (the signed permutation matrices of determinant +1), a group.

    Ordered by rotation angle (identity, then the six 90° turns about the axes, the eight 120° turns
    about the body diagonals, the nine 180° turns), ties in a fixed order, so that the first ``n`` are
    a deterministic, well-spread set of starting orientations for a multi-start fit.

    Returns:
        (24, 3, 3) rotation matrices.
    """
    mats = []
    for perm in ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)):
        for signs in range(8):
            M = torch.zeros(3, 3, dtype=torch.float64)
            for row, col in enumerate(perm):
                M[row, col] = -1.0 if (signs >> row) & 1 else 1.0
            if torch.det(M) > 0:
                mats.append(M)
    mats.sort(key=lambda M: -float(torch.trace(M)))  # trace = 1 + 2 cos(angle); sort is stable
    return torch.stack(mats).to(dtype=dtype, device=device)


#: The six Tait-Bryan axis orders accepted by :func:`euler_to_matrix` / :func:`matrix_to_euler`.
EULER_ORDERS: tuple[str, ...] = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
_AXIS = {"X": 0, "Y": 1, "Z": 2}


def _check_order(order: str) -> tuple[int, int, int, float]:
    if not isinstance(order, str) or order.upper() not in EULER_ORDERS:
        raise ValueError(f"order must be one of {EULER_ORDERS} (three distinct axes), got {order!r}")
    i, j, k = (_AXIS[c] for c in order.upper())
    sign = 1.0 if (j - i) % 3 == 1 else -1.0  # +1 for the cyclic orders XYZ, YZX, ZXY
    return i, j, k, sign


def _axis_rotation(axis: int, angle: Tensor) -> Tensor:
    c, s = torch.cos(angle), torch.sin(angle)
    o, one = torch.zeros_like(angle), torch.ones_like(angle)
    rows = {
        0: [one, o, o, o, c, -s, o, s, c],
        1: [c, o, s, o, one, o, -s, o, c],
        2: [c, -s, o, s, c, o, o, o, one],
    }[axis]
    return torch.stack(rows, -1).reshape(*angle.shape, 3, 3)


def euler_to_matrix(angles: Tensor, order: str = "ZXY") -> Tensor:
    """Tait-Bryan angles to a rotation matrix, ``R = R_a(t0) @ R_b(t1) @ R_c(t2)`` for ``order = "abc"``.

    This is the intrinsic convention of BVH files (the rotation channels in the order listed, each
    about the already rotated axes; Biovision BVH as described by Meredith and Maddock, 2001) and
    of Blender's Euler modes read right to left (``"ZXY"`` here is Blender's ``'YXZ'``).

    Args:
        angles: (..., 3) angles ``(t0, t1, t2)`` about the axes of ``order``, radians.
        order: one of :data:`EULER_ORDERS`.

    Returns:
        (..., 3, 3) rotation matrices.
    """
    _check_last(angles, (3,), "angles")
    i, j, k, _ = _check_order(order)
    a, b, c = angles.unbind(-1)
    return _axis_rotation(i, a) @ _axis_rotation(j, b) @ _axis_rotation(k, c)


def matrix_to_euler(R: Tensor, order: str = "ZXY") -> Tensor:
    """Rotation matrix to Tait-Bryan angles, the inverse of :func:`euler_to_matrix`.

    For ``R = R_i(a) R_j(b) R_k(c)`` with parity ``s`` (+1 for the cyclic orders): ``R[i, k] = s
    sin b``; ``b = atan2(s R[i, k], hypot(R[i, i], R[i, j]))`` (accurate near +-90 degrees, unlike
    ``asin``), ``a = atan2(-s R[j, k], R[k, k])``, ``c = atan2(-s R[i, j], R[i, i])``. At gimbal lock
    (``cos b`` below ``sqrt(eps)`` of the dtype) only ``a + s' c`` is defined; ``c = 0`` and
    ``a = atan2(s R[k, j], R[j, j])`` are returned, and ``euler_to_matrix`` of the result still
    reproduces ``R``.

    Args:
        R: (..., 3, 3) rotation matrices.
        order: one of :data:`EULER_ORDERS`.

    Returns:
        (..., 3) angles, radians: ``t1`` in [-pi/2, pi/2], the others in (-pi, pi].
    """
    _check_last(R, (3, 3), "R")
    i, j, k, s = _check_order(order)
    cb = torch.hypot(R[..., i, i], R[..., i, j])
    b = torch.atan2(s * R[..., i, k], cb)
    a = torch.atan2(-s * R[..., j, k], R[..., k, k])
    c = torch.atan2(-s * R[..., i, j], R[..., i, i])
    lock = cb < torch.finfo(R.dtype).eps ** 0.5
    a = torch.where(lock, torch.atan2(s * R[..., k, j], R[..., j, j]), a)
    c = torch.where(lock, torch.zeros_like(c), c)
    return torch.stack([a, b, c], -1)
