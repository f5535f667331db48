import pytest
import torch
import trimesh
from torch.autograd import gradcheck

from hoikit.geometry import axis_angle_to_matrix, is_watertight, self_intersections
from hoikit.hand import HandModel, KEYPOINT_NAMES, SKELETON_PARENTS, named_pose
from hoikit.hand.joints import FINGER_OF_SKELETON_JOINT
from hoikit.hand.model import MIRROR, load_builtin


@pytest.fixture(scope="module")
def hand():
    return HandModel()


def test_builtin_size_and_metadata(hand):
    assert hand.num_vertices == 778
    assert hand.faces.shape == (1552, 3)
    assert hand.joint_names == KEYPOINT_NAMES and len(hand.joint_names) == 21
    assert hand.parents == SKELETON_PARENTS
    assert hand.part_labels.shape == (778,) and set(hand.part_labels.tolist()) == set(range(16))


def test_rest_mesh_is_a_closed_single_manifold(hand):
    f = hand.faces.numpy()
    assert is_watertight(f)
    m = trimesh.Trimesh(hand.v_template.numpy(), f, process=False)
    assert m.is_watertight and m.is_winding_consistent
    assert len(m.split(only_watertight=False)) == 1
    assert m.euler_number == 2  # genus 0
    # 2-manifold at every vertex: the faces around it form one fan (a single cycle of edges).
    for vi in range(hand.num_vertices):
        ring = f[(f == vi).any(1)]
        opp = [tuple(r[(list(r).index(vi) + k) % 3] for k in (1, 2)) for r in ring]  # edge opposite vi
        nxt = dict(opp)
        assert len(nxt) == len(opp), f"vertex {vi}: repeated fan edge"
        start, cur, steps = opp[0][0], opp[0][0], 0
        while True:
            cur = nxt[cur]
            steps += 1
            if cur == start:
                break
        assert steps == len(opp), f"vertex {vi} is non-manifold (its fan is not one cycle)"
    assert m.volume > 0  # outward normals
    # Anthropometric plausibility: hand length (wrist to middle tip) and breadth at the knuckles.
    J = hand(torch.zeros(1, 48)).joints[0]
    length = (J[12] - J[0]).norm().item()
    assert 0.17 < length < 0.20
    breadth = (J[5] - J[17]).norm().item()
    assert 0.05 < breadth < 0.07  # index-to-little MCP centres (the surface breadth is ~8 cm)
    assert 2.0e-4 < m.volume < 4.5e-4  # m^3: adult hands are 300-450 cm^3


@pytest.mark.parametrize("pose", ["flat", "spread", "fist", "pinch", "relaxed", "point"])
def test_no_self_intersection_in_test_poses(hand, pose):
    with torch.no_grad():
        v = hand(named_pose(pose, hand.joint_frames)).vertices[0]
    assert len(self_intersections(v, hand.faces)) == 0


def test_fist_and_pinch_are_what_they_say(hand):
    with torch.no_grad():
        fist = hand(named_pose("fist", hand.joint_frames)).joints[0]
        pinch = hand(named_pose("pinch", hand.joint_frames)).joints[0]
        flat = hand(named_pose("flat", hand.joint_frames)).joints[0]
    # Fist: fingertips near the palm (within 5 cm of the wrist-MCP centroid); flat: far.
    palm_c = flat[[0, 5, 9, 13, 17]].mean(0)
    for tip in (8, 12, 16, 20):
        assert (fist[tip] - palm_c).norm() < 0.06 < (flat[tip] - palm_c).norm()
    # Pinch: thumb and index tips (nail ends) 1-2 cm apart, i.e. the pads touch.
    assert 0.008 < (pinch[4] - pinch[8]).norm().item() < 0.02


def test_skinning_weights_are_a_partition_of_unity(hand):
    W = hand.weights
    assert (W >= 0).all()
    assert torch.allclose(W.sum(1), torch.ones(778), atol=1e-6)
    assert ((W > 0).sum(1) <= 4).all()


