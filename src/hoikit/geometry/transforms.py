"""Rigid transforms as 4x4 matrices acting on row-vector points: ``x' = x @ R.T + t``."""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

__all__ = ["make_transform", "invert_transform", "transform_points", "compose_transforms", "unit"]


def make_transform(R: Tensor, t: Tensor) -> Tensor:
    """Stack a rotation and a translation into homogeneous matrices.

    Args:
        R: (..., 3, 3) rotations.
        t: (..., 3) translations (metres).

    Returns:
        (..., 4, 4) with ``[[R, t], [0, 0, 0, 1]]``.
    """
    if R.shape[-2:] != (3, 3) or t.shape[-1] != 3 or R.shape[:-2] != t.shape[:-1]:
        raise ValueError(f"expected R (..., 3, 3) and t (..., 3) with the same batch shape, got {tuple(R.shape)} and {tuple(t.shape)}")
    top = torch.cat([R, t[..., None]], dim=-1)
    bottom = torch.zeros_like(top[..., :1, :])
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


def invert_transform(T: Tensor) -> Tensor:
    """Inverse of a rigid transform, ``[[R.T, -R.T t], [0, 1]]`` (exact, no matrix inverse).

    Args:
        T: (..., 4, 4) rigid transforms.

    Returns:
        (..., 4, 4).
    """
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"T must have shape (..., 4, 4), got {tuple(T.shape)}")
    Rt = T[..., :3, :3].transpose(-1, -2)
    t = -(Rt @ T[..., :3, 3:]).squeeze(-1)
    return make_transform(Rt, t)


def transform_points(points: Tensor, T: Tensor) -> Tensor:
    """Apply ``x @ R.T + t``.

    Args:
        points: (..., N, 3).
        T: (..., 4, 4), broadcastable to the points' batch shape.

    Returns:
        (..., N, 3).
    """
    if points.shape[-1] != 3 or T.shape[-2:] != (4, 4):
        raise ValueError(f"expected points (..., N, 3) and T (..., 4, 4), got {tuple(points.shape)} and {tuple(T.shape)}")
    return points @ T[..., :3, :3].transpose(-1, -2) + T[..., None, :3, 3]


def compose_transforms(*Ts: Tensor) -> Tensor:
    """``compose_transforms(A, B, C) == A @ B @ C``: C is applied first."""
    out = Ts[0]
    for T in Ts[1:]:
        out = out @ T
    return out


def unit(v):
    """``v`` divided by its Euclidean norm along the last axis.

    Args:
        v: (..., D) numpy array or torch tensor (no zero vectors: those give NaN).

    Returns:
        same shape and type as ``v``.
    """
    if isinstance(v, torch.Tensor):
        return v / v.norm(dim=-1, keepdim=True)
    v = np.asarray(v, dtype=np.float64) if not isinstance(v, np.ndarray) else v
    return v / np.linalg.norm(v, axis=-1, keepdims=True)
