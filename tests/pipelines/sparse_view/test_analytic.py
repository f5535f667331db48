"""The analytic capsule-hand / primitive-object scene (ground truth of the fitting tests)."""

import math

import pytest
import torch

from hoikit.geometry.rotations import axis_angle_to_matrix, matrix_to_rotation_6d, rotation_6d_to_matrix
from hoikit.hand.kinematics import BONE_PARENT_JOINT
from hoikit.pipelines.sparse_view.analytic import AnalyticHOIScene, AnalyticSceneConfig, capsule_sdf, smooth_min
from hoikit.pipelines.sparse_view.fit_eval import extract_mesh
from hoikit.pipelines.sparse_view.scene import HandPose, ObjectPose

from . import fit_helpers as H


def test_capsule_sdf_against_brute_force():
    g = torch.Generator().manual_seed(0)
    a = torch.randn(4, 3, generator=g, dtype=torch.float64) * 0.05
    b = a + torch.randn(4, 3, generator=g, dtype=torch.float64) * 0.03
    r = torch.tensor([0.01, 0.008, 0.012, 0.005], dtype=torch.float64)
    x = torch.randn(300, 3, generator=g, dtype=torch.float64) * 0.06
    s = torch.linspace(0, 1, 4001, dtype=torch.float64)
    seg = a[None] + s[:, None, None] * (b - a)[None]  # (4001, 4, 3)
    brute = (x[:, None, None] - seg[None]).norm(dim=-1).amin(1) - r
    assert torch.allclose(capsule_sdf(x, a, b, r, r), brute, atol=1e-5)


def test_smooth_min_bounds():
    d = torch.rand(50, 7, dtype=torch.float64) * 0.05
    m = smooth_min(d, 0.003)
    lo = d.amin(-1)
    assert (m <= lo + 1e-12).all() and (m >= lo - 0.003 * math.log(7) - 1e-12).all()
    assert torch.allclose(smooth_min(d, 1e-6), lo, atol=1e-5)


def test_hand_sdf_inside_bones_and_outside_far():
    sc = H.scene()
    hp = H.hand_pose()
    J = hp.joints()
    par = list(BONE_PARENT_JOINT)
    mids = 0.5 * (J[1:] + J[par])
    assert (sc.hand_sdf(mids, hp) < -0.004).all()
    far = J.mean(0) + torch.tensor([[0.3, 0.0, 0.0], [0.0, 0.3, 0.0], [0.0, 0.0, -0.3]])
    assert (sc.hand_sdf(far, hp) > 0.15).all()
    # a rigid motion of the hand (palm rotation and root translation) moves its SDF with it
    R = axis_angle_to_matrix(torch.tensor([0.2, -0.4, 0.1]))
    th = hp.theta.clone()
    th[:6] = matrix_to_rotation_6d((R @ rotation_6d_to_matrix(hp.theta[None, :6])[0])[None])[0]
    th[6:9] = R @ hp.theta[6:9]
    moved = HandPose(theta=th, L=hp.L)
    assert torch.allclose(moved.joints(), J @ R.T, atol=1e-5)
    x = J.mean(0) + torch.randn(200, 3, generator=torch.Generator().manual_seed(0)) * 0.04
    assert torch.allclose(sc.hand_sdf(x @ R.T, moved), sc.hand_sdf(x, hp), atol=1e-5)


def test_hand_sdf_gradcheck():
    sc = AnalyticHOIScene(dtype=torch.float64)
    hp = H.hand_pose()
    L = hp.L.double()
    x = hp.joints().double()[[2, 7, 12]] + 0.004
    th = hp.theta.double().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda t: sc.hand_sdf(x, HandPose(theta=t, L=L)), (th,), eps=1e-6, atol=1e-5)


