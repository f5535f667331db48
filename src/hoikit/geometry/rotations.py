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
