import math

import numpy as np
import pytest
import torch
import trimesh

from hoikit.geometry import is_watertight
from hoikit.metrics.contact import (
    _is_closed_and_oriented, contact_ratio, in_contact, intersection_volume_cm3, penetration_depth_cm,
    signed_distance,
)


def box(extents, centre=(0.0, 0.0, 0.0)):
    m = trimesh.creation.box(extents=extents)
    m.apply_translation(centre)
    return m


def box_sdf(p, half):
    """Analytic signed distance to an axis-aligned box of half-extents ``half`` centred at 0."""
    q = np.abs(p) - half
    return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0)


# --------------------------------------------------------------------------- signed distance


def test_signed_distance_to_unit_cube_matches_analytic():
    cube = box((1.0, 1.0, 1.0))
    pts = np.array([
        [0.0, 0, 0], [0.4, 0, 0], [0.2, 0.3, -0.1],  # inside: -0.5, -0.1, -0.2
        [0.8, 0, 0], [0.8, 0.9, 0], [1.0, 1.0, 1.0],  # outside: face, edge, corner regions
        [0.5, 0.1, 0.2],  # on the surface
    ])
    expected = np.array([-0.5, -0.1, -0.2, 0.3, 0.5, math.sqrt(3) / 2, 0.0])
    sd = signed_distance(pts, cube.vertices, cube.faces)
    assert np.allclose(sd, expected, atol=1e-12)
    rand = np.random.default_rng(0).uniform(-1.0, 1.0, (2000, 3))
    assert np.allclose(signed_distance(rand, cube.vertices, cube.faces), box_sdf(rand, 0.5), atol=1e-12)
    t = signed_distance(torch.tensor(pts, dtype=torch.float32), torch.tensor(cube.vertices), torch.tensor(cube.faces))
    assert t.dtype == torch.float32 and torch.allclose(t, torch.tensor(expected, dtype=torch.float32), atol=1e-6)


def test_inside_out_closed_mesh_keeps_inside_negative():
    cube = box((1.0, 1.0, 1.0))
    pts = np.random.default_rng(1).uniform(-1.0, 1.0, (500, 3))
    sd = signed_distance(pts, cube.vertices, np.asarray(cube.faces)[:, ::-1])
    assert np.allclose(sd, box_sdf(pts, 0.5), atol=1e-12)


def test_open_mesh_raises_unless_allow_open():
    cube = box((1.0, 1.0, 1.0))
    f = np.asarray(cube.faces)
    open_faces = f[~np.all(cube.vertices[f][..., 0] == 0.5, axis=1)]  # the +x side removed
    assert len(open_faces) == 10
    pts = np.array([[0.0, 0, 0], [-0.1, -0.2, 0.1], [2.0, 0, 0], [0, -3.0, 0]])
    with pytest.raises(ValueError, match="watertight"):
        signed_distance(pts, cube.vertices, open_faces)
    with pytest.raises(ValueError, match="allow_open=True"):
        penetration_depth_cm(pts, (cube.vertices, open_faces))
    sd = signed_distance(pts, cube.vertices, open_faces, allow_open=True)
    # Inside (winding number 5/6 at the centre): distances to the remaining sides; outside the
    # hole, (2, 0, 0) is nearest to the rim of the missing side, sqrt(1.5^2 + 0.5^2) away.
    assert np.allclose(sd, [-0.5, -0.3, math.sqrt(2.5), 2.5], atol=1e-12)
    sd_flipped = signed_distance(pts, cube.vertices, open_faces[:, ::-1], allow_open=True)
    assert np.array_equal(sd, sd_flipped)  # |w| > 0.5 does not depend on orientation
    assert in_contact(pts[:1], (cube.vertices, open_faces), allow_open=True)


def test_fast_watertight_check_agrees_with_geometry():
    cube = box((1.0, 1.0, 1.0))
    f = np.asarray(cube.faces)
    one_flipped = f.copy()
    one_flipped[0] = one_flipped[0, ::-1]
    unmerged = trimesh.Trimesh(cube.vertices[f].reshape(-1, 3), np.arange(36).reshape(12, 3), process=False)
    cases = [
        (cube.vertices, f), (cube.vertices, f[2:]), (cube.vertices, one_flipped),
        (cube.vertices, np.concatenate([f, f[:1]])), (unmerged.vertices, unmerged.faces),
        (trimesh.creation.icosphere(subdivisions=3).vertices, trimesh.creation.icosphere(subdivisions=3).faces),
    ]
    got = [_is_closed_and_oriented(np.asarray(ff, dtype=np.int64), len(v)) for v, ff in cases]
    assert got == [is_watertight(ff) for _, ff in cases] == [True, False, False, False, False, True]


# --------------------------------------------------------------------------- penetration and contact


