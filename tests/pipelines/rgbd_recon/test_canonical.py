import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from hoikit.data.synth.objects import box_corners, make_object
from hoikit.metrics.contact import signed_distance
from hoikit.pipelines.rgbd_recon import (
    box_trilinear, canonical_object_box, canonical_object_labels, object_hierarchy, object_view_frame,
)
from hoikit.pipelines.rgbd_recon.graphs import OBJECT_TEMPLATE_RADIUS


def _rz(a: float) -> np.ndarray:
    return Rotation.from_euler("z", a).as_matrix()


@pytest.fixture(scope="module")
def scene():
    """A cylinder (64 columns about its z axis) in front of the camera with a wrist beside it."""
    obj = make_object("cylinder", 3)
    R = Rotation.from_euler("xyz", [0.7, -0.4, 1.1]).as_matrix()
    t = np.array([0.03, -0.02, 0.45])
    wrist = t + np.array([-0.08, 0.05, 0.02])
    return obj, R, t, wrist


def test_frame_is_a_rotation_looking_at_the_object_with_x_towards_the_wrist():
    c, w = np.array([0.1, -0.05, 0.5]), np.array([0.0, 0.02, 0.55])
    F = object_view_frame(c, w)
    np.testing.assert_allclose(F.T @ F, np.eye(3), atol=1e-12)
    assert np.linalg.det(F) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(F[:, 2], c / np.linalg.norm(c), atol=1e-12)
    d = w - c
    perp = d - (d @ F[:, 2]) * F[:, 2]
    np.testing.assert_allclose(F[:, 0], perp / np.linalg.norm(perp), atol=1e-12)
    # a wrist on the viewing ray falls back to the camera's x axis, still a rotation
    G = object_view_frame(c, c * 1.2)
    np.testing.assert_allclose(G.T @ G, np.eye(3), atol=1e-12)
    assert G[:, 0] @ np.array([1.0, 0, 0]) > 0.9


def test_labels_do_not_depend_on_the_symmetric_objects_hidden_rotation(scene):
    """Rotating a cylinder about its own axis by a multiple of its 64 columns' spacing leaves the
    surface unchanged, so the image is the same; the canonical labels must be too (the store's
    object-frame box turns with the hidden rotation: that was the ambiguity)."""
    obj, R, t, wrist = scene
    v0 = obj.vertices @ R.T + t
    Rs = R @ _rz(2 * np.pi * 5 / 64)
    v1 = obj.vertices @ Rs.T + t
    assert np.abs(np.sort(v0, 0) - np.sort(v1, 0)).max() < 1e-9  # the same surface
    c0, w0 = canonical_object_labels(v0, obj.faces, t, wrist)
    c1, w1 = canonical_object_labels(v1, obj.faces, t, wrist)
    np.testing.assert_allclose(c1, c0, atol=1e-9)
    np.testing.assert_allclose(w1, w0, atol=1e-7)
    lo, hi = obj.vertices.min(0), obj.vertices.max(0)
    old0, old1 = box_corners(lo, hi) @ R.T + t, box_corners(lo, hi) @ Rs.T + t
    assert np.linalg.norm(old0 - old1, axis=1).mean() > 0.005  # object-frame corners moved


def test_labels_rotate_with_the_camera(scene):
    """Equivariance: rotating the whole scene about the camera centre rotates both labels."""
    obj, R, t, wrist = scene
    v = obj.vertices @ R.T + t
    Q = Rotation.from_euler("zyx", [0.35, 0.1, -0.05]).as_matrix()
    c0, w0 = canonical_object_labels(v, obj.faces, t, wrist)
    c1, w1 = canonical_object_labels(v @ Q.T, obj.faces, Q @ t, Q @ wrist)
    np.testing.assert_allclose(c1, c0 @ Q.T, atol=1e-9)
    np.testing.assert_allclose(w1, w0 @ Q.T, atol=1e-7)


def test_box_is_tight_and_wrap_is_on_the_surface_along_the_initial_meshs_rays(scene):
    obj, R, t, wrist = scene
    v = obj.vertices @ R.T + t
    corners, wrap = canonical_object_labels(v, obj.faces, t, wrist)
    np.testing.assert_allclose(canonical_object_box(v, t, wrist), corners, atol=1e-12)
    F = object_view_frame(t, wrist)
    u, cu = (v - t) @ F, (corners - t) @ F
    np.testing.assert_allclose(u.min(0), cu[0], atol=1e-12)
    np.testing.assert_allclose(u.max(0), cu[7], atol=1e-12)
    assert wrap.shape == (1000, 3)
    d = np.abs(signed_distance(wrap, v, obj.faces))
    assert d.max() < 1e-6  # a cylinder is star-shaped from its box centre: every ray hits
    # vertex i sits on the ray from the box centre through the network's initial vertex i
    init = box_trilinear(object_hierarchy().template[-1].double() / OBJECT_TEMPLATE_RADIUS,
                         torch.from_numpy(corners)[None])[0].numpy()
    m = corners.mean(0)
    a, b = init - m, wrap - m
    cos = (a * b).sum(1) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1)
    assert cos.min() > 1 - 1e-9


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="camera centre"):
        object_view_frame(np.zeros(3), np.ones(3))
    with pytest.raises(ValueError, match="NaN"):
        object_view_frame(np.array([0, 0, np.nan]), np.ones(3))
    with pytest.raises(ValueError, match=r"\(V, 3\)"):
        canonical_object_box(np.zeros((5, 2)), np.array([0, 0, 0.5]), np.ones(3))
