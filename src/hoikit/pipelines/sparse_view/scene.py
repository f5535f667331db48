"""A hand-object scene of neural fields, posed and volume-rendered (Qu et al., ICCV 2023, Sec. 3, A.5-A.6).

:class:`HOIScene` holds a hand field (:class:`~.fields.HandField` or the density baseline
:class:`~.fields.DensityHandField`) and an object field (:class:`~.fields.ObjectField`), either may
be absent, and renders them together with :func:`hoikit.render.volume.render_sdf_fields` for a
:class:`HandPose` (``theta (36,)``, ``L (20,)``, Qu et al., A.5) and an :class:`ObjectPose` (6D
rotation and translation, A.5: 9 parameters). Each field's renderer bounds come from its pose:
the hand's joints' box grown by ``hand_margin`` (the skin, the palm and the wrist stay within
3.5 cm of the joints' box on hoikit's hand), the object's frame box moved by its pose.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch
from torch import Tensor, nn

from ...geometry.rotations import matrix_to_rotation_6d, rotation_6d_to_matrix
from ...render.volume import VolumeRenderOutput, camera_rays, render_sdf_fields
from .embedding import posed_kinematics
from .fields import DensityHandField, HandField, ObjectField

__all__ = ["HandPose", "ObjectPose", "HOIScene", "RenderedViews", "render_views"]


@dataclass
class HandPose:
    """A hand pose of Qu et al., A.5: ``theta (36,)`` (6D palm rotation, wrist translation, 27 angles)
    and the fixed bone lengths ``L (20,)``, metres."""

    theta: Tensor
    L: Tensor

    def __post_init__(self):
        if self.theta.shape != (36,) or self.L.shape != (20,):
            raise ValueError(f"HandPose needs theta (36,) and L (20,), got {tuple(self.theta.shape)} and {tuple(self.L.shape)}")

    def joints(self) -> Tensor:
        """(21, 3) world joints of the pose."""
        return posed_kinematics(self.theta, self.L).joints[0]


@dataclass
class ObjectPose:
    """An object pose of Qu et al., A.5: ``rot6d (6,)`` (Zhou et al. 2019, the first two columns of
    ``R``) and ``T (3,)``, object -> world ``x = R x_o + T``."""

    rot6d: Tensor
    T: Tensor

    def __post_init__(self):
        if self.rot6d.shape != (6,) or self.T.shape != (3,):
            raise ValueError(f"ObjectPose needs rot6d (6,) and T (3,), got {tuple(self.rot6d.shape)} and {tuple(self.T.shape)}")

    @property
    def R(self) -> Tensor:
        """(3, 3) rotation."""
        return rotation_6d_to_matrix(self.rot6d[None])[0]

    @classmethod
    def from_matrix(cls, R: Tensor, T: Tensor) -> ObjectPose:
        return cls(matrix_to_rotation_6d(R[None])[0], T)


class _Posed:
    """A field bound to a pose: the renderer's ``(x, d) -> (value, rgb)`` and ``sdf(x)``."""

    def __init__(self, field: nn.Module, *pose: Tensor, density: bool = False):
        self.field, self.pose, self.density = field, pose, density

    def __call__(self, x: Tensor, d: Tensor) -> tuple[Tensor, Tensor]:
        out = self.field(x, d, *self.pose)
        return out.sdf, out.rgb

    def sdf(self, x: Tensor) -> Tensor:
        if self.density:
            return self.field.density(x, *self.pose)
        return self.field.sdf(x, *self.pose)


