"""Neural hand and object fields of Qu et al. (ICCV 2023, A.2): SDF shape network + colour network.

- :class:`HandField`: the shape network (an MLP, Qu et al.: 8 layers of width 256 with a skip to the
  middle layer, softplus activations) maps the bone-relative embedding ``e^s``
  (:mod:`.embedding`) to the SDF (metres) and a feature vector; the colour network (Qu et al.: 4
  layers of width 256) maps ``e^s``, the encoded normal ``gamma(n)`` (``n`` = the SDF's autograd
  gradient, turned into the root-aligned hand frame so the colour does not change when the whole
  hand moves) and the feature to RGB.
- :class:`ObjectField`: the same networks in the object frame ``x_o = R^T (x - T)`` on the
  positional encoding of ``x_o``; the colour network also takes the encoded ray direction in object
  coordinates ``l_o = R^T d``.
- :class:`DensityHandField`: the A-NeRF-style density baseline (Su et al., NeurIPS 2021): the same
  embedding to a density ``sigma`` (per metre) and a colour, rendered with NeRF's quadrature.

Geometric initialisation (SAL, Atzmon and Lipman CVPR 2020; IDR, Yariv et al. NeurIPS 2020): the
shape network's first input block is a scaled coordinate ``p`` (hand: the root-aligned coordinate
``B^-1_0 x`` relative to an ellipsoid's centre, divided by its semi-axes; object: ``x_o`` over a
radius) and is initialised so that the network starts as ``|p| - 1`` (an ellipsoid / sphere); the
encoded inputs start with zero weights. The SDF in metres is the network output times
``sdf_scale`` (the smallest semi-axis), so the initial surface is the ellipsoid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as Fn
from torch import Tensor, nn

from ...geometry.rotations import rotation_6d_to_matrix
from ...hand.kinematics import SPARSE_VIEW_CUTOFF
from ...nn.encoding import encoding_dim, positional_encoding
from .embedding import bone_embedding, embedding_dim, posed_kinematics

__all__ = ["FieldOutput", "ShapeMLP", "ColourMLP", "HandField", "ObjectField", "DensityHandField"]


@dataclass
class FieldOutput:
    """Per-point outputs of a field for ``M`` points.

    Attributes:
        sdf: (M,) signed distance, metres (negative inside); for a density field ``sigma`` per metre.
        rgb: (M, 3) colour in [0, 1].
        feature: (M, C) shape-network feature.
        normal: (M, 3) unit SDF gradient (world frame), or None (density field).
        gradient: (M, 3) raw SDF gradient (for the eikonal loss), or None.
    """

    sdf: Tensor
    rgb: Tensor
    feature: Tensor
    normal: Tensor | None = None
    gradient: Tensor | None = None


class ShapeMLP(nn.Module):
    """SDF MLP with a skip connection and geometric initialisation (module docstring).

    Args:
        geo_dim: width of the leading geometric input block ``p`` (3).
        in_dim: total input width (``p`` followed by encodings).
        width, depth: hidden width and number of linear layers (Qu et al.: 256, 8).
        feature_dim: width of the feature output.
        skip: index of the layer whose input is concatenated with the network input (IDR: 4).
        beta: softplus sharpness (NeuS / IDR: 100).
        geometric_init: start as ``|p| - 1``.
        activation: "softplus" or "relu" (density baseline).
    """

    def __init__(self, geo_dim: int, in_dim: int, width: int, depth: int, feature_dim: int, skip: int | None = None,
                 beta: float = 100.0, geometric_init: bool = True, activation: str = "softplus"):
        super().__init__()
        if depth < 2:
            raise ValueError(f"depth must be >= 2, got {depth}")
        self.skip = depth // 2 if skip is None else skip
        self.in_dim, self.geo_dim, self.beta, self.act = in_dim, geo_dim, beta, activation
        self.layers = nn.ModuleList()
        for i in range(depth):
            fan_in = (in_dim if i == 0 else width) + (in_dim if i == self.skip and i > 0 else 0)
            out = 1 + feature_dim if i == depth - 1 else width
            lin = nn.Linear(fan_in, out)
            if geometric_init:
                with torch.no_grad():
                    if i == depth - 1:
                        nn.init.normal_(lin.weight, mean=math.sqrt(math.pi) / math.sqrt(fan_in), std=1e-4)
                        nn.init.constant_(lin.bias, -1.0)
                    else:
                        nn.init.normal_(lin.weight, 0.0, math.sqrt(2) / math.sqrt(out))
                        nn.init.constant_(lin.bias, 0.0)
                        if i == 0 and in_dim > geo_dim:
                            lin.weight[:, geo_dim:] = 0.0
                        elif i == self.skip and in_dim > geo_dim:
                            lin.weight[:, -(in_dim - geo_dim):] = 0.0
            self.layers.append(lin)

    def forward(self, inp: Tensor) -> tuple[Tensor, Tensor]:
        """(M, in_dim) -> ``raw sdf (M,)``, ``feature (M, feature_dim)``."""
        h = inp
        for i, lin in enumerate(self.layers):
            if i == self.skip and i > 0:
                h = torch.cat([h, inp], -1) / math.sqrt(2)
            h = lin(h)
            if i < len(self.layers) - 1:
                h = Fn.softplus(h, beta=self.beta) if self.act == "softplus" else torch.relu(h)
        return h[:, 0], h[:, 1:]


class ColourMLP(nn.Module):
    """RGB MLP (Qu et al.: 4 layers of width 256), ReLU hidden layers, sigmoid output."""

    def __init__(self, in_dim: int, width: int, depth: int):
        super().__init__()
        dims = [in_dim] + [width] * (depth - 1) + [3]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:]))

    def forward(self, inp: Tensor) -> Tensor:
        h = inp
        for i, lin in enumerate(self.layers):
            h = lin(h)
            if i < len(self.layers) - 1:
                h = torch.relu(h)
        return torch.sigmoid(h)


def _sdf_and_gradient(fn, x: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Evaluate ``fn(x) -> (sdf, feature, extra)`` and the SDF's gradient in x, keeping the graph
    when autograd is on outside (training: the colour and eikonal losses reach the shape network)."""
    outer = torch.is_grad_enabled()
    with torch.enable_grad():
        xg = x if x.requires_grad else x.detach().requires_grad_(True)
        sdf, feat, extra = fn(xg)
        (g,) = torch.autograd.grad(sdf.sum(), xg, create_graph=outer, retain_graph=outer)
    if not outer:
        sdf, feat, extra, g = sdf.detach(), feat.detach(), extra.detach(), g.detach()
    return sdf, feat, extra, g


