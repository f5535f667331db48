"""hoikit.data.synth.objects: closed meshes, analytic volumes and areas, exact SDF against the
winding number and analytic SDFs, the 1000-vertex meshes, determinism, files."""

from __future__ import annotations

import pickle

import igl
import numpy as np
import pytest
import trimesh

from hoikit.data.synth import APPEARANCES, FAMILIES, SynthObject, box_corners, load_object_file, make_object, random_object
from hoikit.data.synth._resample import exact_vertex_count, split_longest_edges
from hoikit.geometry.mesh import is_watertight, self_intersections

SEEDS = (0, 1, 2, 3)
_CACHE: dict[tuple[str, int], SynthObject] = {}


def obj(family: str, seed: int) -> SynthObject:
    if (family, seed) not in _CACHE:
        _CACHE[(family, seed)] = make_object(family, seed)
    return _CACHE[(family, seed)]


def volume(v, f) -> float:
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6)


def area(v, f) -> float:
    return float(0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1).sum())


def surface_samples(v, f, n, rng):
    a = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    fi = rng.choice(len(f), n, p=a / a.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    t = v[f[fi]]
    return (1 - s)[:, None] * t[:, 0] + (s * (1 - r2))[:, None] * t[:, 1] + (s * r2)[:, None] * t[:, 2]


def hausdorff(v1, f1, v2, f2, rng, n=4000) -> float:
    p1, p2 = surface_samples(v1, f1, n, rng), surface_samples(v2, f2, n, rng)
    d12 = igl.point_mesh_squared_distance(p1, v2, f2)[0]
    d21 = igl.point_mesh_squared_distance(p2, v1, f1)[0]
    return float(np.sqrt(max(d12.max(), d21.max())))


# ------------------------------------------------------------------------------------ meshes
@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize("seed", SEEDS)
def test_closed_oriented_graspable(family, seed):
    o = obj(family, seed)
    assert o.family == family and o.object_id == 0
    assert o.vertices.dtype == np.float64 and o.vertices.shape[1] == 3
    assert o.faces.dtype == np.int64 and o.faces.shape[1] == 3
    assert is_watertight(o.faces), "not closed / not consistently oriented"
    assert len(np.unique(o.faces)) == len(o.vertices), "unused vertices"
    assert volume(o.vertices, o.faces) > 0, "faces point inwards"
    assert area(o.vertices, o.faces) > 0
    tri_area = 0.5 * np.linalg.norm(np.cross(*(o.vertices[o.faces[:, k]] - o.vertices[o.faces[:, 0]] for k in (1, 2))), axis=1)
    assert tri_area.min() > 1e-12, "degenerate triangles"
    assert 0.03 <= o.extent() <= 0.25
    # bounding-box-centred frame; the corners hold every vertex and are the bounding box
    lo, hi = o.vertices.min(0), o.vertices.max(0)
    np.testing.assert_allclose(lo + hi, 0, atol=1e-12)
    assert o.corners.shape == (8, 3) and o.corners.dtype == np.float64
    np.testing.assert_allclose(o.corners, box_corners(lo, hi))
    assert np.all(o.vertices >= o.corners.min(0) - 1e-12) and np.all(o.vertices <= o.corners.max(0) + 1e-12)


def _exact_pierces(p, q, a, b, c) -> bool:
    """Exact (rational) version of the edge-pierces-triangle test, for the candidates the float test
    reports: collinear vertices of a lathe generatrix make it hit exact zeros, where rounding can
    say 'crossing'."""
    from fractions import Fraction

    def vol(x, y, z, w):
        x, y, z, w = ([Fraction(float(t)) for t in pt] for pt in (x, y, z, w))
        u = [y[i] - x[i] for i in range(3)]
        v = [z[i] - x[i] for i in range(3)]
        r = [w[i] - x[i] for i in range(3)]
        return (u[1] * v[2] - u[2] * v[1]) * r[0] + (u[2] * v[0] - u[0] * v[2]) * r[1] + (u[0] * v[1] - u[1] * v[0]) * r[2]

    if not vol(a, b, c, p) * vol(a, b, c, q) < 0:
        return False
    t = [vol(p, q, a, b), vol(p, q, b, c), vol(p, q, c, a)]
    return all(x > 0 for x in t) or all(x < 0 for x in t)


@pytest.mark.parametrize("family", ["mug", "bowl", "bottle", "torus", "box", "cone"])
def test_no_self_intersections(family):
    from hoikit.geometry.mesh import edge_face_counts

    for seed in (0, 1):
        o = obj(family, seed)
        edges = edge_face_counts(o.faces)[0]
        hits = self_intersections(o.vertices, o.faces)
        real = [(e, f) for e, f in hits if _exact_pierces(*o.vertices[edges[e]], *o.vertices[o.faces[f]])]
        assert not real, f"{family} seed {seed}: {len(real)} edge-face intersections"


def test_mug_is_one_genus_one_surface():
    for seed in SEEDS:
        o = obj("mug", seed)
        chi = len(o.vertices) - len(o.faces) // 2  # V - E + F of a closed mesh
        assert chi == 0, "body + handle must be one surface with one handle (genus 1)"
        m = trimesh.Trimesh(o.vertices, o.faces, process=False)
        assert len(m.split(only_watertight=False)) == 1
        # the handle sticks out of the body on +x: the body axis is off the bbox centre
        assert o.params["handle_reach"] > 0.02
        assert o.vertices[:, 0].max() - o.vertices[:, 0].min() > 2 * o.params["radius"] + 0.015


def test_box_corners_order():
    c = box_corners(np.array([0.0, 0, 0]), np.array([1.0, 2, 3]))
    expected = [[0, 0, 0], [0, 0, 3], [0, 2, 0], [0, 2, 3], [1, 0, 0], [1, 0, 3], [1, 2, 0], [1, 2, 3]]
    np.testing.assert_array_equal(c, expected)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        box_corners(np.zeros(2), np.ones(3))


# ------------------------------------------------------------------------------------ analytic
def _cylinder_formulas(R, H, rho):
    a_corner = rho**2 * (1 - np.pi / 4)
    r_corner = R - rho + 2 * rho / (3 * (4 - np.pi))  # Pappus: centroid of square minus quarter disc
    vol = np.pi * R**2 * H - 2 * 2 * np.pi * r_corner * a_corner
    arc = 2 * np.pi * (R - rho + 2 * rho / np.pi) * (np.pi * rho / 2)
    ar = 2 * np.pi * R * (H - 2 * rho) + 2 * np.pi * (R - rho) ** 2 + 2 * arc
    return vol, ar


def _box_formulas(size, r):
    i = np.asarray(size) - 2 * r
    vol = i.prod() + 2 * r * (i[0] * i[1] + i[1] * i[2] + i[0] * i[2]) + np.pi * r**2 * i.sum() + 4 / 3 * np.pi * r**3
    ar = 2 * (i[0] * i[1] + i[1] * i[2] + i[0] * i[2]) + 2 * np.pi * r * i.sum() + 4 * np.pi * r**2
    return vol, ar


@pytest.mark.parametrize("seed", range(6))
def test_volume_and_area_match_formulas(seed):
    cases = []
    p = obj("sphere", seed % 4).params if seed < 4 else make_object("sphere", seed).params
    R = p["radius"]
    cases.append(("sphere", 4 / 3 * np.pi * R**3, 4 * np.pi * R**2))
    p = make_object("cylinder", seed).params
    cases.append(("cylinder", *_cylinder_formulas(p["radius"], p["height"], p["fillet"])))
    p = make_object("box", seed).params
    cases.append(("box", *_box_formulas(p["size"], p["radius"])))
    p = make_object("torus", seed).params
    Rt, rt = p["major_radius"], p["minor_radius"]
    cases.append(("torus", 2 * np.pi**2 * Rt * rt**2, 4 * np.pi**2 * Rt * rt))
    p = make_object("capsule", seed).params
    Rc, L = p["radius"], p["length"]
    cases.append(("capsule", np.pi * Rc**2 * L + 4 / 3 * np.pi * Rc**3, 2 * np.pi * Rc * L + 4 * np.pi * Rc**2))
    p = make_object("ellipsoid", seed).params
    cases.append(("ellipsoid", 4 / 3 * np.pi * np.prod(p["semi_axes"]), None))
    for fam, vol, ar in cases:
        o = make_object(fam, seed)
        assert volume(o.vertices, o.faces) == pytest.approx(vol, rel=0.02), fam
        if ar is not None:
            assert area(o.vertices, o.faces) == pytest.approx(ar, rel=0.02), fam
    # sharp box: exact
    for s in range(20):
        o = make_object("box", s)
        if o.params["radius"] == 0:
            assert volume(o.vertices, o.faces) == pytest.approx(np.prod(o.params["size"]), rel=1e-9)
            break


# ------------------------------------------------------------------------------------ sdf
def _query_points(o: SynthObject, rng, n=1500):
    lo, hi = o.vertices.min(0), o.vertices.max(0)
    pad = 0.15 * (hi - lo)
    uniform = rng.uniform(lo - pad, hi + pad, (n, 3))
    near = surface_samples(o.vertices, o.faces, n, rng) + rng.normal(0, 0.002, (n, 3))
    return np.concatenate([uniform, near])


@pytest.mark.parametrize("family", FAMILIES)
def test_sdf_sign_matches_winding_number(family):
    rng = np.random.default_rng(0)
    for seed in (0, 1):
        o = obj(family, seed)
        p = _query_points(o, rng)
        d = o.sdf(p)
        assert d.shape == (len(p),) and d.dtype == np.float64
        w = igl.winding_number(o.vertices, o.faces, p)
        inside = w > 0.5
        assert np.all((np.abs(w) < 1e-6) | (np.abs(w - 1) < 1e-6)), "winding number not 0/1: mesh not closed"
        far = np.abs(d) > 1e-7
        np.testing.assert_array_equal(d[far] < 0, inside[far])
        # magnitude: the exact distance to the triangles (libigl, independent of the sign method)
        ref = igl.signed_distance(p, o.vertices, o.faces)[0]
        np.testing.assert_allclose(np.abs(d), np.abs(ref), atol=1e-12)
        np.testing.assert_allclose(o.sdf(p, sign="winding"), d, atol=1e-12)
        sd, cp, fi = o.closest_points(p)
        np.testing.assert_allclose(np.linalg.norm(p - cp, axis=1), np.abs(sd), atol=1e-12)
        assert fi.dtype == np.int64 and fi.min() >= 0 and fi.max() < len(o.faces)


def test_sdf_matches_analytic_sphere_and_box():
    rng = np.random.default_rng(1)
    for seed in SEEDS:
        o = obj("sphere", seed)
        R = o.params["radius"]
        p = _query_points(o, rng)
        exact = np.linalg.norm(p, axis=1) - R
        # the mesh is inscribed: error below the chordal sagitta R (1 - cos(pi / 32))
        assert np.abs(o.sdf(p) - exact).max() < R * (1 - np.cos(np.pi / 32)) * 1.05
    done = 0
    for seed in range(30):
        o = make_object("box", seed)
        h, r = o.params["size"] / 2, o.params["radius"]
        p = _query_points(o, rng)
        q = np.abs(p) - (h - r)
        exact = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(1), 0) - r  # rounded box SDF
        tol = 1e-12 if r == 0 else r * (1 - np.cos(np.pi / 4 / 2)) + 1e-9  # chord of >= 2 segments / 45 deg
        assert np.abs(o.sdf(p) - exact).max() < tol, (seed, r)
        done += r == 0
    assert done > 0, "no sharp box among the seeds"


