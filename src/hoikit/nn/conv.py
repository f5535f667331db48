"""Convolutional building blocks: normalisation by name, conv-norm-activation, residual blocks, a
strided encoder that pools a feature map into a vector."""

from __future__ import annotations

from typing import Sequence

import torch
from torch import Tensor, nn

__all__ = ["NORMS", "norm_layer", "ConvBlock", "ResidualBlock", "ConvEncoder"]

#: Names accepted by :func:`norm_layer`.
NORMS = ("group", "batch", "instance", "none")


def norm_layer(kind: str, channels: int, groups: int = 8) -> nn.Module:
    """A 2D normalisation layer by name.

    Args:
        kind: ``"group"`` (GroupNorm with ``min(groups, channels)`` groups that divide ``channels``;
            independent of the batch, so mixed-domain batches and train/eval behave alike),
            ``"batch"``, ``"instance"`` (affine) or ``"none"``.
        channels: number of channels.
        groups: the largest number of groups for ``"group"``.

    Raises:
        ValueError: an unknown kind.
    """
    if kind == "group":
        g = min(groups, channels)
        while channels % g:
            g -= 1
        return nn.GroupNorm(g, channels)
    if kind == "batch":
        return nn.BatchNorm2d(channels)
    if kind == "instance":
        return nn.InstanceNorm2d(channels, affine=True)
    if kind == "none":
        return nn.Identity()
    raise ValueError(f"norm must be one of {NORMS}, got {kind!r}")


def _activation(kind: str) -> nn.Module:
    if kind == "relu":
        return nn.ReLU(inplace=True)
    if kind == "leaky":
        return nn.LeakyReLU(0.2, inplace=True)
    if kind == "none":
        return nn.Identity()
    raise ValueError(f"activation must be 'relu', 'leaky' or 'none', got {kind!r}")


class ConvBlock(nn.Sequential):
    """``Conv2d -> norm -> activation`` with "same" padding for odd kernels at stride 1.

    Args:
        cin, cout: input and output channels.
        kernel: kernel size (odd for a shape-preserving block).
        stride: convolution stride.
        norm: see :func:`norm_layer`.
        act: ``"relu"``, ``"leaky"`` (slope 0.2) or ``"none"``.

    Shapes: ``(B, cin, H, W) -> (B, cout, ceil(H / stride), ceil(W / stride))`` for odd kernels.
    """

    def __init__(self, cin: int, cout: int, kernel: int = 3, stride: int = 1, norm: str = "group", act: str = "relu"):
        super().__init__(
            nn.Conv2d(cin, cout, kernel, stride, padding=kernel // 2, bias=norm in ("none", "instance")),
            norm_layer(norm, cout),
            _activation(act),
        )


class ResidualBlock(nn.Module):
    """Two 3x3 convolutions with an identity shortcut (He et al. 2016; the blocks of the CycleGAN /
    Johnson et al. 2016 image-translation generators). ``(B, C, H, W) -> (B, C, H, W)``."""

    def __init__(self, channels: int, norm: str = "group"):
        super().__init__()
        self.body = nn.Sequential(ConvBlock(channels, channels, 3, 1, norm, "relu"), ConvBlock(channels, channels, 3, 1, norm, "none"))
        self.act = nn.ReLU(inplace=True)

    def forward(self, x: Tensor) -> Tensor:
        return self.act(x + self.body(x))


class ConvEncoder(nn.Module):
    """Strided convolutions, then adaptive average pooling to a fixed grid, flattened.

    Args:
        cin: input channels.
        widths: output channels of each stride-2 3x3 block (one halving of the resolution each).
        pool: side of the pooled grid (the output does not depend on the input resolution).
        norm: see :func:`norm_layer`.

    Shapes: ``(B, cin, H, W) -> (B, widths[-1] * pool * pool)``.
    """

    def __init__(self, cin: int, widths: Sequence[int], pool: int = 4, norm: str = "group"):
        super().__init__()
        if not widths:
            raise ValueError("ConvEncoder needs at least one width")
        layers, c = [], cin
        for w in widths:
            layers.append(ConvBlock(c, w, 3, 2, norm))
            c = w
        self.body = nn.Sequential(*layers)
        self.pool = nn.AdaptiveAvgPool2d(pool)
        self.out_features = c * pool * pool

    def forward(self, x: Tensor) -> Tensor:
        return torch.flatten(self.pool(self.body(x)), 1)
