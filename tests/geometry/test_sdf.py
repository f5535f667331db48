"""hoikit.geometry.sdf.MeshSDF against libigl's signed_distance and analytic distances."""

from __future__ import annotations

import pickle

import igl
import numpy as np
import pytest
import torch
import trimesh

from hoikit.geometry.sdf import MeshSDF


def test_sphere_distances_are_analytic_up_to_the_facets():
    m = trimesh.creation.icosphere(subdivisions=4, radius=0.1)
    rng = np.random.default_rng(0)
    p = rng.uniform(-0.2, 0.2, (2000, 3))
    sd = MeshSDF(m.vertices, m.faces)(p)
    exact = np.linalg.norm(p, axis=1) - 0.1
    assert np.abs(sd - exact).max() < 5e-4  # the polyhedron's faces sit at most ~0.4 mm inside the sphere
    clear = np.abs(exact) > 5e-4
    assert np.array_equal(np.sign(sd[clear]), np.sign(exact[clear]))


def test_equals_libigl_on_the_hand_including_features():
    from hoikit.hand import HandModel

    hm = HandModel()
    with torch.no_grad():
        v = hm(torch.zeros(1, 48)).vertices[0].double().numpy()
    f = np.asarray(hm.faces, dtype=np.int64)
    rng = np.random.default_rng(1)
    p = np.concatenate([v[rng.integers(0, len(v), 500)] + rng.normal(0, 0.004, (500, 3)),  # near the surface
                        v[rng.integers(0, len(v), 50)],  # on vertices: the vertex pseudo-normal decides
                        rng.uniform(v.min(0) - 0.05, v.max(0) + 0.05, (500, 3))])
    ref, _, cref, _ = igl.signed_distance(p, v, f, sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)
    sdf = MeshSDF(v, f)
    sd, cp, face = sdf.closest_points(p)
    assert np.allclose(np.abs(sd), np.abs(ref), atol=1e-12)
    off_surface = np.abs(ref) > 1e-9
    assert np.array_equal(np.sign(sd[off_surface]), np.sign(ref[off_surface]))
    assert np.allclose(cp, cref, atol=1e-10) and face.dtype == np.int64
    assert np.allclose(np.abs(sdf.winding_sdf(p)), np.abs(ref), atol=1e-12)
    # pickles (worker processes) by rebuilding its tree
    assert np.array_equal(pickle.loads(pickle.dumps(sdf))(p[:20]), sd[:20])


def test_bad_input_is_named():
    m = trimesh.creation.box()
    with pytest.raises(ValueError, match=r"vertices must have shape \(V, 3\)"):
        MeshSDF(np.zeros((4, 2)), m.faces)
    with pytest.raises(ValueError, match="faces index vertices"):
        MeshSDF(m.vertices, m.faces + 100)
    s = MeshSDF(m.vertices, m.faces)
    with pytest.raises(ValueError, match="NaN"):
        s(np.full((1, 3), np.nan))
    assert s(np.zeros((0, 3))).shape == (0,)
    assert s(np.zeros((1, 3)))[0] == pytest.approx(-0.5)