def test_penetration_depth_of_points_at_known_depths():
    obj = box((0.1, 0.1, 0.1))  # 10 cm cube
    depths_cm = np.array([0.5, 1.2, 2.0])
    inside = np.stack([0.05 - depths_cm / 100, np.zeros(3), np.zeros(3)], 1)
    outside = np.array([[0.08, 0.0, 0.0], [0.0, 0.2, 0.0]])
    assert penetration_depth_cm(np.concatenate([outside, inside]), obj) == pytest.approx(2.0, abs=1e-10)
    assert penetration_depth_cm(outside, obj) == 0.0
    assert penetration_depth_cm(np.array([[0.05, 0.01, 0.02]]), obj) == pytest.approx(0.0, abs=1e-12)  # on the surface
    pair = (torch.tensor(obj.vertices), torch.tensor(obj.faces))
    assert penetration_depth_cm(torch.tensor(inside[:2]), pair) == pytest.approx(1.2, abs=1e-10)


def test_contact_ratio_over_samples_with_known_answers():
    obj = box((1.0, 1.0, 1.0))  # exactly representable faces at +-0.5
    apart = np.array([[0.7, 0, 0], [0.9, 0.1, 0]])  # min sd 0.2 > 0
    touching = np.array([[0.5, 0.0, 0.0], [0.9, 0, 0]])  # min sd exactly 0 (libigl returns 0.0 here)
    penetrating = np.array([[0.45, 0, 0], [0.8, 0, 0]])  # min sd -0.05
    far = np.array([[3.0, 3.0, 3.0], [4.0, 0, 0]])
    samples = [apart, touching, penetrating, far]
    assert [in_contact(s, obj) for s in samples] == [False, True, True, False]
    assert contact_ratio(samples, obj) == 50.0
    assert contact_ratio(np.stack(samples), [obj] * 4) == 50.0
    assert contact_ratio(torch.tensor(np.stack(samples[1:3])), (obj.vertices, obj.faces)) == 100.0
    assert contact_ratio([apart], [obj]) == 0.0
    with pytest.raises(ValueError, match="one per sample"):
        contact_ratio(samples, [obj, obj])
    with pytest.raises(ValueError, match="at least one"):
        contact_ratio([], obj)


# --------------------------------------------------------------------------- intersection volume


def test_intersection_volume_of_overlapping_boxes_on_the_centred_grid():
    h = 0.5  # cm
    a = box((0.04, 0.03, 0.05))
    b = box((0.04, 0.03, 0.05), centre=(0.017, 0.013, 0.019))
    L = np.array([2.3, 1.7, 3.1])  # overlap edges in cm; exact volume 12.121 cm^3
    # The centred grid is anchored half a cell outside the overlap's lower corner, so each axis
    # counts round(L / h) centres: 5, 3, 6 -> 90 voxels -> 11.25 cm^3, inside the derived bound
    # [prod(L - h/2), prod(L + h/2)] = [8.47, 16.66] around the exact 12.121.
    iv = intersection_volume_cm3(a, b, voxel_cm=h, grid="centred")
    assert iv == pytest.approx(90 * h**3, abs=1e-12)
    assert np.prod(L - h / 2) <= iv <= np.prod(L + h / 2)
    # Edges that are multiples of the voxel are counted exactly, at any grid.
    assert intersection_volume_cm3(a, b, voxel_cm=0.1, grid="centred") == pytest.approx(np.prod(L), rel=1e-9)
    c = box((0.04, 0.03, 0.05), centre=(0.02, 0.015, 0.02))  # overlap 2.0 x 1.5 x 3.0 cm
    assert intersection_volume_cm3(a, c, grid="centred") == pytest.approx(9.0, abs=1e-12)
    assert intersection_volume_cm3(c, a, grid="centred") == pytest.approx(9.0, abs=1e-12)  # symmetric
    # The protocol's lattice starts at the overlap's lower corner, so for boxes its first interior
    # point on each axis is one cell in: ceil(L / h) - 1 of them, 4 x 3 x 6 -> 72 points.
    assert intersection_volume_cm3(a, b, voxel_cm=h) == pytest.approx(72 * h**3, abs=1e-12)
    with pytest.raises(ValueError, match="grid"):
        intersection_volume_cm3(a, b, grid="center")


def gsdf_lattice_volume_cm3(hand, obj, res=0.005):
    """gSDF's contact evaluation, written out: its lattice (float32 running sums from one cell below
    the overlap of the bounding boxes) and inside tests by the winding number (``> 0.5``)."""
    import igl

    (hv, hf), (ov, of) = hand, obj
    lo, hi = np.maximum(hv.min(0), ov.min(0)), np.minimum(hv.max(0), ov.max(0))
    if not (hi > lo).all():
        return 0.0
    start, stop = lo - res, hi + res
    axes = []
    for i in range(3):
        x = [np.float32(start[i])]
        for _ in range(int((stop[i] - start[i]) / res)):
            x.append(np.float32(x[-1] + np.float32(res)))
        axes.append(np.array(x, dtype=np.float64))
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    inside = (igl.winding_number(hv, hf, pts) > 0.5) & (igl.winding_number(ov, of, pts) > 0.5)
    return inside.sum() * (res * 100) ** 3


