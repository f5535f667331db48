import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from hoikit.metrics.mesh import (
    FREIHAND_THRESHOLDS_MM, HAND_THRESHOLDS_CM, OBJECT_THRESHOLDS_CM, box_corner_error_cm, chamfer_cm2,
    freihand_vertex_fscore, fscore, joint_error_cm, object_center_error_cm, surface_metrics,
)


def sphere_points(radius, n, seed):
    """Points exactly on a sphere (uniform directions), metres."""
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return radius * d / np.linalg.norm(d, axis=1, keepdims=True)


def brute_force_nn(a, b):
    """Slow, obviously correct nearest-neighbour distances a -> b from the full distance matrix."""
    return np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)).min(1)


# --------------------------------------------------------------------------- Chamfer


def area_cm2(mesh) -> float:
    return float(mesh.area) * 1e4


def test_identical_meshes_give_the_sampling_floor_and_point_sets_zero():
    # Two independent uniform samples of one surface, rho = n / area per cm^2: the squared distance
    # from a point to the other sample's nearest point is ~ Exp(pi rho) (a Poisson process in the
    # tangent plane), so each direction adds 1 / (pi rho) and F at threshold t is 1 - exp(-pi rho t^2).
    m = trimesh.creation.icosphere(subdivisions=3, radius=0.04)
    n = 5000
    rho = n / area_cm2(m)
    torch_pair = (torch.tensor(m.vertices), torch.tensor(m.faces))
    for other in (m, (np.asarray(m.vertices), np.asarray(m.faces)), torch_pair):
        assert chamfer_cm2(m, other, n=n) == pytest.approx(2 / (np.pi * rho), rel=0.05)
        res = fscore(m, other, HAND_THRESHOLDS_CM + OBJECT_THRESHOLDS_CM, n=n)
        assert res[0.1] == pytest.approx(1 - np.exp(-np.pi * rho * 0.1**2), abs=0.02)
        assert all(res[t] == 1.0 and res.precision[t] == 1.0 and res.recall[t] == 1.0 for t in (0.5, 1.0))
    pts = sphere_points(0.04, 500, 0)
    assert chamfer_cm2(pts, pts.copy()) == 0.0  # point sets are used as they are


def concentric_icospheres(r_a=0.050, r_b=0.052):
    return (trimesh.creation.icosphere(subdivisions=4, radius=r_a),
            trimesh.creation.icosphere(subdivisions=4, radius=r_b))


def test_concentric_icospheres_of_one_topology_match_the_analytic_value():
    # Radii 5.0 and 5.2 cm, the same faces: the exact surfaces give 2 * 0.2^2 = 0.08 cm^2, and
    # independent samples add 1 / (pi rho) per direction (see above): 0.0869 cm^2 at n = 30000.
    # Sampling both surfaces from one stream pairs the points face by face and gives ~0.080.
    a, b = concentric_icospheres()
    n = 30000
    expected = 2 * 0.2**2 + 1 / (np.pi * n / area_cm2(a)) + 1 / (np.pi * n / area_cm2(b))
    cds = [chamfer_cm2(a, b, n=n, seed=s) for s in range(3)]
    assert np.mean(cds) == pytest.approx(expected, rel=0.005)  # facets' sagitta: -0.2 %; noise 0.03 %
    # F-score at 0.22 cm: a point counts when its tangential gap s has s^2 < 0.22^2 - 0.2^2 (one stream: all)
    t, s2 = 0.22, 0.22**2 - 0.2**2
    p_ab, p_ba = 1 - np.exp(-np.pi * n / area_cm2(b) * s2), 1 - np.exp(-np.pi * n / area_cm2(a) * s2)
    res = fscore(a, b, t, n=n)
    assert res.precision[t] == pytest.approx(p_ab, abs=0.02) and res.recall[t] == pytest.approx(p_ba, abs=0.02)


