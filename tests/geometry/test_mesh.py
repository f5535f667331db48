import numpy as np
import pytest
import torch
import trimesh

from hoikit.geometry import (
    face_areas, face_normals, is_watertight, mesh_edges, sample_surface, self_intersections, uniform_laplacian,
    vertex_normals,
)


def box():
    m = trimesh.creation.box(extents=(1.0, 2.0, 3.0))
    return torch.tensor(m.vertices, dtype=torch.float64), torch.tensor(m.faces, dtype=torch.int64)


def test_box_areas_normals_edges():
    v, f = box()
    assert torch.isclose(face_areas(v, f).sum(), torch.tensor(2 * (1 * 2 + 2 * 3 + 1 * 3), dtype=torch.float64))
    n = face_normals(v, f)
    centers = v[f].mean(1)
    assert (torch.sum(n * centers, -1) > 0).all()  # outward
    assert torch.allclose(n.abs().sum(-1), torch.ones(len(f), dtype=torch.float64))
    vn = vertex_normals(v, f)
    assert torch.allclose(vn.norm(dim=-1), torch.ones(len(v), dtype=torch.float64))
    assert (torch.sum(vn * v, -1) > 0).all()
    assert len(mesh_edges(f)) == 18  # 8 - E + 12 = 2


def test_batched_normals_match_unbatched():
    v, f = box()
    vb = torch.stack([v, v * 2.0])
    assert torch.allclose(vertex_normals(vb, f)[1], vertex_normals(v, f))
    assert torch.allclose(face_areas(vb, f)[1], 4 * face_areas(v, f))


def test_mesh_edges_are_the_sorted_unique_undirected_edges():
    f = torch.tensor(trimesh.creation.icosphere(subdivisions=2).faces, dtype=torch.int64)
    f = f[torch.randperm(len(f), generator=torch.Generator().manual_seed(1))]
    e = torch.cat([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    ref = torch.unique(torch.sort(e, dim=1).values, dim=0)
    assert torch.equal(mesh_edges(f), ref) and mesh_edges(f).dtype == torch.int64
    assert len(ref) == 3 * len(f) // 2  # a closed mesh: every edge in two faces
    assert mesh_edges(torch.zeros(0, 3, dtype=torch.int64)).shape == (0, 2)


def test_uniform_laplacian_against_a_loop():
    m = trimesh.creation.icosphere(subdivisions=2)
    g = torch.Generator().manual_seed(0)
    v = torch.tensor(m.vertices, dtype=torch.float64) + 0.05 * torch.randn(len(m.vertices), 3, generator=g, dtype=torch.float64)
    f = torch.tensor(m.faces, dtype=torch.int64)
    nbrs = [set() for _ in range(len(v))]
    for a, b, c in f.tolist():
        for x, y in ((a, b), (b, c), (c, a)):
            nbrs[x].add(y)
            nbrs[y].add(x)
    ref = torch.stack([v[i] - v[sorted(nb)].mean(0) for i, nb in enumerate(nbrs)])
    torch.testing.assert_close(uniform_laplacian(v, f), ref, atol=1e-12, rtol=0)
    # translation leaves it unchanged, a scale scales it, and a batch is per item
    torch.testing.assert_close(uniform_laplacian(v + torch.tensor([0.3, -2.0, 5.0], dtype=v.dtype), f), ref, atol=1e-12, rtol=0)
    torch.testing.assert_close(uniform_laplacian(torch.stack([v, 2 * v]), f)[1], 2 * ref, atol=1e-12, rtol=0)
    # a vertex in no face: zero
    v2 = torch.cat([v, torch.ones(1, 3, dtype=v.dtype)])
    assert uniform_laplacian(v2, f)[-1].abs().max() == 0


def test_sampling_is_area_weighted_and_deterministic():
    v = torch.tensor([[0, 0, 0], [1, 0, 0], [0, 1, 0], [10, 0, 0], [11, 0, 0], [10, 3, 0]], dtype=torch.float64)
    f = torch.tensor([[0, 1, 2], [3, 4, 5]])
    g = torch.Generator().manual_seed(3)
    pts, fi = sample_surface(v, f, 40000, generator=g)
    frac = (fi == 1).double().mean().item()
    assert abs(frac - 0.75) < 0.01  # areas 0.5 and 1.5
    p0 = pts[fi == 0]
    assert (p0[:, 0] + p0[:, 1] <= 1 + 1e-12).all() and (p0 >= 0).all()
    assert abs(p0[:, 0].mean().item() - 1 / 3) < 0.01  # centroid of the triangle
    pts2, _ = sample_surface(v, f, 40000, generator=torch.Generator().manual_seed(3))
    assert torch.equal(pts, pts2)


def test_watertight_detection():
    _, f = box()
    assert is_watertight(f)
    assert not is_watertight(f[1:])  # a hole
    flipped = f.clone()
    flipped[0] = flipped[0, [0, 2, 1]]
    assert not is_watertight(flipped)  # inconsistent orientation


def test_self_intersections_on_crossing_and_separate_triangles():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.2, 0.2, -0.5], [0.3, 0.2, 0.5], [0.2, 0.3, 0.5]], float)
    f = np.array([[0, 1, 2], [3, 4, 5]])
    assert len(self_intersections(v, f)) > 0
    v2 = v.copy()
    v2[3:, 0] += 5.0
    assert len(self_intersections(v2, f)) == 0
    # A closed convex mesh never self-intersects.
    m = trimesh.creation.icosphere(subdivisions=2)
    assert len(self_intersections(m.vertices, m.faces)) == 0


def test_bad_shapes():
    with pytest.raises(ValueError, match=r"\(F, 3\)"):
        face_normals(torch.zeros(4, 3), torch.zeros(4, 4, dtype=torch.int64))


def test_decimate_keeps_a_closed_sphere_on_its_surface():
    from hoikit.geometry.mesh import decimate, is_watertight

    s = trimesh.creation.icosphere(subdivisions=5, radius=0.05)
    assert len(s.faces) == 20480
    v, f = decimate(s.vertices, s.faces, 2000)
    assert 1500 < len(f) <= 2000 and is_watertight(f)
    assert np.abs(np.linalg.norm(v, axis=1) - 0.05).max() < 5e-4  # within 0.5 mm of the 5 cm sphere
    small = trimesh.creation.icosphere(subdivisions=1)
    v2, f2 = decimate(torch.as_tensor(small.vertices), torch.as_tensor(small.faces), 2000)  # within budget: unchanged
    assert np.array_equal(v2, small.vertices) and np.array_equal(f2, small.faces)
    with pytest.raises(ValueError, match="max_faces"):
        decimate(s.vertices, s.faces, 2)
    with pytest.raises(ValueError, match=r"\(V, 3\)"):
        decimate(s.vertices[:, :2], s.faces, 100)