class HandField(nn.Module):
    """Qu et al.'s neural hand model (module docstring).

    Args:
        width, depth: shape MLP (Qu et al.: 256, 8).
        colour_width, colour_depth: colour MLP (Qu et al.: 256, 4).
        feature_dim: shape feature width (256 in the paper preset).
        n_freq_v, n_freq_r: embedding octaves (Qu et al.: 10, 7); n_freq_normal: of ``gamma(n)`` (4).
        cutoff_k: cutoff sharpness (200 / m).
        ellipsoid_centre, ellipsoid_axes: initial shape in the root-aligned frame, metres.
        init_inv_s: initial NeuS ``s`` of this field, per metre (learnt as ``log s``).
        side: "right" or "left".
    """

    def __init__(self, width: int = 256, depth: int = 8, colour_width: int = 256, colour_depth: int = 4,
                 feature_dim: int = 256, n_freq_v: int = 10, n_freq_r: int = 7, n_freq_normal: int = 4,
                 cutoff_k: float = 200.0, ellipsoid_centre=(0.0, -0.08, -0.01), ellipsoid_axes=(0.06, 0.10, 0.03),
                 init_inv_s: float = 200.0, side: str = "right"):
        super().__init__()
        self.n_freq_v, self.n_freq_r, self.n_freq_normal, self.cutoff_k, self.side = n_freq_v, n_freq_r, n_freq_normal, cutoff_k, side
        self.register_buffer("cutoff", torch.tensor(SPARSE_VIEW_CUTOFF))
        self.register_buffer("centre", torch.tensor(ellipsoid_centre, dtype=torch.float32))
        self.register_buffer("axes", torch.tensor(ellipsoid_axes, dtype=torch.float32))
        e = embedding_dim(n_freq_v, n_freq_r)
        self.shape_net = ShapeMLP(3, 3 + e, width, depth, feature_dim)
        self.colour_net = ColourMLP(e + encoding_dim(3, n_freq_normal) + feature_dim, colour_width, colour_depth)
        self.log_inv_s = nn.Parameter(torch.tensor(math.log(init_inv_s)))

    @property
    def inv_s(self) -> Tensor:
        return self.log_inv_s.exp()

    def _shape(self, x: Tensor, kin):
        emb = bone_embedding(x, kin=kin, k=self.cutoff_k, cutoff=self.cutoff, n_freq_v=self.n_freq_v, n_freq_r=self.n_freq_r)
        p = (emb.local[:, 0] - self.centre) / self.axes
        raw, feat = self.shape_net(torch.cat([p, emb.features], -1))
        return raw * self.axes.min(), feat, emb.features

    @staticmethod
    def _check(x: Tensor, theta: Tensor, L: Tensor) -> None:
        if x.dim() != 2 or x.shape[-1] != 3:
            raise ValueError(f"x must have shape (M, 3), got {tuple(x.shape)}")
        if theta.numel() != 36 or L.numel() != 20:
            raise ValueError(f"expected theta (36,) and L (20,), got {tuple(theta.shape)} and {tuple(L.shape)}")

    def sdf(self, x: Tensor, theta: Tensor, L: Tensor) -> Tensor:
        """(M,) signed distance of world points ``x (M, 3)`` to the hand posed by ``theta (36,)``, ``L (20,)``."""
        self._check(x, theta, L)
        kin = posed_kinematics(theta.reshape(36).to(x.dtype), L.reshape(20).to(x.dtype), self.side)
        return self._shape(x, kin)[0]

    def forward(self, x: Tensor, d: Tensor, theta: Tensor, L: Tensor) -> FieldOutput:
        """Field at world points ``x (M, 3)`` seen along unit directions ``d (M, 3)`` (unused by the hand's colour)."""
        self._check(x, theta, L)
        kin = posed_kinematics(theta.reshape(36).to(x.dtype), L.reshape(20).to(x.dtype), self.side)
        sdf, feat, emb, g = _sdf_and_gradient(lambda xx: self._shape(xx, kin), x)
        n = g / g.norm(dim=-1, keepdim=True).clamp_min(1e-9)
        n_hand = n @ kin.bone_transforms_inv[0, 0, :3, :3].T.to(x.dtype)  # root-aligned frame
        rgb = self.colour_net(torch.cat([emb, positional_encoding(n_hand, self.n_freq_normal), feat], -1))
        return FieldOutput(sdf=sdf, rgb=rgb, feature=feat, normal=n, gradient=g)