@pytest.mark.parametrize("kind,size,point,want", [
    ("sphere", (0.03,), (0.05, 0.0, 0.0), 0.02),
    ("box", (0.03, 0.02, 0.01, 0.0), (0.0, 0.05, 0.0), 0.03),
    ("box", (0.03, 0.02, 0.01, 0.0), (0.0, 0.0, 0.0), -0.01),
    ("box", (0.03, 0.02, 0.01, 0.0), (0.04, 0.03, 0.0), math.sqrt(2) * 0.01),
    ("capsule", (0.02, 0.01), (0.0, 0.0, 0.05), 0.02),
    ("capsule", (0.02, 0.01), (0.03, 0.0, 0.01), 0.02),
])
def test_object_sdf_values_and_frame(kind, size, point, want):
    sc = AnalyticHOIScene(AnalyticSceneConfig(object_kind=kind, object_size=size), dtype=torch.float64)
    R = axis_angle_to_matrix(torch.tensor([0.3, -0.2, 0.9], dtype=torch.float64))
    T = torch.tensor([0.1, -0.05, 0.4], dtype=torch.float64)
    pose = ObjectPose(rot6d=matrix_to_rotation_6d(R[None])[0], T=T)
    x = torch.tensor([point], dtype=torch.float64) @ R.T + T  # the point given in object coordinates
    assert sc.object_sdf(x, pose).item() == pytest.approx(want, abs=1e-6)
    assert sc.object_sdf(sc.object_points.double() @ R.T + T, pose).abs().max() < 1e-6


def test_grid_object_matches_the_mesh():
    sphere = AnalyticHOIScene(AnalyticSceneConfig(object_kind="sphere", object_size=(0.03,)), dtype=torch.float64)
    v, f = extract_mesh(lambda x: sphere._object_sdf_local(x.double()), [-0.04] * 3, [0.04] * 3, 40)
    grid = AnalyticHOIScene().set_object_grid(torch.tensor(v), torch.tensor(f), resolution=40)
    x = (torch.rand(500, 3, generator=torch.Generator().manual_seed(1)) - 0.5) * 0.1
    pose = ObjectPose(rot6d=torch.tensor([1.0, 0, 0, 0, 1, 0]), T=torch.zeros(3))
    got = grid.object_sdf(x, pose)
    want = x.norm(dim=-1) - 0.03
    near = want.abs() < 0.01  # near the surface (what rendering and contact use): trilinear error only
    assert (got - want)[near].abs().max() < 1e-3
    assert (got - want)[~near].min() > -1e-3  # farther out (past the grid): never closer than the truth
    assert grid.object_radius() > 0.04 and grid.object_points.shape == (len(v), 3)


def test_render_depth_opacity_and_colour():
    sc = AnalyticHOIScene(AnalyticSceneConfig(object_kind="sphere", object_size=(0.03,), object_pattern=0.0))
    hp = H.hand_pose()
    op = ObjectPose(rot6d=torch.tensor([1.0, 0, 0, 0, 1, 0]), T=torch.tensor([0.5, 0.0, 0.5]))  # far from the hand
    o = torch.tensor([[0.5, 0.0, 0.0], [0.5, 0.05, 0.0]])
    d = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    out = sc.render(o, d, hp, op, background=torch.tensor([0.0, 1.0, 0.0]))
    assert out.opacity[0].item() > 0.98 and out.depth[0].item() == pytest.approx(0.47, abs=0.002)
    assert torch.allclose(out.rgb[0], sc.object_color, atol=0.03)
    assert out.opacity[1].item() < 1e-4 and torch.allclose(out.rgb[1], torch.tensor([0.0, 1.0, 0.0]), atol=1e-4)
    assert out.field_opacity[0, 1].item() > 0.98 and out.field_opacity[0, 0].item() < 1e-4


def test_config_checks():
    with pytest.raises(ValueError, match="object_kind"):
        AnalyticHOIScene(AnalyticSceneConfig(object_kind="torus"))
    with pytest.raises(ValueError, match="object_size"):
        AnalyticHOIScene(AnalyticSceneConfig(object_kind="box", object_size=(0.1,)))
    with pytest.raises(ValueError, match="set_object_grid"):
        AnalyticHOIScene(AnalyticSceneConfig(object_kind="grid")).object_radius()
