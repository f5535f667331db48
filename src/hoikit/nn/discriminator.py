"""PatchGAN discriminator (Isola et al., "Image-to-Image Translation with Conditional Adversarial
Networks", CVPR 2017): a fully convolutional net (DCGAN-style strided 4x4 convolutions, leaky
ReLU, Radford et al. 2016) whose output is one real/fake logit per overlapping image patch."""

from __future__ import annotations

from torch import Tensor, nn

from .conv import norm_layer

__all__ = ["PatchDiscriminator"]


class PatchDiscriminator(nn.Module):
    """``(B, C, H, W) -> (B, 1, H', W')`` logits, one per receptive-field patch.

    Args:
        in_channels: image channels.
        base: channels of the first layer (doubled per layer, capped at ``8 * base``).
        layers: stride-2 layers (3 in pix2pix's 70x70 PatchGAN).
        norm: normalisation after every layer but the first (see :func:`hoikit.nn.norm_layer`).

    :meth:`score` averages the patch logits into one logit per image ``(B,)`` (the ``X -> R``
    map of Table 1 of Baek et al., CVPR 2020).
    """

    def __init__(self, in_channels: int = 3, base: int = 64, layers: int = 3, norm: str = "group"):
        super().__init__()
        if layers < 1:
            raise ValueError(f"layers must be >= 1, got {layers}")
        seq = [nn.Conv2d(in_channels, base, 4, 2, 1), nn.LeakyReLU(0.2, inplace=True)]
        c = base
        for _ in range(layers - 1):
            n = min(2 * c, 8 * base)
            seq += [nn.Conv2d(c, n, 4, 2, 1, bias=norm == "none"), norm_layer(norm, n), nn.LeakyReLU(0.2, inplace=True)]
            c = n
        n = min(2 * c, 8 * base)
        seq += [nn.Conv2d(c, n, 3, 1, 1, bias=norm == "none"), norm_layer(norm, n), nn.LeakyReLU(0.2, inplace=True),
                nn.Conv2d(n, 1, 3, 1, 1)]
        self.net = nn.Sequential(*seq)

    def forward(self, x: Tensor) -> Tensor:
        if x.dim() != 4:
            raise ValueError(f"PatchDiscriminator expects (B, C, H, W), got {tuple(x.shape)}")
        return self.net(x)

    def score(self, x: Tensor) -> Tensor:
        """(B,) mean patch logit of each image."""
        return self(x).mean((1, 2, 3))
