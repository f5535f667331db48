"""Attention blocks: CBAM spatial attention over feature maps and dense mutual attention between
two graphs.

* :class:`SpatialAttention` — the spatial branch of CBAM (Woo, Park, Lee and Kweon, "CBAM:
  Convolutional Block Attention Module", ECCV 2018, Eq. 3), Eq. 1-2 of the Sensors 2026 RGB-D paper:
  ``M = sigmoid(conv7x7([AvgPool_c(F); MaxPool_c(F)]))`` with the poolings over channels, and the
  refined features ``F' = M * F`` (broadcast over channels).
* :class:`MutualAttention` — dense mutual attention between every hand and every object node
  (Wang, Mao and Li, "Interacting Hand-Object Pose Estimation via Dense Mutual Attention", WACV
  2023), the RGB-D paper's Eq. 6-8: per-node queries, keys and values from 1D (kernel 1)
  convolutions, object-to-hand attention ``softmax(Q_h K_o^T / sqrt(d)) V_o`` (Vaswani et al. 2017's
  scaled dot product), hand-to-object ``softmax(Q_o K_h^T / sqrt(d)) V_h``, and a fusion of the
  aggregated feature into each node ``F_h + f_h([F_h; F_{o->h}])`` (``f_h``, ``f_o`` separate
  two-layer 1D convolution networks, added residually).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor, nn

__all__ = ["SpatialAttention", "MutualAttention", "MutualAttentionOutput", "scaled_dot_attention"]


class SpatialAttention(nn.Module):
    """CBAM spatial attention (Woo et al. 2018 Eq. 3; the RGB-D paper's Eq. 1-2).

    Args:
        kernel: the convolution's kernel size (the paper: 7).

    Shapes: ``(B, C, H, W) -> (B, C, H, W)``; :meth:`weights` gives the ``(B, 1, H, W)`` map ``M``.
    """

    def __init__(self, kernel: int = 7):
        super().__init__()
        if kernel < 1 or kernel % 2 == 0:
            raise ValueError(f"the attention kernel must be odd and positive, got {kernel}")
        self.conv = nn.Conv2d(2, 1, kernel, padding=kernel // 2, bias=False)

    def weights(self, x: Tensor) -> Tensor:
        """``M = sigmoid(conv([mean_c x; max_c x]))``, (B, 1, H, W) in (0, 1)."""
        if x.dim() != 4:
            raise ValueError(f"SpatialAttention expects (B, C, H, W), got {tuple(x.shape)}")
        pooled = torch.cat([x.mean(1, keepdim=True), x.amax(1, keepdim=True)], 1)
        return torch.sigmoid(self.conv(pooled))

    def forward(self, x: Tensor) -> Tensor:
        return self.weights(x) * x


def scaled_dot_attention(q: Tensor, k: Tensor, v: Tensor) -> tuple[Tensor, Tensor]:
    """``softmax(q k^T / sqrt(d)) v`` (Vaswani et al. 2017 Eq. 1).

    Args:
        q: (B, Nq, d) queries; k: (B, Nk, d) keys; v: (B, Nk, dv) values.

    Returns:
        ``(out (B, Nq, dv), weights (B, Nq, Nk))``, the weights' rows summing to 1.
    """
    if q.dim() != 3 or k.dim() != 3 or v.dim() != 3 or q.shape[-1] != k.shape[-1] or k.shape[1] != v.shape[1]:
        raise ValueError(f"expected q (B, Nq, d), k (B, Nk, d), v (B, Nk, dv), got {tuple(q.shape)}, "
                         f"{tuple(k.shape)}, {tuple(v.shape)}")
    w = torch.softmax(q @ k.transpose(1, 2) / math.sqrt(q.shape[-1]), dim=-1)
    return w @ v, w


@dataclass
class MutualAttentionOutput:
    """Result of :class:`MutualAttention`.

    Attributes:
        hand: (B, Nh, C) hand node features after fusion (Eq. 8).
        object: (B, No, C) object node features after fusion.
        object_to_hand: (B, Nh, No) attention of each hand node over the object nodes (Eq. 6), or
            None unless asked for.
        hand_to_object: (B, No, Nh) attention of each object node over the hand nodes (Eq. 7).
    """

    hand: Tensor
    object: Tensor
    object_to_hand: Tensor | None = None
    hand_to_object: Tensor | None = None


def _conv1d(cin: int, cout: int) -> nn.Conv1d:
    return nn.Conv1d(cin, cout, 1)


class MutualAttention(nn.Module):
    """Dense mutual attention between a hand graph and an object graph (the RGB-D paper's Eq. 6-8).

    Args:
        channels: node feature channels C of both graphs.
        attn_channels: width d of queries and keys (default: C).
        fusion_hidden: hidden width of the fusion networks ``f_h``, ``f_o`` (default: C).

    Shapes: ``hand (B, Nh, C), object (B, No, C) -> MutualAttentionOutput``.
    """

    def __init__(self, channels: int, attn_channels: int | None = None, fusion_hidden: int | None = None):
        super().__init__()
        d = attn_channels or channels
        hid = fusion_hidden or channels
        self.channels = channels
        self.q_h, self.k_h, self.v_h = _conv1d(channels, d), _conv1d(channels, d), _conv1d(channels, channels)
        self.q_o, self.k_o, self.v_o = _conv1d(channels, d), _conv1d(channels, d), _conv1d(channels, channels)
        self.f_h = nn.Sequential(_conv1d(2 * channels, hid), nn.ReLU(inplace=True), _conv1d(hid, channels))
        self.f_o = nn.Sequential(_conv1d(2 * channels, hid), nn.ReLU(inplace=True), _conv1d(hid, channels))

    def forward(self, hand: Tensor, obj: Tensor, return_weights: bool = False) -> MutualAttentionOutput:
        C = self.channels
        if hand.dim() != 3 or obj.dim() != 3 or hand.shape[-1] != C or obj.shape[-1] != C or hand.shape[0] != obj.shape[0]:
            raise ValueError(f"MutualAttention expects hand (B, Nh, {C}) and object (B, No, {C}), got "
                             f"{tuple(hand.shape)} and {tuple(obj.shape)}")
        h, o = hand.transpose(1, 2), obj.transpose(1, 2)  # (B, C, N): Conv1d layout

        def t(conv: nn.Module, x: Tensor) -> Tensor:
            return conv(x).transpose(1, 2)

        o2h, w_oh = scaled_dot_attention(t(self.q_h, h), t(self.k_o, o), t(self.v_o, o))  # Eq. 6
        h2o, w_ho = scaled_dot_attention(t(self.q_o, o), t(self.k_h, h), t(self.v_h, h))  # Eq. 7
        hand_out = hand + self.f_h(torch.cat([h, o2h.transpose(1, 2)], 1)).transpose(1, 2)  # Eq. 8
        obj_out = obj + self.f_o(torch.cat([o, h2o.transpose(1, 2)], 1)).transpose(1, 2)
        if return_weights:
            return MutualAttentionOutput(hand_out, obj_out, w_oh, w_ho)
        return MutualAttentionOutput(hand_out, obj_out)