def test_sdf_input_checks_and_pickle():
    o = obj("cylinder", 0)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        o.sdf(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="NaN"):
        o.sdf(np.full((1, 3), np.nan))
    with pytest.raises(ValueError, match="sign"):
        o.sdf(np.zeros((1, 3)), sign="magic")
    assert o.sdf(np.zeros((0, 3))).shape == (0,)
    p = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    d = o.sdf(p)
    assert d[0] < 0 < d[1]
    o2 = pickle.loads(pickle.dumps(o))  # the cached igl tree is dropped and rebuilt
    np.testing.assert_array_equal(o2.sdf(p), d)


# ------------------------------------------------------------------------------------ 1000 vertices
@pytest.mark.parametrize("family", FAMILIES)
def test_1000_vertex_mesh(family):
    rng = np.random.default_rng(2)
    for seed in SEEDS:
        o = obj(family, seed)
        assert o.vertices_1000.shape == (1000, 3) and o.vertices_1000.dtype == np.float64
        assert o.faces_1000.dtype == np.int64 and len(np.unique(o.faces_1000)) == 1000
        assert is_watertight(o.faces_1000)
        chi = len(o.vertices) - len(o.faces) // 2
        assert len(o.faces_1000) == 2000 - 2 * chi  # same topology as the full mesh
        assert volume(o.vertices_1000, o.faces_1000) > 0
        assert hausdorff(o.vertices, o.faces, o.vertices_1000, o.faces_1000, rng) < 0.05 * o.extent()


