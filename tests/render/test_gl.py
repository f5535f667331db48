"""hoikit.render.gl against analytic scenes and a numpy point-in-triangle reference on pixel centres."""

from __future__ import annotations

import ctypes.util

import numpy as np
import pytest
import torch
import trimesh

from hoikit.geometry import project
from hoikit.hand import HandModel
from hoikit.render.gl import APT_LINE, MAX_LIGHTS, GLRenderer
from hoikit.render.scene import Lights, MeshInstance

_probe = GLRenderer(4, 4)  # also the 4x4 renderer of the module
try:
    _probe.context
except RuntimeError as e:  # only when EGL truly cannot start on this machine
    pytest.skip(f"headless EGL OpenGL is unavailable: {e}", allow_module_level=True)

_RENDERERS: dict[tuple[int, int], GLRenderer] = {(4, 4): _probe}
NO_LIGHT = Lights(ambient=1.0, directions=(), intensities=())


def renderer(W: int, H: int) -> GLRenderer:
    """One renderer (one context) per image size for the whole module."""
    if (W, H) not in _RENDERERS:
        _RENDERERS[(W, H)] = GLRenderer(W, H)
    return _RENDERERS[(W, H)]


def intrinsics(f: float, W: int, H: int, skew: float = 0.0, fy: float | None = None) -> np.ndarray:
    return np.array([[f, skew, (W - 1) / 2.0], [0.0, f if fy is None else fy, (H - 1) / 2.0], [0.0, 0.0, 1.0]])


def rays(K: np.ndarray, W: int, H: int) -> np.ndarray:
    """(H, W, 3) camera-frame rays ``K^-1 (u, v, 1)`` through the pixel centres (u, v) = (i, j)."""
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    return np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T


def cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def raster_reference(uv: np.ndarray, z: np.ndarray, W: int, H: int, tol: float):
    """Slow reference: which pixel centres lie inside the projected triangles.

    Args:
        uv: (F, 3, 2) projected corners, pixels. z: (F, 3) camera z of the corners.

    Returns:
        covered (H, W) bool, near (H, W) bool (within ``tol`` px of some triangle's boundary),
        depth (H, W) perspective-correct z of the nearest covering triangle (0 where none).
    """
    covered = np.zeros((H, W), bool)
    near = np.zeros((H, W), bool)
    depth = np.full((H, W), np.inf)
    for t, zt in zip(uv, z):
        lo = np.maximum(np.floor(t.min(0) - 1), 0).astype(int)
        hi = np.minimum(np.ceil(t.max(0) + 1), [W - 1, H - 1]).astype(int)
        if (hi < lo).any():
            continue
        i, j = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1))
        p = np.stack([i, j], -1).astype(np.float64)
        area = cross2(t[1] - t[0], t[2] - t[0])
        if abs(area) < 1e-12:
            continue
        e = np.stack([cross2(t[(k + 1) % 3] - t[k], p - t[k]) for k in range(3)], -1) * np.sign(area)
        dist = e / np.array([np.linalg.norm(t[(k + 1) % 3] - t[k]) for k in range(3)])
        inside = (dist >= 0).all(-1)
        bnd = (dist >= -tol).all(-1) & (np.abs(dist) <= tol).any(-1)
        b = e[..., [1, 2, 0]] / abs(area)  # screen barycentrics of corners 0, 1, 2
        zi = 1.0 / (b / zt).sum(-1)
        covered[j, i] |= inside
        near[j, i] |= bnd
        depth[j, i] = np.where(inside, np.minimum(depth[j, i], zi), depth[j, i])
    return covered, near, np.where(np.isinf(depth), 0.0, depth)