class ObjectField(nn.Module):
    """Qu et al.'s neural object model in the object frame (module docstring).

    Args:
        width, depth, colour_width, colour_depth, feature_dim: network sizes.
        n_freq_x: octaves of the object-frame position (NeuS: 6); n_freq_normal, n_freq_dir: of
            ``gamma(n)`` and ``gamma(l_o)`` (4).
        radius: scale of the position input and radius of the initial sphere, metres.
        bbox: (2, 3) box holding the object in its frame (the renderer's bounds), metres.
        init_inv_s: initial NeuS ``s``, per metre.
    """

    def __init__(self, width: int = 256, depth: int = 8, colour_width: int = 256, colour_depth: int = 4,
                 feature_dim: int = 256, n_freq_x: int = 6, n_freq_normal: int = 4, n_freq_dir: int = 4,
                 radius: float = 0.06, bbox=None, init_inv_s: float = 200.0):
        super().__init__()
        self.n_freq_x, self.n_freq_normal, self.n_freq_dir = n_freq_x, n_freq_normal, n_freq_dir
        self.register_buffer("radius", torch.tensor(float(radius)))
        box = torch.tensor(bbox, dtype=torch.float32) if bbox is not None else torch.tensor([[-1.0] * 3, [1.0] * 3]) * 1.5 * radius
        self.register_buffer("bbox", box)
        e = encoding_dim(3, n_freq_x)
        self.shape_net = ShapeMLP(3, 3 + e, width, depth, feature_dim)
        self.colour_net = ColourMLP(e + encoding_dim(3, n_freq_normal) + encoding_dim(3, n_freq_dir) + feature_dim,
                                    colour_width, colour_depth)
        self.log_inv_s = nn.Parameter(torch.tensor(math.log(init_inv_s)))

    @property
    def inv_s(self) -> Tensor:
        return self.log_inv_s.exp()

    @staticmethod
    def rotation(R: Tensor) -> Tensor:
        """A (3, 3) rotation from a (3, 3) matrix or a (6,) 6D vector."""
        if R.shape == (6,):
            return rotation_6d_to_matrix(R[None])[0]
        if R.shape != (3, 3):
            raise ValueError(f"R must be a (3, 3) rotation or a (6,) 6D rotation, got {tuple(R.shape)}")
        return R

    def _shape(self, xo: Tensor):
        p = xo / self.radius
        enc = positional_encoding(p, self.n_freq_x)
        raw, feat = self.shape_net(torch.cat([p, enc], -1))
        return raw * self.radius, feat, enc

    def sdf(self, x: Tensor, R: Tensor, T: Tensor) -> Tensor:
        """(M,) signed distance of world points to the object posed by ``R (3, 3) or (6,)``, ``T (3,)``."""
        R = self.rotation(R).to(x.dtype)
        return self._shape((x - T.to(x.dtype)) @ R)[0]

    def forward(self, x: Tensor, d: Tensor, R: Tensor, T: Tensor) -> FieldOutput:
        """Field at world points ``x (M, 3)`` along directions ``d (M, 3)`` for the pose ``R, T``."""
        if x.dim() != 2 or x.shape[-1] != 3 or d.shape != x.shape:
            raise ValueError(f"expected x and d (M, 3), got {tuple(x.shape)} and {tuple(d.shape)}")
        R = self.rotation(R).to(x.dtype)
        T = T.to(x.dtype)
        sdf, feat, enc, g = _sdf_and_gradient(lambda xx: self._shape((xx - T) @ R), x)
        n = g / g.norm(dim=-1, keepdim=True).clamp_min(1e-9)
        rgb = self.colour_net(torch.cat([enc, positional_encoding(n @ R, self.n_freq_normal),
                                         positional_encoding(d @ R, self.n_freq_dir), feat], -1))
        return FieldOutput(sdf=sdf, rgb=rgb, feature=feat, normal=n, gradient=g)

    def world_bounds(self, R: Tensor, T: Tensor, margin: float = 0.01) -> Tensor:
        """(2, 3) world AABB of the object-frame box under the pose, grown by ``margin`` metres."""
        R = self.rotation(R)
        lo, hi = self.bbox[0], self.bbox[1]
        corners = torch.stack(torch.meshgrid(*[torch.stack([lo[i], hi[i]]) for i in range(3)], indexing="ij"), -1).reshape(8, 3)
        w = corners.to(R.dtype) @ R.T + T.to(R.dtype)
        return torch.stack([w.min(0).values - margin, w.max(0).values + margin]).detach()