def test_exact_vertex_count_from_coarse_and_split():
    box = trimesh.creation.box((0.05, 0.04, 0.03))  # 8 vertices: subdivided, then decimated
    v, f = exact_vertex_count(box.vertices, box.faces, 1000)
    assert len(v) == 1000 and is_watertight(f) and volume(v, f) == pytest.approx(6e-5, rel=1e-6)
    ico = trimesh.creation.icosphere(2)  # 162 vertices
    v2, f2 = split_longest_edges(ico.vertices, ico.faces, 37)
    assert len(v2) == 199 and is_watertight(f2) and len(f2) == 2 * 199 - 4


# ------------------------------------------------------------------------------------ appearance
@pytest.mark.parametrize("appearance", APPEARANCES)
def test_appearance(appearance):
    for family in FAMILIES:
        o = make_object(family, 5, appearance=appearance)
        assert o.appearance == appearance
        V = len(o.vertices)
        if appearance == "solid":
            assert o.colors.shape == (V, 3) and o.colors.dtype == np.float32
            assert o.colors.min() >= 0 and o.colors.max() <= 1
            assert o.uv is None and o.texture is None
        else:
            assert o.colors is None
            assert o.uv.shape == (V, 2) and o.uv.dtype == np.float32
            assert np.isfinite(o.uv).all() and o.uv.min() >= 0 and o.uv.max() <= 1
            assert o.texture.shape == (128, 128, 3) and o.texture.dtype == np.uint8
            assert o.texture.std() > 5, "the pattern must be visible"


