"""Sparse-to-dense hand and object meshes with dense mutual attention (the Sensors 2026 RGB-D
paper, Sec. 3.2, Fig. 5, Table 1, Eq. 4-8).

Three stages grow the 29 sparse nodes to 112 (hand 56 + object 56), 445 (222 + 223) and 1778
(778 + 1000) vertices on the fixed graphs of :mod:`.graphs`. Each stage:

1. unpools the previous stage's node features along the parent map (stage one: each hand node
   from its nearest joint in the template, each object node from the box corner of its octant);
2. places its vertices at an initial position: the previous stage's parent position plus the
   template offset between child and parent, both carried into the camera frame by the current
   hand / object placement (the hand: the rigid Kabsch fit of the template joints' palm to the
   predicted palm, plus, at stage one, each node's parent joint's deviation from that fit; the
   object: the trilinear map of the template sphere into the predicted box corners);
3. builds node features (Eq. 4): the unpooled features, bilinear samples of the feature maps at
   the vertex projections, the global image feature and the vertex position relative to the
   predicted wrist;
4. refines them with two graph convolutions (Eq. 5) on the hand and object graphs;
5. applies dense mutual attention between the two graphs (Eq. 6-8; skipped without the MAM);
6. regresses per-vertex offsets from the initial positions.

The paper's upsampling "with predefined parent-child node mappings along with bilinear
interpolation, enhanced by distance weighting and local normal constraints" is not specified
further; step 2 is our reading of it.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from ...geometry.alignment import orthogonal_procrustes
from ...geometry.camera import project
from ...nn.attention import MutualAttention
from ...nn.graph import GraphResBlock
from .config import RGBDReconConfig
from .fusion import sample_at
from .graphs import MeshHierarchy
from .pom import NUM_HAND

__all__ = ["PALM_JOINTS", "box_trilinear", "MeshStages", "DenseMeshNet"]

#: Joints of the (nearly rigid) palm used to place the hand template: wrist, thumb CMC and the four MCPs.
PALM_JOINTS = (0, 1, 5, 9, 13, 17)


def box_trilinear(t: Tensor, corners: Tensor) -> Tensor:
    """Trilinear map of points of the cube ``[-1, 1]^3`` into a (deformed) box given by its corners.

    Args:
        t: (N, 3) points of the unit cube.
        corners: (B, 8, 3) corners in the order ``4i + 2j + l -> (x_i, y_j, z_l)``, 0 = low, 1 = high.

    Returns:
        (B, N, 3): ``sum_k w_k(t) corners_k`` with ``w_k = prod_a (1 + s_ka t_a) / 2``, ``s = -1`` for a
        low and +1 for a high coordinate (corner t = (+-1, +-1, +-1) maps to its corner exactly).
    """
    k = torch.arange(8, device=t.device)
    bits = torch.stack([(k >> 2) & 1, (k >> 1) & 1, k & 1], -1).to(t.dtype) * 2 - 1  # (8, 3) signs
    w = ((1 + bits[None] * t[:, None]) / 2).prod(-1)  # (N, 8)
    return torch.einsum("nk,bkc->bnc", w.to(corners.dtype), corners)


@dataclass
class MeshStages:
    """Result of :class:`DenseMeshNet`.

    Attributes:
        hand: per stage (B, 56 / 222 / 778, 3) hand vertices, camera frame, metres.
        object: per stage (B, 56 / 223 / 1000, 3) object vertices.
        hand_rotation: (B, 3, 3) the hand's global rotation (template frame -> camera), from the palm.
        hand_center: (B, 3) its rotation centre, the predicted wrist.
        object_center: (B, 3) the predicted object translation, the centre of its box corners.
    """

    hand: list[Tensor]
    object: list[Tensor]
    hand_rotation: Tensor
    hand_center: Tensor
    object_center: Tensor


class _Stage(nn.Module):
    def __init__(self, cin: int, c: int, A_hand: Tensor, A_obj: Tensor, use_mam: bool, attn: int):
        super().__init__()
        self.proj_h, self.proj_o = nn.Linear(cin, c), nn.Linear(cin, c)
        self.gcn_h, self.gcn_o = GraphResBlock(c, c, A_hand), GraphResBlock(c, c, A_obj)
        self.mam = MutualAttention(c, attn or None) if use_mam else None
        self.head_h, self.head_o = nn.Linear(c, 3), nn.Linear(c, 3)
        for head in (self.head_h, self.head_o):
            with torch.no_grad():
                head.weight.mul_(0.1)
                head.bias.zero_()

    def forward(self, xh: Tensor, xo: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        h = self.gcn_h(torch.relu(self.proj_h(xh)))  # Eq. 5
        o = self.gcn_o(torch.relu(self.proj_o(xo)))
        if self.mam is not None:  # Eq. 6-8
            m = self.mam(h, o)
            h, o = m.hand, m.object
        return h, o, self.head_h(h), self.head_o(o)


class DenseMeshNet(nn.Module):
    """The three-stage sparse-to-dense mesh network (see the module docstring).

    Args:
        cfg: the pipeline config.
        hand: the hand :class:`MeshHierarchy`; object: the object's.
        template_joints: (21, 3) the hand template's joints (rest pose, template frame).
        n_maps: number of sampled feature maps.

    Forward: ``sparse_xyz (B, 29, 3), sparse_feat (B, 29, Cp), maps [(B, Cs, h, w)], global_feat
    (B, G), K (B, 3, 3) -> MeshStages``.
    """

    def __init__(self, cfg: RGBDReconConfig, hand: MeshHierarchy, obj: MeshHierarchy, template_joints: Tensor, n_maps: int):
        super().__init__()
        self.cfg = cfg
        self.sizes_h, self.sizes_o = tuple(hand.sizes), tuple(obj.sizes)
        for name, h in (("hand", hand), ("object", obj)):
            for lvl in range(3):
                self.register_buffer(f"{name}_template{lvl}", h.template[lvl].float().clone())
            for lvl in range(2):
                self.register_buffer(f"{name}_parents{lvl}", h.parents[lvl].clone())
        tj = template_joints.float()
        self.register_buffer("template_joints", tj.clone())
        d = torch.cdist(hand.template[0].float(), tj)
        self.register_buffer("hand_parents_sparse", d.argmin(1))  # (56,) nearest joint
        t0 = obj.template[0].float()
        k = 4 * (t0[:, 0] > 0).long() + 2 * (t0[:, 1] > 0).long() + (t0[:, 2] > 0).long()
        self.register_buffer("object_parents_sparse", k)  # (56,) corner of the octant
        self.object_radius = float(obj.template[-1].norm(dim=-1).max())
        Cs, G = cfg.sample_channels, cfg.global_channels
        widths = (cfg.sparse_channels,) + tuple(cfg.mesh_channels)
        self.stages = nn.ModuleList(
            _Stage(widths[s] + n_maps * Cs + G + 3, widths[s + 1], hand.adjacency(s), obj.adjacency(s), cfg.use_mam, cfg.attn_channels)
            for s in range(3))

    def _templates(self, name: str, lvl: int) -> Tensor:
        return getattr(self, f"{name}_template{lvl}")

    def forward(self, sparse_xyz: Tensor, sparse_feat: Tensor, maps: list[Tensor], global_feat: Tensor, K: Tensor) -> MeshStages:
        cfg, B = self.cfg, sparse_xyz.shape[0]
        stride = cfg.image_size // maps[0].shape[-1]
        joints, corners = sparse_xyz[:, :NUM_HAND], sparse_xyz[:, NUM_HAND:]
        wrist = joints[:, 0]
        palm = list(PALM_JOINTS)
        tj = self.template_joints
        # the palm's rotation about the wrist (Kabsch, wrist-relative: no centroid)
        R = orthogonal_procrustes((tj[palm] - tj[0])[None].expand(B, -1, -1), (joints[:, palm] - wrist[:, None]).detach())[0]
        R = R.detach()
        r = self.object_radius

        def place_h(t: Tensor) -> Tensor:  # template frame (wrist at the origin) -> camera
            return t @ R.transpose(1, 2) + wrist[:, None]

        def place_o(t: Tensor) -> Tensor:
            return box_trilinear(t / r, corners)

        hs, os_ = [], []
        h_feat = sparse_feat[:, :NUM_HAND][:, self.hand_parents_sparse]
        o_feat = sparse_feat[:, NUM_HAND:][:, self.object_parents_sparse]
        ph = place_h(self._templates("hand", 0))
        par = self.hand_parents_sparse
        ph = ph + (joints - place_h(tj))[:, par]  # follow each node's joint's deviation from the rigid palm fit
        po = place_o(self._templates("object", 0))
        for s, stage in enumerate(self.stages):
            if s > 0:
                ph_par, po_par = getattr(self, f"hand_parents{s - 1}"), getattr(self, f"object_parents{s - 1}")
                th, th_prev = self._templates("hand", s), self._templates("hand", s - 1)
                to, to_prev = self._templates("object", s), self._templates("object", s - 1)
                ph = hs[-1][:, ph_par] + place_h(th) - place_h(th_prev)[:, ph_par]
                po = os_[-1][:, po_par] + place_o(to) - place_o(to_prev)[:, po_par]
                h_feat, o_feat = h_feat[:, ph_par], o_feat[:, po_par]
            g = global_feat[:, None]

            def node_input(feat: Tensor, p: Tensor) -> Tensor:
                local = torch.cat([sample_at(m, project(p, K), stride) for m in maps], -1)
                return torch.cat([feat, local, g.expand(-1, p.shape[1], -1), (p - wrist[:, None]) / cfg.unit_m], -1)

            h_feat, o_feat, dh, do = stage(node_input(h_feat, ph), node_input(o_feat, po))
            hs.append(ph + cfg.offset_scale_m * dh)
            os_.append(po + cfg.offset_scale_m * do)
        return MeshStages(hs, os_, R, wrist, corners.mean(1))
