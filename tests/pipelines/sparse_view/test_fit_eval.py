"""Evaluation of the online fitting: pose errors, meshes and contact, jitter, stability, novel views."""

import math

import numpy as np
import pytest
import torch

from hoikit.geometry.rotations import axis_angle_to_matrix, matrix_to_rotation_6d
from hoikit.pipelines.sparse_view.fit_eval import (
    contact_metrics, contact_stability, extract_mesh, hand_mpjpe_mm, jitter_mm, novel_view_metrics, object_pose_error,
    pose_errors, scene_meshes,
)
from hoikit.pipelines.sparse_view.fit_init import noisy_init
from hoikit.pipelines.sparse_view.scene import ObjectPose

from . import fit_helpers as H


def sphere(c, r):
    c = torch.as_tensor(c, dtype=torch.float64)
    return lambda x: (x.double() - c).norm(dim=-1) - r


def test_object_pose_error_analytic():
    R = axis_angle_to_matrix(torch.tensor([0.0, 0.0, math.radians(30.0)]))
    V = torch.tensor([[0.02, 0.0, 0.0], [0.0, 0.02, 0.0]])
    e = object_pose_error(R, torch.zeros(3), torch.eye(3), torch.zeros(3), V)
    assert e["rotation_deg"] == pytest.approx(30.0, abs=1e-4)
    assert e["vertex_mm"] == pytest.approx(2 * 20.0 * math.sin(math.radians(15.0)), rel=1e-5)
    e = object_pose_error(torch.eye(3), torch.tensor([0.003, 0.004, 0.0]), torch.eye(3), torch.zeros(3), V)
    assert e["translation_mm"] == pytest.approx(5.0, rel=1e-5) and e["vertex_mm"] == pytest.approx(5.0, rel=1e-5)
    J = torch.randn(21, 3)
    assert hand_mpjpe_mm(J + torch.tensor([0.0, 0.0, 0.002]), J) == pytest.approx(2.0, rel=1e-4)


def test_pose_errors_of_a_frame(synth_dataset):
    from hoikit.pipelines.sparse_view.views import load_frame

    gt = load_frame(synth_dataset("multiview"), 0).gt
    h, o = noisy_init(gt, 0.0, 4.0, 3.0, seed=0)
    e = pose_errors(h.joints(), o, gt)
    assert e["hand_mpjpe_mm"] < 2.5  # the kinematics represent the built-in hand to ~1-2 mm
    assert e["object_rotation_deg"] == pytest.approx(4.0, abs=1e-3) and e["object_translation_mm"] == pytest.approx(3.0, rel=1e-3)


def test_extract_mesh_sphere():
    v, f = extract_mesh(sphere([0.01, 0.0, -0.02], 0.03), [-0.03, -0.04, -0.06], [0.05, 0.04, 0.02], 40)
    r = np.linalg.norm(v - [0.01, 0.0, -0.02], axis=1)
    assert abs(r.mean() - 0.03) < 5e-4 and r.max() - r.min() < 2e-3
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    vol = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6  # outward faces: positive volume
    assert vol == pytest.approx(4 / 3 * math.pi * 0.03 ** 3, rel=0.03)
    ev, ef = extract_mesh(sphere([1.0, 1.0, 1.0], 0.01), [-0.01] * 3, [0.01] * 3, 8)
    assert ev.shape == (0, 3) and ef.shape == (0, 3)


