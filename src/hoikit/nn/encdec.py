"""Encoder-decoder image generator (the CycleGAN / Johnson et al. 2016 layout: strided encoder,
residual blocks, up-sampling decoder), here decoding low-resolution feature maps to an image."""

from __future__ import annotations

from torch import Tensor, nn

from .conv import ConvBlock, ResidualBlock

__all__ = ["EncoderDecoder"]


class EncoderDecoder(nn.Module):
    """``(B, C_in, h, w) -> (B, C_out, h * 2**upsample, w * 2**upsample)`` in [0, 1].

    Encoder: a 3x3 block to ``base`` channels, then ``down`` stride-2 blocks doubling the channels
    (capped at ``8 * base``). Bottleneck: ``residual`` residual blocks. Decoder: ``down + upsample``
    stages of nearest-neighbour 2x up-sampling and a 3x3 block halving the channels (no transposed
    convolutions, which leave checkerboard artefacts — Odena et al. 2016), then a 3x3 convolution
    and a sigmoid.

    Args:
        in_channels, out_channels: channels of the input maps and the image.
        base: channels after the first block.
        down: stride-2 encoder blocks.
        residual: residual blocks at the bottleneck.
        upsample: net 2x up-samplings from input to output (3 for the 1/8 maps of Baek et al., CVPR
            2020 -> image).
        norm: see :func:`hoikit.nn.norm_layer`.
    """

    def __init__(self, in_channels: int, out_channels: int = 3, base: int = 64, down: int = 1, residual: int = 3,
                 upsample: int = 3, norm: str = "group"):
        super().__init__()
        if down < 0 or residual < 0 or upsample < 0:
            raise ValueError(f"down, residual and upsample must be >= 0, got {down}, {residual}, {upsample}")
        enc, c = [ConvBlock(in_channels, base, 3, 1, norm)], base
        for _ in range(down):
            n = min(2 * c, 8 * base)
            enc.append(ConvBlock(c, n, 3, 2, norm))
            c = n
        self.encoder = nn.Sequential(*enc)
        self.bottleneck = nn.Sequential(*[ResidualBlock(c, norm) for _ in range(residual)])
        dec = []
        for _ in range(down + upsample):
            n = max(c // 2, 16)
            dec += [nn.Upsample(scale_factor=2, mode="nearest"), ConvBlock(c, n, 3, 1, norm)]
            c = n
        dec += [nn.Conv2d(c, out_channels, 3, padding=1), nn.Sigmoid()]
        self.decoder = nn.Sequential(*dec)
        self.scale = 2 ** upsample

    def forward(self, x: Tensor) -> Tensor:
        if x.dim() != 4:
            raise ValueError(f"EncoderDecoder expects (B, C, h, w), got {tuple(x.shape)}")
        return self.decoder(self.bottleneck(self.encoder(x)))