def plane_quad(z: float, half: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """A square at depth z whose normal points at the camera (-z)."""
    v = np.array([[-half, -half, z], [-half, half, z], [half, half, z], [half, -half, z]])
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def test_full_screen_plane_depth_mask_normals():
    W, H = 37, 23  # odd, non-square, skewed, off-centre principal point
    K = np.array([[41.0, 2.5, 15.3], [0.0, 39.0, 12.7], [0.0, 0.0, 1.0]])
    v, f = plane_quad(0.5)
    out = renderer(W, H).render([MeshInstance(v, f)], K, normals=True)
    assert out.rgb.shape == (H, W, 3) and out.rgb.dtype == np.uint8
    assert out.depth.shape == (H, W) and out.depth.dtype == np.float32
    np.testing.assert_allclose(out.depth, 0.5, atol=1e-6)
    assert (out.mask == 1).all()
    np.testing.assert_allclose(out.normals, np.broadcast_to([0.0, 0.0, -1.0], (H, W, 3)), atol=1e-6)
    assert (out.rgb == out.rgb[0, 0]).all()


def test_triangle_covers_exactly_the_pixel_centres_inside():
    W, H = 48, 40
    K = np.array([[60.0, 3.0, 23.5], [0.0, 55.0, 19.25], [0.0, 0.0, 1.0]])
    for px, z in [
        (([3, 5], [44, 12], [17, 37]), [0.4, 0.7, 0.55]),
        (([1, 1], [46, 1], [1, 38]), [0.5, 0.5, 0.9]),  # axis-aligned edges through pixel centres
        (([2, 30], [45, 33], [40, 35]), [0.3, 0.6, 0.45]),  # a sliver
    ]:
        uv = np.asarray(px, np.float64)
        X = np.concatenate([uv, np.ones((3, 1))], 1) @ np.linalg.inv(K).T * np.asarray(z)[:, None]
        uv_proj = project(torch.from_numpy(X)[None], torch.from_numpy(K)[None])[0].numpy()
        np.testing.assert_allclose(uv_proj, uv, atol=1e-9)
        covered, near, ref_depth = raster_reference(uv[None], np.asarray(z)[None], W, H, tol=1e-3)
        for faces in ([[0, 1, 2]], [[0, 2, 1]]):  # either winding: no culling
            out = renderer(W, H).render([MeshInstance(X, np.array(faces))], K)
            differ = (out.mask == 1) != covered
            assert not (differ & ~near).any(), f"{(differ & ~near).sum()} pixels away from an edge differ"
            both = (out.mask == 1) & covered
            assert both.sum() > 0.9 * covered.sum()
            np.testing.assert_allclose(out.depth[both], ref_depth[both], rtol=1e-5)
            assert (out.depth[out.mask == 0] == 0).all()


def sphere_and_box(sphere_id=None, box_id=None, box_first=False):
    s = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    b = trimesh.creation.box(extents=(0.4, 0.4, 0.6))
    meshes = [MeshInstance(s.vertices + [0.0, 0.0, 0.5], s.faces, instance_id=sphere_id),
              MeshInstance(b.vertices + [0.0, 0.0, 1.0], b.faces, instance_id=box_id)]
    return meshes[::-1] if box_first else meshes


def test_sphere_in_front_of_box_ids_and_depth_order():
    W = H = 64
    K = intrinsics(80.0, W, H)
    out = renderer(W, H).render(sphere_and_box(), K)
    d = rays(K, W, H)
    d_unit = d / np.linalg.norm(d, axis=-1, keepdims=True)
    c, r = np.array([0.0, 0.0, 0.5]), 0.1
    tc = d_unit @ c
    rho = np.sqrt(np.maximum(c @ c - tc**2, 0.0))  # distance of each ray to the sphere centre
    on_sphere, off_sphere = rho < 0.97 * r, rho > 1.001 * r
    xy = d[..., :2] * 0.7  # where each ray meets the box's front face z = 0.7
    on_box = (np.abs(xy) < 0.2 - 1e-3).all(-1) & off_sphere
    empty = (np.abs(xy) > 0.2 + 1e-3).any(-1) & off_sphere
    assert on_sphere.sum() > 300 and on_box.sum() > 1000 and empty.sum() > 500
    assert (out.mask[on_sphere] == 1).all() and (out.mask[on_box] == 2).all() and (out.mask[empty] == 0).all()
    np.testing.assert_allclose(out.depth[on_box], 0.7, atol=1e-6)
    assert (out.depth[empty] == 0).all()
    inner = rho < 0.9 * r  # analytic front of the sphere vs its icosphere (max sag ~0.4 mm)
    z_true = (tc - np.sqrt(np.maximum(r**2 - rho**2, 0.0))) * d_unit[..., 2]
    np.testing.assert_allclose(out.depth[inner], z_true[inner], atol=1.5e-3)
    assert (out.depth[on_sphere] < 0.5).all()
    # Draw order does not matter; custom instance ids are written as given.
    swapped = renderer(W, H).render(sphere_and_box(sphere_id=7, box_id=3, box_first=True), K)
    np.testing.assert_array_equal(swapped.mask, np.select([out.mask == 1, out.mask == 2], [7, 3], 0))
    np.testing.assert_array_equal(swapped.depth, out.depth)


def test_per_vertex_and_per_face_colours_are_the_albedo_without_lights():
    W, H = 50, 40
    K = intrinsics(45.0, W, H)
    v = np.array([[-0.3, -0.25, 0.4], [-0.3, 0.25, 0.4], [0.3, 0.25, 0.8], [0.3, -0.25, 0.8]])  # slanted
    f = np.array([[0, 1, 2], [0, 2, 3]])
    cols = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.9, 0.8, 0.1]])
    out = renderer(W, H).render([MeshInstance(v, f, cols)], K, lights=NO_LIGHT, background=(0.2, 0.4, 0.6))
    # Reference: the 3D point each pixel's ray meets, its barycentrics in its triangle (perspective-correct).
    d = rays(K, W, H).reshape(-1, 3)
    expect = np.zeros_like(d)
    found = np.zeros(len(d), bool)
    for tri in f:
        A = v[tri]
        n = np.cross(A[1] - A[0], A[2] - A[0])
        X = d * ((A[0] @ n) / (d @ n))[:, None]
        b = np.linalg.lstsq(np.stack([A[1] - A[0], A[2] - A[0]], 1), (X - A[0]).T, rcond=None)[0].T
        bary = np.concatenate([1 - b.sum(1, keepdims=True), b], 1)
        inside = (bary > 1e-4).all(1)  # away from the outline
        expect[inside] = bary[inside] @ cols[tri]
        found |= inside
    found = found.reshape(H, W) & (out.mask == 1)
    assert found.sum() > 500
    diff = np.abs(out.rgb.astype(np.float64) - 255.0 * expect.reshape(H, W, 3))
    assert diff[found].max() <= 1.0
    assert (out.rgb[out.mask == 0] == np.round(255 * np.array([0.2, 0.4, 0.6]))).all()
    # Per-face colours: every pixel of a face has exactly that face's colour.
    fc = np.array([[0.1, 0.6, 0.3], [0.7, 0.2, 0.9]])
    out = renderer(W, H).render([MeshInstance(torch.tensor(v), torch.tensor(f), torch.tensor(fc))], K, lights=NO_LIGHT)
    uv = project(torch.tensor(v)[None], torch.tensor(K)[None])[0].numpy()
    for k, tri in enumerate(f):
        cov, near, _ = raster_reference(uv[tri][None], v[tri, 2][None], W, H, tol=1e-3)
        sel = cov & ~near
        assert sel.sum() > 200
        assert np.abs(out.rgb[sel].astype(float) - 255 * fc[k]).max() <= 1.0