def test_random_appearance_mix():
    kinds = {make_object("sphere", s).appearance for s in range(40)}
    assert kinds == set(APPEARANCES)


# ------------------------------------------------------------------------------------ seeds
@pytest.mark.parametrize("family", FAMILIES)
def test_deterministic(family):
    a, b = make_object(family, 7), make_object(family, 7)
    for name in ("vertices", "faces", "corners", "vertices_1000", "faces_1000", "colors", "uv", "texture"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None and y is None) or np.array_equal(x, y), name
    assert a.appearance == b.appearance
    c = make_object(family, 8)
    assert not (a.vertices.shape == c.vertices.shape and np.allclose(a.vertices, c.vertices))


def test_generator_seed_and_random_object():
    g1, g2 = np.random.default_rng(3), np.random.default_rng(3)
    a, b = make_object("bottle", g1), make_object("bottle", g2)
    assert np.array_equal(a.vertices, b.vertices)
    o = random_object(11, object_id=42)
    assert o.object_id == 42 and o.family in FAMILIES
    assert np.array_equal(o.vertices, random_object(11, object_id=42).vertices)
    fams = {random_object(s, families=("mug", "torus")).family for s in range(12)}
    assert fams == {"mug", "torus"}
    assert {random_object(s).family for s in range(80)} == set(FAMILIES)


def test_bad_arguments():
    with pytest.raises(ValueError, match="family must be one of"):
        make_object("teapot", 0)
    with pytest.raises(ValueError, match="appearance"):
        make_object("box", 0, appearance="shiny")
    with pytest.raises(ValueError, match="seed"):
        make_object("box", -1)
    with pytest.raises(ValueError, match="seed"):
        make_object("box", 1.5)
    with pytest.raises(ValueError, match="families"):
        random_object(0, families=())
    with pytest.raises(ValueError, match="families"):
        random_object(0, families=("box", "teapot"))


