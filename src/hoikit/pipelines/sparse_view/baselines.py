"""Baselines of the pose-fitting comparison of Qu et al. (ICCV 2023; Table 1, supplement B.1).

- :func:`fit_mesh_silhouette`, the "parametric model" baseline ("I2L+CP+Mesh Fitting"): the
  hoikit HandModel mesh (MANO-like; no texture, so no colour loss, as in B.1: "the mask loss is the
  main loss for pose optimization with MANO") and the fixed object mesh are fitted to the
  observed hand and object masks through the differentiable soft rasteriser
  (:func:`hoikit.render.soft.soft_render`, SoftRas, Liu et al. 2019). The hand is drawn pure red and
  the object pure green, unshaded, over black, so the red and green channels of the soft render are
  the soft *visible* masks of hand and object (occlusion comes from SoftRas' depth aggregation).
  The loss is ``mean |red - mask_hand| + mean |green - mask_object|`` plus the same pose prior
  as the SDF fitting (joints and object vertices near the initialisation) and the HandModel's
  anatomical limit penalty. It starts from the HandModel fitted to the initial joints
  (:func:`hoikit.hand.fitting.fit_to_keypoints`), so both methods start from the same skeleton.
- :func:`fit_scene_baseline`: the density-model ("LT+CP+A-NeRF") baseline runs the online fitting
  with any scene — e.g. a ``HOIScene`` whose hand is the density field ``DensityHandField``; a
  scene without a hand SDF is fitted without the interaction loss.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import torch
from torch import Tensor

from ...geometry.rotations import rotation_6d_to_matrix
from ...hand import HandModel
from ...hand.fitting import KeypointFitConfig as HandFitConfig
from ...hand.fitting import fit_to_keypoints
from ...render.soft import SoftRasterSettings, soft_render
from .fit import FitConfig, FitResult, fit_frame
from .fit_losses import pose_loss
from .scene import HandPose, ObjectPose
from .views import ObservedViews

__all__ = ["MeshFitConfig", "MeshFitResult", "fit_mesh_silhouette", "render_mesh_masks", "fit_scene_baseline",
           "hand_model_from_joints"]


@dataclass
class MeshFitConfig:
    """Settings of :func:`fit_mesh_silhouette`."""

    iterations: int = 60
    """Adam steps."""
    lr: float = 0.02
    """Learning rate of the axis-angle pose and the object's 6D rotation (radians)."""
    lr_translation: float = 0.002
    """Learning rate of the hand's and the object's translation (metres)."""
    lr_decay: float = 0.1
    """Exponential decay of the learning rates to ``lr * lr_decay`` over the steps."""
    sigma: float = 0.5
    """SoftRas sharpness at the first step, pixels^2 (wide edges reach far from the silhouette)."""
    sigma_end: float = 0.02
    """SoftRas sharpness at the last step: sigma anneals geometrically (coarse to fine), because
    the union of many small faces' soft coverages inflates a dense mesh's silhouette by about
    sqrt(sigma) pixels (measured on the built-in hand: +16 % area at 0.1, +3 % at 0.01)."""
    w_pose_hand: float = 20.0
    """Weight of the mean squared joint offset from the initialisation, per m^2."""
    w_pose_object: float = 20.0
    """Weight of the mean squared object-vertex offset from the initialisation, per m^2."""
    w_limits: float = 0.05
    """Weight of the HandModel's anatomical limit penalty (radians^2)."""
    fit_object: bool = True
    """Optimise the object pose too."""
    init_steps: int = 30
    """Levenberg-Marquardt steps fitting the HandModel to the initial joints."""


@dataclass
class MeshFitResult:
    """Result of :func:`fit_mesh_silhouette` (world frame, metres).

    Attributes:
        pose: (48,) axis-angle, shape: (10,), trans: (3,) HandModel parameters.
        joints: (21, 3), vertices: (778, 3) fitted hand. init_joints: (21, 3) the model fitted to the init.
        object_pose: fitted :class:`ObjectPose`; object_R (3, 3), object_t (3,).
        history: per step ``{"total", "hand_mask", "object_mask", "pose", "limits"}``.
        seconds: wall time.
    """

    pose: Tensor
    shape: Tensor
    trans: Tensor
    joints: Tensor
    vertices: Tensor
    init_joints: Tensor
    object_pose: ObjectPose
    object_R: Tensor
    object_t: Tensor
    history: list[dict] = field(default_factory=list)
    seconds: float = 0.0


def hand_model_from_joints(model: HandModel, joints: Tensor, steps: int = 30) -> dict:
    """HandModel ``{"pose" (1, 48), "shape" (1, 10), "trans" (1, 3)}`` fitted to (21, 3) joints (LM)."""
    fit = fit_to_keypoints(model, keypoints_3d=joints[None].to(model.v_template.dtype),
                           config=HandFitConfig(steps=steps, optimizer="lm"))
    return {"pose": fit.pose, "shape": fit.shape, "trans": fit.trans}


def render_mesh_masks(hand_vertices: Tensor, hand_faces: Tensor, object_vertices: Tensor, object_faces: Tensor,
                      views: ObservedViews, sigma: float = 0.1) -> tuple[Tensor, Tensor]:
    """Soft visible masks ``(hand (V, H, W), object (V, H, W))`` of two world-frame meshes in every view
    (``sigma``: SoftRas sharpness, pixels^2)."""
    H, W = views.image_size
    cam = lambda x: x[None] @ views.cam_R.transpose(1, 2) + views.cam_t[:, None]  # noqa: E731
    dt = hand_vertices.dtype
    red = torch.tensor([1.0, 0.0, 0.0], dtype=dt).expand(hand_vertices.shape[0], 3)
    green = torch.tensor([0.0, 1.0, 0.0], dtype=dt).expand(object_vertices.shape[0], 3)
    out = soft_render([(cam(hand_vertices), hand_faces, red), (cam(object_vertices), object_faces, green)], views.K.to(dt),
                      (H, W), SoftRasterSettings(sigma=sigma), lights=None, background=(0.0, 0.0, 0.0))
    # SoftRas' colour is the depth-weighted mean colour of the faces covering a pixel (the nearest
    # dominates), its silhouette the coverage: their product splits the coverage between the meshes.
    sil = out.silhouette[:, 0]
    return sil * out.rgb[:, 0], sil * out.rgb[:, 1]