def test_intersection_volume_matches_the_protocol_lattice_on_posed_hands():
    from hoikit.hand import NAMED_POSES, HandModel, named_pose

    hand = HandModel().to(torch.float64)
    faces = hand.faces.numpy().astype(np.int64)
    rng = np.random.default_rng(0)
    ours, centred, ref = [], [], []
    for name in list(NAMED_POSES)[:4]:
        hv = hand(named_pose(name, hand.joint_frames).double(), torch.zeros(1, 10, dtype=torch.float64),
                  torch.zeros(1, 3, dtype=torch.float64)).vertices[0].numpy()
        ball = trimesh.creation.icosphere(subdivisions=3, radius=0.03)
        ball.apply_translation(hv[rng.integers(len(hv))] + rng.normal(scale=0.01, size=3))
        obj = (np.asarray(ball.vertices), np.asarray(ball.faces))
        ours.append(intersection_volume_cm3((hv, faces), obj))
        centred.append(intersection_volume_cm3((hv, faces), obj, grid="centred"))
        ref.append(gsdf_lattice_volume_cm3((hv, faces), obj))
    assert min(ref) > 1.0  # every hand overlaps its ball
    assert ours == pytest.approx(ref, abs=1e-9)  # the same points, counted the same
    assert centred != pytest.approx(ref, abs=1e-9)  # half a cell away: other points


def test_intersection_volume_disjoint_or_touching_boxes_is_zero():
    a = box((0.04, 0.03, 0.05))
    assert intersection_volume_cm3(a, box((0.04, 0.03, 0.05), centre=(0.1, 0.0, 0.0))) == 0.0
    assert intersection_volume_cm3(a, box((0.04, 0.03, 0.05), centre=(0.04, 0.0, 0.0))) == 0.0  # shared face
    # bounding boxes overlap, meshes do not: a small cube in the corner region outside a sphere
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    assert intersection_volume_cm3(ball, box((0.01, 0.01, 0.01), centre=(0.045, 0.045, 0.045))) == 0.0


def test_intersection_volume_of_two_spheres_converges_to_the_lens():
    R, d = 0.03, 0.02
    a = trimesh.creation.icosphere(subdivisions=4, radius=R)
    b = trimesh.creation.icosphere(subdivisions=4, radius=R)
    b.apply_translation((d, 0.0, 0.0))
    lens = math.pi * (4 * R + d) * (2 * R - d) ** 2 / 12 * 1e6  # cm^3, 58.64
    # Heuristic tolerance: boundary-cell errors largely cancel; 2% at 0.25 cm (rigorous bound
    # sqrt(3) * area * h is ~55% here), plus the icosphere's <0.5% volume deficit.
    for grid in ("protocol", "centred"):
        assert intersection_volume_cm3(a, b, voxel_cm=0.25, grid=grid) == pytest.approx(lens, rel=0.02)


def test_intersection_volume_needs_closed_meshes_or_allow_open():
    a = box((0.04, 0.03, 0.05))
    b = box((0.04, 0.03, 0.05), centre=(0.02, 0.015, 0.02))
    open_a = (np.asarray(a.vertices), np.asarray(a.faces)[2:])
    with pytest.raises(ValueError, match="watertight"):
        intersection_volume_cm3(open_a, b)
    assert 0.0 < intersection_volume_cm3(open_a, b, allow_open=True, grid="centred") <= 9.0 + 1e-12
    mm = box((40.0, 30.0, 50.0))  # millimetres by mistake
    with pytest.raises(ValueError, match="metres"):
        intersection_volume_cm3(mm, mm)
    with pytest.raises(ValueError, match="voxel_cm"):
        intersection_volume_cm3(a, b, voxel_cm=0.0)


# --------------------------------------------------------------------------- bad input


def test_bad_inputs_raise_clear_errors():
    cube = box((1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="NaN"):
        signed_distance(np.array([[0.0, np.nan, 0]]), cube.vertices, cube.faces)
    with pytest.raises(ValueError, match="NaN"):
        penetration_depth_cm(np.zeros((2, 3)), (np.full((8, 3), np.nan), cube.faces))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        signed_distance(np.zeros((4, 2)), cube.vertices, cube.faces)
    with pytest.raises(ValueError, match="empty"):
        signed_distance(np.zeros((0, 3)), cube.vertices, cube.faces)
    with pytest.raises(ValueError, match="empty mesh"):
        signed_distance(np.zeros((1, 3)), cube.vertices, np.zeros((0, 3), dtype=np.int64))
    with pytest.raises(ValueError, match="empty mesh"):
        in_contact(np.zeros((1, 3)), (np.zeros((0, 3)), cube.faces))
    with pytest.raises(ValueError, match="empty mesh"):
        intersection_volume_cm3(trimesh.Trimesh(), cube)
    with pytest.raises(ValueError, match=r"\(F, 3\)"):
        signed_distance(np.zeros((1, 3)), cube.vertices, np.asarray(cube.faces)[:, :2])
    with pytest.raises(ValueError, match=r"\(B, V, 3\)"):
        contact_ratio(np.zeros((5, 3)), cube)
