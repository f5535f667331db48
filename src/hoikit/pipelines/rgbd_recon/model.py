"""``RGBDReconNet``: the network of the Sensors 2026 RGB-D paper end to end (Fig. 1).

RGB-D crop -> adaptive fusion (:mod:`.fusion`) -> coarse 2D, POM and 3D sparse nodes (:mod:`.pom`)
-> three-stage sparse-to-dense meshes with mutual attention (:mod:`.mam`) -> hand / object SDF
decoders (:mod:`.scm`). :meth:`RGBDReconNet.sdf` queries the decoders of one forward pass at any
camera-frame points, which is what a mesher (marching cubes) needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from ...nn.conv import ConvBlock
from .config import RGBDReconConfig
from .fusion import AdaptiveFusion, sample_at
from .graphs import hand_hierarchy, object_hierarchy
from .mam import DenseMeshNet
from .pom import NUM_HAND, NUM_NODES, SparsePoseNet
from .scm import FoldedSDF, SDFContext, SurfaceConstraintModule

__all__ = ["RGBDReconNet", "RGBDReconOutput", "SDFValues"]


@dataclass
class SDFValues:
    """Signed distances (metres, negative inside) at query points: hand (B, N), object (B, N);
    None for a decoder not run (:meth:`RGBDReconNet.sdf` with ``which``)."""

    hand: Tensor | None
    object: Tensor | None


@dataclass
class RGBDReconOutput:
    """Result of :meth:`RGBDReconNet.forward`; 3D quantities in the camera frame, metres.

    Attributes:
        uv_coarse: (B, 29, 2) coarse 2D nodes (21 joints, 8 box corners), pixels.
        uv: (B, 29, 2) POM-refined 2D nodes.
        z: (B, 29) regressed node depths.
        xyz_coarse: (B, 29, 3) back-projected 3D nodes.
        xyz: (B, 29, 3) corrected 3D nodes.
        occlusion_logits: (B, 21) "joint occluded" logits (adaptive fusion only, else None; with the
            per-pixel mask, ``occlusion_map`` sampled at the refined 2D joints ``uv``).
        rgb_weight: (B,) soft RGB mask of Eq. 3, or the per-pixel mask's image mean (adaptive fusion
            only, else None).
        depth_ref: (B,) reference depth.
        hand_stages: hand vertices per mesh stage, (B, 56 / 222 / 778, 3).
        object_stages: object vertices per stage, (B, 56 / 223 / 1000, 3).
        context: what :meth:`RGBDReconNet.sdf` needs (None without the SCM).
        occlusion_map: (B, 1, S/4, S/4) per-pixel occlusion logits (``occlusion_mask="pixel"``, else None).
    """

    uv_coarse: Tensor
    uv: Tensor
    z: Tensor
    xyz_coarse: Tensor
    xyz: Tensor
    occlusion_logits: Tensor | None
    rgb_weight: Tensor | None
    depth_ref: Tensor
    hand_stages: list[Tensor]
    object_stages: list[Tensor]
    hand_rotation: Tensor
    hand_center: Tensor
    object_center: Tensor
    context: SDFContext | None
    occlusion_map: Tensor | None = None

    @property
    def joints(self) -> Tensor:
        """(B, 21, 3) hand joints."""
        return self.xyz[:, :NUM_HAND]

    @property
    def corners(self) -> Tensor:
        """(B, 8, 3) object box corners."""
        return self.xyz[:, NUM_HAND:]

    @property
    def hand_vertices(self) -> Tensor:
        """(B, 778, 3) dense hand mesh (faces: :attr:`RGBDReconNet.hand_faces`)."""
        return self.hand_stages[-1]

    @property
    def object_vertices(self) -> Tensor:
        """(B, 1000, 3) dense object mesh on the shared template (faces: :attr:`RGBDReconNet.object_faces`)."""
        return self.object_stages[-1]


class RGBDReconNet(nn.Module):
    """The RGB-D paper's hand-object reconstruction network.

    Args:
        cfg: :class:`RGBDReconConfig` (input mode and module switches included).
        hand_model: the :class:`hoikit.hand.HandModel` whose topology the hand mesh uses (None: the
            built-in right hand).

    Shapes: ``rgb (B, 3, S, S)`` in [0, 1] (None for ``input_mode="depth"``), ``depth (B, 1, S, S)``
    metres with 0 = no measurement (None for ``"rgb"``), ``K (B, 3, 3)`` intrinsics of the crop ->
    :class:`RGBDReconOutput`.
    """

    def __init__(self, cfg: RGBDReconConfig | None = None, hand_model=None):
        super().__init__()
        from ...hand import HandModel

        self.cfg = cfg = cfg or RGBDReconConfig()
        hand_model = hand_model if hand_model is not None else HandModel()
        hh, oh = hand_hierarchy(hand_model), object_hierarchy()
        with torch.no_grad():
            tj = hand_model(torch.zeros(1, hand_model.pose_dim, dtype=hand_model.v_template.dtype)).joints[0]
        self.fusion = AdaptiveFusion(cfg)
        C, Cs, G = cfg.hg_channels, cfg.sample_channels, cfg.global_channels
        self.map_names = ["fused"] + (["texture"] if cfg.uses_rgb else []) + (["geometry"] if cfg.uses_depth else [])
        self.map_proj = nn.ModuleDict({k: ConvBlock(C, Cs, 1, 1, cfg.norm) for k in self.map_names})
        self.global_head = nn.Sequential(ConvBlock(C, C, 3, 2, cfg.norm), nn.AdaptiveAvgPool2d(1), nn.Flatten(),
                                         nn.Linear(C, G), nn.ReLU(inplace=True))
        n = len(self.map_names)
        self.sparse = SparsePoseNet(cfg, n)
        self.mesh = DenseMeshNet(cfg, hh, oh, tj, n)
        self.scm = SurfaceConstraintModule(cfg, n) if cfg.use_scm else None
        self.register_buffer("hand_faces", hh.faces[-1].clone(), persistent=False)
        self.register_buffer("object_faces", oh.faces[-1].clone(), persistent=False)
        self.hierarchies = (hh, oh)

    def _check(self, rgb: Tensor | None, depth: Tensor | None, K: Tensor) -> int:
        S, cfg = self.cfg.image_size, self.cfg
        ref = rgb if rgb is not None else depth
        if ref is None:
            raise ValueError("RGBDReconNet needs an rgb and/or a depth image")
        B = ref.shape[0]
        if cfg.uses_rgb and (rgb is None or tuple(rgb.shape) != (B, 3, S, S)):
            raise ValueError(f"rgb must be (B, 3, {S}, {S}) for input_mode {cfg.input_mode!r}, got "
                             f"{None if rgb is None else tuple(rgb.shape)}")
        if cfg.uses_depth and (depth is None or tuple(depth.shape) != (B, 1, S, S)):
            raise ValueError(f"depth must be (B, 1, {S}, {S}) metres for input_mode {cfg.input_mode!r}, got "
                             f"{None if depth is None else tuple(depth.shape)}")
        if tuple(K.shape) != (B, 3, 3):
            raise ValueError(f"K must be (B={B}, 3, 3), got {tuple(K.shape)}")
        return B

    def forward(self, rgb: Tensor | None, depth: Tensor | None, K: Tensor) -> RGBDReconOutput:
        self._check(rgb, depth, K)
        cfg = self.cfg
        f = self.fusion(rgb if cfg.uses_rgb else None, depth if cfg.uses_depth else None, K)
        raw = {"fused": f.fused, "texture": f.texture, "geometry": f.geometry}
        proj = {k: self.map_proj[k](raw[k]) for k in self.map_names}
        maps = [proj[k] for k in self.map_names]
        g = self.global_head(f.fused)
        geo = proj.get("geometry", proj.get("texture"))
        tex = proj.get("texture", proj.get("geometry"))
        sp = self.sparse(f.fused, maps, geo, tex, f.depth_input, g, f.depth_ref, K)
        mesh = self.mesh(sp.xyz, sp.features, maps, g, K)
        ctx = SDFContext(maps, g, K, mesh.hand_rotation, mesh.hand_center, mesh.object_center) if self.scm is not None else None
        occ = f.occlusion_logits
        if f.occlusion_map is not None:  # per-pixel mask: read it at the predicted joints (the loss reads it at the labelled ones)
            occ = sample_at(f.occlusion_map, sp.uv[:, :NUM_HAND].detach(), self.fusion.downsample)[..., 0]
        return RGBDReconOutput(sp.uv_coarse, sp.uv, sp.z, sp.xyz_coarse, sp.xyz, occ, f.rgb_weight,
                               f.depth_ref, mesh.hand, mesh.object, mesh.hand_rotation, mesh.hand_center,
                               mesh.object_center, ctx, f.occlusion_map)

    def sdf(self, points: Tensor, out: RGBDReconOutput, frozen: bool = False, which: str = "both") -> SDFValues:
        """Hand and object signed distances at camera-frame points for the images of ``out``.

        Args:
            points: (B, N, 3) metres, camera frame of each image (B as in ``out``).
            out: a forward pass's output.
            frozen: detach the decoders' parameters (see :meth:`SurfaceConstraintModule.forward`).
            which: ``"both"``, or ``"hand"`` / ``"object"`` to run one decoder (the other field
                is None; about half the decoder cost).

        Returns:
            :class:`SDFValues` (B, N) metres, negative inside.

        Raises:
            ValueError: the model has no SCM (``use_scm=False``) or the points have the wrong shape.
        """
        if self.scm is None or out.context is None:
            raise ValueError("this model has no SDF decoders (use_scm=False); its meshes are the GCN meshes")
        h, o = self.scm(points, out.context, frozen=frozen, which=which)
        return SDFValues(h, o)

    def sdf_fn(self, out: RGBDReconOutput, index: int = 0, which: str = "hand", chunk: int = 4096):
        """A ``(N, 3) -> (N,)`` function of one image's hand or object SDF, for marching cubes.

        It is :class:`~.scm.FoldedSDF` (the decoder's linear input stage folded per image: the
        values of :meth:`sdf` up to float rounding, at about 60 % of its cost), called in chunks.

        Args:
            out: a forward pass's output; index: the image in its batch; which: "hand" or "object".
            chunk: points per decoder call. The values do not depend on it; the time does: 4,096
                points keep a layer's activations (4 MiB at 256 channels) in the CPU's cache and mesh
                1.6-1.7x faster than 65,536 (docs/benchmarks.md).
        """
        if which not in ("hand", "object"):
            raise ValueError(f"which must be 'hand' or 'object', got {which!r}")
        if self.scm is None or out.context is None:
            raise ValueError("this model has no SDF decoders (use_scm=False)")
        c = out.context
        one = SDFContext([m[index: index + 1] for m in c.maps], c.global_feat[index: index + 1], c.K[index: index + 1],
                         c.hand_rotation[index: index + 1], c.hand_center[index: index + 1], c.object_center[index: index + 1])
        folded = FoldedSDF(self.scm, one, which)

        def fn(p: Tensor) -> Tensor:
            if p.dim() != 2 or p.shape[-1] != 3:
                raise ValueError(f"sdf points must be (N, 3), got {tuple(p.shape)}")
            res = [folded(p[i: i + chunk].to(c.K.dtype)) for i in range(0, p.shape[0], chunk)]
            return torch.cat(res) if res else p.new_zeros(0)

        return fn

    @property
    def num_nodes(self) -> int:
        return NUM_NODES
