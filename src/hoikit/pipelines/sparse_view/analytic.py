"""An analytic hand-object scene with the interface of the neural ``HOIScene`` (the online stage of
Qu et al., ICCV 2023).

The hand is a union of tapered capsules around the 20 bones of the HALO-style skeleton
(:func:`hoikit.hand.kinematics.forward_kinematics`, Qu et al., A.3-A.5) plus three palm webs
between neighbouring knuckles, joined by the smooth minimum ``-k log sum_i exp(-d_i / k)``
(log-sum-exp; within ``k log 2`` of the exact union where two capsules meet). A tapered capsule
around the segment ``a -> b`` with radii ``r_a``, ``r_b`` has ``d(x) = |x - a - h (b - a)| - (r_a + h
(r_b - r_a))``, ``h = clamp((x - a).(b - a) / |b - a|^2, 0, 1)`` (exact for equal radii). Colours are
per finger (darker towards the tip), blended between capsules with softmax weights of ``-d``.

The object is a sphere, rounded box, capsule (along its z axis) or a sampled SDF grid of a mesh
(trilinear), in the object frame ``x_o = (x - T) R`` (``x = x_o R^T + T``, R from the 6D rotation of
Zhou et al. 2019), with a smooth colour pattern ``c + a sin(2 pi x_o / period)`` (channel i uses
coordinate i) so that its rotation can be seen even when its shape is symmetric.

Both fields render together through :func:`hoikit.render.volume.render_sdf_fields` (NeuS, with
empty-space skipping over per-field boxes). The scene is the ground truth of the fitting tests (a
known pose rendered from known cameras) and the fallback scene of ``hoikit fit sparse-view``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as Fn
from torch import Tensor, nn

from ...geometry.rotations import rotation_6d_to_matrix
from ...hand.kinematics import BONE_PARENT_JOINT, forward_kinematics
from ...render.volume import VolumeRenderOutput, render_sdf_fields
from .scene import HandPose, ObjectPose

__all__ = ["AnalyticSceneConfig", "AnalyticHOIScene", "JOINT_RADII", "FINGER_COLORS", "PALM_WEBS", "capsule_sdf",
           "smooth_min"]

#: Radius of the capsules at each of the 21 joints (metres), keypoint order.
JOINT_RADII: tuple[float, ...] = (
    0.020, 0.015, 0.012, 0.010, 0.0085,
    0.0105, 0.0095, 0.0085, 0.0075,
    0.0105, 0.0095, 0.0085, 0.0075,
    0.010, 0.009, 0.008, 0.007,
    0.0095, 0.008, 0.007, 0.0065,
)
#: Extra capsules between neighbouring knuckles (index-middle, middle-ring, ring-little MCPs).
PALM_WEBS: tuple[tuple[int, int], ...] = ((5, 9), (9, 13), (13, 17))
#: Albedo of the palm and of the five fingers (thumb..little).
FINGER_COLORS: tuple[tuple[float, float, float], ...] = (
    (0.85, 0.66, 0.55), (0.85, 0.30, 0.25), (0.30, 0.75, 0.35), (0.25, 0.40, 0.85), (0.85, 0.80, 0.25), (0.70, 0.35, 0.80),
)


def capsule_sdf(x: Tensor, a: Tensor, b: Tensor, ra: Tensor, rb: Tensor) -> Tensor:
    """Distance of points to S tapered capsules (see the module docstring).

    Args:
        x: (M, 3) points. a, b: (S, 3) segment ends. ra, rb: (S,) radii at a and b.

    Returns:
        (M, S) signed distances, metres.
    """
    ab = b - a
    ap = x[:, None, :] - a[None]
    h = ((ap * ab).sum(-1) / (ab * ab).sum(-1).clamp_min(1e-12)).clamp(0.0, 1.0)
    q = ap - h[..., None] * ab
    return torch.sqrt((q * q).sum(-1) + 1e-12) - (ra + h * (rb - ra))


def smooth_min(d: Tensor, k: float) -> Tensor:
    """Log-sum-exp smooth minimum over the last axis, ``-k log sum exp(-d / k)``; ``k -> 0`` is ``min``."""
    return -k * torch.logsumexp(-d / k, dim=-1)


@dataclass
class AnalyticSceneConfig:
    """Shape, colour and rendering settings of :class:`AnalyticHOIScene`."""

    object_kind: str = "sphere"
    """'sphere', 'box', 'capsule' or 'grid' (an SDF grid, see :meth:`AnalyticHOIScene.set_object_grid`)."""
    object_size: tuple[float, ...] = (0.035,)
    """sphere: (radius,); box: (half x, half y, half z, rounding); capsule: (half length, radius), metres."""
    object_color: tuple[float, float, float] = (0.35, 0.55, 0.75)
    """Base albedo of the object."""
    object_pattern: float = 0.25
    """Amplitude of the object's colour pattern (0: a plain colour)."""
    pattern_period: float = 0.05
    """Period of the object's colour pattern, metres."""
    hand_colors: tuple[tuple[float, float, float], ...] = FINGER_COLORS
    """Albedo of the palm and the five fingers (6 colours)."""
    level_darkening: float = 0.12
    """Each finger level further from the palm is darker by this fraction."""
    joint_radii: tuple[float, ...] = JOINT_RADII
    """Capsule radius at each joint, metres."""
    palm_webs: bool = True
    """Add the capsules of :data:`PALM_WEBS`."""
    smooth_k: float = 0.003
    """Smooth-minimum scale of the capsule union, metres."""
    color_k: float = 0.003
    """Softmax scale blending the capsules' colours, metres."""
    inv_s: float = 800.0
    """NeuS ``s`` of both fields, per metre (sharpness of the rendered surfaces)."""
    n_samples: int = 32
    """Coarse samples per ray."""
    n_importance: int = 32
    """Up-sampled points per ray."""
    up_steps: int = 2
    """Up-sampling rounds."""
    near: float = 0.01
    """Ray start, metres (samples are taken only inside the fields' boxes)."""
    far: float = 10.0
    """Ray end, metres."""
    box_margin: float = 0.01
    """Margin of the per-field boxes around their surfaces, metres."""