# ------------------------------------------------------------------------------------ files
@pytest.mark.parametrize("ext", ["obj", "ply", "stl", "glb"])
def test_file_round_trip(tmp_path, ext):
    src = obj("mug", 1)
    mm = trimesh.Trimesh(src.vertices * 1000 + np.array([5.0, -3.0, 20.0]), src.faces, process=False)  # millimetres, off-centre
    path = tmp_path / f"mug.{ext}"
    mm.export(path)
    o = load_object_file(path, scale=src.extent(), object_id=9)
    assert o.family == "file" and o.object_id == 9 and o.appearance == "solid"
    assert is_watertight(o.faces) and volume(o.vertices, o.faces) > 0
    assert o.extent() == pytest.approx(src.extent(), rel=1e-9)
    np.testing.assert_allclose(o.vertices.min(0) + o.vertices.max(0), 0, atol=1e-9)
    assert volume(o.vertices, o.faces) == pytest.approx(volume(src.vertices, src.faces), rel=1e-5)
    assert o.vertices_1000.shape == (1000, 3) and is_watertight(o.faces_1000)
    np.testing.assert_allclose(o.corners, box_corners(o.vertices.min(0), o.vertices.max(0)))
    p = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]])
    assert o.sdf(p)[1] > 0
    # no recentring, no scaling: the file's frame and units
    raw = load_object_file(path, recentre=False, appearance="checker")
    assert raw.extent() == pytest.approx(1000 * src.extent(), rel=1e-6)
    np.testing.assert_allclose(raw.vertices.min(0), mm.vertices.min(0), atol=1e-6)
    assert raw.uv.shape == (len(raw.vertices), 2) and raw.texture.shape == (128, 128, 3)


def test_file_inside_out_is_reoriented(tmp_path):
    src = obj("sphere", 0)
    path = tmp_path / "flipped.ply"
    trimesh.Trimesh(src.vertices, src.faces[:, ::-1], process=False).export(path)
    o = load_object_file(path)
    assert volume(o.vertices, o.faces) > 0 and o.sdf(np.zeros((1, 3)))[0] < 0


def test_file_not_watertight(tmp_path):
    src = obj("cylinder", 0)
    keep = np.ones(len(src.faces), bool)
    keep[[10, 500, 501]] = False  # three small holes
    path = tmp_path / "open.obj"
    trimesh.Trimesh(src.vertices, src.faces[keep], process=False).export(path)
    with pytest.raises(ValueError, match=r"not a closed \(watertight\) surface: \d+ boundary edges.*repair=True"):
        load_object_file(path)
    o = load_object_file(path, repair=True)
    assert is_watertight(o.faces)
    assert volume(o.vertices, o.faces) == pytest.approx(volume(src.vertices, src.faces), rel=1e-3)


def test_file_repair_by_remeshing(tmp_path):
    src = obj("box", 1)
    top = src.vertices[src.faces].mean(1)[:, 2] > src.vertices[:, 2].max() - 1e-9  # a whole face missing
    path = tmp_path / "open_box.ply"
    trimesh.Trimesh(src.vertices, src.faces[~top], process=False).export(path)
    with pytest.raises(ValueError, match="boundary edges"):
        load_object_file(path)
    o = load_object_file(path, repair=True)
    assert is_watertight(o.faces) and volume(o.vertices, o.faces) > 0
    assert volume(o.vertices, o.faces) == pytest.approx(volume(src.vertices, src.faces), rel=0.1)


def test_file_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_object_file(tmp_path / "missing.obj")
    bad = tmp_path / "bad.obj"
    bad.write_text("this is not a mesh\n")
    with pytest.raises(ValueError):
        load_object_file(bad)
    good = tmp_path / "ok.stl"
    trimesh.creation.icosphere().export(good)
    with pytest.raises(ValueError, match="scale"):
        load_object_file(good, scale=-1.0)
    with pytest.raises(ValueError, match="appearance"):
        load_object_file(good, appearance="shiny")


# ------------------------------------------------------------------------------------ render
def test_renders_every_family():
    from hoikit.render import GLRenderer, MeshInstance

    ren = GLRenderer(64, 64)
    try:
        ren.context
    except RuntimeError as e:
        pytest.skip(f"headless EGL OpenGL is unavailable: {e}")
    K = np.array([[60.0, 0, 31.5], [0, 60.0, 31.5], [0, 0, 1]])
    for family in FAMILIES:
        for appearance in ("solid", "checker"):
            o = make_object(family, 0, appearance=appearance)
            v = o.vertices + np.array([0.0, 0.0, 1.3 * o.extent() * 60 / 64 + 0.05])
            out = ren.render([MeshInstance(v, o.faces, o.colors, uv=o.uv, texture=o.texture)], K)
            assert (out.mask == 1).mean() > 0.01, family  # a thin box seen edge-on covers ~4 %
    ren.close()
