"""Stacked hourglass networks (Newell, Yang and Deng, "Stacked Hourglass Networks for Human Pose
Estimation", ECCV 2016).

An hourglass is a symmetric encoder-decoder: at each of ``depth`` levels the input is kept on a
skip branch (one residual module) and max-pooled into the lower branch; the lowest level is a
residual module; on the way up the lower branch is upsampled (nearest neighbour) and added to the
skip branch (Sec. 3.1, Fig. 3). A stacked hourglass is a stem that brings the image to a quarter of
its resolution (7x7 stride-2 convolution, residual, max pool, residuals; Sec. 3.1), then ``stacks``
hourglasses in sequence; between stacks the features (and, with heads, the intermediate
predictions mapped back by a 1x1 convolution) are added to the stack's input (Sec. 3.2, Fig. 4).

The Sensors 2026 RGB-D paper (Sec. 3.1.1) uses two of these, identical in structure, on the RGB and
the depth image.
"""

from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor, nn
from torch.nn import functional as F

from .conv import norm_layer as _norm_layer

__all__ = ["BottleneckResidual", "Hourglass", "StackedHourglass", "HourglassOutput"]


def _hourglass_norm(kind: str, channels: int) -> nn.Module:
    """:func:`hoikit.nn.norm_layer` with at least 4 channels per group for GroupNorm (at most 32
    groups), so the 1x1 maps at the bottom of an hourglass still have statistics to normalise."""
    return _norm_layer(kind, channels, groups=min(32, max(1, channels // 4)))


class BottleneckResidual(nn.Module):
    """The hourglass residual module (Newell et al. 2016 Fig. 4 left; He et al. 2016's bottleneck):
    ``norm-ReLU-1x1 (cout/2) -> norm-ReLU-3x3 (cout/2) -> norm-ReLU-1x1 (cout)`` plus a shortcut (a
    1x1 convolution when ``cin != cout``). Pre-activation order, as in the paper's code.

    Shapes: ``(B, cin, H, W) -> (B, cout, H, W)``.
    """

    def __init__(self, cin: int, cout: int, norm: str = "group"):
        super().__init__()
        mid = max(cout // 2, 1)
        self.body = nn.Sequential(
            _hourglass_norm(norm, cin), nn.ReLU(inplace=False), nn.Conv2d(cin, mid, 1),
            _hourglass_norm(norm, mid), nn.ReLU(inplace=True), nn.Conv2d(mid, mid, 3, padding=1),
            _hourglass_norm(norm, mid), nn.ReLU(inplace=True), nn.Conv2d(mid, cout, 1),
        )
        self.skip = nn.Identity() if cin == cout else nn.Conv2d(cin, cout, 1)

    def forward(self, x: Tensor) -> Tensor:
        return self.skip(x) + self.body(x)


class Hourglass(nn.Module):
    """One hourglass of ``depth`` levels (Newell et al. 2016 Sec. 3.1), built recursively.

    Args:
        channels: feature channels at every level.
        depth: number of poolings (the paper: 4, from 64x64 down to 4x4).
        norm: normalisation of the residual modules (see :func:`hoikit.nn.norm_layer`).

    Shapes: ``(B, C, H, W) -> (B, C, H, W)``; H and W must be divisible by ``2 ** depth``.
    """

    def __init__(self, channels: int, depth: int = 4, norm: str = "group"):
        super().__init__()
        if depth < 1:
            raise ValueError(f"hourglass depth must be >= 1, got {depth}")
        self.depth = depth
        self.up = BottleneckResidual(channels, channels, norm)
        self.low1 = BottleneckResidual(channels, channels, norm)
        self.low2 = Hourglass(channels, depth - 1, norm) if depth > 1 else BottleneckResidual(channels, channels, norm)
        self.low3 = BottleneckResidual(channels, channels, norm)

    def forward(self, x: Tensor) -> Tensor:
        m = 2 ** self.depth
        if x.shape[-1] % m or x.shape[-2] % m:
            raise ValueError(f"an hourglass of depth {self.depth} needs H and W divisible by {m}, got {tuple(x.shape[-2:])}")
        low = self.low3(self.low2(self.low1(F.max_pool2d(x, 2))))
        return self.up(x) + F.interpolate(low, scale_factor=2, mode="nearest")


@dataclass
class HourglassOutput:
    """Result of :class:`StackedHourglass`.

    Attributes:
        features: (B, C, H / 4, W / 4) features of the last stack.
        stacks: the per-stack features, each (B, C, H / 4, W / 4) (``stacks[-1] is features``).
        heads: the per-stack intermediate predictions (B, head_channels, H / 4, W / 4), or empty
            when the network has no heads.
    """

    features: Tensor
    stacks: list[Tensor]
    heads: list[Tensor]


class StackedHourglass(nn.Module):
    """Stem + ``stacks`` hourglasses with intermediate re-injection (Newell et al. 2016 Sec. 3.2).

    Args:
        in_channels: image channels (3 for RGB, 1 for depth).
        channels: feature channels (the paper: 256).
        stacks: number of hourglasses (the paper: 8; the RGB-D paper does not say).
        depth: poolings per hourglass (the paper: 4).
        head_channels: channels of each stack's intermediate prediction (e.g. 21 heatmaps) fed back
            to the next stack; 0: no heads (features only are re-injected).
        norm: normalisation of every residual module.

    Shapes: ``(B, in_channels, H, W) -> HourglassOutput`` with maps at ``H / 4 x W / 4``; H and W
    must be divisible by ``4 * 2 ** depth``.
    """

    def __init__(self, in_channels: int = 3, channels: int = 256, stacks: int = 2, depth: int = 4,
                 head_channels: int = 0, norm: str = "group"):
        super().__init__()
        if in_channels < 1 or channels < 2 or stacks < 1 or head_channels < 0:
            raise ValueError(f"need in_channels >= 1, channels >= 2, stacks >= 1, head_channels >= 0, got "
                             f"{in_channels}, {channels}, {stacks}, {head_channels}")
        self.in_channels, self.channels, self.depth = in_channels, channels, depth
        half = max(channels // 2, 1)
        self.stem = nn.Sequential(
            nn.Conv2d(in_channels, half, 7, 2, 3), _hourglass_norm(norm, half), nn.ReLU(inplace=True),
            BottleneckResidual(half, half, norm), nn.MaxPool2d(2),
            BottleneckResidual(half, half, norm), BottleneckResidual(half, channels, norm),
        )
        self.hourglasses = nn.ModuleList(Hourglass(channels, depth, norm) for _ in range(stacks))
        self.post = nn.ModuleList(
            nn.Sequential(BottleneckResidual(channels, channels, norm), nn.Conv2d(channels, channels, 1),
                          _hourglass_norm(norm, channels), nn.ReLU(inplace=True))
            for _ in range(stacks))
        self.heads = nn.ModuleList(nn.Conv2d(channels, head_channels, 1) for _ in range(stacks)) if head_channels else None
        self.merge_features = nn.ModuleList(nn.Conv2d(channels, channels, 1) for _ in range(stacks - 1))
        self.merge_heads = (nn.ModuleList(nn.Conv2d(head_channels, channels, 1) for _ in range(stacks - 1))
                            if head_channels else None)

    @property
    def downsample(self) -> int:
        """Stride of the output maps relative to the input (4)."""
        return 4

    def forward(self, x: Tensor) -> HourglassOutput:
        m = 4 * 2 ** self.depth
        if x.dim() != 4 or x.shape[1] != self.in_channels or x.shape[-1] % m or x.shape[-2] % m:
            raise ValueError(f"StackedHourglass expects (B, {self.in_channels}, H, W) with H, W divisible by {m}, "
                             f"got {tuple(x.shape)}")
        x = self.stem(x)
        feats, heads = [], []
        for i, hg in enumerate(self.hourglasses):
            f = self.post[i](hg(x))
            feats.append(f)
            h = self.heads[i](f) if self.heads is not None else None
            if h is not None:
                heads.append(h)
            if i + 1 < len(self.hourglasses):
                x = x + self.merge_features[i](f)
                if h is not None:
                    x = x + self.merge_heads[i](h)
        return HourglassOutput(features=feats[-1], stacks=feats, heads=heads)