def test_face_order_does_not_change_the_expected_value():
    a, b = concentric_icospheres()
    perm = np.random.default_rng(0).permutation(len(b.faces))
    b_perm = (np.asarray(b.vertices), np.asarray(b.faces)[perm])
    a_perm = (np.asarray(a.vertices), np.asarray(a.faces)[np.random.default_rng(1).permutation(len(a.faces))])
    base = np.mean([chamfer_cm2(a, b, n=20000, seed=s) for s in range(3)])
    for x, y in ((a, b_perm), (a_perm, b), (a_perm, b_perm)):
        assert np.mean([chamfer_cm2(x, y, n=20000, seed=s) for s in range(3)]) == pytest.approx(base, rel=0.005)
        f = np.mean([surface_metrics(x, y, 0.22, n=20000, seed=s).fscore[0.22] for s in range(3)])
        assert f == pytest.approx(np.mean([fscore(a, b, 0.22, n=20000, seed=s)[0.22] for s in range(3)]), abs=0.01)


def reference_chamfer_fscore(mesh_a, mesh_b, thresholds_cm, n, seed):
    """The AlignSDF/gSDF formula with independent trimesh samples of each surface (cm, cm^2)."""
    pa = trimesh.sample.sample_surface(mesh_a, n, seed=seed)[0] * 100
    pb = trimesh.sample.sample_surface(mesh_b, n, seed=seed + 1000)[0] * 100
    d_ab = cKDTree(pb).query(pa)[0]
    d_ba = cKDTree(pa).query(pb)[0]
    f = {}
    for t in thresholds_cm:
        p, r = np.mean(d_ab < t), np.mean(d_ba < t)
        f[t] = 2 * p * r / (p + r) if p + r > 0 else 0.0
    return np.mean(d_ab**2) + np.mean(d_ba**2), f


def test_same_topology_hands_agree_with_an_independent_sampling_reference():
    # Two built-in hands of the same topology, poses a few degrees apart (a good prediction), 30k samples.
    from hoikit.hand import HandModel

    hand = HandModel()
    pose = torch.zeros(2, 48, dtype=torch.float64)
    pose[1, 3:] = torch.from_numpy(np.random.default_rng(2).normal(scale=0.05, size=45))
    out = hand.to(torch.float64)(pose, torch.zeros(2, 10, dtype=torch.float64), torch.zeros(2, 3, dtype=torch.float64))
    faces = hand.faces.numpy()
    pred, gt = (trimesh.Trimesh(out.vertices[k].numpy(), faces, process=False) for k in (1, 0))
    thr = HAND_THRESHOLDS_CM
    ref = [reference_chamfer_fscore(pred, gt, thr, 30000, seed) for seed in range(3)]
    ours = [surface_metrics(pred, gt, thr, n=30000, seed=seed) for seed in range(3)]
    ref_cd, our_cd = np.mean([r[0] for r in ref]), np.mean([o.chamfer_cm2 for o in ours])
    assert our_cd == pytest.approx(ref_cd, rel=0.02)
    for t in thr:
        assert np.mean([o.fscore[t] for o in ours]) == pytest.approx(np.mean([r[1][t] for r in ref]), rel=0.02)


def test_concentric_sphere_point_sets_give_known_chamfer():
    r1, r2, n = 0.05, 0.06, 20000
    cd = chamfer_cm2(sphere_points(r1, n, 1), sphere_points(r2, n, 2))
    exact = 2 * ((r2 - r1) * 100) ** 2  # 2 cm^2
    # Every squared NN distance is >= (r2 - r1)^2, so cd >= exact. Above it, the tangential gap to
    # the nearest neighbour of a uniform sample of density n / (4 pi r^2) adds E[s^2] = 4 r^2 / n
    # per direction: (4 * 25 + 4 * 36) / 20000 = 0.0122 cm^2; allow 2.5x that.
    assert exact <= cd <= exact + 0.03


def test_concentric_icospheres_give_known_chamfer():
    a = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    b = trimesh.creation.icosphere(subdivisions=5, radius=0.06)
    cd = chamfer_cm2(a, b, n=10000, seed=3)
    assert cd == pytest.approx(2.0, rel=0.02)  # sampling gap (~1.2%) plus the facets' sagitta (<0.2%)


