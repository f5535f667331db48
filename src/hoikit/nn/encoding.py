"""Positional (Fourier feature) encodings of coordinates.

NeRF (Mildenhall et al., ECCV 2020, Eq. 4): ``gamma(p) = (p, sin(2^0 pi p), cos(2^0 pi p), ...,
sin(2^(L-1) pi p), cos(2^(L-1) pi p))`` applied to every coordinate of ``p``; A-NeRF (Su et al.,
NeurIPS 2021) and Qu et al. (ICCV 2023, A.2) encode the bone-relative distance and direction the
same way.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

__all__ = ["positional_encoding", "encoding_dim", "PositionalEncoding"]


def encoding_dim(in_dim: int, n_freqs: int, include_input: bool = True) -> int:
    """Width of :func:`positional_encoding` of ``in_dim`` coordinates: ``in_dim (include_input + 2 n_freqs)``."""
    return in_dim * (int(include_input) + 2 * n_freqs)


def positional_encoding(x: Tensor, n_freqs: int, include_input: bool = True, base: float = math.pi) -> Tensor:
    """NeRF's ``gamma`` of each coordinate (module docstring), frequencies ``base * 2^k``, k < n_freqs.

    Args:
        x: (..., D) coordinates.
        n_freqs: number of octaves L (0: the identity when ``include_input``).
        include_input: keep ``x`` itself as the first ``D`` features.
        base: lowest angular frequency (NeRF: pi; NeuS uses 1).

    Returns:
        (..., D (include_input + 2 n_freqs)): ``[x, sin(f_0 x), cos(f_0 x), sin(f_1 x), ...]``
        where each ``sin``/``cos`` block holds all D coordinates.
    """
    if n_freqs < 0:
        raise ValueError(f"n_freqs must be >= 0, got {n_freqs}")
    if not include_input and n_freqs == 0:
        raise ValueError("an encoding with no input and no frequencies is empty")
    if n_freqs == 0:
        return x
    # one sin over (..., 2L, D): rows 2k and 2k+1 are sin(f_k x) and cos(f_k x) = sin(f_k x + pi/2)
    k = torch.arange(2 * n_freqs, device=x.device)
    scale = (base * 2.0 ** (k // 2).to(x.dtype))[:, None]
    phase = ((k % 2).to(x.dtype) * (math.pi / 2))[:, None]
    enc = torch.sin(torch.addcmul(phase, x[..., None, :], scale)).flatten(-2)
    return torch.cat([x, enc], -1) if include_input else enc


class PositionalEncoding(nn.Module):
    """Module form of :func:`positional_encoding` with a fixed input width.

    Args:
        in_dim: coordinates per input D.
        n_freqs: octaves L.
        include_input: keep the raw coordinates.
        base: lowest angular frequency.

    Attributes:
        out_dim: output width.
    """

    def __init__(self, in_dim: int, n_freqs: int, include_input: bool = True, base: float = math.pi):
        super().__init__()
        self.in_dim, self.n_freqs, self.include_input, self.base = in_dim, n_freqs, include_input, base
        self.out_dim = encoding_dim(in_dim, n_freqs, include_input)
        if self.out_dim == 0:
            raise ValueError("an encoding with no input and no frequencies is empty")

    def forward(self, x: Tensor) -> Tensor:
        """(..., in_dim) -> (..., out_dim)."""
        if x.shape[-1] != self.in_dim:
            raise ValueError(f"expected (..., {self.in_dim}) inputs, got {tuple(x.shape)}")
        return positional_encoding(x, self.n_freqs, self.include_input, self.base)

    def extra_repr(self) -> str:
        return f"in_dim={self.in_dim}, n_freqs={self.n_freqs}, include_input={self.include_input}"