def test_each_joint_moves_only_its_own_segment(hand):
    labels = hand.part_labels
    finger_of_part = torch.tensor(FINGER_OF_SKELETON_JOINT)[labels]
    rest = hand(torch.zeros(1, 48)).vertices[0]
    for j in range(1, 16):
        pose = torch.zeros(1, 48)
        pose[0, 3 * j:3 * j + 3] = torch.tensor([0.4, 0.3, -0.2])
        moved = (hand(pose).vertices[0] - rest).norm(dim=-1) > 1e-7
        # No vertex of another finger moves.
        other = (finger_of_part >= 0) & (finger_of_part != FINGER_OF_SKELETON_JOINT[j])
        assert not moved[other].any(), f"joint {j} moves another finger"
        # Every vertex of the joint's own segment and of its descendants moves.
        sub = {j}
        for c, p in enumerate(SKELETON_PARENTS):
            if p in sub:
                sub.add(c)
        own = torch.tensor([int(l) in sub for l in labels])
        assert moved[own].all()
        # Palm vertices far from the joint's segment stay (more than 4.5 cm from its bone).
        a = hand.J_template[j]
        children = [c for c, p in enumerate(SKELETON_PARENTS) if p == j]
        b = hand.J_template[children[0]] if children else hand.v_template[hand.tip_vertex_ids[{3: 1, 6: 2, 9: 4, 12: 3, 15: 0}[j]]]
        ab = b - a
        t = ((rest - a) @ ab / (ab @ ab)).clamp(0, 1)
        dist = (rest - (a + t[:, None] * ab)).norm(dim=-1)
        far = (labels == 0) & (dist > 0.045)
        assert not moved[far].any(), f"joint {j} moves the palm {dist[(labels == 0) & moved].max():.3f} m from its bone"


def test_zero_pose_gives_template_and_regressed_joints(hand):
    out = hand(torch.zeros(2, 48))
    assert torch.allclose(out.vertices[0], hand.v_template, atol=1e-7)
    d = load_builtin()
    skel = torch.tensor(d["skeleton_joints"], dtype=torch.float32)
    assert torch.allclose(out.transforms[0, :, :3, 3], skel, atol=1e-4)  # regressor reproduces the skeleton
    assert torch.allclose(out.transforms[0, :, :3, :3], torch.eye(3).expand(16, 3, 3))
    assert out.joints.shape == (2, 21, 3)


def test_rigid_global_rotation_and_translation(hand):
    aa = torch.tensor([[0.3, -1.2, 0.5]])
    t = torch.tensor([[0.1, -0.2, 0.6]])
    pose = torch.zeros(1, 48)
    pose[:, :3] = aa
    out = hand(pose, trans=t)
    R = axis_angle_to_matrix(aa)[0]
    J0 = hand.J_template[0]
    expected = (hand.v_template - J0) @ R.T + J0 + t
    assert torch.allclose(out.vertices[0], expected, atol=1e-6)


def test_matrix_pose_equals_axis_angle_pose(hand):
    pose = 0.3 * torch.randn(3, 48)
    a = hand(pose)
    b = hand(axis_angle_to_matrix(pose.view(3, 16, 3)))
    assert torch.allclose(a.vertices, b.vertices, atol=1e-6)


def test_joint_transforms_follow_the_kinematic_chain(hand):
    pose = 0.3 * torch.randn(2, 48)
    out = hand(pose)
    R = axis_angle_to_matrix(pose.view(2, 16, 3))
    T = out.transforms
    for j in range(1, 16):
        p = SKELETON_PARENTS[j]
        assert torch.allclose(T[:, j, :3, :3], T[:, p, :3, :3] @ R[:, j], atol=1e-5)
        bone = hand.J_template[j] - hand.J_template[p]
        assert torch.allclose(T[:, j, :3, 3], T[:, p, :3, 3] + (T[:, p, :3, :3] @ bone), atol=1e-6)


def test_pca_with_all_components_reproduces_axis_angle():
    full = HandModel(use_pca=False, flat_hand_mean=False)
    pca = HandModel(use_pca=True, ncomps=45, flat_hand_mean=False)
    fingers = 0.2 * torch.randn(2, 45)
    comps = pca.hands_components
    coeffs = torch.linalg.solve(comps.T, fingers.T).T  # fingers = coeffs @ comps
    g = torch.randn(2, 3) * 0.1
    a = full(torch.cat([g, fingers], 1)).vertices
    b = pca(torch.cat([g, coeffs], 1)).vertices
    assert torch.allclose(a, b, atol=1e-5)
    # flat_hand_mean=False: the zero pose is the mean pose, not the flat hand.
    assert not torch.allclose(full(torch.zeros(1, 48)).vertices[0], full.v_template, atol=1e-3)
    assert pca.pose_dim == 48
    assert HandModel(use_pca=True, ncomps=6).pose_dim == 9