def test_kdtree_chamfer_and_fscore_match_brute_force():
    rng = np.random.default_rng(4)
    a, b = rng.uniform(-0.05, 0.05, (300, 3)), rng.uniform(-0.05, 0.05, (410, 3))
    d_ab, d_ba = brute_force_nn(a * 100, b * 100), brute_force_nn(b * 100, a * 100)
    ref = np.mean(d_ab**2) + np.mean(d_ba**2)
    assert abs(chamfer_cm2(a, b) - ref) < 1e-9
    res = fscore(a, b, (0.5, 1.0, 2.0))
    for t in (0.5, 1.0, 2.0):
        p, r = np.mean(d_ab < t), np.mean(d_ba < t)
        assert res.precision[t] == p and res.recall[t] == r
        assert abs(res[t] - 2 * p * r / (p + r)) < 1e-12
    both = surface_metrics(a, b, (0.5, 1.0, 2.0))
    assert abs(both.chamfer_cm2 - ref) < 1e-9 and both.fscore.f == res.f


def test_one_millimetre_shift_gives_point_02_cm2():
    grid = np.stack(np.meshgrid(*[np.arange(4) * 0.05] * 3, indexing="ij"), -1).reshape(-1, 3)
    shifted = grid + np.array([0.001, 0.0, 0.0])
    assert chamfer_cm2(grid, shifted) == pytest.approx(2 * 0.1**2, abs=1e-12)  # 0.1 cm each way
    assert chamfer_cm2(torch.tensor(grid), torch.tensor(shifted)) == pytest.approx(0.02, abs=1e-12)


def test_sampling_is_seeded_and_deterministic():
    a = trimesh.creation.box(extents=(0.1, 0.05, 0.02))
    b = trimesh.creation.icosphere(subdivisions=3, radius=0.04)
    first = chamfer_cm2(a, b, n=3000, seed=7)
    assert chamfer_cm2(a, b, n=3000, seed=7) == first
    other = chamfer_cm2(a, b, n=3000, seed=8)
    assert other != first and other == pytest.approx(first, rel=0.05)
    pair = (torch.tensor(a.vertices, dtype=torch.float32), torch.tensor(a.faces))
    assert chamfer_cm2(pair, b, n=3000, seed=7) == pytest.approx(first, rel=1e-5)


# --------------------------------------------------------------------------- F-score


def test_fscore_hand_computed_with_strict_threshold():
    gt = np.array([[0.0, 0, 0], [0.5, 0, 0]])  # metres
    pred = np.array([[0.0, 0, 0.002], [0.5, 0, 0.01], [0.0, 0.3, 0]])
    # pred -> gt: 0.2, 1.0, 30 cm; gt -> pred: 0.2, 1.0 cm.
    res = fscore(pred, gt, (0.1, 0.5, 1.0, 1.0001))
    assert res[0.1] == 0.0 and res.precision[0.1] == 0.0 and res.recall[0.1] == 0.0
    for t in (0.5, 1.0):  # 1.0 cm exactly is not < 1.0
        assert res.precision[t] == pytest.approx(1 / 3) and res.recall[t] == 0.5
        assert res[t] == pytest.approx(0.4)  # 2 (1/3)(1/2) / (5/6)
    assert res.precision[1.0001] == pytest.approx(2 / 3) and res.recall[1.0001] == 1.0
    assert res[1.0001] == pytest.approx(0.8)
    assert fscore(pred, gt, 0.5)[0.5] == pytest.approx(0.4)  # a single threshold


def test_freihand_vertex_fscore_with_and_without_alignment():
    rng = np.random.default_rng(5)
    gt = rng.uniform(-0.05, 0.05, (778, 3))
    rot = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix()
    pred = 1.2 * gt @ rot.T + np.array([0.1, 0.0, -0.05])
    assert freihand_vertex_fscore(gt, gt)[5] == 1.0
    assert freihand_vertex_fscore(pred, gt)[5] < 0.5
    aligned = freihand_vertex_fscore(pred, gt, align=True)
    assert aligned.keys() == {5.0, 15.0} and aligned[5] == 1.0 and aligned.precision[15] == 1.0
    mirrored = gt * np.array([-1.0, 1.0, 1.0])
    assert freihand_vertex_fscore(mirrored, gt, align=True)[5] == 1.0  # reflections allowed (scipy's)
    assert freihand_vertex_fscore(mirrored, gt, align=True, allow_reflection=False)[5] < 1.0