def test_contact_metrics_two_spheres():
    # two 1 cm spheres whose centres are 1.5 cm apart: the deepest hand vertex is 0.5 cm inside,
    # the intersection is a lens of volume pi (4r + d)(2r - d)^2 / 12
    hand = extract_mesh(sphere([0.0, 0.0, 0.0], 0.01), [-0.012] * 3, [0.012] * 3, 48)
    obj = extract_mesh(sphere([0.015, 0.0, 0.0], 0.01), [0.003, -0.012, -0.012], [0.027, 0.012, 0.012], 48)
    m = contact_metrics(hand, obj, voxel_cm=0.05)
    assert m["in_contact"] and m["penetration_depth_cm"] == pytest.approx(0.5, abs=0.03)
    lens = math.pi * (4 + 1.5) * (2 - 1.5) ** 2 / 12
    assert m["intersection_volume_cm3"] == pytest.approx(lens, rel=0.2)
    far = extract_mesh(sphere([0.03, 0.0, 0.0], 0.01), [0.018, -0.012, -0.012], [0.042, 0.012, 0.012], 24)
    m = contact_metrics(hand, far)
    assert not m["in_contact"] and m["penetration_depth_cm"] == 0.0 and m["intersection_volume_cm3"] == 0.0


def test_scene_meshes_of_touching_pose():
    sc = H.scene()
    h, o = scene_meshes(sc, H.hand_pose(), H.object_pose(), 40)
    m = contact_metrics(h, o)
    assert m["penetration_depth_cm"] < 0.1 and m["intersection_volume_cm3"] < 0.05  # the helper pose only touches
    assert len(h[1]) > 500 and len(o[1]) > 200


def test_jitter():
    t = torch.arange(6, dtype=torch.float64)[:, None, None]
    a = torch.tensor([0.001, -0.002, 0.002], dtype=torch.float64)
    x = torch.randn(1, 21, 3, dtype=torch.float64) + 0.5 * a * t ** 2 + 0.01 * t
    assert jitter_mm(x) == pytest.approx(3.0, rel=1e-9)  # |a| = 3 mm / frame^2
    with pytest.raises(ValueError, match="T >= 3"):
        jitter_mm(x[:2])


def test_contact_stability_static_and_sliding():
    sc = H.scene()
    hp, op = H.hand_pose(), H.object_pose()
    pts = sc.object_points
    static = contact_stability(sc, [hp] * 3, [op] * 3, pts, threshold=0.002)
    assert static["contact_iou"] == 1.0 and static["contact_drift_mm"] == 0.0 and static["contact_frames"] == 3
    # a ball touching the palm rolls: the contact point moves over the ball's surface
    ball = H.scene(object_kind="sphere", object_size=(0.03,))
    lo, hi = -0.12, -0.03  # bisection on the ball's depth below the palm: hand SDF on its surface -> 0
    for _ in range(30):
        z = 0.5 * (lo + hi)
        o = ObjectPose(op.rot6d, torch.tensor([0.0, -0.08, z]))
        lo, hi = (z, hi) if float(ball.hand_sdf(ball.object_points @ o.R.T + o.T, hp).min()) > 0.0005 else (lo, z)
    rolled = []
    for k in range(3):
        Rk = axis_angle_to_matrix(torch.tensor([0.0, math.radians(12.0 * k), 0.0])) @ o.R
        rolled.append(ObjectPose(matrix_to_rotation_6d(Rk[None])[0], o.T))
    assert contact_stability(ball, [hp] * 3, [o] * 3, ball.object_points, threshold=0.002)["contact_iou"] == 1.0
    moving = contact_stability(ball, [hp] * 3, rolled, ball.object_points, threshold=0.002)
    assert moving["contact_frames"] == 3
    assert moving["contact_iou"] < 0.5 and moving["contact_drift_mm"] > 3.0


def test_novel_view_metrics():
    sc = H.scene()
    hp, op = H.hand_pose(), H.object_pose()
    K, R, t = H.rig(2, 24)
    obs = H.observe(sc, hp, op, K, R, t, 24, background=0.0)
    good = novel_view_metrics(sc, obs, hp, op)
    off = novel_view_metrics(sc, obs, hp, ObjectPose(op.rot6d, op.T + torch.tensor([0.015, 0.0, 0.0])))
    assert good["psnr"] > 25.0 and good["ssim"] > 0.9
    assert off["psnr"] < good["psnr"] - 3.0 and off["ssim"] < good["ssim"]
    assert good["rendered"].shape == (2, 3, 24, 24) and len(good["psnr_views"]) == 2