def test_lambert_on_a_plane_facing_the_light():
    W, H = 20, 16
    K = intrinsics(20.0, W, H)
    v, f = plane_quad(0.5)
    a = np.deg2rad(60.0)
    albedo = np.array([0.8, 0.5, 0.3])
    lights = Lights(ambient=0.2, directions=((0.0, 2 * np.sin(a), -2 * np.cos(a)), (0.0, 0.0, 1.0)),
                    intensities=(0.6, 0.9))  # second light is behind the plane: clamped to 0
    out = renderer(W, H).render([MeshInstance(v, f, np.tile(albedo, (4, 1)))], K, lights=lights)
    expect = 255 * albedo * (0.2 + 0.6 * np.cos(a))
    assert np.abs(out.rgb.reshape(-1, 3) - expect).max() <= 1.0
    bright = Lights(ambient=0.9, directions=((0.0, 0.0, -1.0),), intensities=(0.9,))
    out = renderer(W, H).render([MeshInstance(v, f, np.tile([1.0, 0.5, 0.2], (4, 1)))], K, lights=bright)
    assert np.abs(out.rgb.reshape(-1, 3) - 255 * np.array([1.0, 0.9, 0.36])).max() <= 1.0  # clipped to 1


def test_normals_are_unit_and_face_the_camera():
    W = H = 48
    K = intrinsics(60.0, W, H)
    s = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    c = np.array([0.02, -0.01, 0.5])
    out = renderer(W, H).render([MeshInstance(s.vertices + c, s.faces)], K, normals=True)
    m = out.mask == 1
    assert m.sum() > 300 and out.normals.dtype == np.float32
    n = out.normals[m]
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-5)
    d = rays(K, W, H)[m]
    assert ((n * d).sum(-1) < 0).all()
    X = d * out.depth[m][:, None]  # surface point seen at each pixel
    analytic = (X - c) / np.linalg.norm(X - c, axis=-1, keepdims=True)
    assert (n * analytic).sum(-1).min() > 0.995
    assert (out.normals[~m] == 0).all()
    assert renderer(W, H).render([MeshInstance(s.vertices + c, s.faces)], K).normals is None