class DensityHandField(nn.Module):
    """A-NeRF-style density hand (the baseline of Qu et al.'s Table A): embedding -> (sigma, colour).

    ``sigma = density_scale * softplus(raw - 1)`` per metre; the colour network sees the embedding,
    the feature and the encoded ray direction in the root-aligned frame (A-NeRF's view dependence).
    """

    def __init__(self, width: int = 256, depth: int = 8, colour_width: int = 256, colour_depth: int = 4,
                 feature_dim: int = 256, n_freq_v: int = 10, n_freq_r: int = 7, n_freq_dir: int = 4,
                 cutoff_k: float = 200.0, density_scale: float = 100.0, side: str = "right"):
        super().__init__()
        self.n_freq_v, self.n_freq_r, self.n_freq_dir, self.cutoff_k, self.side = n_freq_v, n_freq_r, n_freq_dir, cutoff_k, side
        self.density_scale = density_scale
        self.register_buffer("cutoff", torch.tensor(SPARSE_VIEW_CUTOFF))
        e = embedding_dim(n_freq_v, n_freq_r)
        self.density_net = ShapeMLP(0, e, width, depth, feature_dim, beta=1.0, geometric_init=False, activation="relu")
        self.colour_net = ColourMLP(e + encoding_dim(3, n_freq_dir) + feature_dim, colour_width, colour_depth)

    def _embed(self, x, theta, L):
        if x.dim() != 2 or x.shape[-1] != 3:
            raise ValueError(f"x must have shape (M, 3), got {tuple(x.shape)}")
        kin = posed_kinematics(theta.reshape(36).to(x.dtype), L.reshape(20).to(x.dtype), self.side)
        emb = bone_embedding(x, kin=kin, k=self.cutoff_k, cutoff=self.cutoff, n_freq_v=self.n_freq_v, n_freq_r=self.n_freq_r)
        return emb.features, kin

    def density(self, x: Tensor, theta: Tensor, L: Tensor) -> Tensor:
        """(M,) density per metre at world points."""
        e, _ = self._embed(x, theta, L)
        raw, _ = self.density_net(e)
        return self.density_scale * Fn.softplus(raw - 1.0)

    def forward(self, x: Tensor, d: Tensor, theta: Tensor, L: Tensor) -> FieldOutput:
        """``FieldOutput`` whose ``sdf`` holds the density ``sigma (M,)``; no normals."""
        e, kin = self._embed(x, theta, L)
        raw, feat = self.density_net(e)
        d_hand = d @ kin.bone_transforms_inv[0, 0, :3, :3].T.to(x.dtype)
        rgb = self.colour_net(torch.cat([e, positional_encoding(d_hand, self.n_freq_dir), feat], -1))
        return FieldOutput(sdf=self.density_scale * Fn.softplus(raw - 1.0), rgb=rgb, feature=feat)
