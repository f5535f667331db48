"""The depth-consistent refinement (pipelines/rgbd_recon/refine.py): back-projection, the depth split,
and fits that recover a disturbed hand and object from a synthetic frame's depth."""

import math

import numpy as np
import pytest
import torch

from hoikit.data import HOIDataset
from hoikit.geometry.camera import project
from hoikit.geometry.rotations import axis_angle_to_matrix
from hoikit.hand import HandModel
from hoikit.pipelines.rgbd_recon import (
    DepthRefineConfig, Reconstruction, backproject_depth, ground_truth_from_sample, refine_reconstruction,
    refine_to_depth, resolve_depth_refinement, split_depth_points,
)


@pytest.fixture(scope="module")
def hand_model():
    return HandModel()


@pytest.fixture(scope="module")
def scene(synth_dataset):
    """One synthetic RGB-D frame (64 x 64): its ground truth, depth (sensor noise) and intrinsics, as float32 tensors."""
    s = HOIDataset(synth_dataset("rgbd", num=3))[0]
    g = ground_truth_from_sample(s)
    f = lambda x: torch.as_tensor(np.asarray(x, np.float32))  # noqa: E731
    return dict(hv=f(g.hand_vertices), j=f(g.joints), ov=f(g.object_vertices), of=torch.as_tensor(g.object_faces),
                depth=f(s.depth), K=f(s.K), gt=g, uv=f(s.joints_2d))


def _turn_about_wrist(x, wrist, deg, axis=(0.3, 1.0, 0.2), shift=(0.006, -0.004, 0.008)):
    a = torch.tensor(axis, dtype=x.dtype)
    R = axis_angle_to_matrix((a / a.norm() * math.radians(deg))[None])[0]
    return (x - wrist) @ R.T + wrist + torch.tensor(shift, dtype=x.dtype)


def _rr_joint_error(j, gt):
    """Mean root-relative joint error, metres."""
    return float(((j - j[:1]) - (gt - gt[:1])).norm(dim=-1).mean())