def fit_mesh_silhouette(views: ObservedViews, init_joints: Tensor, init_object: ObjectPose, object_vertices: Tensor,
                        object_faces: Tensor, cfg: MeshFitConfig | None = None, model: HandModel | None = None,
                        side: str = "right") -> MeshFitResult:
    """The parametric-model baseline of Qu et al., B.1 (module docstring).

    Args:
        views: the fitting views (with ``mask_hand`` and ``mask_object``).
        init_joints: (21, 3) initial hand joints, world frame.
        init_object: initial :class:`ObjectPose`.
        object_vertices: (N, 3) object mesh in its own frame; object_faces: (F, 3).
        cfg: :class:`MeshFitConfig`.
        model: the HandModel (default: the built-in one of ``side``).

    Returns:
        :class:`MeshFitResult`.
    """
    cfg = cfg or MeshFitConfig()
    if init_joints.shape != (21, 3):
        raise ValueError(f"init_joints must have shape (21, 3), got {tuple(init_joints.shape)}")
    if object_vertices.dim() != 2 or object_vertices.shape[1] != 3 or object_faces.dim() != 2 or object_faces.shape[1] != 3:
        raise ValueError(f"object mesh must be vertices (N, 3) and faces (F, 3), got {tuple(object_vertices.shape)} "
                         f"and {tuple(object_faces.shape)}")
    t0 = time.perf_counter()
    dt = views.K.dtype
    model = model or HandModel(side=side, dtype=dt)
    init = hand_model_from_joints(model, init_joints, cfg.init_steps)
    pose = init["pose"].clone().requires_grad_(True)
    trans = init["trans"].clone().requires_grad_(True)
    shape = init["shape"].detach()
    orot = init_object.rot6d.detach().clone().requires_grad_(cfg.fit_object)
    otr = init_object.T.detach().clone().requires_grad_(cfg.fit_object)
    Vo = object_vertices.to(dt)
    with torch.no_grad():
        J0 = model(init["pose"], shape, init["trans"]).joints[0]
        V0 = Vo @ rotation_6d_to_matrix(orot[None])[0].T + otr
    groups = [{"params": [pose], "lr": cfg.lr}, {"params": [trans], "lr": cfg.lr_translation}]
    if cfg.fit_object:
        groups += [{"params": [orot], "lr": cfg.lr}, {"params": [otr], "lr": cfg.lr_translation}]
    opt = torch.optim.Adam(groups)
    base = [g["lr"] for g in opt.param_groups]
    mh, mo = views.mask_hand[:, 0], views.mask_object[:, 0]
    history = []
    for it in range(cfg.iterations):
        f = cfg.lr_decay ** (it / max(cfg.iterations, 1))
        for g, b in zip(opt.param_groups, base):
            g["lr"] = b * f
        opt.zero_grad(set_to_none=True)
        out = model(pose, shape, trans)
        Vw = Vo @ rotation_6d_to_matrix(orot[None])[0].T + otr
        sig = cfg.sigma * (cfg.sigma_end / cfg.sigma) ** (it / max(cfg.iterations - 1, 1))
        ph, po = render_mesh_masks(out.vertices[0], model.faces, Vw, object_faces, views, sig)
        lh, lo = (ph - mh).abs().mean(), (po - mo).abs().mean()
        lp = pose_loss(out.joints[0], J0, Vw, V0, cfg.w_pose_hand, cfg.w_pose_object)
        lim = model.limit_penalty(pose)[0]
        total = lh + lo + lp + cfg.w_limits * lim
        total.backward()
        opt.step()
        history.append({k: float(v.detach()) for k, v in (("total", total), ("hand_mask", lh), ("object_mask", lo),
                                                           ("pose", lp), ("limits", lim))})
    with torch.no_grad():
        out = model(pose, shape, trans)
        R = rotation_6d_to_matrix(orot[None])[0]
    return MeshFitResult(pose=pose.detach()[0], shape=shape[0], trans=trans.detach()[0], joints=out.joints[0],
                         vertices=out.vertices[0], init_joints=J0, object_pose=ObjectPose(rot6d=orot.detach().clone(), T=otr.detach().clone()),
                         object_R=R, object_t=otr.detach().clone(), history=history, seconds=time.perf_counter() - t0)


def _has_hand_sdf(scene, hand: HandPose) -> bool:
    try:
        scene.hand_sdf(hand.theta.new_zeros(1, 3), hand)
    except ValueError:
        return False
    return True


def fit_scene_baseline(scene, views: ObservedViews, init_hand: HandPose, init_object: ObjectPose,
                       cfg: FitConfig | None = None) -> FitResult:
    """Online fitting with any scene (e.g. the A-NeRF-style density hand, Qu et al.'s Table 1
    "LT+CP+A-NeRF"): :func:`.fit.fit_frame`, without the interaction loss when the scene's hand has
    no SDF (its ``hand_sdf`` raises ValueError)."""
    cfg = cfg or FitConfig()
    if not _has_hand_sdf(scene, init_hand):
        cfg = replace(cfg, w_contact=0.0, w_penetration=0.0, w_stable=0.0)
    return fit_frame(scene, views, init_hand, init_object, cfg)
