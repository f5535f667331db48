"""Surface constraint module: hand and object SDF decoders (the Sensors 2026 RGB-D paper, Sec. 3.3,
Fig. 6).

Each decoder maps a 256-dimensional image feature and a 6-dimensional point feature to a signed
distance (metres, negative inside). The point feature is the query point and its canonical twin,
both relative to the predicted wrist in units of ``cfg.unit_m``:

* hand: ``(x - c) / u`` and ``R^T (x - c) / u``, with ``R`` the hand's estimated global rotation and
  ``c`` its rotation centre (the wrist): the point in the "canonical hand pose" of zero global
  rotation (the AlignSDF / gSDF canonicalisation, Chen et al. 2022-2023);
* object: ``(x - c) / u`` and ``(x - t_o) / u``, with ``t_o`` the estimated object translation
  (zero-translation "canonical object pose").

The image feature of a point is a linear map of the global image feature and the feature maps
sampled at the point's projection (pixel-aligned, as PIFu / gSDF do) to 256 dimensions. The
decoders are DeepSDF-style MLPs (Park et al. 2019): the input is concatenated again at the
middle layer. The estimated rotation and centres are not differentiated through here.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn
from torch.func import functional_call

from ...geometry.camera import project
from .config import RGBDReconConfig
from .fusion import sample_at

__all__ = ["SDFDecoder", "SDFContext", "SurfaceConstraintModule", "FoldedSDF", "hand_point_features", "object_point_features"]


class SDFDecoder(nn.Module):
    """``(B, N, cin) -> (B, N)``: MLP with a skip of the input into the middle layer (DeepSDF)."""

    def __init__(self, cin: int, hidden: tuple[int, ...]):
        super().__init__()
        if not hidden:
            raise ValueError("SDFDecoder needs at least one hidden layer")
        self.skip_at = len(hidden) // 2 if len(hidden) > 1 else -1
        layers, c = [], cin
        for i, h in enumerate(hidden):
            layers.append(nn.Linear(c + (cin if i == self.skip_at else 0), h))
            c = h
        self.layers = nn.ModuleList(layers)
        self.out = nn.Linear(c, 1)
        with torch.no_grad():  # start near 0, inside the loss's clamp band: a clamped prediction gets no gradient
            self.out.weight.mul_(0.01)
            self.out.bias.zero_()

    def forward(self, x: Tensor) -> Tensor:
        h = x
        for i, layer in enumerate(self.layers):
            if i == self.skip_at:
                h = torch.cat([h, x], -1)
            h = torch.relu(layer(h))
        return self.out(h)[..., 0]


def hand_point_features(points: Tensor, center: Tensor, rotation: Tensor, unit: float) -> Tensor:
    """``[(x - c) / u, R^T (x - c) / u]``: (B, N, 6) from points (B, N, 3), c (B, 3), R (B, 3, 3)."""
    rel = (points - center[:, None]) / unit
    return torch.cat([rel, rel @ rotation], -1)  # row vectors: (R^T r)^T = r^T R


def object_point_features(points: Tensor, center: Tensor, translation: Tensor, unit: float) -> Tensor:
    """``[(x - c) / u, (x - t_o) / u]``: (B, N, 6)."""
    return torch.cat([(points - center[:, None]) / unit, (points - translation[:, None]) / unit], -1)


@dataclass
class SDFContext:
    """What the decoders need of one forward pass (kept in the model's output).

    Attributes:
        maps: the sampled feature maps, each (B, Cs, h, w).
        global_feat: (B, G).
        K: (B, 3, 3).
        hand_rotation: (B, 3, 3); hand_center: (B, 3); object_center: (B, 3).
    """

    maps: list[Tensor]
    global_feat: Tensor
    K: Tensor
    hand_rotation: Tensor
    hand_center: Tensor
    object_center: Tensor


class SurfaceConstraintModule(nn.Module):
    """The hand and object SDF decoders and the per-point image feature."""

    def __init__(self, cfg: RGBDReconConfig, n_maps: int):
        super().__init__()
        self.cfg = cfg
        cin = cfg.global_channels + n_maps * cfg.sample_channels
        self.feat_hand = nn.Linear(cin, cfg.sdf_feature_dim)
        self.feat_object = nn.Linear(cin, cfg.sdf_feature_dim)
        self.hand = SDFDecoder(cfg.sdf_feature_dim + 6, tuple(cfg.sdf_hidden))
        self.object = SDFDecoder(cfg.sdf_feature_dim + 6, tuple(cfg.sdf_hidden))

    def _image_features(self, points: Tensor, ctx: SDFContext) -> Tensor:
        stride = self.cfg.image_size // ctx.maps[0].shape[-1]
        uv = project(points, ctx.K)
        local = torch.cat([sample_at(m, uv, stride) for m in ctx.maps], -1)
        return torch.cat([ctx.global_feat[:, None].expand(-1, points.shape[1], -1), local], -1)

    def forward(self, points: Tensor, ctx: SDFContext, frozen: bool = False,
                which: str = "both") -> tuple[Tensor | None, Tensor | None]:
        """Signed distances of camera-frame points to the predicted hand and object surfaces.

        Args:
            points: (B, N, 3) camera frame, metres.
            ctx: the forward pass's :class:`SDFContext`.
            frozen: use detached module parameters (gradients reach the points and the feature
                maps only; for losses on predicted vertices that must not move the decoders).
            which: ``"both"``, or ``"hand"`` / ``"object"`` to run that decoder only (the other
                output is None; the one computed is the same, to the bit, as with ``"both"``).

        Returns:
            ``(hand (B, N), object (B, N))`` metres, negative inside.
        """
        if which not in ("both", "hand", "object"):
            raise ValueError(f"which must be 'both', 'hand' or 'object', got {which!r}")
        if points.dim() != 3 or points.shape[-1] != 3 or points.shape[0] != ctx.K.shape[0]:
            raise ValueError(f"points must be (B={ctx.K.shape[0]}, N, 3), got {tuple(points.shape)}")
        if frozen:  # the same computation with every parameter of the module detached
            params = {k: v.detach() for k, v in self.named_parameters()}
            return functional_call(self, params, (points, ctx), {"frozen": False, "which": which})
        u = self.cfg.unit_m
        img = self._image_features(points, ctx)
        rot, ch, co = ctx.hand_rotation.detach(), ctx.hand_center.detach(), ctx.object_center.detach()
        h = o = None
        if which != "object":
            h = u * self.hand(torch.cat([self.feat_hand(img), hand_point_features(points, ch, rot, u)], -1))
        if which != "hand":
            o = u * self.object(torch.cat([self.feat_object(img), object_point_features(points, ch, co, u)], -1))
        return h, o


class FoldedSDF:
    """One image's hand or object SDF with the decoder's linear input stage folded, for meshing.

    The point's image feature ``W_f [g, l] + b_f`` (``g`` the global feature, ``l`` the sampled
    maps) enters the decoder only through linear maps (its first layer and the DeepSDF skip), so
    ``W_0 [W_f [g, l] + b_f, p] + b_0 = (W_0^f W_fg g + W_0^f b_f + b_0) + (W_0^f W_fl) l + W_0^p p``:
    the first bracket is one vector per image and the rest a narrow matrix on ``[l, p]``
    (``n_maps * sample_channels + 6`` wide instead of ``sdf_feature_dim + 6``), the same for the
    skip layer. The values are those of :meth:`SurfaceConstraintModule.forward` up to float
    rounding, at about 60 % of its multiply-adds per point. Parameters are read when the object is
    built: build it again after changing them.

    Args:
        scm: the module.
        ctx: an :class:`SDFContext` of one image (batch 1).
        which: ``"hand"`` or ``"object"``.

    Call: ``(N, 3)`` camera-frame points, metres -> ``(N,)`` signed distances, metres, no gradient.
    """

    def __init__(self, scm: SurfaceConstraintModule, ctx: SDFContext, which: str):
        if which not in ("hand", "object"):
            raise ValueError(f"which must be 'hand' or 'object', got {which!r}")
        if ctx.K.shape[0] != 1:
            raise ValueError(f"FoldedSDF needs the context of one image, got a batch of {ctx.K.shape[0]}")
        self.scm, self.ctx, self.which = scm, ctx, which
        cfg = scm.cfg
        dec = scm.hand if which == "hand" else scm.object
        feat = scm.feat_hand if which == "hand" else scm.feat_object
        G, F_ = cfg.global_channels, cfg.sdf_feature_dim
        with torch.no_grad():
            Wf = feat.weight.to(ctx.K.dtype)
            fg = ctx.global_feat[0].to(Wf.dtype) @ Wf[:, :G].T + feat.bias.to(Wf.dtype)  # (F,) per image
            Wfl = Wf[:, G:]  # (F, L)
            mats, consts = [], []
            for i, layer in enumerate(dec.layers):
                if i != 0 and i != dec.skip_at:
                    continue
                off = 0 if i == 0 else layer.in_features - (F_ + 6)
                W = layer.weight.to(Wf.dtype)
                Wfe, Wp = W[:, off: off + F_], W[:, off + F_: off + F_ + 6]
                mats.append(torch.cat([Wfe @ Wfl, Wp], 1))
                consts.append(Wfe @ fg + layer.bias.to(Wf.dtype))
                if i != 0:
                    self.skip_h = W[:, :off]  # the skip layer's weight on the hidden features
            self.in_mat = torch.cat(mats, 0)  # (h0 [+ h_skip], L + 6)
            self.in_const = torch.cat(consts, 0)
            self.h0 = dec.layers[0].out_features
        self.dec = dec

    def __call__(self, points: Tensor) -> Tensor:
        if points.dim() != 2 or points.shape[-1] != 3:
            raise ValueError(f"sdf points must be (N, 3), got {tuple(points.shape)}")
        scm, ctx, dec = self.scm, self.ctx, self.dec
        u = scm.cfg.unit_m
        p = points[None].to(self.in_mat.dtype)
        with torch.no_grad():
            stride = scm.cfg.image_size // ctx.maps[0].shape[-1]
            uv = project(p, ctx.K.to(p.dtype))
            local = torch.cat([sample_at(m, uv, stride) for m in ctx.maps], -1)[0].to(p.dtype)  # (N, L)
            ch = ctx.hand_center.to(p.dtype)
            if self.which == "hand":
                pf = hand_point_features(p, ch, ctx.hand_rotation.to(p.dtype), u)[0]
            else:
                pf = object_point_features(p, ch, ctx.object_center.to(p.dtype), u)[0]
            pre = torch.addmm(self.in_const, torch.cat([local, pf], -1), self.in_mat.T)  # (N, h0 [+ h_skip])
            h = torch.relu(pre[:, : self.h0])
            for i, layer in enumerate(dec.layers):
                if i == 0:
                    continue
                if i == dec.skip_at:
                    h = torch.relu(torch.addmm(pre[:, self.h0:], h, self.skip_h.T))
                else:
                    h = torch.relu(layer(h.to(layer.weight.dtype)).to(p.dtype))
            return u * dec.out(h.to(dec.out.weight.dtype))[:, 0].to(p.dtype)
