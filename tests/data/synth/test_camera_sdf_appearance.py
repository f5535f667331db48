"""Cameras, SDF samples and appearance of the data engine (no grasping involved)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from hoikit.data.synth.appearance import depth_sensor_noise, procedural_background, random_lights, skin_colors
from hoikit.data.synth.camera import crop_intrinsics_for, look_at, ring_rig, sample_view
from hoikit.data.synth.sdf import SDFSampleConfig, mesh_sdf, sdf_samples
from hoikit.hand import HandModel, named_pose


def test_look_at_frame():
    eye, target = np.array([0.3, -0.2, 0.5]), np.array([0.01, 0.02, 0.03])
    R, t = look_at(eye, target, up=np.array([0, 0, 1.0]))
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(R), 1.0)
    assert np.allclose(R @ eye + t, 0, atol=1e-12)  # the eye is the camera centre
    tc = R @ target + t
    assert np.allclose(tc[:2], 0, atol=1e-12) and np.isclose(tc[2], np.linalg.norm(target - eye))
    # world up points towards image -y (OpenCV: y down)
    assert (R @ np.array([0, 0, 1.0]))[1] < 0
    R2, _ = look_at(eye, target, up=np.array([0, 0, 1.0]), roll=np.pi / 2)
    assert np.allclose(R2[2], R[2]) and np.allclose(R2[0], R[1], atol=1e-12)


def test_crop_intrinsics_spans_fill_and_centres():
    rng = np.random.default_rng(0)
    p = rng.uniform(-0.05, 0.05, (200, 3)) + np.array([0.02, -0.01, 0.5])
    K = crop_intrinsics_for(p, (256, 256), fill=0.7)
    uv = p[:, :2] / p[:, 2:] * K[0, 0] + K[:2, 2]
    span = uv.max(0) - uv.min(0)
    assert np.isclose(span.max(), 0.7 * 256)
    assert np.allclose((uv.max(0) + uv.min(0)) / 2, 127.5)
    K2 = crop_intrinsics_for(p, (256, 256), fill=0.7, shift=(0.1, 0.0))
    assert np.isclose(K2[0, 2] - K[0, 2], 25.6)
    with pytest.raises(ValueError, match="in front"):
        crop_intrinsics_for(p - [0, 0, 1.0], (64, 64), 0.5)


def test_sample_view_and_rig_look_at_target():
    rng = np.random.default_rng(1)
    target = np.array([0.1, 0.0, 0.2])
    R, t, eye = sample_view(rng, target, (0.4, 0.5))
    assert 0.4 <= np.linalg.norm(eye - target) <= 0.5
    assert np.allclose((R @ target + t)[:2], 0, atol=1e-12)
    Rs, ts = ring_rig(8, target, 0.55)
    assert Rs.shape == (8, 3, 3) and ts.shape == (8, 3)
    for R, t in zip(Rs, ts):
        c = -R.T @ t
        assert np.isclose(np.linalg.norm(c - target), 0.55)
        assert np.allclose((R @ target + t)[:2], 0, atol=1e-12)
    assert len({tuple(np.round(-R.T @ t, 6)) for R, t in zip(Rs, ts)}) == 8


def _posed_hand():
    h = HandModel()
    with torch.no_grad():
        o = h(named_pose("relaxed", h.joint_frames))
    return o.vertices[0].double().numpy(), h.faces.numpy(), o.joints[0, 0].double().numpy()


def test_sdf_samples_counts_signs_and_frame():
    hv, hf, wrist = _posed_hand()
    ball = trimesh.creation.icosphere(3, radius=0.04)
    ov = ball.vertices + hv.mean(0) + np.array([0.0, -0.05, 0.0])
    c = SDFSampleConfig(n_inside=200, n_outside=150, n_uniform=100)
    s = sdf_samples(np.random.default_rng(0), hv, hf, wrist, ov, ball.faces, c)
    n = 2 * (200 + 150) + 100
    assert s.points.shape == (n, 3) and s.sdf_hand.shape == (n,) and s.sdf_object.shape == (n,)
    assert np.abs(s.points).max() <= 1.0 + 1e-6
    # the stored order: hand inside, hand outside, object inside, object outside, uniform
    assert (s.sdf_hand[:200] < 0).all() and (s.sdf_hand[200:350] >= 0).all()
    assert (s.sdf_object[350:550] < 0).all() and (s.sdf_object[550:700] >= 0).all()
    # the normalised frame: both meshes fit inside the cube, the wrist is the origin
    hn = (hv - s.offset) * s.scale
    assert np.isclose(np.abs(np.concatenate([hn, (ov - s.offset) * s.scale])).max(), c.margin, atol=1e-5)
    assert np.allclose(s.offset, wrist, atol=1e-6)
    # object distances: analytic for the sphere (up to the icosphere's faceting)
    centre_n = (ov.mean(0) - s.offset) * s.scale
    analytic = np.linalg.norm(s.points - centre_n, axis=1) - 0.04 * s.scale
    assert np.abs(s.sdf_object - analytic).max() < 0.002 * s.scale
    # hand signs agree with an independent inside test (generalised winding number, not pseudo-normals)
    import igl

    far = np.abs(s.sdf_hand) > 1e-3
    inside = igl.winding_number(hn, hf.astype(np.int64), s.points[far].astype(np.float64)) > 0.5
    assert np.mean(inside == (s.sdf_hand[far] < 0)) > 0.995


def test_sdf_samples_hand_alone_and_determinism():
    hv, hf, wrist = _posed_hand()
    c = SDFSampleConfig(50, 50, 20)
    a = sdf_samples(np.random.default_rng(3), hv, hf, wrist, None, None, c)
    b = sdf_samples(np.random.default_rng(3), hv, hf, wrist, None, None, c)
    assert a.sdf_object is None and a.points.shape == (120, 3)
    assert np.array_equal(a.points, b.points) and np.array_equal(a.sdf_hand, b.sdf_hand)


def test_mesh_sdf_box_analytic():
    box = trimesh.creation.box((0.1, 0.2, 0.3))
    p = np.array([[0.0, 0, 0], [0.2, 0, 0], [0, 0, 0.16]])
    assert np.allclose(mesh_sdf(p, box.vertices, box.faces), [-0.05, 0.15, 0.01], atol=1e-12)


def test_depth_sensor_noise_model():
    rng = np.random.default_rng(0)
    z = np.zeros((128, 128), np.float32)
    z[:, :64] = 0.5
    z[:, 64:] = 1.2
    z[:4] = 0.0
    n = depth_sensor_noise(z, np.random.default_rng(0))
    assert n.dtype == np.float32 and (n[:4] == 0).all()  # no measurement stays empty
    near, far = n[10:, 5:58], n[10:, 70:122]
    near, far = near[near > 0], far[far > 0]
    assert abs(near.mean() - 0.5) < 0.003 and abs(far.mean() - 1.2) < 0.01
    assert far.std() > 2 * near.std()  # axial noise grows with distance
    # holes concentrate on the depth edge (columns 63/64) and the empty-band border
    holes = (n == 0) & (z > 0)
    assert holes[:, 62:66].mean() > 0.2 and holes[10:, 10:50].mean() < 0.01
    assert np.array_equal(n, depth_sensor_noise(z, np.random.default_rng(0)))
    del rng


def test_backgrounds_lights_skin_are_seeded():
    a = procedural_background(np.random.default_rng(5), (64, 80))
    b = procedural_background(np.random.default_rng(5), (64, 80))
    assert a.shape == (64, 80, 3) and a.dtype == np.uint8 and np.array_equal(a, b)
    assert a.std() > 10  # clutter, not a flat colour
    L = random_lights(np.random.default_rng(2))
    d = L.direction_array()
    assert (d[:, 2] < 0).all() and 0.25 <= L.ambient <= 0.5
    hv, _, _ = _posed_hand()
    col = skin_colors(np.random.default_rng(0), hv)
    assert col.shape == (778, 3) and col.dtype == np.float32 and 0 <= col.min() and col.max() <= 1
    assert (col[:, 0] >= col[:, 2]).mean() > 0.99  # skin: red above blue
