"""Synthetic ground truth for the fitting tests: an analytic scene, a known pose, a camera ring."""

import math

import numpy as np
import torch

from hoikit.data.synth.camera import ring_rig
from hoikit.geometry.rotations import axis_angle_to_matrix, matrix_to_rotation_6d
from hoikit.hand import HandModel
from hoikit.hand.kinematics import canonical_params, joints_to_params
from hoikit.pipelines.sparse_view.analytic import AnalyticHOIScene, AnalyticSceneConfig
from hoikit.pipelines.sparse_view.scene import HandPose, ObjectPose, render_views
from hoikit.pipelines.sparse_view.views import ObservedViews

_L = None


def hand_bone_lengths() -> torch.Tensor:
    """(20,) bone lengths of the built-in hand at rest."""
    global _L
    if _L is None:
        with torch.no_grad():
            J = HandModel()(torch.zeros(1, 48)).joints
        _L = joints_to_params(J.double())[1][0].float()
    return _L


def hand_pose(flex: float = 0.35, frame: float = 0.0) -> HandPose:
    """A slightly curled right hand, wrist near the origin, fingers along -y, palm facing -z;
    ``frame`` moves it along +x and bends it a little (a short motion)."""
    th = canonical_params(1)[0]
    th[16:26:2] = flex * 0.6 + 0.1 * frame  # level-1 flexions
    th[26:36] = flex + 0.05 * frame
    th[16] = 0.2
    th[6:9] = torch.tensor([0.004 * frame, 0.0, 0.0])
    return HandPose(theta=th, L=hand_bone_lengths())


def object_pose(frame: float = 0.0) -> ObjectPose:
    """A box touching the palm (no penetration: the hand SDF on its surface is >= -0.1 mm), turned
    about a tilted axis."""
    R = axis_angle_to_matrix(torch.tensor([0.3, 0.5, 0.2]))
    return ObjectPose(rot6d=matrix_to_rotation_6d(R[None])[0], T=torch.tensor([0.004 * frame, -0.075, -0.0595]))


def scene(**kw) -> AnalyticHOIScene:
    c = dict(object_kind="box", object_size=(0.03, 0.022, 0.035, 0.004), pattern_period=0.04)
    c.update(kw)
    return AnalyticHOIScene(AnalyticSceneConfig(**c))


def rig(num_views: int = 3, size: int = 32, radius: float = 0.45, focal: float = 2.2):
    """``(K (V, 3, 3), cam_R (V, 3, 3), cam_t (V, 3))`` of a ring around the hand."""
    R, t = ring_rig(num_views, np.array([0.0, -0.09, -0.03]), radius, up=np.array([0.0, -1.0, 0.0]), phase=0.3)
    f = focal * size
    K = torch.tensor([[f, 0.0, (size - 1) / 2], [0.0, f, (size - 1) / 2], [0.0, 0.0, 1.0]]).expand(num_views, 3, 3).clone()
    return K, torch.tensor(R, dtype=torch.float32), torch.tensor(t, dtype=torch.float32)


def observe(sc, hp: HandPose, op: ObjectPose, K, cam_R, cam_t, size: int, background=0.4) -> ObservedViews:
    """Render the scene into observed views (masks: per-field opacity > 0.5)."""
    tmp = ObservedViews(torch.zeros(len(K), 3, size, size), torch.zeros(len(K), 1, size, size),
                        torch.zeros(len(K), 1, size, size), K, cam_R, cam_t, tuple(range(len(K))))
    r = render_views(sc, hp, op, K, tmp.cam_to_world(), size, size, background=background)
    return ObservedViews(r.rgb, (r.hand_mask > 0.5).float(), (r.object_mask > 0.5).float(), K, cam_R, cam_t,
                         tuple(range(len(K))))


def rotation_deg(a: ObjectPose, b: ObjectPose) -> float:
    c = ((torch.trace(a.R.T @ b.R) - 1) / 2).clamp(-1, 1)
    return math.degrees(float(torch.arccos(c)))
