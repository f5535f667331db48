"""Convolutional pose machine (Wei, Ramakrishna, Kanade and Sheikh, "Convolutional Pose Machines",
CVPR 2016).

A shared feature extractor produces image features ``f`` at ``1 / 2**len(widths)`` of the input
resolution; stage 1 predicts keypoint heatmaps from ``f`` alone and every later stage ``t`` refines
them from ``[f, h_{t-1}]`` with large-kernel convolutions (7x7 in the paper), which widen the
receptive field so a stage can use the other joints' beliefs as spatial context. Every stage is
supervised (intermediate supervision against vanishing gradients, Sec. 3.3 of the paper).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import torch
from torch import Tensor, nn

from .conv import ConvBlock

__all__ = ["CPMOutput", "ConvolutionalPoseMachine"]


@dataclass
class CPMOutput:
    """Result of :class:`ConvolutionalPoseMachine`.

    Attributes:
        features: (B, C_f, H / s, W / s) shared image features ``f`` (s: the down-sampling).
        heatmaps: (B, J, H / s, W / s) the last stage's heatmaps ``h``.
        stages: every stage's heatmaps, first to last (``stages[-1] is heatmaps``).
    """

    features: Tensor
    heatmaps: Tensor
    stages: list[Tensor]


class ConvolutionalPoseMachine(nn.Module):
    """A multi-stage CPM: ``(B, 3, H, W) -> CPMOutput``.

    Args:
        in_channels: image channels.
        num_joints: heatmaps per stage (21 hand keypoints).
        widths: channels of the feature extractor's levels; each level is ``convs_per_level`` 3x3
            blocks followed by 2x2 max pooling, so the down-sampling is ``2 ** len(widths)``
            (Baek et al., CVPR 2020, Sec. 3.1: 8x, three levels).
        convs_per_level: 3x3 blocks per level.
        feature_channels: channels of ``f`` (Baek et al., Table 1: 128).
        stages: number of stages (Baek et al.: 3).
        stage_channels: width of the stage networks.
        stage_depth: large-kernel blocks of each refinement stage (stages >= 2).
        stage_kernel: kernel of those blocks (7 in Wei et al.; 3 is much cheaper on a CPU).
        norm: normalisation of every block (see :func:`hoikit.nn.norm_layer`).
    """

    def __init__(
        self,
        in_channels: int = 3,
        num_joints: int = 21,
        widths: Sequence[int] = (64, 128, 256),
        convs_per_level: int = 2,
        feature_channels: int = 128,
        stages: int = 3,
        stage_channels: int = 128,
        stage_depth: int = 5,
        stage_kernel: int = 7,
        norm: str = "group",
    ):
        super().__init__()
        if stages < 1 or not widths or convs_per_level < 1 or stage_kernel % 2 == 0:
            raise ValueError(f"need stages >= 1, >= 1 width, convs_per_level >= 1 and an odd stage_kernel; got "
                             f"stages={stages}, widths={tuple(widths)}, convs_per_level={convs_per_level}, stage_kernel={stage_kernel}")
        self.num_joints, self.downsample = num_joints, 2 ** len(widths)
        layers, c = [], in_channels
        for w in widths:
            for _ in range(convs_per_level):
                layers.append(ConvBlock(c, w, 3, 1, norm))
                c = w
            layers.append(nn.MaxPool2d(2))
        layers.append(ConvBlock(c, feature_channels, 3, 1, norm))
        self.features = nn.Sequential(*layers)
        self.feature_channels = feature_channels

        def head(cin: int, depth: int, k: int) -> nn.Sequential:
            blocks, ch = [], cin
            for _ in range(depth):
                blocks.append(ConvBlock(ch, stage_channels, k, 1, norm))
                ch = stage_channels
            out = nn.Conv2d(stage_channels, num_joints, 1)
            out.weight.data.mul_(0.1)  # start near empty heatmaps: a small first L_Heat, gradients intact
            out.bias.data.zero_()
            blocks += [ConvBlock(ch, stage_channels, 1, 1, norm), out]
            return nn.Sequential(*blocks)

        self.stages = nn.ModuleList([head(feature_channels, 1, 3)] + [
            head(feature_channels + num_joints, stage_depth, stage_kernel) for _ in range(stages - 1)])

    def forward(self, x: Tensor) -> CPMOutput:
        """Args: x: (B, C_in, H, W), H and W divisible by :attr:`downsample`. Returns :class:`CPMOutput`."""
        if x.dim() != 4 or x.shape[-1] % self.downsample or x.shape[-2] % self.downsample:
            raise ValueError(f"CPM input must be (B, C, H, W) with H, W divisible by {self.downsample}, got {tuple(x.shape)}")
        f = self.features(x)
        h = self.stages[0](f)
        outs = [h]
        for stage in self.stages[1:]:
            h = stage(torch.cat([f, h], 1))
            outs.append(h)
        return CPMOutput(features=f, heatmaps=h, stages=outs)