class HOIScene(nn.Module):
    """Hand and object fields rendered together (module docstring).

    Args:
        hand: the hand field, or None.
        obj: the object field, or None.
        hand_margin: growth of the joints' box into the hand's renderer bounds, metres.
        object_margin: growth of the object's box, metres.
    """

    def __init__(self, hand: HandField | DensityHandField | None = None, obj: ObjectField | None = None,
                 hand_margin: float = 0.035, object_margin: float = 0.01):
        super().__init__()
        if hand is None and obj is None:
            raise ValueError("a scene needs a hand field, an object field or both")
        self.hand, self.obj = hand, obj
        self.hand_margin, self.object_margin = hand_margin, object_margin

    @property
    def hand_is_density(self) -> bool:
        return isinstance(self.hand, DensityHandField)

    def hand_bounds(self, hand_pose: HandPose) -> Tensor:
        """(2, 3) world box of the hand: its joints' box grown by ``hand_margin``."""
        J = hand_pose.joints().detach()
        return torch.stack([J.min(0).values - self.hand_margin, J.max(0).values + self.hand_margin])

    def object_bounds(self, object_pose: ObjectPose) -> Tensor:
        """(2, 3) world box of the object under its pose."""
        return self.obj.world_bounds(object_pose.R.detach(), object_pose.T.detach(), self.object_margin)

    def fields(self, hand_pose: HandPose | None, object_pose: ObjectPose | None):
        """``(fields, bounds, inv_s, kinds, slots)`` for the renderer; ``slots`` maps each to 0 (hand) or 1 (object)."""
        fields, bounds, inv_s, kinds, slots = [], [], [], [], []
        if self.hand is not None and hand_pose is not None:
            dens = self.hand_is_density
            fields.append(_Posed(self.hand, hand_pose.theta, hand_pose.L, density=dens))
            bounds.append(self.hand_bounds(hand_pose))
            inv_s.append(torch.zeros(()) if dens else self.hand.inv_s)
            kinds.append("density" if dens else "sdf")
            slots.append(0)
        if self.obj is not None and object_pose is not None:
            fields.append(_Posed(self.obj, object_pose.R, object_pose.T))
            bounds.append(self.object_bounds(object_pose))
            inv_s.append(self.obj.inv_s)
            kinds.append("sdf")
            slots.append(1)
        if not fields:
            raise ValueError("nothing to render: give the pose of a field the scene holds")
        return fields, bounds, inv_s, kinds, slots

    def render(self, rays_o: Tensor, rays_d: Tensor, hand_pose: HandPose | None = None, object_pose: ObjectPose | None = None,
               *, skip: bool = True, near: float = 0.01, far: float = 10.0, **render_kw) -> VolumeRenderOutput:
        """Render the posed fields along rays ``(N, 3)``.

        Args:
            rays_o, rays_d: world rays, unit directions.
            hand_pose, object_pose: poses of the fields to draw (None: leave that field out).
            skip: empty-space skipping with the pose-derived bounds (else dense over [near, far]).
            near, far: ray interval, metres.
            render_kw: further :func:`render_sdf_fields` arguments (n_samples, n_importance,
                up_steps, background, generator, up_inv_s).

        Returns:
            :class:`VolumeRenderOutput` whose ``field_opacity`` is (N, 2): hand, object (0 for an
            absent field).
        """
        fields, bounds, inv_s, kinds, slots = self.fields(hand_pose, object_pose)
        dev = rays_o.device
        inv_s = [s.to(dev) for s in inv_s]
        out = render_sdf_fields(rays_o, rays_d, fields, inv_s, near=near, far=far, bounds=[b.to(dev) for b in bounds] if skip else None,
                                kinds=kinds, **render_kw)
        fop = torch.zeros(rays_o.shape[0], 2, dtype=out.opacity.dtype, device=dev)
        fop = fop.index_copy(1, torch.tensor(slots, device=dev), out.field_opacity)
        out.field_opacity = fop
        return out

    def hand_sdf(self, x: Tensor, hand_pose: HandPose) -> Tensor:
        """(M,) hand SDF at world points ``x (M, 3)``, metres (differentiable in x and the pose)."""
        if self.hand is None:
            raise ValueError("this scene has no hand field")
        if self.hand_is_density:
            raise ValueError("the density hand (A-NeRF baseline) has no SDF; fit it without the interaction loss")
        return self.hand.sdf(x, hand_pose.theta, hand_pose.L)

    def object_sdf(self, x: Tensor, object_pose: ObjectPose) -> Tensor:
        """(M,) object SDF at world points ``x (M, 3)``, metres."""
        if self.obj is None:
            raise ValueError("this scene has no object field")
        return self.obj.sdf(x, object_pose.R, object_pose.T)


@dataclass
class RenderedViews:
    """Images of :func:`render_views` for ``V`` cameras.

    Attributes:
        rgb: (V, 3, H, W) in [0, 1].
        mask: (V, 1, H, W) soft mask (opacity).
        depth: (V, 1, H, W) camera z, metres (0 where nothing is drawn).
        hand_mask, object_mask: (V, 1, H, W) per-field soft masks.
    """

    rgb: Tensor
    mask: Tensor
    depth: Tensor
    hand_mask: Tensor
    object_mask: Tensor


def render_views(scene: HOIScene, hand_pose: HandPose | None, object_pose: ObjectPose | None, K: Tensor,
                 cam_to_world: Tensor, H: int, W: int, *, chunk: int = 4096, background: Tensor | float = 0.0,
                 on_view: Callable[[], None] | None = None, **render_kw) -> RenderedViews:
    """Render full images of the scene from cameras, without autograd, in ray chunks.

    Args:
        scene: the scene.
        hand_pose, object_pose: the poses (None leaves the field out).
        K: (V, 3, 3) or (3, 3) intrinsics; cam_to_world: (V, 4, 4) or (4, 4).
        H, W: image size.
        chunk: rays per renderer call.
        background: background colour ((3,) or a grey level).
        on_view: called after each view is rendered (progress).
        render_kw: :meth:`HOIScene.render` options.

    Returns:
        :class:`RenderedViews`.
    """
    K = K[None] if K.dim() == 2 else K
    c2w = cam_to_world[None] if cam_to_world.dim() == 2 else cam_to_world
    if K.shape[1:] != (3, 3) or c2w.shape[1:] != (4, 4) or K.shape[0] != c2w.shape[0]:
        raise ValueError(f"expected K (V, 3, 3) and cam_to_world (V, 4, 4), got {tuple(K.shape)} and {tuple(c2w.shape)}")
    bg = torch.as_tensor(background, dtype=K.dtype, device=K.device).expand(3)
    outs = []
    with torch.no_grad():
        for v in range(K.shape[0]):
            o, d = camera_rays(K[v], c2w[v], H, W)
            parts = [scene.render(o[i:i + chunk], d[i:i + chunk], hand_pose, object_pose, background=bg, **render_kw)
                     for i in range(0, o.shape[0], chunk)]
            cat = lambda name: torch.cat([getattr(p, name) for p in parts])  # noqa: E731
            zdir = (d @ c2w[v, :3, :3])[:, 2]  # ray direction's camera z
            outs.append((cat("rgb"), cat("opacity"), cat("depth") * zdir, cat("field_opacity")))
            if on_view is not None:
                on_view()
    img = lambda x: x.reshape(H, W, -1).permute(2, 0, 1)  # noqa: E731
    rgb = torch.stack([img(o[0]) for o in outs]).clamp(0, 1)
    mask = torch.stack([img(o[1][:, None]) for o in outs])
    depth = torch.stack([img(o[2][:, None]) for o in outs])
    fo = torch.stack([img(o[3]) for o in outs])
    return RenderedViews(rgb=rgb, mask=mask, depth=depth, hand_mask=fo[:, :1], object_mask=fo[:, 1:])
