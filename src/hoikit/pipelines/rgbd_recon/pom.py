"""Sparse node estimation: 2D pose with the physical optimisation module and 3D pose regression
(the Sensors 2026 RGB-D paper, Sec. 3.1.2-3.1.3, Fig. 3-4).

The 29 sparse nodes are the 21 hand joints (hoikit / FreiHAND order) and the 8 corners of the
object's bounding box (order of :func:`hoikit.data.synth.objects.box_corners`: corner ``4i + 2j + l``
is ``(x_i, y_j, z_l)``).

* Coarse 2D: "two 3x3 convolution layers and a fully connected layer branch ... estimate the hand
  and object coarse 2D poses, respectively": the hand's 21 joints from two 3x3 convolutions giving
  one map per joint, read out by a soft-argmax (integral regression, Sun et al. ECCV 2018, so the
  coordinates train end to end); the 8 box corners, which often fall outside the hand-centred
  crop, regressed by a fully connected branch (two stride-2 3x3 convolutions, pooling, an MLP).
* POM: a three-layer GCN over the 29 nodes refines the coarse 2D positions; its graph is the
  hand's fixed anatomical adjacency (the kinematic tree) and the box's fixed adjacency (its 12
  edges), plus a learned adjacency over all node pairs (the "implicit kinematic constraints").
* 3D: the depth of each node from the spatially attended depth features sampled at its refined
  2D position (plus the normalised depth value there), relative to the image's reference depth;
  back-projection with K gives the coarse 3D pose; an MLP over the texture features and the
  coarse pose corrects it.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from ...geometry.camera import unproject
from ...hand.joints import KEYPOINT_PARENTS
from ...nn.conv import ConvBlock
from ...nn.graph import GraphConv
from ...nn.mlp import MLP
from .config import RGBDReconConfig
from .fusion import sample_at
from .graphs import normalized_adjacency

__all__ = ["NUM_HAND", "NUM_CORNERS", "NUM_NODES", "sparse_edges", "soft_argmax", "SparsePose", "SparsePoseNet"]

NUM_HAND, NUM_CORNERS = 21, 8
NUM_NODES = NUM_HAND + NUM_CORNERS


def sparse_edges() -> Tensor:
    """(32, 2) long: the 20 bones of the hand's kinematic tree and the 12 edges of the box (corners
    differing in exactly one coordinate), box nodes numbered from 21."""
    hand = [(p, j) for j, p in enumerate(KEYPOINT_PARENTS) if p >= 0]
    box = [(NUM_HAND + a, NUM_HAND + b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    return torch.tensor(hand + box, dtype=torch.long)


@dataclass
class SparsePose:
    """Result of :class:`SparsePoseNet`.

    Attributes:
        uv_coarse: (B, 29, 2) coarse 2D nodes, image pixels.
        uv: (B, 29, 2) refined 2D nodes (equal to uv_coarse without the POM).
        z: (B, 29) regressed depths, metres.
        xyz_coarse: (B, 29, 3) back-projected coarse 3D nodes, camera frame, metres.
        xyz: (B, 29, 3) corrected 3D nodes.
        features: (B, 29, C) node features handed to the dense-mesh network.
    """

    uv_coarse: Tensor
    uv: Tensor
    z: Tensor
    xyz_coarse: Tensor
    xyz: Tensor
    features: Tensor


def soft_argmax(logits: Tensor, stride: int) -> Tensor:
    """Expected position under the spatial softmax of each map (Sun et al. 2018), image pixels.

    Args:
        logits: (B, J, h, w) maps at ``stride`` image pixels per cell.

    Returns:
        (B, J, 2) ``(u, v)``, cell k centred at image coordinate ``k stride + (stride - 1) / 2``.
    """
    B, J, h, w = logits.shape
    p = torch.softmax(logits.flatten(2), -1).view(B, J, h, w)
    xs = torch.arange(w, dtype=p.dtype, device=p.device) * stride + (stride - 1) / 2
    ys = torch.arange(h, dtype=p.dtype, device=p.device) * stride + (stride - 1) / 2
    return torch.stack([(p.sum(2) * xs).sum(-1), (p.sum(3) * ys).sum(-1)], -1)


class SparsePoseNet(nn.Module):
    """Coarse 2D (hand maps + soft-argmax, box FC) -> POM -> z regression -> back-projection -> MLP correction.

    Args:
        cfg: the pipeline config.
        n_maps: number of sampled maps in ``maps`` (the fused, texture and geometry maps present).

    Forward inputs: ``fused (B, C, h, w)``; ``maps``: the sampled maps, each ``(B, Cs, h, w)``;
    ``depth_maps``: ``(B, Cs, h, w)`` the attended geometry (texture for RGB only) projected;
    ``texture_maps``: same, texture (geometry for depth only); ``depth_input (B, 1, S, S)`` or None;
    ``global_feat (B, G)``; ``depth_ref (B,)``; ``K (B, 3, 3)``.
    """

    def __init__(self, cfg: RGBDReconConfig, n_maps: int):
        super().__init__()
        self.cfg = cfg
        C, Cs, G, E = cfg.hg_channels, cfg.sample_channels, cfg.global_channels, cfg.node_embedding
        self.hand_maps = nn.Sequential(ConvBlock(C, cfg.pom_channels, 3, 1, cfg.norm), nn.Conv2d(cfg.pom_channels, NUM_HAND, 3, padding=1))
        self.coarse = nn.Sequential(ConvBlock(C, cfg.pom_channels, 3, 2, cfg.norm), ConvBlock(cfg.pom_channels, cfg.pom_channels, 3, 2, cfg.norm),
                                    nn.AdaptiveAvgPool2d(cfg.pom_pool), nn.Flatten())
        self.coarse_fc = MLP(cfg.pom_channels * cfg.pom_pool ** 2, (cfg.pom_hidden,), NUM_CORNERS * 2, last_scale=0.1)
        self.embedding = nn.Parameter(torch.randn(NUM_NODES, E) * 0.1)
        A = normalized_adjacency(sparse_edges(), NUM_NODES)
        if cfg.use_pom:
            gin = 2 + n_maps * Cs + E
            self.gcn = nn.ModuleList([GraphConv(gin, cfg.gcn_channels, A, learn_adjacency=True),
                                      GraphConv(cfg.gcn_channels, cfg.gcn_channels, A, learn_adjacency=True),
                                      GraphConv(cfg.gcn_channels, 2, A, learn_adjacency=True)])
            with torch.no_grad():
                self.gcn[-1].weight.mul_(0.1)
        else:
            self.gcn = None
        zin = Cs + E + G + (1 if cfg.uses_depth else 0)
        self.z_mlp = nn.Sequential(nn.Linear(zin, 128), nn.ReLU(inplace=True), nn.Linear(128, 1))
        with torch.no_grad():
            self.z_mlp[-1].weight.mul_(0.1)
            self.z_mlp[-1].bias.zero_()
        self.refine = MLP(G + NUM_NODES * (Cs + 3), cfg.refine_hidden, NUM_NODES * 3, last_scale=0.1)
        self.node_proj = nn.Linear(n_maps * Cs + E + 3, cfg.sparse_channels)

    def forward(self, fused: Tensor, maps: list[Tensor], depth_maps: Tensor, texture_maps: Tensor,
                depth_input: Tensor | None, global_feat: Tensor, depth_ref: Tensor, K: Tensor) -> SparsePose:
        cfg, B = self.cfg, fused.shape[0]
        stride, half = cfg.image_size // fused.shape[-1], cfg.image_size / 2.0
        emb = self.embedding[None].expand(B, -1, -1)
        uv_hand = soft_argmax(self.hand_maps(fused), stride)
        uv_box = half + half * self.coarse_fc(self.coarse(fused)).view(B, NUM_CORNERS, 2)
        uv_c = torch.cat([uv_hand, uv_box], 1)
        uv = uv_c
        if self.gcn is not None:  # POM (Sec. 3.1.2)
            local = torch.cat([sample_at(m, uv_c, stride) for m in maps], -1)
            h = torch.cat([(uv_c - half) / half, local, emb], -1)
            h = torch.relu(self.gcn[0](h))
            h = torch.relu(self.gcn[1](h))
            uv = uv_c + half * self.gcn[2](h)
        # z from the attended depth features (Sec. 3.1.3)
        zf = [sample_at(depth_maps, uv, stride), emb, global_feat[:, None].expand(-1, NUM_NODES, -1)]
        if depth_input is not None:
            zf.append(sample_at(depth_input, uv, 1))
        dz = cfg.z_range_m * torch.tanh(self.z_mlp(torch.cat(zf, -1))[..., 0])
        z = depth_ref[:, None] + dz
        xyz_c = unproject(uv, z, K)
        # texture-feature MLP correction of the coarse 3D pose
        root = xyz_c[:, :1]
        tf = sample_at(texture_maps, uv, stride)
        rel = (xyz_c - root) / cfg.unit_m
        delta = self.refine(torch.cat([global_feat, tf.flatten(1), rel.flatten(1)], -1)).view(B, NUM_NODES, 3)
        xyz = xyz_c + cfg.refine_range_m * torch.tanh(delta)
        local = torch.cat([sample_at(m, uv, stride) for m in maps], -1)
        feats = torch.relu(self.node_proj(torch.cat([local, emb, (xyz - xyz[:, :1]) / cfg.unit_m], -1)))
        return SparsePose(uv_c, uv, z, xyz_c, xyz, feats)
