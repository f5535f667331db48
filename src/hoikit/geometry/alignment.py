"""Least-squares alignment of corresponding point sets: the rotation of the orthogonal Procrustes
problem (Kabsch 1976), and rigid or similarity transforms with translation (Umeyama 1991).

Conventions: points are row vectors ``(B, N, D)``; a transform maps ``x`` to
``scale * x @ R.T + t`` (DESIGN.md), so ``dst ~ scale * src @ R.T + t``. Optional weights
``(B, N)`` (or ``(N,)``) weigh each correspondence; 0/1 weights select a subset (annotated joints).
Every function is batched and differentiable (through the SVD; its gradient is finite where the
covariance's singular values are distinct).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

__all__ = ["Alignment", "orthogonal_procrustes", "kabsch_umeyama"]


def _check(src: Tensor, dst: Tensor, weights: Tensor | None) -> Tensor | None:
    if not isinstance(src, Tensor) or not isinstance(dst, Tensor):
        raise ValueError(f"src and dst: expected torch tensors, got {type(src).__name__} and {type(dst).__name__}")
    if src.ndim != 3 or src.shape != dst.shape or src.shape[1] == 0:
        raise ValueError(f"src and dst: expected equal shapes (B, N, D) with N >= 1, got {tuple(src.shape)} "
                         f"and {tuple(dst.shape)}")
    if weights is None:
        return None
    w = weights.to(src.dtype)
    if w.ndim == 1:
        w = w.expand(src.shape[0], -1)
    if w.shape != src.shape[:2]:
        raise ValueError(f"weights: expected shape (B, N) = {tuple(src.shape[:2])} or (N,), got {tuple(weights.shape)}")
    return w


def orthogonal_procrustes(src: Tensor, dst: Tensor, weights: Tensor | None = None,
                          allow_reflection: bool = False) -> tuple[Tensor, Tensor]:
    """The orthogonal matrix ``R`` minimising ``sum_i w_i |src_i @ R.T - dst_i|^2`` (no centring).

    With ``H = sum_i w_i src_i^T dst_i = U S V^T``, ``R = V D U^T`` where ``D = diag(1, .., 1, d)``
    and ``d = det(V U^T)`` flips the weakest axis so that ``R`` is a rotation (Kabsch 1976;
    Umeyama 1991, Eq. 39-43), or ``d = 1`` with ``allow_reflection`` (any orthogonal matrix, as
    ``scipy.linalg.orthogonal_procrustes``).

    Args:
        src: (B, N, D) points, already centred if a translation is to be excluded.
        dst: (B, N, D) corresponding points.
        weights: optional (B, N) or (N,) non-negative weights.
        allow_reflection: allow ``det R = -1``.

    Returns:
        ``(R, trace)``: (B, D, D) with ``dst ~ src @ R.T``, and (B,) ``sum_i D_ii S_i``, the
        maximised ``sum_i w_i <src_i @ R.T, dst_i>`` (Umeyama's scale numerator); float32 for
        half-precision inputs, else the inputs' dtype.
    """
    w = _check(src, dst, weights)
    # SVD and det have no half-precision kernels: under autocast (or with bf16 / fp16 inputs) the
    # 3x3 problem is solved in float32
    ft = torch.promote_types(torch.promote_types(src.dtype, dst.dtype), torch.float32)
    with torch.autocast(device_type=src.device.type, enabled=False):
        a = src.to(ft) if w is None else src.to(ft) * w[..., None].to(ft)
        H = a.transpose(-1, -2) @ dst.to(ft)  # (B, D, D) = sum w src^T dst
        U, S, Vh = torch.linalg.svd(H)
        if allow_reflection:
            return (U @ Vh).transpose(-1, -2), S.sum(-1)
        d = torch.where(torch.linalg.det(U @ Vh) < 0, -1.0, 1.0).to(S.dtype)
        D = torch.ones_like(S)
        D[:, -1] = d
        return ((U * D[:, None, :]) @ Vh).transpose(-1, -2), (S * D).sum(-1)


@dataclass(frozen=True)
class Alignment:
    """A least-squares transform ``x -> scale * x @ rotation.T + translation``.

    Attributes:
        rotation: (B, D, D) orthogonal matrices (rotations unless reflections were allowed).
        scale: (B,) scales (1 for a rigid alignment).
        translation: (B, D) translations.
    """

    rotation: Tensor
    scale: Tensor
    translation: Tensor

    def apply(self, points: Tensor) -> Tensor:
        """``scale * points @ rotation.T + translation`` for (B, M, D) points."""
        return self.scale[:, None, None] * points @ self.rotation.transpose(-1, -2) + self.translation[:, None, :]


def kabsch_umeyama(src: Tensor, dst: Tensor, weights: Tensor | None = None, with_scale: bool = False,
                   allow_reflection: bool = False) -> Alignment:
    """The rigid (Kabsch 1976) or similarity (Umeyama 1991) transform of ``src`` onto ``dst``.

    Minimises ``sum_i w_i |s src_i @ R.T + t - dst_i|^2`` over the rotation ``R`` (orthogonal with
    ``allow_reflection``), the translation ``t`` and, with ``with_scale``, the scale ``s``: both
    sets are centred on their weighted means, ``R`` solves :func:`orthogonal_procrustes` on the
    centred sets, ``s = trace / sum_i w_i |src_i - mean|^2`` (Umeyama's Eq. 42; 1 for a degenerate
    ``src``) and ``t = mean_dst - s mean_src @ R.T``.

    Args:
        src: (B, N, D) points to align.
        dst: (B, N, D) corresponding target points.
        weights: optional (B, N) or (N,) non-negative weights (0/1 selects correspondences).
        with_scale: fit a scale (similarity) rather than 1 (rigid).
        allow_reflection: allow ``det R = -1``.

    Returns:
        :class:`Alignment`; ``.apply(src)`` is the aligned ``src``.
    """
    w = _check(src, dst, weights)
    if w is None:
        mu_s, mu_d = src.mean(1, keepdim=True), dst.mean(1, keepdim=True)
    else:
        n = w.sum(1)[:, None, None].clamp_min(torch.finfo(src.dtype).tiny)
        mu_s, mu_d = (src * w[..., None]).sum(1, keepdim=True) / n, (dst * w[..., None]).sum(1, keepdim=True) / n
    xs, xd = src - mu_s, dst - mu_d
    R, trace = orthogonal_procrustes(xs, xd, w, allow_reflection)
    if with_scale:
        var = (xs.pow(2).sum(-1) if w is None else w * xs.pow(2).sum(-1)).sum(-1)
        scale = torch.where(var > 0, trace / torch.where(var > 0, var, torch.ones_like(var)), torch.ones_like(var))
    else:
        scale = torch.ones(src.shape[0], dtype=src.dtype, device=src.device)
    t = mu_d[:, 0] - scale[:, None] * (mu_s @ R.transpose(-1, -2))[:, 0]
    return Alignment(rotation=R, scale=scale, translation=t)
