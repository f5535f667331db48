"""Neural hand / object fields, the HOI scene and render_views (Qu et al., ICCV 2023, A.2)."""

import pytest
import torch

from hoikit.geometry.rotations import matrix_to_rotation_6d, rotation_6d_to_matrix
from hoikit.pipelines.sparse_view import (
    DensityHandField, HandField, HandPose, HOIScene, ObjectField, ObjectPose, posed_kinematics, render_views,
)
from hoikit.render.volume import camera_rays

from .test_embedding import pose

D = torch.float64
SMALL = dict(width=32, depth=4, colour_width=16, colour_depth=2, feature_dim=8)


def rigid(seed=5):
    g = torch.Generator().manual_seed(seed)
    A = torch.linalg.qr(torch.randn(3, 3, dtype=D, generator=g))[0]
    return A * torch.det(A).sign(), torch.tensor([0.05, -0.1, 0.2], dtype=D)


def moved(th, A, t):
    th2 = th.clone()
    th2[:6] = matrix_to_rotation_6d((A @ rotation_6d_to_matrix(th[None, :6])[0])[None])[0]
    th2[6:9] = th[6:9] @ A.T + t
    return th2


def test_hand_geometric_init_is_an_ellipsoid_around_the_palm():
    torch.manual_seed(0)
    f = HandField(n_freq_v=2, n_freq_r=1, **SMALL).double()
    th, L = pose()
    kin = posed_kinematics(th, L)
    Binv0 = kin.bone_transforms_inv[0, 0]
    R, t = Binv0[:3, :3].T, -(Binv0[:3, :3].T @ Binv0[:3, 3])  # root-aligned -> world
    c = f.centre.double()
    u = torch.randn(200, 3, dtype=D)
    u = u / u.norm(dim=-1, keepdim=True)
    with torch.no_grad():
        inside = f.sdf((c + 0.5 * u * f.axes.double()) @ R.T + t, th, L)
        outside = f.sdf((c + 2.0 * u * f.axes.double()) @ R.T + t, th, L)
        centre = f.sdf((c @ R.T + t)[None], th, L)
    assert (inside < 0).float().mean() > 0.95 and (outside > 0).float().mean() > 0.95
    assert abs(centre.item() + f.axes.min().item()) < 0.35 * f.axes.min().item()  # |p| - 1 = -1 at the centre


def test_hand_field_is_invariant_to_rigid_motion_and_normals_are_gradients():
    torch.manual_seed(0)
    f = HandField(n_freq_v=2, n_freq_r=1, **SMALL).double()
    with torch.no_grad():  # leave the initialisation so that the embedding matters
        for p in f.parameters():
            p.add_(0.05 * torch.randn_like(p))
    th, L = pose(1)
    J = posed_kinematics(th, L).joints[0]
    x = J[[0, 5, 8, 12]] + 0.004
    d = torch.nn.functional.normalize(torch.randn(4, 3, dtype=D), dim=-1)
    out = f(x, d, th, L)
    assert out.sdf.shape == (4,) and out.rgb.shape == (4, 3) and out.feature.shape == (4, 8)
    A, t = rigid()
    out2 = f(x @ A.T + t, d @ A.T, moved(th, A, t), L)
    torch.testing.assert_close(out2.sdf, out.sdf, atol=1e-9, rtol=0)
    torch.testing.assert_close(out2.rgb, out.rgb, atol=1e-9, rtol=0)
    torch.testing.assert_close(out2.normal, out.normal @ A.T, atol=1e-9, rtol=0)
    # normal = normalised finite-difference gradient of the SDF
    h = 1e-6
    fd = torch.stack([(f.sdf(x + h * e, th, L) - f.sdf(x - h * e, th, L)) / (2 * h) for e in torch.eye(3, dtype=D)], -1)
    torch.testing.assert_close(out.gradient, fd, atol=1e-6, rtol=1e-5)
    # gradients reach the pose and the networks
    thg = th.clone().requires_grad_(True)
    o = f(x, d, thg, L)
    (o.sdf.sum() + o.rgb.sum()).backward()
    assert thg.grad.abs().sum() > 0 and f.colour_net.layers[0].weight.grad.abs().sum() > 0
    assert f.shape_net.layers[0].weight.grad.abs().sum() > 0