def test_hand_mesh_lands_where_project_puts_it():
    W = H = 96
    hand = HandModel()
    pose = torch.zeros(1, 48)
    pose[0, 0] = np.pi / 2  # palm towards the camera
    with torch.no_grad():
        verts = hand(pose, trans=torch.tensor([[0.0, 0.0, 0.4]])).vertices[0].double()
    assert verts.shape == (778, 3)
    K = np.array([[150.0, 0.0, 0.0], [0.0, 150.0, 0.0], [0.0, 0.0, 1.0]])
    m = verts.mean(0).numpy()
    K[:2, 2] = np.array([(W - 1) / 2.0, (H - 1) / 2.0]) - 150.0 * m[:2] / m[2]
    faces = hand.faces.numpy()
    out = renderer(W, H).render([MeshInstance(verts, hand.faces)], torch.tensor(K)[None])
    uv = project(verts[None], torch.tensor(K)[None])[0].numpy()
    z = verts[:, 2].numpy()
    covered, near, ref_depth = raster_reference(uv[faces], z[faces], W, H, tol=1e-2)
    assert covered.sum() > 1500
    differ = (out.mask == 1) != covered
    assert not (differ & ~near).any(), f"{(differ & ~near).sum()} silhouette pixels differ away from edges"
    sel = covered & ~near & (out.mask == 1)
    np.testing.assert_allclose(out.depth[sel], ref_depth[sel], atol=1e-4)  # 0.1 mm
    # Each vertex seen at its nearest pixel centre (depth agrees there) lies on a hand pixel.
    ij = np.round(uv).astype(int)
    assert ((ij >= 0) & (ij < [W, H])).all()
    seen = np.abs(out.depth[ij[:, 1], ij[:, 0]] - z) < 2e-3
    robust = ~near[ij[:, 1], ij[:, 0]]
    assert (seen & robust).sum() > 250
    assert (out.mask[ij[:, 1], ij[:, 0]][robust & covered[ij[:, 1], ij[:, 0]]] == 1).all()


