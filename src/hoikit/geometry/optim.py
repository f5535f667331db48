"""Batched Levenberg-Marquardt with a forward-difference Jacobian (small problems, many at once)."""

from __future__ import annotations

from typing import Callable

import torch
from torch import Tensor

__all__ = ["levenberg_marquardt"]


@torch.no_grad()
def levenberg_marquardt(
    residual: Callable[[Tensor], Tensor],
    x: Tensor,
    steps: int,
    free: Tensor | None = None,
    h: float = 1e-6,
    lam0: float = 1e-3,
    down: float = 0.3,
    up: float = 10.0,
    ridge: float = 1e-9,
    history: list | None = None,
) -> Tensor:
    """Minimise ``sum(residual(x)^2)`` independently for every row of ``x``.

    Marquardt's damping ``(J^T J + lam (diag(J^T J) + ridge I)) dx = -J^T r`` (Marquardt 1963);
    a step is kept only where it lowers that row's cost (then ``lam *= down``, else ``lam *= up``).
    The Jacobian comes from forward differences: ``residual`` is called once on all B * P perturbed
    rows, so it must map ``(N, P)`` to ``(N, R)`` for any N that is a multiple of B, row
    ``i`` belonging to problem ``i // (N // B)``.

    Args:
        residual: (N, P) -> (N, R).
        x: (B, P) starting points (float64 recommended).
        steps: iterations.
        free: (P,) 0/1 mask of the parameters that may move (default all).
        h: finite-difference step.
        lam0, down, up, ridge: damping schedule.
        history: if given, the mean cost after each iteration is appended.

    Returns:
        (B, P) the refined points.
    """
    B, P = x.shape
    eye = torch.eye(P, dtype=x.dtype, device=x.device)
    free = torch.ones(P, dtype=x.dtype, device=x.device) if free is None else free.to(x)
    r = residual(x)
    cost = (r * r).sum(-1)
    lam = torch.full((B, 1, 1), lam0, dtype=x.dtype, device=x.device)
    for _ in range(steps):
        xp = (x[:, None, :] + h * (eye * free)[None]).reshape(B * P, P)
        Jt = (residual(xp).view(B, P, -1) - r[:, None]) / h * free[None, :, None]  # (B, P, R) = J^T
        JtJ = Jt @ Jt.transpose(1, 2)
        g = (Jt @ r[..., None])[..., 0]
        A = JtJ + lam * (torch.diag_embed(torch.diagonal(JtJ, dim1=1, dim2=2)) + ridge * eye)
        cand = x + torch.linalg.solve(A, -g) * free
        rc = residual(cand)
        cc = (rc * rc).sum(-1)
        better = cc < cost
        x = torch.where(better[:, None], cand, x)
        r = torch.where(better[:, None], rc, r)
        cost = torch.where(better, cc, cost)
        lam = torch.where(better[:, None, None], lam * down, lam * up).clamp(1e-9, 1e9)
        if history is not None:
            history.append(float(cost.mean()))
    return x