def test_object_field_pose_equivariance_and_init_sphere():
    torch.manual_seed(0)
    f = ObjectField(n_freq_x=2, radius=0.05, **{**SMALL, "width": 64}).double()
    g = torch.Generator().manual_seed(1)
    x = torch.randn(30, 3, dtype=D, generator=g) * 0.04
    d = torch.nn.functional.normalize(torch.randn(30, 3, dtype=D, generator=g), dim=-1)
    I, z = torch.eye(3, dtype=D), torch.zeros(3, dtype=D)
    A, t = rigid(2)
    o1 = f(x, d, I, z)
    o2 = f(x @ A.T + t, d @ A.T, matrix_to_rotation_6d(A[None])[0], t)
    torch.testing.assert_close(o2.sdf, o1.sdf)
    torch.testing.assert_close(o2.rgb, o1.rgb)
    with torch.no_grad():
        u = torch.nn.functional.normalize(torch.randn(200, 3, dtype=D, generator=g), dim=-1)
        assert (f.sdf(0.5 * 0.05 * u, I, z) < 0).float().mean() > 0.95
        assert (f.sdf(2.0 * 0.05 * u, I, z) > 0).float().mean() > 0.95
    # the colour depends on the ray direction (in object coordinates)
    assert (f(x, -d, I, z).rgb - o1.rgb).abs().max() > 0
    box = f.world_bounds(A, t, margin=0.0)
    corners = f.bbox.double()
    assert box.shape == (2, 3) and (box[1] - box[0]).min() >= (corners[1] - corners[0]).min() - 1e-9


def test_density_hand_and_no_grad_mode():
    torch.manual_seed(0)
    f = DensityHandField(n_freq_v=2, n_freq_r=1, **SMALL)
    th, L = pose(0, torch.float32)
    x = posed_kinematics(th, L).joints[0]
    out = f(x, torch.nn.functional.normalize(torch.randn(21, 3), dim=-1), th, L)
    assert out.sdf.shape == (21,) and (out.sdf >= 0).all() and out.normal is None
    torch.testing.assert_close(f.density(x, th, L), out.sdf)
    h = HandField(n_freq_v=2, n_freq_r=1, **SMALL)
    with torch.no_grad():
        o = h(x, x, th, L)
    assert not o.sdf.requires_grad and not o.rgb.requires_grad and o.normal is not None


def test_scene_render_views_and_sdfs():
    torch.manual_seed(0)
    th, L = pose(0, torch.float32)
    hp = HandPose(th, L)
    centre = hp.joints().mean(0)
    obj = ObjectField(n_freq_x=2, radius=0.03, **SMALL)
    op = ObjectPose(torch.tensor([1.0, 0, 0, 0, 1, 0]), centre + torch.tensor([0.0, 0.0, -0.06]))
    scene = HOIScene(HandField(n_freq_v=2, n_freq_r=1, **SMALL), obj)
    K = torch.tensor([[40.0, 0, 7.5], [0, 40.0, 7.5], [0, 0, 1]])
    c2w = torch.eye(4)
    c2w[:3, 3] = centre - torch.tensor([0.0, 0.0, 0.4])
    rv = render_views(scene, hp, op, K, c2w, 16, 16, n_samples=8, n_importance=8, up_steps=2)
    assert rv.rgb.shape == (1, 3, 16, 16) and rv.mask.shape == rv.depth.shape == rv.hand_mask.shape == (1, 1, 16, 16)
    torch.testing.assert_close(rv.hand_mask + rv.object_mask, rv.mask, atol=1e-5, rtol=0)
    assert rv.mask.max() > 0.5 and rv.object_mask.max() > 0.5
    drawn = rv.mask[0, 0] > 0.9
    z = rv.depth[0, 0][drawn]
    assert ((z > 0.3) & (z < 0.5)).all()  # camera z of surfaces 0.3-0.5 m in front of it
    o, d = camera_rays(K, c2w, 16, 16)
    only_hand = scene.render(o, d, hp, None, n_samples=8, n_importance=8, up_steps=2)
    assert only_hand.field_opacity.shape == (256, 2) and only_hand.field_opacity[:, 1].abs().max() == 0
    assert scene.hand_sdf(o[:5], hp).shape == (5,) and scene.object_sdf(o[:5], op).shape == (5,)
    with pytest.raises(ValueError, match="no SDF"):
        HOIScene(DensityHandField(n_freq_v=2, n_freq_r=1, **SMALL)).hand_sdf(o[:5], hp)
    with pytest.raises(ValueError, match="no object"):
        HOIScene(HandField(n_freq_v=2, n_freq_r=1, **SMALL)).object_sdf(o[:5], op)
    with pytest.raises(ValueError, match="theta"):
        HandPose(th[:30], L)
