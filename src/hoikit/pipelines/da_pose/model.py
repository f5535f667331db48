"""The networks of Baek et al. (CVPR 2020; Table 1, Fig. 2): the domain adaptation network
f^DAN = g^MR o g^FPE, the GAN generator g^GAN and the discriminators d1^GAN, d2^GAN.

Data flow of one training pass (Fig. 2)::

    x --g_FPE--> (f, h) --g_HME--> p --g_MANO--> mesh m --g_Reg--> joints y
                   |  \\--g_Tex--> per-face colours t
                   |        (m, t) --g_NR--> x'  --g_FPE--> (f', h') --g_HME--> y' (L_Pos on x')
                   \\------------------ (f, h, f', h') --g_GAN--> x'' --g_FPE--> (f'', h'')

The parameter vector ``p`` (Baek et al.'s Sec. 3.2 uses a 63-dimensional MANO vector, not split in
the paper) is laid out by :class:`ParamLayout`::

    p = [ global rotation (3, axis-angle, on top of cfg.mean_orientation; or 6 with rotation = "6d":
          the continuous 6D form of Zhou et al. 2019, first two columns minus the identity's)
        | articulation (45: 15 finger joints x 3 axis-angle; or pca_comps PCA coefficients)
        | shape beta (num_betas = 10)
        | camera (3): pixel offset (a, b) of the anchor joint (middle-finger MCP, the palm's centre)
          from the crop centre in half-crop units, and a log-depth offset c of that joint,
          z = z_ref exp(r tanh(c / r)), z_ref = f_x * hand_extent / (crop_fill * S) ]

61 entries with the defaults: the paper's 63 minus two, because our camera is a full perspective
one through the sample's intrinsics K (3 numbers: where the wrist projects and how deep it is)
rather than a weak-perspective scale, rotation-free 2D translation and its extras (64 with 6D).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from ...geometry.camera import crop_intrinsics, unproject
from ...geometry.rotations import axis_angle_to_matrix, rotation_6d_to_matrix
from ...hand.model import HandModel
from ...nn import (
    ConvBlock, ConvEncoder, ConvolutionalPoseMachine, CPMOutput, EncoderDecoder, MLP, PatchDiscriminator, StackedHourglass,
)
from ...render.scene import Lights
from ...render.soft import SoftRasterSettings, SoftRender, soft_render
from .config import DAPoseConfig

__all__ = [
    "ParamLayout", "HandMesh", "HourglassFPE", "build_fpe", "HandMeshEstimator", "TextureEstimator", "NeuralRenderer",
    "HandImageGenerator", "DAPoseOutput", "DAPoseNet", "build_discriminators", "check_inputs",
]

NUM_JOINTS = 21
#: Joint placed by p's camera part: the middle-finger MCP (hoikit order), the centre of the palm.
ANCHOR_JOINT = 9


@dataclass(frozen=True)
class ParamLayout:
    """Where each part of the parameter vector ``p`` lives (see the module docstring).

    Attributes:
        articulation: entries of the finger articulation (45 axis-angle or the PCA count).
        shape: shape coefficients.
        rotation: entries of the global rotation (3 axis-angle, 6 for the 6D form).
    """

    articulation: int = 45
    shape: int = 10
    rotation: int = 3

    @classmethod
    def from_config(cls, cfg) -> "ParamLayout":
        """The layout of :class:`HandMeshEstimator`'s ``p`` under a :class:`DAPoseConfig`."""
        return cls(45 if cfg.articulation == "axis_angle" else cfg.pca_comps, cfg.num_betas,
                   6 if cfg.rotation == "6d" else 3)

    @property
    def dim(self) -> int:
        """Length of ``p``: rotation + articulation + shape + 3."""
        return self.rotation + self.articulation + self.shape + 3

    @property
    def depth_index(self) -> int:
        """Index in ``p`` of the camera's log-depth offset c (the last entry)."""
        return self.dim - 1

    def split(self, p: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``(rotation (B, 3|6), articulation (B, A), shape (B, S), camera (B, 3))`` of ``p (B, dim)``."""
        if p.dim() != 2 or p.shape[1] != self.dim:
            raise ValueError(f"p must be (B, {self.dim}) = rotation {self.rotation} + articulation {self.articulation} "
                             f"+ shape {self.shape} + camera 3, got {tuple(p.shape)}")
        r = self.rotation
        a, s = r + self.articulation, r + self.articulation + self.shape
        return p[:, :r], p[:, r:a], p[:, a:s], p[:, s:]


@dataclass
class HandMesh:
    """A decoded parameter vector: the mesh m and the joints y of g_MR.

    Attributes:
        params: (B, P) the parameter vector p.
        vertices: (B, 778, 3) mesh m, camera frame, metres.
        joints: (B, 21, 3) joints y = g_Reg(m), camera frame, metres, hoikit order.
        trans: (B, 3) the hand model's translation, metres.
        rotations: (B, 16, 3, 3) local joint rotations (global first, MANO order).
    """

    params: Tensor
    vertices: Tensor
    joints: Tensor
    trans: Tensor
    rotations: Tensor


def check_inputs(x: Tensor, K: Tensor, image_size: int) -> None:
    """Raise a ValueError unless ``x`` is (B, 3, S, S) with S = image_size and K is (B, 3, 3)."""
    if not isinstance(x, Tensor) or x.dim() != 4 or x.shape[1] != 3 or tuple(x.shape[2:]) != (image_size, image_size):
        raise ValueError(f"x must be (B, 3, {image_size}, {image_size}) float in [0, 1], got "
                         f"{tuple(x.shape) if isinstance(x, Tensor) else type(x).__name__}")
    if not isinstance(K, Tensor) or K.shape != (x.shape[0], 3, 3):
        raise ValueError(f"K must be (B, 3, 3) with B={x.shape[0]}, got {tuple(K.shape) if isinstance(K, Tensor) else K}")


class HandMeshEstimator(nn.Module):
    """g^HME: (f, h) -> parameter vector p (Sec. 3.2), and g^MANO / g^Reg: p -> (mesh m, joints y).

    The hand model is hoikit's built-in ``HandModel`` (MANO's API; its buffers are fixed, as the
    paper's MANO layer and joint regressor [54]). ``forward`` regresses p; :meth:`decode` is the
    differentiable map from p to the mesh, also used by the test-time refinement (Eq. 6).
    """

    def __init__(self, cfg: DAPoseConfig):
        super().__init__()
        self.cfg = cfg
        self.layout = ParamLayout.from_config(cfg)
        self.encoder = ConvEncoder(cfg.feature_channels + NUM_JOINTS, cfg.hme_widths, pool=4, norm=cfg.norm)
        self.mlp = MLP(self.encoder.out_features, cfg.hme_hidden, self.layout.dim, last_scale=0.01)
        self.hand = HandModel(flat_hand_mean=True, num_betas=max(cfg.num_betas, 0))
        self.register_buffer("mean_rotation", axis_angle_to_matrix(torch.tensor(cfg.mean_orientation, dtype=torch.float64)).float())

    def forward(self, f: Tensor, h: Tensor) -> Tensor:
        """(B, C_f, s, s), (B, 21, s, s) -> p (B, P)."""
        return self.mlp(self.encoder(torch.cat([f, h], 1)))

    def finger_pose(self, art: Tensor) -> Tensor:
        """(B, A) articulation -> (B, 45) finger axis-angle (PCA expanded, mean pose added if configured)."""
        if self.cfg.articulation == "pca":
            art = art @ self.hand.hands_components[: self.cfg.pca_comps].to(art)
        if self.cfg.mean_pose:
            art = art + self.hand.hands_mean.to(art)
        return art

    def decode(self, p: Tensor, K: Tensor, image_size: int) -> HandMesh:
        """g^MANO then g^Reg: the mesh and joints of ``p`` seen through ``K``.

        Args:
            p: (B, P) parameter vectors.
            K: (B, 3, 3) intrinsics of the crop.
            image_size: crop side S, pixels.

        Returns:
            :class:`HandMesh` in the camera frame.
        """
        B = p.shape[0]
        if K.shape != (B, 3, 3):
            raise ValueError(f"K must be (B, 3, 3) with B={B}, got {tuple(K.shape)}")
        with torch.autocast(p.device.type, enabled=False):  # the hand model runs in its own precision
            dt = self.mean_rotation.dtype
            return self._decode(p.to(dt), K.to(dt), image_size)

    def _decode(self, p: Tensor, K: Tensor, image_size: int) -> HandMesh:
        rot, art, beta, cam = self.layout.split(p)
        B = p.shape[0]
        if rot.shape[1] == 6:  # p = 0 is the identity's columns (1, 0, 0), (0, 1, 0)
            R_d = rotation_6d_to_matrix(rot + torch.tensor([1.0, 0, 0, 0, 1.0, 0], dtype=p.dtype, device=p.device))
        else:
            R_d = axis_angle_to_matrix(rot)
        R_g = R_d @ self.mean_rotation.to(p)
        R_f = axis_angle_to_matrix(self.finger_pose(art).reshape(B, 15, 3))
        rotations = torch.cat([R_g[:, None], R_f], 1)
        out = self.hand(rotations, beta if self.cfg.num_betas else None)
        S = float(image_size)
        c = (S - 1.0) / 2.0
        uv = torch.stack([c + cam[:, 0] * S / 2.0, c + cam[:, 1] * S / 2.0], -1)[:, None]
        r = self.cfg.depth_range
        z_ref = K[:, 0, 0] * self.cfg.hand_extent_m / (self.cfg.crop_fill * S)
        z = z_ref * torch.exp(r * torch.tanh(cam[:, 2] / r))
        anchor = unproject(uv, z[:, None], K)[:, 0]
        trans = anchor - out.joints[:, ANCHOR_JOINT]
        return HandMesh(params=p, vertices=out.vertices + trans[:, None], joints=out.joints + trans[:, None],
                        trans=trans, rotations=rotations)


class TextureEstimator(nn.Module):
    """g^Tex: (f, h) -> t, one RGB colour in [0, 1] per face of the hand mesh (Sec. 3.2)."""

    def __init__(self, cfg: DAPoseConfig, num_faces: int):
        super().__init__()
        self.num_faces = num_faces
        self.encoder = ConvEncoder(cfg.feature_channels + NUM_JOINTS, cfg.tex_widths, pool=4, norm=cfg.norm)
        self.mlp = MLP(self.encoder.out_features, cfg.tex_hidden, 3 * num_faces, last_scale=0.1)

    def forward(self, f: Tensor, h: Tensor) -> Tensor:
        """(B, C_f, s, s), (B, 21, s, s) -> (B, F, 3) colours."""
        return torch.sigmoid(self.mlp(self.encoder(torch.cat([f, h], 1)))).view(f.shape[0], self.num_faces, 3)


class NeuralRenderer(nn.Module):
    """g^NR: (mesh m, colours t) -> hand-only image x' (Sec. 3.2; the paper uses Kato et al.'s neural
    renderer [25], we use hoikit's differentiable soft rasteriser, Liu et al. 2019). No parameters:
    fixed, as in the paper, but differentiable in the vertices and colours."""

    def __init__(self, cfg: DAPoseConfig, faces: Tensor):
        super().__init__()
        self.register_buffer("faces", faces.clone(), persistent=False)
        self.settings = SoftRasterSettings(sigma=cfg.render_sigma, gamma=cfg.render_gamma)
        self.lights = Lights() if cfg.render_shading else None
        self.image_size = cfg.image_size

    def silhouette(self, vertices: Tensor, K: Tensor, downsample: int = 1) -> Tensor:
        """vertices (B, V, 3), K (B, 3, 3) -> (B, 1, S/d, S/d) soft silhouette at 1/``downsample`` of the
        crop, with the edge blur (sigma, pixels^2) scaled by 1/d^2 so it spans the same part of the image."""
        S, d = self.image_size, int(downsample)
        with torch.autocast(vertices.device.type, enabled=False):
            dt = vertices.dtype
            K, st = K.to(dt), self.settings
            if d > 1:
                box = torch.tensor([[0.0, 0.0, S, S]], dtype=dt, device=K.device).expand(K.shape[0], 4)
                K = crop_intrinsics(K, box, (S // d, S // d))
                st = dataclasses.replace(st, sigma=st.sigma / d ** 2)
            return soft_render([(vertices, self.faces, None)], K, (S // d, S // d), st, None).silhouette

    def forward(self, vertices: Tensor, colors: Tensor, K: Tensor) -> SoftRender:
        """vertices (B, V, 3) camera frame, colors (B, F, 3), K (B, 3, 3) -> :class:`SoftRender` at (S, S)
        on a black background (the background of the masked targets x * s_Hand)."""
        S = self.image_size
        with torch.autocast(vertices.device.type, enabled=False):  # rasterise in the mesh's precision
            dt = vertices.dtype
            return soft_render([(vertices, self.faces, colors.to(dt))], K.to(dt), (S, S), self.settings, self.lights)


class HourglassFPE(nn.Module):
    """g^FPE as a stacked hourglass (Newell, Yang and Deng, ECCV 2016; not in Baek et al., whose
    g_FPE is a CPM): ``(B, 3, S, S) -> CPMOutput`` with f and h at stride 4. Each stack's 21
    heatmaps are one stage of L_Heat (the hourglass's intermediate supervision, as the CPM's
    stages); f is the last stack's features mapped to ``feature_channels`` by a 1x1 block.
    """

    def __init__(self, cfg: DAPoseConfig):
        super().__init__()
        self.net = StackedHourglass(3, cfg.hg_channels, cfg.hg_stacks, cfg.hg_depth, NUM_JOINTS, cfg.norm)
        for head in self.net.heads:  # start near empty heatmaps, as the CPM's stage outputs
            head.weight.data.mul_(0.1)
            head.bias.data.zero_()
        self.project = ConvBlock(cfg.hg_channels, cfg.feature_channels, 1, 1, cfg.norm)
        self.downsample = 4

    def forward(self, x: Tensor) -> CPMOutput:
        """x (B, 3, S, S) -> f (B, feature_channels, S/4, S/4), h and every stack's heatmaps (B, 21, S/4, S/4)."""
        out = self.net(x)
        return CPMOutput(features=self.project(out.features), heatmaps=out.heads[-1], stages=list(out.heads))


def build_fpe(cfg: DAPoseConfig) -> nn.Module:
    """g^FPE of ``cfg.fpe_backbone``: Baek et al.'s CPM or the :class:`HourglassFPE`."""
    if cfg.fpe_backbone == "hourglass":
        return HourglassFPE(cfg)
    return ConvolutionalPoseMachine(
        3, NUM_JOINTS, cfg.fpe_widths, cfg.fpe_convs_per_level, cfg.feature_channels, cfg.cpm_stages,
        cfg.cpm_channels, cfg.cpm_depth, cfg.cpm_kernel, cfg.norm)


class HandImageGenerator(nn.Module):
    """g^GAN: (f, h, f', h') -> refined hand-only image x'' (Sec. 3.3), an encoder-decoder
    (CycleGAN-style, [85, 23]) from the concatenated 1/8-resolution maps (the hourglass backbone's:
    1/4) of x and x' to the image."""

    def __init__(self, cfg: DAPoseConfig):
        super().__init__()
        c = 2 * (cfg.feature_channels + NUM_JOINTS)
        self.net = EncoderDecoder(c, 3, cfg.gan_base, cfg.gan_down, cfg.gan_residual, upsample=cfg.downsample.bit_length() - 1,
                                  norm=cfg.norm)

    def forward(self, f: Tensor, h: Tensor, f2: Tensor, h2: Tensor) -> Tensor:
        """Four (B, ., s, s) maps -> (B, 3, S, S) image in [0, 1] (S = s * cfg.downsample)."""
        return self.net(torch.cat([f, h, f2, h2], 1))


@dataclass
class DAPoseOutput:
    """One training pass of :class:`DAPoseNet` (Fig. 2). Entries of the x' and x'' branches are
    None when the pass stopped after x (the warm-up of Sec. 3.4).

    Attributes:
        fpe: g_FPE(x): features f, heatmaps h and every CPM stage.
        mesh: g_MR's mesh m and joints y from (f, h).
        colors: (B, F, 3) texture t = g_Tex(f, h).
        render: g_NR(m, t), whose ``rgb`` is x' (B, 3, S, S).
        fpe_prime: g_FPE(x'): f', h'.
        mesh_prime: g_HME on (f', h'): the joints of x' for L_Pos.
        x_dprime: (B, 3, S, S) x'' = g_GAN(f, h, f', h').
        fpe_dprime: g_FPE(x'').
        silhouette: (B, 1, S/d, S/d) soft silhouette of m with its geometry attached (d =
            ``silhouette_downsample``; only when ``w_silhouette > 0``).
    """

    fpe: CPMOutput
    mesh: HandMesh
    colors: Tensor | None = None
    render: SoftRender | None = None
    fpe_prime: CPMOutput | None = None
    mesh_prime: HandMesh | None = None
    x_dprime: Tensor | None = None
    fpe_dprime: CPMOutput | None = None
    silhouette: Tensor | None = None

    @property
    def x_prime(self) -> Tensor | None:
        """(B, 3, S, S) the rendered hand-only image x'."""
        return None if self.render is None else self.render.rgb


class DAPoseNet(nn.Module):
    """The generator side of Baek et al.: g_FPE, g_HME (+ g_MANO, g_Reg), g_Tex, g_NR and g_GAN.

    Args:
        cfg: :class:`DAPoseConfig`.
    """

    def __init__(self, cfg: DAPoseConfig):
        super().__init__()
        self.cfg = cfg
        self.fpe = build_fpe(cfg)
        self.hme = HandMeshEstimator(cfg)
        faces = self.hme.hand.faces
        self.tex = TextureEstimator(cfg, int(faces.shape[0]))
        self.nr = NeuralRenderer(cfg, faces)
        self.gan = HandImageGenerator(cfg)

    def mesh_renderer(self, fpe: CPMOutput, K: Tensor, texture: bool = True) -> tuple[HandMesh, Tensor | None, SoftRender | None]:
        """g^MR: (f, h) -> (mesh m with joints y, colours t, render x'); colours and render only with ``texture``."""
        mesh = self.hme.decode(self.hme(fpe.features, fpe.heatmaps), K, self.cfg.image_size)
        if not texture:
            return mesh, None, None
        colors = self.tex(fpe.features, fpe.heatmaps)
        verts = mesh.vertices if self.cfg.render_geometry_grad else mesh.vertices.detach()
        return mesh, colors, self.nr(verts, colors, K)

    def forward(self, x: Tensor, K: Tensor, full: bool = True) -> DAPoseOutput:
        """The training pass of Fig. 2.

        Args:
            x: (B, 3, S, S) input images in [0, 1].
            K: (B, 3, 3) intrinsics of the crops.
            full: run the x' and x'' branches (False: only g_FPE and g_HME on x, the warm-up).

        Returns:
            :class:`DAPoseOutput`.
        """
        check_inputs(x, K, self.cfg.image_size)
        fpe = self.fpe(x)
        if not full:
            mesh = self.hme.decode(self.hme(fpe.features, fpe.heatmaps), K, self.cfg.image_size)
            return DAPoseOutput(fpe=fpe, mesh=mesh)
        mesh, colors, render = self.mesh_renderer(fpe, K)
        fpe_p = self.fpe(render.rgb)
        mesh_p = self.hme.decode(self.hme(fpe_p.features, fpe_p.heatmaps), K, self.cfg.image_size)
        x2 = self.gan(fpe.features, fpe.heatmaps, fpe_p.features, fpe_p.heatmaps)
        fpe_pp = self.fpe(x2)
        sil = None
        if self.cfg.w_silhouette > 0:
            d = self.cfg.silhouette_downsample
            sil = (render.silhouette if d == 1 and self.cfg.render_geometry_grad
                   else self.nr.silhouette(mesh.vertices, K, d))
        return DAPoseOutput(fpe=fpe, mesh=mesh, colors=colors, render=render, fpe_prime=fpe_p, mesh_prime=mesh_p,
                            x_dprime=x2, fpe_dprime=fpe_pp, silhouette=sil)


def build_discriminators(cfg: DAPoseConfig) -> tuple[PatchDiscriminator, PatchDiscriminator]:
    """d1^GAN (real hand-only vs synthesised) and d2^GAN (hand-only vs HOI), PatchGAN discriminators
    whose mean patch logit is the ``X -> R`` score of Table 1."""
    return (PatchDiscriminator(3, cfg.disc_base, cfg.disc_layers, cfg.norm),
            PatchDiscriminator(3, cfg.disc_base, cfg.disc_layers, cfg.norm))
