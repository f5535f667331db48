"""Mesh hierarchies, shrink-wrapping and the GCN propagation matrix of the Sensors 2026 RGB-D paper,
Sec. 3.2."""

import numpy as np
import pytest
import torch

from hoikit.data.synth.objects import make_object
from hoikit.geometry import is_watertight, mesh_edges
from hoikit.hand import HandModel
from hoikit.metrics import chamfer_cm2, signed_distance
from hoikit.pipelines.rgbd_recon import graphs as G


@pytest.fixture(scope="module")
def hand():
    return G.hand_hierarchy()


@pytest.fixture(scope="module")
def obj():
    return G.object_hierarchy()


@pytest.mark.parametrize("which,sizes", [("hand", (56, 222, 778)), ("obj", (56, 223, 1000))])
def test_levels_sizes_topology(which, sizes, request):
    h = request.getfixturevalue(which)
    assert h.sizes == sizes
    assert sum(h.sizes[i] for i in range(3)) == sizes[0] + sizes[1] + sizes[2]
    for lvl, n in enumerate(sizes):
        f, e, t = h.faces[lvl], h.edges[lvl], h.template[lvl]
        assert f.dtype == torch.int64 and e.dtype == torch.int64 and t.shape == (n, 3)
        assert is_watertight(f), f"level {lvl} not watertight"
        assert len(torch.unique(f)) == n  # every vertex used
        assert f.shape[0] == 2 * (n - 2)  # closed genus-0 surface: Euler V - E + F = 2
        assert torch.equal(e, mesh_edges(f))
        assert (e[:, 0] < e[:, 1]).all() and len(torch.unique(e, dim=0)) == len(e)
        assert e.shape[0] == 3 * f.shape[0] // 2
        # outward orientation: positive enclosed volume
        v = t.double()
        vol = torch.einsum("ij,ij->i", v[f[:, 0]], torch.linalg.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6
        assert vol > 0


def test_combined_node_counts_match_table_1(hand, obj):
    assert [a + b for a, b in zip(hand.sizes, obj.sizes)] == [112, 445, 1778]


@pytest.mark.parametrize("which", ["hand", "obj"])
def test_parents_are_nearest_coarse_nodes(which, request):
    h = request.getfixturevalue(which)
    for lvl in range(2):
        p = h.parents[lvl]
        assert p.shape == (h.sizes[lvl + 1],) and p.dtype == torch.int64
        ref = torch.cdist(h.template[lvl + 1].double(), h.template[lvl].double()).argmin(1)
        assert torch.equal(p, ref)
        assert torch.bincount(p, minlength=h.sizes[lvl]).min() >= 1  # no coarse node is dropped
    for lvl in range(3):
        ref = torch.cdist(h.template[lvl].double(), h.template[-1].double()).argmin(1)
        assert torch.equal(h.representatives[lvl], ref)
    assert torch.equal(h.representatives[-1], torch.arange(h.sizes[-1]))


def test_hand_levels_follow_the_hand(hand):
    m = HandModel()
    assert torch.equal(hand.template[-1], m.v_template)
    assert torch.equal(hand.faces[-1], m.faces)
    # simplified levels stay on the hand: every coarse vertex within 1 cm of the dense surface
    for lvl in range(2):
        sd = signed_distance(hand.template[lvl].double().numpy(), m.v_template.double().numpy(), m.faces.numpy())
        assert np.abs(sd).max() < 0.01
    # and spread over it: the coarse level covers the fingertips (every dense vertex within 4 cm)
    d = torch.cdist(m.v_template, hand.template[0]).min(1).values
    assert d.max() < 0.04


def test_object_template_uniform_sphere(obj):
    for lvl, n in enumerate(obj.sizes):
        t = obj.template[lvl].double()
        assert torch.allclose(t.norm(dim=1), torch.full((n,), G.OBJECT_TEMPLATE_RADIUS, dtype=torch.float64), atol=1e-6)
        d = torch.cdist(t, t) + torch.eye(n, dtype=torch.float64)
        nn = d.min(1).values
        assert nn.std() / nn.mean() < 0.05  # near-uniform spacing
        assert t.mean(0).norm() < 5e-3 * G.OBJECT_TEMPLATE_RADIUS


def test_unpool_downsample(hand):
    x = torch.randn(2, 56, 4)
    y = hand.unpool(x, 0)
    assert y.shape == (2, 222, 4)
    assert torch.equal(y[:, 17], x[:, hand.parents[0][17]])
    z = hand.downsample(torch.randn(3, 778, 3), 1)
    assert z.shape == (3, 222, 3)
    with pytest.raises(ValueError, match="expected"):
        hand.unpool(torch.randn(2, 57, 4), 0)
    with pytest.raises(ValueError, match="level"):
        hand.unpool(x, 2)
    with pytest.raises(ValueError, match="778"):
        hand.downsample(torch.randn(3, 222, 3), 0)


def test_cached_and_deterministic(hand):
    assert G.hand_hierarchy() is hand
    assert G.object_hierarchy() is G.object_hierarchy()
    G._CACHE.clear()
    again = G.hand_hierarchy()
    assert again is not hand
    for a, b in zip(again.faces + again.parents + again.template, hand.faces + hand.parents + hand.template):
        assert torch.equal(a, b)


def test_to_copies(obj):
    c = obj.to(dtype=torch.float64)
    assert c.template[0].dtype == torch.float64 and c.faces[0] is not obj.faces[0]
    assert torch.equal(c.parents[1], obj.parents[1])


def test_open_hand_mesh_is_closed_first():
    m = HandModel()
    f = m.faces.numpy()
    # cut a hole: drop all but one of the k faces around vertex 300; the hole's boundary loop runs
    # through vertex 300 and its k ring vertices, so fanning it adds k - 1 triangles
    around = (f == 300).any(1)
    k = int(around.sum())
    keep = ~around
    keep[np.flatnonzero(around)[0]] = True
    hole = f[keep]
    closed = G._close_boundary_loops(hole)
    assert is_watertight(closed) and not is_watertight(hole)
    assert len(closed) == len(hole) + (k - 1) == len(f)

    class Open:
        v_template = m.v_template
        faces = torch.as_tensor(hole)

    h = G.hand_hierarchy(Open())
    assert h.sizes == (56, 222, 778) and all(is_watertight(f) for f in h.faces)
    assert len(h.faces[-1]) == len(closed)


def test_hand_hierarchy_rejects_wrong_template():
    class Bad:
        v_template = torch.zeros(100, 3)
        faces = torch.zeros(10, 3, dtype=torch.int64)

    with pytest.raises(ValueError, match=r"\(778, 3\)"):
        G.hand_hierarchy(Bad())


def test_fibonacci_sphere_any_count():
    for n in (4, 57, 301):
        v, f = G.fibonacci_sphere(n, 2.0)
        assert v.shape == (n, 3) and f.shape == (2 * n - 4, 3) and is_watertight(f)
        assert np.allclose(np.linalg.norm(v, axis=1), 2.0)
    with pytest.raises(ValueError, match="n >= 4"):
        G.fibonacci_sphere(3)


# ----------------------------------------------------------------------------- shrink-wrap


def test_ray_hits_sphere_analytic():
    v, f = G.fibonacci_sphere(2000, 1.0)
    d = np.array([[1.0, 0, 0], [0, 0, 1.0], [0.6, 0.8, 0]])
    first, last = G._ray_hits(np.zeros(3), d, v[f])
    assert np.allclose(first, last) and np.allclose(first, 1.0, atol=3e-3)  # inscribed polyhedron
    for got, ref in zip((first, last), G._ray_hits_all_pairs(np.zeros(3), d, v[f])):
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)
    origin = np.array([-3.0, 0.0, 0.0])  # outside: enters at x=-1, leaves at x=+1
    first, last = G._ray_hits(origin, np.array([[1.0, 0, 0], [-1.0, 0, 0]]), v[f])
    assert first[0] == pytest.approx(2.0, abs=3e-3) and last[0] == pytest.approx(4.0, abs=3e-3)
    assert np.isnan(first[1]) and np.isnan(last[1])