def test_shape_space(hand):
    z = torch.zeros(1, 48)
    rest = hand(z)
    size = torch.zeros(1, 10)
    size[0, 0] = 1.0  # one standard deviation of overall size = +6 %
    big = hand(z, shape=size)
    assert torch.allclose(big.joints, rest.joints * 1.06, atol=2e-4)
    assert torch.allclose(big.vertices, rest.vertices * 1.06, atol=1e-6)
    # Finger length (+7 %) lengthens the middle finger, not the palm.
    fl = torch.zeros(1, 10)
    fl[0, 4] = 1.0
    longer = hand(z, shape=fl).joints[0]
    r = rest.joints[0]
    assert torch.isclose((longer[12] - longer[9]).norm(), (r[12] - r[9]).norm() * 1.07, rtol=0.02)
    assert torch.isclose((longer[9] - longer[0]).norm(), (r[9] - r[0]).norm(), rtol=5e-3)  # within 0.5 mm
    # Each shape direction changes the mesh, and the shaped mesh stays free of self-intersections.
    for k in range(10):
        b = torch.zeros(1, 10)
        b[0, k] = 2.0
        v = hand(z, shape=b).vertices[0]
        assert (v - rest.vertices[0]).abs().max() > 1e-3
        assert len(self_intersections(v.detach(), hand.faces)) == 0


def test_left_hand_is_the_mirrored_right():
    right, left = HandModel("right"), HandModel("left")
    M = torch.tensor(MIRROR, dtype=torch.float32)
    pose_r = 0.3 * torch.randn(2, 48)
    pose_l = (pose_r.view(2, 16, 3) * torch.tensor([-1.0, -1.0, 1.0])).view(2, 48)
    t = torch.randn(2, 3) * 0.1
    shape = torch.randn(2, 10)
    a = right(pose_r, shape, t)
    b = left(pose_l, shape, t @ M)
    assert torch.allclose(b.vertices, a.vertices @ M, atol=1e-6)
    assert torch.allclose(b.joints, a.joints @ M, atol=1e-6)
    m = trimesh.Trimesh(left.v_template.numpy(), left.faces.numpy(), process=False)
    assert m.volume > 0  # faces flipped: normals still point out
    # The same anatomical angles mean the same motion on both sides.
    for name in ("fist", "pinch"):
        pr, pl = named_pose(name, right.joint_frames), named_pose(name, left.joint_frames)
        assert torch.allclose(left(pl).vertices, right(pr).vertices @ M, atol=1e-5)


def test_float64_gradcheck_through_the_model():
    hand = HandModel(dtype=torch.float64)
    pose = (0.3 * torch.randn(1, 48, dtype=torch.float64)).requires_grad_(True)
    shape = torch.randn(1, 10, dtype=torch.float64, requires_grad=True)
    trans = torch.randn(1, 3, dtype=torch.float64, requires_grad=True)
    sub = torch.arange(0, 778, 37)

    def f(p, s, t):
        o = hand(p, s, t)
        return o.vertices[:, sub], o.joints

    assert gradcheck(f, (pose, shape, trans), eps=1e-6, atol=1e-6)


def test_bad_inputs_get_clear_errors(hand):
    with pytest.raises(ValueError, match=r"\(B, 48\)"):
        hand(torch.zeros(1, 45))
    with pytest.raises(ValueError, match=r"shape must be \(B, 10\)"):
        hand(torch.zeros(1, 48), shape=torch.zeros(1, 5))
    with pytest.raises(ValueError, match="NaN"):
        hand(torch.full((1, 48), float("nan")))
    with pytest.raises(ValueError, match="dtype"):
        hand(torch.zeros(1, 48, dtype=torch.float64))
    with pytest.raises(ValueError, match="side"):
        HandModel(side="middle")
    with pytest.raises(FileNotFoundError, match="mano.is.tue.mpg.de"):
        HandModel(model="/nonexistent/MANO_RIGHT.pkl")


def test_float64_and_batch_consistency():
    h32, h64 = HandModel(), HandModel(dtype=torch.float64)
    pose = 0.4 * torch.randn(5, 48, dtype=torch.float64)
    a = h64(pose).vertices
    b = h32(pose.float()).vertices
    assert a.dtype == torch.float64
    assert torch.allclose(a.float(), b, atol=1e-5)
    one = h64(pose[2:3]).vertices
    assert torch.allclose(one[0], a[2], atol=1e-12)