_KINDS = ("sphere", "box", "capsule", "grid")
_SIZES = {"sphere": 1, "box": 4, "capsule": 2}


class AnalyticHOIScene(nn.Module):
    """Analytic hand (capsule skeleton) and object (primitive) with the fitting interface.

    ``render(rays_o, rays_d, hand_pose, object_pose, **kw)``, ``hand_sdf(x, hand_pose)``,
    ``object_sdf(x, object_pose)`` as the neural ``HOIScene``; ``object_points`` (P, 3) are points on
    the object's surface in its own frame (the fixed ``V_o`` of Qu et al., A.6).

    Args:
        config: :class:`AnalyticSceneConfig`.
        dtype: floating dtype of the buffers.
    """

    def __init__(self, config: AnalyticSceneConfig | None = None, dtype: torch.dtype = torch.float32):
        super().__init__()
        c = config or AnalyticSceneConfig()
        if c.object_kind not in _KINDS:
            raise ValueError(f"object_kind must be one of {_KINDS}, got {c.object_kind!r}")
        if c.object_kind != "grid" and len(c.object_size) != _SIZES[c.object_kind]:
            raise ValueError(f"object_size of a {c.object_kind} must have {_SIZES[c.object_kind]} values, got {c.object_size}")
        if len(c.joint_radii) != 21 or len(c.hand_colors) != 6:
            raise ValueError(f"need 21 joint radii and 6 hand colours, got {len(c.joint_radii)} and {len(c.hand_colors)}")
        self.config = c
        segs = [(p, i + 1) for i, p in enumerate(BONE_PARENT_JOINT)] + (list(PALM_WEBS) if c.palm_webs else [])
        self.register_buffer("seg_a", torch.tensor([s[0] for s in segs]), persistent=False)
        self.register_buffer("seg_b", torch.tensor([s[1] for s in segs]), persistent=False)
        self.register_buffer("joint_radii", torch.tensor(c.joint_radii, dtype=dtype))
        cols = []
        for i, (_, ch) in enumerate(segs):
            if i >= 20 or i % 4 == 0:  # level-0 bones and webs: the palm
                cols.append(c.hand_colors[0])
            else:
                lvl = i % 4
                cols.append(tuple(v * (1.0 - c.level_darkening * (lvl - 1)) for v in c.hand_colors[1 + i // 4]))
        self.register_buffer("seg_colors", torch.tensor(cols, dtype=dtype))
        self.register_buffer("object_color", torch.tensor(c.object_color, dtype=dtype))
        self.grid: Tensor | None = None
        self.grid_box: Tensor | None = None
        self._object_points: Tensor | None = None

    # ------------------------------------------------------------------ object grid
    def set_object_grid(self, vertices, faces, resolution: int = 48, padding: float = 0.01) -> AnalyticHOIScene:
        """Make the object the exact signed distance of a closed mesh (object frame, metres), sampled
        on a ``resolution^3`` grid over its box grown by ``padding`` and interpolated trilinearly
        (libigl's point-to-triangle distances, :func:`hoikit.metrics.contact.signed_distance`)."""
        from ...metrics.contact import signed_distance

        v = np.asarray(torch.as_tensor(vertices).detach().cpu(), np.float64)
        f = np.asarray(torch.as_tensor(faces).detach().cpu(), np.int64)
        lo, hi = v.min(0) - padding, v.max(0) + padding
        ax = [np.linspace(lo[i], hi[i], resolution) for i in range(3)]
        pts = np.stack(np.meshgrid(*ax, indexing="ij"), -1).reshape(-1, 3)
        sd = signed_distance(pts, v, f, allow_open=True).reshape(resolution, resolution, resolution)
        dt = self.joint_radii.dtype
        self.grid = torch.as_tensor(sd, dtype=dt)
        self.grid_box = torch.as_tensor(np.stack([lo, hi]), dtype=dt)
        self.config.object_kind = "grid"
        self._object_points = torch.as_tensor(v, dtype=dt)
        return self

    @classmethod
    def for_views(cls, views, object_vertices=None, object_faces=None, resolution: int = 40,
                  config: AnalyticSceneConfig | None = None) -> AnalyticHOIScene:
        """A fallback scene for observed views (no trained model): plain colours, the mean observed
        colour inside the hand and the object masks; the object from its mesh (object frame) when
        given (an SDF grid), else the config's primitive.

        Args:
            views: :class:`.views.ObservedViews` with rgb and masks.
            object_vertices, object_faces: optional object mesh, object frame, metres.
            resolution: grid size of the object's SDF.
            config: base settings.
        """
        c = config or AnalyticSceneConfig()

        def mean_colour(m):
            w = m.expand_as(views.rgb)
            n = float(m.sum())
            return tuple(float(x) for x in ((views.rgb * w).sum((0, 2, 3)) / n)) if n > 0 else None

        ch, co = mean_colour(views.mask_hand), mean_colour(views.mask_object)
        from dataclasses import replace as _replace

        c = _replace(c, hand_colors=(ch,) * 6 if ch else c.hand_colors, object_color=co or c.object_color,
                     object_pattern=0.0, level_darkening=0.0)
        scene = cls(c, dtype=views.K.dtype)
        if object_vertices is not None:
            scene.set_object_grid(object_vertices, object_faces, resolution)
        return scene

    # ------------------------------------------------------------------ hand
    def hand_joints(self, hand_pose: HandPose) -> Tensor:
        """(21, 3) joints of the pose, world frame (forward kinematics, Qu et al., A.3)."""
        th, L = hand_pose.theta, hand_pose.L
        if th.shape != (36,) or L.shape != (20,):
            raise ValueError(f"hand_pose must hold theta (36,) and L (20,), got {tuple(th.shape)} and {tuple(L.shape)}")
        return forward_kinematics(th[None], L[None]).joints[0]

    def _hand_dist(self, x: Tensor, J: Tensor) -> Tensor:
        r = self.joint_radii.to(J)
        return capsule_sdf(x, J[self.seg_a], J[self.seg_b], r[self.seg_a], r[self.seg_b])

    def hand_sdf(self, x: Tensor, hand_pose: HandPose) -> Tensor:
        """(M,) signed distance of points x (M, 3) to the capsule hand, metres."""
        _check_points(x)
        return smooth_min(self._hand_dist(x, self.hand_joints(hand_pose).to(x)), self.config.smooth_k)

    def hand_field(self, hand_pose: HandPose, joints: Tensor | None = None):
        """The hand as a renderer field ``(x, d) -> (sdf, rgb)`` (with an ``sdf(x, d)`` shortcut)."""
        J = self.hand_joints(hand_pose) if joints is None else joints
        k, kc = self.config.smooth_k, self.config.color_k
        scene = self

        class _Field:
            def __call__(self, x, d):
                dist = scene._hand_dist(x, J.to(x))
                w = torch.softmax(-dist / kc, dim=-1)
                return smooth_min(dist, k), w @ scene.seg_colors.to(x)

            def sdf(self, x, d=None):
                return smooth_min(scene._hand_dist(x, J.to(x)), k)

        return _Field()

    # ------------------------------------------------------------------ object
    def _to_object(self, x: Tensor, object_pose: ObjectPose) -> Tensor:
        if object_pose.rot6d.shape != (6,) or object_pose.T.shape != (3,):
            raise ValueError(f"object_pose must hold rot6d (6,) and T (3,), got {tuple(object_pose.rot6d.shape)} "
                             f"and {tuple(object_pose.T.shape)}")
        R = rotation_6d_to_matrix(object_pose.rot6d.to(x)[None])[0]
        return (x - object_pose.T.to(x)) @ R

    def _object_sdf_local(self, xo: Tensor) -> Tensor:
        c = self.config
        s = c.object_size
        if c.object_kind == "sphere":
            return xo.norm(dim=-1) - s[0]
        if c.object_kind == "box":
            h = torch.tensor(s[:3], dtype=xo.dtype, device=xo.device) - s[3]
            q = xo.abs() - h
            out = torch.sqrt((q.clamp_min(0.0) ** 2).sum(-1) + 1e-12) + q.amax(-1).clamp_max(0.0)
            return out - s[3]
        if c.object_kind == "capsule":
            z = xo[:, 2].clamp(-s[0], s[0])
            q = xo - torch.stack([torch.zeros_like(z), torch.zeros_like(z), z], -1)
            return torch.sqrt((q * q).sum(-1) + 1e-12) - s[1]
        if self.grid is None:
            raise ValueError("object_kind 'grid' needs set_object_grid(vertices, faces) first")
        box = self.grid_box.to(xo)
        u = (xo - box[0]) / (box[1] - box[0]) * 2.0 - 1.0
        uc = u.clamp(-1.0, 1.0)
        g = self.grid.to(xo)[None, None]  # (1, 1, X, Y, Z): grid_sample reads (x, y, z) as (W, H, D)
        val = Fn.grid_sample(g.permute(0, 1, 4, 3, 2), uc[None, None, None], mode="bilinear", align_corners=True)
        val = val.reshape(-1)
        outside = (u - uc) * (box[1] - box[0]) / 2.0
        return val + torch.sqrt((outside * outside).sum(-1) + 1e-12) - 1e-6

    def object_sdf(self, x: Tensor, object_pose: ObjectPose) -> Tensor:
        """(M,) signed distance of points x (M, 3) to the object, metres."""
        _check_points(x)
        return self._object_sdf_local(self._to_object(x, object_pose))

    def _object_rgb(self, xo: Tensor) -> Tensor:
        c = self.config
        pat = torch.sin(2.0 * math.pi * xo / c.pattern_period)
        return (self.object_color.to(xo) + c.object_pattern * pat).clamp(0.0, 1.0)

    def object_field(self, object_pose: ObjectPose):
        """The object as a renderer field ``(x, d) -> (sdf, rgb)``."""
        scene = self

        class _Field:
            def __call__(self, x, d):
                xo = scene._to_object(x, object_pose)
                return scene._object_sdf_local(xo), scene._object_rgb(xo)

            def sdf(self, x, d=None):
                return scene._object_sdf_local(scene._to_object(x, object_pose))

        return _Field()

    def object_radius(self) -> float:
        """Radius of a ball around the object frame's origin that holds the object, metres."""
        c = self.config
        s = c.object_size
        if c.object_kind == "sphere":
            return float(s[0])
        if c.object_kind == "box":
            return float(math.sqrt(s[0] ** 2 + s[1] ** 2 + s[2] ** 2))
        if c.object_kind == "capsule":
            return float(s[0] + s[1])
        if self.grid_box is None:
            raise ValueError("object_kind 'grid' needs set_object_grid(vertices, faces) first")
        return float(self.grid_box.abs().amax(0).norm())

    @property
    def object_points(self) -> Tensor:
        """(P, 3) points on the object surface, object frame (mesh vertices for a grid object)."""
        if self._object_points is None:
            self._object_points = _primitive_points(self.config, self.joint_radii.dtype)
        return self._object_points

    # ------------------------------------------------------------------ rendering
    def bounds(self, joints: Tensor, object_pose: ObjectPose) -> list[Tensor]:
        """Per-field (2, 3) boxes: the joints' box grown by the largest radius, the object's ball."""
        m = self.config.box_margin
        J = joints.detach()
        rh = float(self.joint_radii.max()) + m
        hb = torch.stack([J.amin(0) - rh, J.amax(0) + rh])
        T = object_pose.T.detach().to(J)
        ro = self.object_radius() + m
        return [hb, torch.stack([T - ro, T + ro])]

    def render(self, rays_o: Tensor, rays_d: Tensor, hand_pose: HandPose, object_pose: ObjectPose,
               **kw) -> VolumeRenderOutput:
        """Render both fields along the rays (keyword arguments override the config's
        ``inv_s``, ``n_samples``, ``n_importance``, ``up_steps``, ``near``, ``far`` and pass
        ``background`` / ``generator`` to :func:`hoikit.render.volume.render_sdf_fields`)."""
        c = self.config
        J = self.hand_joints(hand_pose).to(rays_o)
        opts = dict(inv_s=c.inv_s, n_samples=c.n_samples, n_importance=c.n_importance, up_steps=c.up_steps,
                    near=c.near, far=c.far)
        opts.update(kw)
        opts.setdefault("bounds", self.bounds(J, object_pose))
        inv_s = opts.pop("inv_s")
        return render_sdf_fields(rays_o, rays_d, [self.hand_field(hand_pose, J), self.object_field(object_pose)],
                                 inv_s, **opts)


def _check_points(x: Tensor) -> None:
    if not isinstance(x, Tensor) or x.dim() != 2 or x.shape[1] != 3:
        raise ValueError(f"x must be a (M, 3) tensor, got {tuple(getattr(x, 'shape', ()))}")


def _primitive_points(c: AnalyticSceneConfig, dtype) -> Tensor:
    """About 500 points on a primitive's surface (object frame): a Fibonacci sphere pushed onto it."""
    n = 500
    i = torch.arange(n, dtype=torch.float64) + 0.5
    phi = torch.acos(1 - 2 * i / n)
    th = math.pi * (1 + 5 ** 0.5) * i
    u = torch.stack([torch.cos(th) * torch.sin(phi), torch.sin(th) * torch.sin(phi), torch.cos(phi)], -1)
    scene = AnalyticHOIScene(AnalyticSceneConfig(object_kind=c.object_kind, object_size=c.object_size), torch.float64)
    p = u * scene.object_radius()
    for _ in range(30):  # project onto the zero level set along the SDF gradient
        p = p.detach().requires_grad_(True)
        s = scene._object_sdf_local(p)
        (g,) = torch.autograd.grad(s.sum(), p)
        p = p - s[:, None] * g / g.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    return p.detach().to(dtype)