@pytest.mark.parametrize("family", ["box", "cylinder", "sphere", "ellipsoid", "capsule", "cone", "bottle", "mug", "bowl",
                                    "torus"])
def test_culled_ray_hits_equal_all_pairs(family):
    """The cone-culled ray test finds what testing every (ray, triangle) pair finds, from the
    centre (the shrink-wrap's origin), from a point outside, and from a point a hair above a face
    (whose cone is nearly a hemisphere: tested against every ray)."""
    ob = make_object(family, 2)
    v, f = np.asarray(ob.vertices, np.float64), np.asarray(ob.faces, np.int64)
    rng = np.random.default_rng(0)
    d = rng.normal(size=(200, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    tri = v[f]
    face = tri[len(f) // 3]
    n = np.cross(face[1] - face[0], face[2] - face[0])
    origins = [0.5 * (v.min(0) + v.max(0)), v.max(0) * 3.0 + 0.01, face.mean(0) + 1e-9 * n / np.linalg.norm(n)]
    for o in origins:
        towards = v[rng.integers(0, len(v), 200)] + rng.normal(scale=1e-3, size=(200, 3)) - o  # rays at the object
        d = np.concatenate([d[:200], towards / np.linalg.norm(towards, axis=1, keepdims=True)])
        a1, b1 = G._ray_hits_all_pairs(o, d, tri)
        a2, b2 = G._ray_hits(o, d, tri)
        assert np.array_equal(np.isnan(a1), np.isnan(a2)) and np.array_equal(np.isnan(b1), np.isnan(b2))
        assert np.isfinite(a1).sum() > 100  # the rays do hit
        np.testing.assert_allclose(a2, a1, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b2, b1, rtol=0, atol=1e-12)


def test_shrink_wrap_box_exact(obj):
    # a 6 x 4 x 2 cm box centred at (0.1, 0, 0.3): hits are on the planes |x|=3, |y|=2, |z|=1 cm
    ob = make_object("box", 3)
    v = ob.vertices + np.array([0.1, 0.0, 0.3])
    w = G.shrink_wrap(v, ob.faces)
    assert w.shape == (1000, 3) and w.dtype == torch.float32
    sd = signed_distance(w.double().numpy(), v, ob.faces)
    assert np.abs(sd).max() < 1e-6
    # the vertex lies along its template direction from the centre
    c = 0.5 * (v.min(0) + v.max(0))
    dirs = obj.template[-1].double().numpy()
    rel = w.double().numpy() - c
    cos = (rel * dirs).sum(1) / np.linalg.norm(rel, axis=1) / np.linalg.norm(dirs, axis=1)
    assert cos.min() > 1 - 1e-6
    assert chamfer_cm2((w.numpy(), obj.faces[-1].numpy()), (v, ob.faces)) < 0.05


def test_shrink_wrap_tensor_dtype_and_modes():
    ob = make_object("sphere", 1)
    v = torch.as_tensor(ob.vertices, dtype=torch.float64)
    w = G.shrink_wrap(v, torch.as_tensor(ob.faces))
    assert w.dtype == torch.float64
    w_first = G.shrink_wrap(v, torch.as_tensor(ob.faces), mode="first")
    assert torch.allclose(w, w_first, atol=1e-9)  # convex: one hit per ray
    r = (ob.vertices - 0.5 * (ob.vertices.min(0) + ob.vertices.max(0)))
    radius = np.linalg.norm(r, axis=1).max()
    assert np.allclose(w.norm(dim=1).numpy(), radius, rtol=0.01)


@pytest.mark.parametrize("family,bound", [("bottle", 0.05), ("cylinder", 0.05), ("mug", 0.8), ("bowl", 0.6), ("torus", 3.5)])
def test_shrink_wrap_chamfer_to_true_mesh(obj, family, bound):
    """Star-shaped objects are wrapped to within sampling error; a mug's mouth and handle hole, a
    bowl's inside and a torus's hole are spanned by a skin (the documented genus-0 fallback)."""
    ob = make_object(family, 0)
    w = G.shrink_wrap(ob.vertices, ob.faces)
    sd = signed_distance(w.double().numpy(), ob.vertices, ob.faces)
    assert np.abs(sd).max() < 1e-6  # every vertex on the surface, ray hits and fallbacks alike
    cd = chamfer_cm2((w.numpy(), obj.faces[-1].numpy()), (ob.vertices, ob.faces), n=10000)
    assert cd < bound


def test_shrink_wrap_farthest_skips_cavity():
    # a mug: from the centre, the first hit is the inner wall, the farthest the outer wall
    ob = make_object("mug", 0)
    far = G.shrink_wrap(ob.vertices, ob.faces).double()
    first = G.shrink_wrap(ob.vertices, ob.faces, mode="first").double()
    assert (far.norm(dim=1) >= first.norm(dim=1) - 1e-9).all()
    assert (far.norm(dim=1) > first.norm(dim=1) + 1e-3).float().mean() > 0.3


def test_shrink_wrap_validation():
    ob = make_object("box", 0)
    with pytest.raises(ValueError, match=r"\(V, 3\)"):
        G.shrink_wrap(ob.vertices[:, :2], ob.faces)
    with pytest.raises(ValueError, match="indices"):
        G.shrink_wrap(ob.vertices, ob.faces + 10_000)
    with pytest.raises(ValueError, match="mode"):
        G.shrink_wrap(ob.vertices, ob.faces, mode="last")
    with pytest.raises(ValueError, match="center"):
        G.shrink_wrap(ob.vertices, ob.faces, center=[0.0, 0.0])


# ----------------------------------------------------------------------------- adjacency


def _reference_adjacency(edges, n):
    a = np.eye(n)
    for i, j in edges:
        a[i, j] = a[j, i] = 1.0
    d = a.sum(1)
    return np.array([[a[i, j] / np.sqrt(d[i] * d[j]) for j in range(n)] for i in range(n)])


def test_normalized_adjacency_reference_and_spectrum(hand):
    e = torch.tensor([[0, 1], [1, 2], [2, 0], [2, 3], [1, 0], [3, 3]])  # duplicate and self-loop ignored
    a = G.normalized_adjacency(e, 5, torch.float64)
    assert torch.allclose(a, torch.as_tensor(_reference_adjacency([(0, 1), (1, 2), (2, 0), (2, 3)], 5)))
    assert a[4, 4] == 1.0  # isolated node keeps itself
    A = hand.adjacency(0, torch.float64)
    assert torch.allclose(A, A.T)
    ev = torch.linalg.eigvalsh(A)
    assert ev.max() == pytest.approx(1.0, abs=1e-10) and ev.min() > -1.0
    deg = torch.bincount(hand.edges[0].flatten(), minlength=56).double() + 1
    # sqrt(degree) is the eigenvector of eigenvalue 1
    assert torch.allclose(A @ deg.sqrt(), deg.sqrt())


def test_normalized_adjacency_validation():
    with pytest.raises(ValueError, match=r"\(E, 2\)"):
        G.normalized_adjacency(torch.zeros(3, 3, dtype=torch.long), 4)
    with pytest.raises(ValueError, match="indices"):
        G.normalized_adjacency(torch.tensor([[0, 4]]), 4)
    with pytest.raises(ValueError, match="positive"):
        G.normalized_adjacency(torch.tensor([[0, 1]]), 0)