def test_freihand_vertex_fscore_hand_computed_and_batch_mean():
    gt = np.array([[0.0, 0, 0], [0.1, 0, 0]])
    pred = np.array([[0.0, 0, 0.005], [0.1, 0, 0.003]])  # 5 mm (not < 5) and 3 mm
    res = freihand_vertex_fscore(pred, gt, FREIHAND_THRESHOLDS_MM)
    assert res[5] == pytest.approx(0.5) and res[15] == 1.0
    far = pred + np.array([0.0, 0.0, 0.05])
    batch = freihand_vertex_fscore(torch.tensor(np.stack([gt, far])), torch.tensor(np.stack([gt, gt])))
    assert batch[5] == pytest.approx(0.5) and batch.recall[15] == pytest.approx(0.5)


# --------------------------------------------------------------------------- errors in cm


def test_joint_center_and_corner_errors_are_analytic():
    gt = np.random.default_rng(6).normal(size=(2, 21, 3)) * 0.05
    assert joint_error_cm(gt + np.array([0.003, 0.004, 0.0]), gt) == pytest.approx(0.5, abs=1e-12)
    assert joint_error_cm(torch.tensor(gt[0]), torch.tensor(gt[0])) == 0.0
    centres = np.zeros((2, 3))
    assert object_center_error_cm(np.array([[0.01, 0, 0], [0, 0.02, 0]]), centres) == pytest.approx(1.5)
    assert object_center_error_cm([0.0, 0.0, 0.03], [0.0, 0.0, 0.0]) == pytest.approx(3.0)
    corners = np.asarray(trimesh.creation.box(extents=(0.1, 0.06, 0.04)).vertices)  # (8, 3)
    assert box_corner_error_cm(corners + np.array([0.0, 0.0, 0.02]), corners) == pytest.approx(2.0)
    flipped = corners * np.array([-1.0, -1.0, 1.0])  # 180 deg about z: each corner moves 2 |(x, y)|
    assert box_corner_error_cm(flipped[None], corners[None]) == pytest.approx(2 * np.hypot(5, 3))


# --------------------------------------------------------------------------- bad input


def test_bad_inputs_raise_clear_errors():
    m = trimesh.creation.icosphere(subdivisions=1, radius=0.04)
    pts = sphere_points(0.04, 50, 0)
    nan = pts.copy()
    nan[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        chamfer_cm2(nan, pts)
    with pytest.raises(ValueError, match="NaN"):
        chamfer_cm2((np.full((3, 3), np.nan), np.array([[0, 1, 2]])), m)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        chamfer_cm2(pts[:, :2], pts)
    with pytest.raises(ValueError, match="empty"):
        chamfer_cm2((np.asarray(m.vertices), np.zeros((0, 3), dtype=np.int64)), m)
    with pytest.raises(ValueError, match="empty"):
        fscore(np.zeros((0, 3)), pts, 0.5)
    with pytest.raises(ValueError, match="indices"):
        chamfer_cm2((np.asarray(m.vertices), np.array([[0, 1, 999]])), m)
    with pytest.raises(ValueError, match="zero surface area"):
        chamfer_cm2((np.zeros((3, 3)), np.array([[0, 1, 2]])), m)
    with pytest.raises(ValueError, match="positive integer"):
        chamfer_cm2(m, m, n=0)
    with pytest.raises(ValueError, match="thresholds"):
        fscore(m, m, (-0.5,))
    with pytest.raises(ValueError, match="trimesh.Trimesh"):
        chamfer_cm2("mesh.obj", m)
    with pytest.raises(ValueError, match="differ"):
        joint_error_cm(np.zeros((2, 21, 3)), np.zeros((2, 20, 3)))
    with pytest.raises(ValueError, match=r"\(8, 3\)"):
        box_corner_error_cm(np.zeros((2, 4, 3)), np.zeros((2, 4, 3)))
    with pytest.raises(ValueError, match="NaN"):
        object_center_error_cm(np.array([np.nan, 0, 0]), np.zeros(3))
    with pytest.raises(ValueError, match="differ"):
        freihand_vertex_fscore(np.zeros((778, 3)), np.zeros((777, 3)))
