"""Feature extraction and adaptive RGB-D fusion (Sensors 2026 RGB-D paper, Sec. 3.1.1, Fig. 2, Eq. 1-3).

Two stacked hourglasses of the same structure turn the RGB crop into texture features ``F_t`` and
the depth crop into geometric features ``F_g``. With the adaptive fusion (``input_mode =
"rgbd_aff"``): spatial attention on each (Eq. 1-2, :class:`hoikit.nn.attention.SpatialAttention`);
a per-joint occlusion predictor on the geometric features (supervised by visibility labels: a
joint is occluded when the rendered depth at its pixel is closer than the joint by more than
30 mm; by default only joints the object hides count, see ``RGBDReconConfig.occlusion_label``)
whose expected number of occluded joints drives a soft mask on the texture features
(Eq. 3: towards 0 with more than five occluded joints, towards 1 otherwise) or, with
``occlusion_mask = "pixel"`` (hoikit's variant), an occlusion logit per feature pixel that weights
the texture features pixel by pixel (:func:`pixel_occlusion_weight`); then a pixel-level
dense fusion, a 1x1 convolution over the concatenated maps (DenseFusion, Wang et al. 2019).
``"rgbd"`` is the plain fusion of Table 6 (concatenation and 1x1 convolution, no attention and no
mask), ``"rgb"`` / ``"depth"`` one stream only (with its spatial attention, no mask).

Also here: the depth normalisation of the network input and bilinear sampling of feature maps at
image points (used by every later module).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from ...nn.attention import SpatialAttention
from ...nn.conv import ConvBlock
from ...nn.heatmaps import image_to_heatmap
from ...nn.hourglass import StackedHourglass
from .config import RGBDReconConfig

__all__ = ["FusionOutput", "AdaptiveFusion", "occlusion_weight", "pixel_occlusion_weight", "reference_depth", "normalize_depth", "sample_at"]


def occlusion_weight(occluded_prob: Tensor, threshold: float = 5.5, sharpness: float = 3.0) -> Tensor:
    """Soft RGB mask of the RGB-D paper's Eq. 3: ``1 - sigmoid(sharpness * (sum_j p_j - threshold))``.

    ``sum_j p_j`` is the expected number of occluded joints; the weight tends to 0 when more than
    five joints are occluded (threshold 5.5) and to 1 otherwise, smoothly so it trains.

    Args:
        occluded_prob: (B, 21) probability that each joint is occluded.

    Returns:
        (B,) weights in (0, 1).
    """
    if occluded_prob.dim() != 2:
        raise ValueError(f"occluded_prob must be (B, J), got {tuple(occluded_prob.shape)}")
    return 1.0 - torch.sigmoid(sharpness * (occluded_prob.sum(-1) - threshold))


def pixel_occlusion_weight(occlusion_map: Tensor) -> Tensor:
    """Per-pixel soft RGB mask ``1 - sigmoid(logit)`` (hoikit's per-pixel form of the RGB-D paper's Eq. 3).

    Where the predictor says a hand point is hidden (logit > 0) the texture features are damped,
    elsewhere they pass; one weight per feature pixel instead of Eq. 3's one per image.

    Args:
        occlusion_map: (B, 1, h, w) logits of "the hand point at this pixel is occluded".

    Returns:
        (B, 1, h, w) weights in (0, 1).
    """
    if occlusion_map.dim() != 4 or occlusion_map.shape[1] != 1:
        raise ValueError(f"occlusion_map must be (B, 1, h, w), got {tuple(occlusion_map.shape)}")
    return 1.0 - torch.sigmoid(occlusion_map)


def reference_depth(depth: Tensor) -> Tensor:
    """Per image, the median of the valid (positive) depths of the central half of the crop (the
    hand is centred in it), or of the whole crop if the centre has none.

    Args:
        depth: (B, 1, H, W) metres, 0 = no measurement.

    Returns:
        (B,) metres.

    Raises:
        ValueError: an image without any valid depth.
    """
    B, _, H, W = depth.shape
    out = []
    for b in range(B):
        d = depth[b, 0]
        c = d[H // 4: H - H // 4, W // 4: W - W // 4]
        v = c[c > 0]
        if v.numel() == 0:
            v = d[d > 0]
        if v.numel() == 0:
            raise ValueError(f"depth image {b} has no valid (positive) pixel; check the depth units and file")
        out.append(v.median())
    return torch.stack(out)


def normalize_depth(depth: Tensor, ref: Tensor, scale: float) -> Tensor:
    """Network input ``clamp((d - ref) / scale, -3, 3)``, invalid pixels (d <= 0) set to +3 (far).

    Args:
        depth: (B, 1, H, W) metres; ref: (B,) metres.
    """
    n = ((depth - ref[:, None, None, None]) / scale).clamp(-3.0, 3.0)
    return torch.where(depth > 0, n, torch.full_like(n, 3.0))


def sample_at(maps: Tensor, uv: Tensor, stride: int) -> Tensor:
    """Bilinear samples of feature maps at image points (the ``B(.)`` of the RGB-D paper's Eq. 4).

    Args:
        maps: (B, C, h, w) features at ``stride`` image pixels per cell (cell k centred at image
            coordinate ``k stride + (stride - 1) / 2``, see :mod:`hoikit.nn.heatmaps`).
        uv: (B, N, 2) image pixels.

    Returns:
        (B, N, C); points outside the map take the border values.
    """
    if maps.dim() != 4 or uv.dim() != 3 or uv.shape[-1] != 2 or uv.shape[0] != maps.shape[0]:
        raise ValueError(f"expected maps (B, C, h, w) and uv (B, N, 2), got {tuple(maps.shape)} and {tuple(uv.shape)}")
    h, w = maps.shape[-2:]
    c = image_to_heatmap(uv, stride)
    grid = torch.stack([(c[..., 0] + 0.5) / w * 2 - 1, (c[..., 1] + 0.5) / h * 2 - 1], -1)
    return F.grid_sample(maps, grid[:, None].to(maps.dtype), mode="bilinear", padding_mode="border",
                         align_corners=False)[:, :, 0].transpose(1, 2)


@dataclass
class FusionOutput:
    """Result of :class:`AdaptiveFusion`.

    Attributes:
        fused: (B, C, h, w) the fused features F (h = H / 4).
        texture: (B, C, h, w) the (attended) RGB features before the soft mask, or None (depth only).
        geometry: (B, C, h, w) the (attended) depth features, or None (RGB only).
        occlusion_logits: (B, 21) logits of "joint occluded" (``occlusion_mask="image"``), or None
            (without the adaptive fusion, or with the per-pixel mask, whose ``occlusion_map`` the
            network reads at its predicted 2D joints).
        rgb_weight: (B,) the soft mask of Eq. 3 (per-pixel mask: its mean over the image), or None.
        depth_ref: (B,) the reference depth, metres (median depth, or the RGB-only prior).
        depth_input: (B, 1, H, W) the normalised depth given to the depth stream, or None.
        occlusion_map: (B, 1, h, w) per-pixel occlusion logits (``occlusion_mask="pixel"``), or None.
        rgb_weight_map: (B, 1, h, w) the per-pixel RGB weights applied to the texture features, or None.
    """

    fused: Tensor
    texture: Tensor | None
    geometry: Tensor | None
    occlusion_logits: Tensor | None
    rgb_weight: Tensor | None
    depth_ref: Tensor
    depth_input: Tensor | None
    occlusion_map: Tensor | None = None
    rgb_weight_map: Tensor | None = None


class AdaptiveFusion(nn.Module):
    """The two hourglass streams and their fusion for ``cfg.input_mode`` (see the module docstring).

    Shapes: ``rgb (B, 3, S, S), depth (B, 1, S, S) metres, K (B, 3, 3) -> FusionOutput`` at S / 4.
    """

    def __init__(self, cfg: RGBDReconConfig):
        super().__init__()
        self.cfg = cfg
        C = cfg.hg_channels
        hg = dict(channels=C, stacks=cfg.hg_stacks, depth=cfg.hg_depth, norm=cfg.norm)
        self.rgb_net = StackedHourglass(3, **hg) if cfg.uses_rgb else None
        self.depth_net = StackedHourglass(1, **hg) if cfg.uses_depth else None
        aff = cfg.input_mode in ("rgbd_aff", "depth", "rgb")
        self.rgb_attention = SpatialAttention(cfg.attention_kernel) if cfg.uses_rgb and aff else None
        self.depth_attention = SpatialAttention(cfg.attention_kernel) if cfg.uses_depth and aff else None
        if cfg.input_mode == "rgbd_aff" and cfg.occlusion_mask == "pixel":
            self.occlusion = nn.Sequential(ConvBlock(C, C, 3, 1, cfg.norm), nn.Conv2d(C, 1, 1))
            with torch.no_grad():  # start at p = 0.12 per pixel (RGB weight 0.88 everywhere), as the per-image head
                self.occlusion[-1].weight.mul_(0.1)
                self.occlusion[-1].bias.fill_(-2.0)
        elif cfg.input_mode == "rgbd_aff":
            self.occlusion = nn.Sequential(ConvBlock(C, C, 3, 2, cfg.norm), nn.AdaptiveAvgPool2d(4), nn.Flatten(),
                                           nn.Linear(16 * C, 21))
            with torch.no_grad():  # start at p = 0.12 per joint (2.5 expected occluded: RGB weight ~1), not 0.5 (10.5: ~0)
                self.occlusion[-1].weight.mul_(0.1)
                self.occlusion[-1].bias.fill_(-2.0)
        else:
            self.occlusion = None
        n_streams = int(cfg.uses_rgb) + int(cfg.uses_depth)
        self.fuse = ConvBlock(n_streams * C, C, 1, 1, cfg.norm)
        self.downsample = 4

    def forward(self, rgb: Tensor | None, depth: Tensor | None, K: Tensor) -> FusionOutput:
        cfg = self.cfg
        S = cfg.image_size
        if cfg.uses_depth:
            ref = reference_depth(depth)
            d_in = normalize_depth(depth, ref, cfg.depth_scale_m)
        else:  # the hand spans crop_fill of the crop at this depth (pinhole: size_px = f size / z)
            ref = K[:, 0, 0] * cfg.hand_extent_m / (cfg.crop_fill * S)
            d_in = None
        tex = geo = occ = w = occ_map = w_map = None
        parts = []
        if self.rgb_net is not None:
            tex = self.rgb_net(rgb).features
            if self.rgb_attention is not None:
                tex = self.rgb_attention(tex)  # Eq. 1-2
        if self.depth_net is not None:
            geo = self.depth_net(d_in).features
            if self.depth_attention is not None:
                geo = self.depth_attention(geo)
        if self.occlusion is not None and cfg.occlusion_mask == "pixel":
            occ_map = self.occlusion(geo)
            w_map = pixel_occlusion_weight(occ_map if cfg.occlusion_mask_grad else occ_map.detach())
            w = w_map.mean((1, 2, 3))
        elif self.occlusion is not None:
            occ = self.occlusion(geo)
            p = torch.sigmoid(occ)
            w = occlusion_weight(p if cfg.occlusion_mask_grad else p.detach(), cfg.occlusion_threshold,
                                 cfg.occlusion_sharpness)  # Eq. 3
        if tex is not None:
            if w_map is not None:
                tex_in = tex * w_map
            else:
                tex_in = tex * w[:, None, None, None] if w is not None else tex
            parts.append(tex_in)
        if geo is not None:
            parts.append(geo)
        fused = self.fuse(torch.cat(parts, 1))  # pixel-level dense fusion
        return FusionOutput(fused, tex, geo, occ, w, ref, d_in, occ_map, w_map)