def test_backproject_inverts_the_projection():
    K = torch.tensor([[120.0, 0.0, 30.5], [0.0, 110.0, 33.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    depth = torch.zeros(8, 10, dtype=torch.float64)
    depth[2, 3], depth[5, 7], depth[7, 0] = 0.4, 0.55, 0.7
    pts, pix = backproject_depth(depth, K)
    assert pts.shape == (3, 3) and pix.shape == (3, 2)
    np.testing.assert_allclose(project(pts[None], K[None])[0].numpy(), pix.numpy(), atol=1e-10)
    np.testing.assert_allclose(sorted(pts[:, 2].tolist()), [0.4, 0.55, 0.7])
    assert sorted(map(tuple, pix.long().tolist())) == [(0, 7), (3, 2), (7, 5)]
    with pytest.raises(ValueError, match=r"\(H, W\)"):
        backproject_depth(depth[None], K)


def test_split_assigns_points_to_the_nearer_part_within_the_radius():
    hand = torch.tensor([[0.0, 0.0, 0.5], [0.01, 0.0, 0.5]])
    obj = torch.tensor([[0.1, 0.0, 0.5]])
    pts = torch.tensor([[0.002, 0.0, 0.5],    # on the hand
                        [0.095, 0.0, 0.5],    # on the object
                        [0.05, 0.0, 0.5],     # between, 4 cm from either: neither
                        [0.0, 0.0, 0.8]])     # background
    h, o = split_depth_points(pts, hand, obj, 0.015, 0.015)
    assert h.tolist() == [True, False, False, False]
    assert o.tolist() == [False, True, False, False]


def test_refinement_recovers_a_turned_and_shifted_hand(scene, hand_model):
    """A hand turned 15 degrees about its wrist and shifted 1 cm: fitting to the depth brings it back
    (vertices and root-relative joints), deterministically."""
    hv0, j0 = scene["hv"], scene["j"]
    hv = _turn_about_wrist(hv0, j0[0], 15.0)
    j = _turn_about_wrist(j0, j0[0], 15.0)
    cfg = DepthRefineConfig(steps=100, lr=0.02, object_steps=0)
    r = refine_to_depth(hv, j, scene["ov"], scene["of"], scene["depth"], scene["K"], config=cfg, model=hand_model)
    before = float((hv - hv0).norm(dim=-1).mean())
    after = float((r.hand_vertices - hv0).norm(dim=-1).mean())
    assert before > 0.01 and after < 0.5 * before, (before, after)
    assert _rr_joint_error(r.joints, j0) < 0.6 * _rr_joint_error(j, j0)
    assert r.hand_points > 50 and r.hypothesis == 0 and len(r.energy) == 100
    assert r.energy[-1] < r.energy[0]
    assert r.hand_vertices.shape == (778, 3) and r.pose.shape == (48,) and r.trans.shape == (3,)
    r2 = refine_to_depth(hv, j, scene["ov"], scene["of"], scene["depth"], scene["K"], config=cfg, model=hand_model)
    assert torch.equal(r.hand_vertices, r2.hand_vertices)


def test_refinement_keeps_the_true_hand(scene, hand_model):
    r = refine_to_depth(scene["hv"], scene["j"], scene["ov"], scene["of"], scene["depth"], scene["K"],
                        joints_2d=scene["uv"], config=DepthRefineConfig(w_joints2d=0.01), model=hand_model)
    assert float((r.hand_vertices - scene["hv"]).norm(dim=-1).mean()) < 0.004
    assert _rr_joint_error(r.joints, scene["j"]) < 0.004


def test_free_space_pushes_a_hand_in_front_of_the_surface_back(scene, hand_model):
    """With only the free-space term, a hand 3 cm towards the camera (in front of what the sensor measured)
    moves back along the view."""
    toward = -0.03 * scene["j"][0] / scene["j"][0].norm()
    hv, j = scene["hv"] + toward, scene["j"] + toward
    cfg = DepthRefineConfig(steps=60, lr=0.02, w_depth=0.0, w_net=0.0, w_penetration=0.0, object_steps=0)
    r = refine_to_depth(hv, j, scene["ov"], scene["of"], scene["depth"], scene["K"], config=cfg, model=hand_model)
    gap_before = float((j[0] - scene["j"][0]).norm())
    gap_after = float((r.joints[0] - scene["j"][0]).norm())
    assert gap_after < 0.6 * gap_before, (gap_before, gap_after)


def test_object_icp_recovers_a_shifted_object(scene, hand_model):
    shift = torch.tensor([0.008, -0.006, 0.005])
    cfg = DepthRefineConfig(steps=0, object_steps=15, object_radius_m=0.03, object_deform_steps=0)
    r = refine_to_depth(scene["hv"], scene["j"], scene["ov"] + shift, scene["of"], scene["depth"], scene["K"],
                        config=cfg, model=hand_model)
    err = float((r.object_vertices - scene["ov"]).norm(dim=-1).mean())
    assert r.object_points > 50 and err < 0.5 * float(shift.norm()), err
    moved = r.move_object(scene["ov"] + shift)
    torch.testing.assert_close(moved, r.object_vertices)


def _mean_distance(a, b):
    """Mean distance of each row of a (N, 3) to its closest row of b (M, 3)."""
    return float(torch.cdist(a.double(), b.double()).min(1).values.mean())


def _object_points(scene):
    """The frame's depth points on the object, by the true meshes."""
    pts, _ = backproject_depth(scene["depth"], scene["K"])
    _, o_mask = split_depth_points(pts, scene["hv"], scene["ov"], 0.015, 0.004)
    assert int(o_mask.sum()) > 50
    return pts[o_mask]


def test_object_fit_moves_a_shifted_object_onto_its_depth(scene, hand_model):
    """The non-rigid object fit alone (no ICP, the hand as given): the seen side of an object 11 mm
    off moves onto the depth points (their mean distance to the mesh falls by 30 % or more), the box
    and centre follow the mean vertex offset, and a stiff Laplacian term keeps the mesh's shape."""
    from hoikit.geometry import uniform_laplacian

    shift = torch.tensor([0.008, -0.006, 0.005])
    ov = scene["ov"] + shift
    obj_pts = _object_points(scene)
    cfg = DepthRefineConfig(steps=0, object_steps=0, object_deform_steps=60, object_radius_m=0.03)
    r = refine_to_depth(scene["hv"], scene["j"], ov, scene["of"], scene["depth"], scene["K"], config=cfg, model=hand_model)
    before, after = _mean_distance(obj_pts, ov), _mean_distance(obj_pts, r.object_vertices)
    assert r.object_points > 50 and after < 0.7 * before, (before, after)
    torch.testing.assert_close(r.object_rotation, torch.eye(3))
    torch.testing.assert_close(r.move_object(ov.mean(0)), r.object_vertices.mean(0))
    lap = lambda v: uniform_laplacian(v, scene["of"])  # noqa: E731
    assert float((lap(r.object_vertices) - lap(ov)).norm(dim=-1).max()) > 1e-3  # it did reshape (> 1 mm)
    stiff = refine_to_depth(scene["hv"], scene["j"], ov, scene["of"], scene["depth"], scene["K"],
                            config=DepthRefineConfig(steps=0, object_deform_steps=60, object_radius_m=0.03,
                                                     w_object_smooth=1e4), model=hand_model)
    assert float((lap(stiff.object_vertices) - lap(ov)).norm(dim=-1).max()) < 2e-4  # < 0.2 mm


def test_object_fit_shrinks_an_inflated_object_onto_its_depth(scene, hand_model):
    """An object mesh 25 % too large about its centre: after the fit its surface lies on the object's
    measured depth points (their distance to the mesh at least halved), and the fit is deterministic."""
    ov0 = scene["ov"]
    c = ov0.mean(0)
    ov = (ov0 - c) * 1.25 + c
    obj_pts = _object_points(scene)
    cfg = DepthRefineConfig(steps=0, object_deform_steps=60, object_radius_m=0.03)
    r = refine_to_depth(scene["hv"], scene["j"], ov, scene["of"], scene["depth"], scene["K"], config=cfg, model=hand_model)
    before, after = _mean_distance(obj_pts, ov), _mean_distance(obj_pts, r.object_vertices)
    assert after < 0.5 * before, (before, after)
    r2 = refine_to_depth(scene["hv"], scene["j"], ov, scene["of"], scene["depth"], scene["K"], config=cfg, model=hand_model)
    assert torch.equal(r.object_vertices, r2.object_vertices)
    off = refine_to_depth(scene["hv"], scene["j"], ov, scene["of"], scene["depth"], scene["K"],
                          config=DepthRefineConfig(steps=0, object_deform_steps=0), model=hand_model)
    assert torch.equal(off.object_vertices, ov)


def test_refine_reconstruction_moves_the_box_and_centre_with_the_object(scene, hand_model):
    g = scene["gt"]
    shift = np.array([0.006, 0.0, -0.004])
    rec = Reconstruction(g.hand_vertices, g.hand_faces, g.object_vertices + shift, g.object_faces, g.joints,
                         g.corners + shift, g.object_center + shift)
    out, r = refine_reconstruction(rec, scene["depth"].numpy(), scene["K"].numpy(),
                                   config=DepthRefineConfig(steps=5, object_steps=15, object_radius_m=0.03), model=hand_model)
    R, t = r.object_rotation.double().numpy(), r.object_translation.double().numpy()
    np.testing.assert_allclose(out.corners, rec.corners @ R.T + t, atol=1e-5)
    np.testing.assert_allclose(out.object_center, rec.object_center @ R.T + t, atol=1e-5)
    np.testing.assert_array_equal(out.hand_faces, hand_model.faces.numpy())
    assert np.linalg.norm(out.object_center - g.object_center) < np.linalg.norm(shift)


def test_bad_inputs_name_the_problem(scene, hand_model):
    a = (scene["hv"], scene["j"], scene["ov"], scene["of"], scene["depth"], scene["K"])
    with pytest.raises(ValueError, match=r"hand_vertices must be a tensor of shape \(778, 3\)"):
        refine_to_depth(scene["hv"][:100], *a[1:], model=hand_model)
    bad = scene["depth"].clone()
    bad[0, 0] = float("nan")
    with pytest.raises(ValueError, match="depth contains NaN"):
        refine_to_depth(*a[:4], bad, a[5], model=hand_model)
    with pytest.raises(ValueError, match="needs the object mesh"):
        refine_to_depth(a[0], a[1], a[2][:0], *a[3:], model=hand_model)
    with pytest.raises(ValueError, match="needs joints_2d"):
        refine_to_depth(*a, config=DepthRefineConfig(w_joints2d=1.0), model=hand_model)
    with pytest.raises(ValueError, match="w_depth"):
        DepthRefineConfig(w_depth=-1.0)
    with pytest.raises(ValueError, match="hand_radius_m"):
        DepthRefineConfig(hand_radius_m=0.0)
    with pytest.raises(ValueError, match="steps: expected an integer"):
        DepthRefineConfig(steps=1.5)
    with pytest.raises(ValueError, match="hypotheses: expected 1..12"):
        DepthRefineConfig(hypotheses=13)
    with pytest.raises(ValueError, match="expected none"):
        resolve_depth_refinement("icp")
    assert resolve_depth_refinement("none") is None and resolve_depth_refinement("depth") is not None


def test_the_written_out_adam_is_torchs_adam_with_exponential_decay():
    from hoikit.pipelines.rgbd_recon.refine import _Adam

    g = torch.Generator().manual_seed(0)
    A = torch.randn(5, 5, generator=g, dtype=torch.float64)
    target = torch.randn(5, generator=g, dtype=torch.float64)
    a = torch.zeros(5, dtype=torch.float64, requires_grad=True)
    b = torch.zeros(5, dtype=torch.float64, requires_grad=True)
    ours = _Adam([a], [0.05], 0.97)
    ref = torch.optim.Adam([b], lr=0.05)
    sched = torch.optim.lr_scheduler.ExponentialLR(ref, gamma=0.97)
    for _ in range(30):
        ((A @ a - target) ** 2).sum().backward()
        ours.step()
        ref.zero_grad()
        ((A @ b - target) ** 2).sum().backward()
        ref.step()
        sched.step()
    assert a.grad is None and float((a - b).detach().abs().max()) < 1e-12 and float(a.detach().abs().max()) > 0.1


def test_a_hand_turned_over_is_recovered_by_the_turned_start(scene, hand_model):
    """A hand turned 180 degrees about its wrist-to-middle-finger axis (palm and back swapped) stays wrong from one
    start; with two starts the second (the same turn back) wins on the depth energy and recovers it."""
    hv0, j0 = scene["hv"], scene["j"]
    axis = (j0[9] - j0[0]).tolist()
    hv = _turn_about_wrist(hv0, j0[0], 180.0, axis=axis, shift=(0.0, 0.0, 0.0))
    j = _turn_about_wrist(j0, j0[0], 180.0, axis=axis, shift=(0.0, 0.0, 0.0))
    cfg = DepthRefineConfig(hypotheses=2, w_net=0.0)
    r = refine_to_depth(hv, j, scene["ov"], scene["of"], scene["depth"], scene["K"], config=cfg, model=hand_model)
    one = refine_to_depth(hv, j, scene["ov"], scene["of"], scene["depth"], scene["K"],
                          config=DepthRefineConfig(w_net=0.0), model=hand_model)
    assert r.scores.shape == (2,) and r.hypothesis == int(r.scores.argmin()) == 1
    err = float((r.hand_vertices - hv0).norm(dim=-1).mean())
    err_one = float((one.hand_vertices - hv0).norm(dim=-1).mean())
    assert err < 0.006 and err_one > 2 * err, (err, err_one)
