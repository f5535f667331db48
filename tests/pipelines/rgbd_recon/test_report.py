import numpy as np

from hoikit.pipelines.rgbd_recon.evaluate import Reconstruction, evaluate_reconstructions
from hoikit.pipelines.rgbd_recon.report import (
    BOX_EDGES, CONTACT_MM, ReportExample, contact_colors, depth_image, draw_overlay, rgbd_recon_report,
)

K = np.array([[100.0, 0, 40.0], [0, 110.0, 30.0], [0, 0, 1]])


def _tet(offset=(0.0, 0.0, 0.0), s=0.02):
    v = np.array([[0.0, 0, 0.5], [s, 0, 0.5], [0, s, 0.5], [0, 0, 0.5 + s]]) + offset
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return v, f


def _recon(obj_offset=(0.01, 0, 0), obj_size=0.02):
    v, f = _tet()
    vo, fo = _tet(obj_offset, obj_size)
    joints = np.column_stack([np.linspace(-0.02, 0.02, 21), np.zeros(21), np.full(21, 0.5)])
    corners = np.array([[x, y, z] for x in (-0.01, 0.01) for y in (-0.01, 0.01) for z in (0.49, 0.51)])
    return Reconstruction(v, f, vo, fo, joints, corners)


def test_overlay_draws_at_projected_points():
    rgb = np.zeros((60, 80, 3), np.uint8)
    rec = _recon()
    img = draw_overlay(rgb, K, rec)
    assert img.shape == (60, 80, 3)
    u, v = (rec.joints[10, :2] / rec.joints[10, 2]) * [100, 110] + [40, 30]
    assert tuple(img[int(round(v)), int(round(u))]) == (230, 30, 30)  # a joint dot
    assert img.sum() > 0 and (img[0] == 0).all()  # nothing drawn far from the hand
    assert len(BOX_EDGES) == 12 and all(bin(a ^ b).count("1") == 1 for a, b in BOX_EDGES)


def test_contact_colors_mark_contact_and_penetration():
    d = np.array([-0.02, -0.005, 0.0, 0.5 * CONTACT_MM * 1e-3, 0.01, 0.2])
    c = contact_colors(d)
    assert c.shape == (6, 3) and (c >= 0).all() and (c <= 1).all()
    np.testing.assert_allclose(c[2], (0.2, 0.75, 0.3))
    np.testing.assert_allclose(c[3], (0.2, 0.75, 0.3))
    assert c[0, 0] > 0.4 and c[0, 1] == 0 and c[1, 0] > c[0, 0]  # red inside, darker deeper
    np.testing.assert_allclose(c[4], (0.91, 0.72, 0.63))  # away from the object: skin
    np.testing.assert_allclose(c[5], c[4])


def test_depth_image_near_is_bright_and_missing_is_black():
    d = np.array([[0.0, 0.4], [0.5, 0.6]])
    im = depth_image(d)
    assert im.shape == (2, 2, 3) and im.dtype == np.uint8
    assert (im[0, 0] == 0).all() and im[0, 1, 0] > im[1, 0, 0] > im[1, 1, 0]
    assert (depth_image(np.zeros((3, 3))) == 0).all()


def test_report_has_every_example_meshes_and_metrics(tmp_path):
    pred, gt = _recon((-0.005, -0.005, -0.005), 0.04), _recon()  # the predicted object swallows a hand vertex
    res = {"gcn meshes": evaluate_reconstructions([pred], [gt], n_samples=500),
           "ground truth": evaluate_reconstructions([gt], [gt], n_samples=500)}
    assert res["gcn meshes"].penetration_depth_cm > 0
    ex = ReportExample(np.zeros((60, 80, 3), np.uint8), np.full((60, 80), 0.5), K, {"gcn": pred}, gt,
                       {"gcn": {"CDh": 0.1, "Eh": 1.0}}, title="Sample 0")
    path = rgbd_recon_report(tmp_path / "r" / "report.html", [ex], res, note="a note")
    page = path.read_text()
    assert "Sample 0" in page and "a note" in page and "gcn meshes" in page and "ground truth" in page
    assert page.count("Plotly.newPlot") == 2  # predicted and true meshes
    assert "vertexcolor" in page  # the contact map
    assert (tmp_path / "r" / "contact.png").is_file()


def test_dense_meshes_are_drawn_decimated(tmp_path):
    import json

    import trimesh

    from hoikit.pipelines.rgbd_recon.report import DISPLAY_FACES

    s = trimesh.creation.icosphere(subdivisions=5, radius=0.03)  # 20,480 faces, like a marching-cubes hand
    v = s.vertices + [0, 0, 0.5]
    rec = Reconstruction(v, s.faces, v + [0.05, 0, 0], s.faces, np.tile([0.0, 0, 0.5], (21, 1)), np.zeros((8, 3)))
    ex = ReportExample(np.zeros((60, 80, 3), np.uint8), np.full((60, 80), 0.5), K, {"sdf": rec}, rec, title="dense")
    res = {"sdf meshes": evaluate_reconstructions([rec], [rec], n_samples=200)}
    path = rgbd_recon_report(tmp_path / "report.html", [ex], res)
    parts = json.loads(path.with_name("report.parts.json").read_text())
    meshes = []

    def walk(x):
        if isinstance(x, dict):
            if "faces" in x and "vertices" in x:
                meshes.append(x)
            for y in x.values():
                walk(y)
        elif isinstance(x, list):
            for y in x:
                walk(y)

    walk(parts)
    assert len(meshes) == 4  # hand and object, predicted and true
    assert all(len(m["faces"]) <= DISPLAY_FACES for m in meshes)
    assert all(len(m["vertex_colors"]) == len(m["vertices"]) for m in meshes if m.get("vertex_colors"))
    assert path.with_name("report.parts.json").stat().st_size < 600_000  # 4 x 20,480 faces would be ~2.7 MB