def test_state_is_reused_and_results_do_not_alias():
    W, H = 32, 24
    K = intrinsics(30.0, W, H)
    v, f = plane_quad(0.5, half=0.1)
    r = renderer(W, H)
    first = r.render([MeshInstance(v, f)], K)
    snap = (first.rgb.copy(), first.depth.copy(), first.mask.copy())
    big = trimesh.creation.icosphere(subdivisions=4, radius=0.1)  # 15,360 corners: the buffer grows
    other = r.render([MeshInstance(big.vertices + [0, 0, 0.6], big.faces)], K)
    assert (other.mask == 1).sum() > 50
    again = r.render([MeshInstance(v, f)], K)
    for a, b, c in zip(snap, (first.rgb, first.depth, first.mask), (again.rgb, again.depth, again.mask)):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)
    # Two renderers (two contexts) interleaved; an empty scene; outputs that were not asked for.
    r2 = renderer(16, 16)
    K2 = intrinsics(16.0, 16, 16)
    e = r2.render([], K2, background=(1.0, 0.0, 0.0))
    assert (e.rgb == [255, 0, 0]).all() and (e.depth == 0).all() and (e.mask == 0).all()
    np.testing.assert_array_equal(r.render([MeshInstance(v, f)], K).depth, snap[1])
    only = r2.render([MeshInstance(v, f)], K2, rgb=False, mask=False)
    assert only.rgb is None and only.mask is None and only.depth.shape == (16, 16)


def test_bad_inputs_raise_value_errors():
    r = renderer(8, 8)
    K = intrinsics(8.0, 8, 8)
    v, f = plane_quad(0.5)
    cases = [
        ([MeshInstance(v[:, :2], f)], K, "vertices must have shape"),
        ([MeshInstance(np.where(v == v[0, 0], np.nan, v), f)], K, "NaN"),
        ([MeshInstance(v, f + 2)], K, r"faces index vertices in \[2, 5\], expected \[0, 4\)"),
        ([MeshInstance(v, -f)], K, "faces index"),
        ([MeshInstance(v, f.astype(float))], K, "integer array"),
        ([MeshInstance(v, f[:, :2])], K, "faces must be"),
        ([MeshInstance(v, f, np.ones((3, 3)))], K, "colors must be"),
        ([MeshInstance(v, f, instance_id=-1)], K, "instance_id"),
        ([MeshInstance(v, f)], K[:2], r"K must have shape \(3, 3\)"),
        ([MeshInstance(v, f)], np.stack([K, K]), "K must have shape"),
        ([MeshInstance(v, f)], np.diag([1.0, 1.0, 2.0]), "K must be"),
        (MeshInstance(v, f), K, "meshes must be a list"),
    ]
    for meshes, KK, msg in cases:
        with pytest.raises(ValueError, match=msg):
            r.render(meshes, KK)
    many = Lights(directions=((0.0, 0.0, -1.0),) * (MAX_LIGHTS + 1), intensities=(0.1,) * (MAX_LIGHTS + 1))
    with pytest.raises(ValueError, match="lights"):
        r.render([MeshInstance(v, f)], K, lights=many)
    with pytest.raises(ValueError, match="width and height"):
        GLRenderer(0, 8)
    with pytest.raises(ValueError, match="znear"):
        GLRenderer(8, 8, znear=1.0, zfar=0.5)


def test_missing_egl_names_the_library_and_the_apt_line(monkeypatch):
    import moderngl

    def fail(**kwargs):
        raise Exception("eglGetDisplay failed")

    monkeypatch.setattr(moderngl, "create_standalone_context", fail)
    monkeypatch.setattr(ctypes.util, "find_library", lambda name: None)
    v, f = plane_quad(0.5)
    with pytest.raises(RuntimeError) as err:
        GLRenderer(4, 4).render([MeshInstance(v, f)], intrinsics(4.0, 4, 4))
    assert "libEGL.so.1" in str(err.value) and APT_LINE in str(err.value)
    assert "eglGetDisplay failed" in str(err.value)


def test_numpy_vertex_normals_match_the_geometry_module():
    import numpy as np
    import torch

    from hoikit.geometry.mesh import vertex_normals
    from hoikit.hand import HandModel
    from hoikit.render.gl import _vertex_normals

    h = HandModel(dtype=torch.float64)
    v = h(torch.randn(1, 48, dtype=torch.float64) * 0.3).vertices[0]
    want = vertex_normals(v, h.faces).numpy()
    assert np.abs(_vertex_normals(v.numpy(), h.faces.numpy()) - want).max() < 1e-12
