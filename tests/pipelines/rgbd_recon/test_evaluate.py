"""Tables 2-4 metrics of the Sensors 2026 RGB-D paper over reconstructions (pipelines/rgbd_recon/evaluate.py)."""

import math

import numpy as np
import pytest
import torch

from hoikit.geometry import is_watertight
from hoikit.metrics import contact as C
from hoikit.metrics import mesh as M
from hoikit.pipelines.rgbd_recon import evaluate as E
from hoikit.pipelines.rgbd_recon.graphs import fibonacci_sphere

CUBE_F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                   [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])


def box(lo, hi):
    """Closed outward box mesh; vertex k = 4 i + 2 j + l is (x_i, y_j, z_l)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    v = np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    return v, CUBE_F.copy()


def test_box_helper_is_closed_outward():
    v, f = box([0, 0, 0], [1, 2, 3])
    assert is_watertight(f)
    vol = np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6
    assert vol == pytest.approx(6.0)


def make_rec(hand_lo=(0.0, 0.005, 0.005), hand_hi=(0.02, 0.015, 0.015), obj_lo=(0.01, 0.0, 0.0),
             obj_hi=(0.03, 0.02, 0.02), seed=0):
    rng = np.random.default_rng(seed)
    hv, hf = box(hand_lo, hand_hi)
    ov, of = box(obj_lo, obj_hi)
    joints = rng.uniform(0, 0.02, (21, 3))
    corners = ov.copy()  # box_corners order: same lexicographic order as the helper
    return E.Reconstruction(hv, hf, ov, of, joints, corners)


def sampling_floor_cm2(vertices, faces, n):
    """Chamfer of two independent n-point samples of one surface: 2 / (pi rho), rho = n / area (cm^-2)."""
    v = np.asarray(vertices) * 100.0
    area = 0.5 * np.linalg.norm(np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]]), axis=1).sum()
    return 2.0 * area / (math.pi * n)


def test_identical_prediction_scores_perfectly():
    r = make_rec()
    m = E.sample_metrics(r, r, n_samples=2000)
    # the surfaces are sampled independently (the protocol), so a perfect mesh scores the sampling floor
    assert m["cd_hand_cm2"] == pytest.approx(sampling_floor_cm2(r.hand_vertices, r.hand_faces, 2000), rel=0.15)
    assert m["cd_object_cm2"] == pytest.approx(sampling_floor_cm2(r.object_vertices, r.object_faces, 2000), rel=0.15)
    assert m["fscore_hand_1mm"] > 0.99 and m["fscore_object_10mm"] == 1.0
    assert m["hand_joint_error_cm"] == 0.0 and m["object_center_error_cm"] == 0.0 and m["box_corner_error_cm"] == 0.0


def test_contact_metrics_analytic_boxes():
    # hand box [0,2]x[.5,1.5]x[.5,1.5] cm inside object box [1,3]x[0,2]x[0,2] cm over x in [1, 2]:
    # its x=2 vertices lie 0.5 cm deep (nearest object faces y=0 / y=2 / z=0 / z=2), overlap 1 cm^3
    r = make_rec()
    m = E.sample_metrics(r, r, n_samples=500)
    assert m["in_contact"] == 1.0
    assert m["penetration_depth_cm"] == pytest.approx(0.5, abs=1e-9)
    # Iv is the protocol's lattice count on the hand-root frame's meshes (the lattice follows the
    # bounding boxes; its exact value for boxes on the centred grid: tests/metrics/test_contact.py)
    q = r.translated(-r.joints[0])
    iv = C.intersection_volume_cm3((q.hand_vertices, q.hand_faces), (q.object_vertices, q.object_faces))
    assert m["intersection_volume_cm3"] == iv and 0.125 <= iv <= 27 * 0.125  # 1 to 27 points of the 1 cm^3 overlap
    apart = make_rec(hand_lo=(-0.02, 0.005, 0.005), hand_hi=(0.0, 0.015, 0.015))
    m = E.sample_metrics(apart, apart, n_samples=500)
    assert m["in_contact"] == 0.0 and m["penetration_depth_cm"] == 0.0 and m["intersection_volume_cm3"] == 0.0


def test_intersection_volume_only_in_contact_as_gsdf_scores_it():
    # a small object inside a large hand box: the meshes overlap but no hand vertex is inside the
    # object, so the frame is not in contact and gSDF's evaluation gives Iv = 0
    r = make_rec(hand_lo=(0.0, 0.0, 0.0), hand_hi=(0.04, 0.04, 0.04), obj_lo=(0.013, 0.013, 0.013),
                 obj_hi=(0.027, 0.027, 0.027))
    m = E.sample_metrics(r, r, n_samples=200)
    assert m["in_contact"] == 0.0 and m["intersection_volume_cm3"] == 0.0
    assert C.intersection_volume_cm3((r.hand_vertices, r.hand_faces), (r.object_vertices, r.object_faces)) > 1.0


def test_hand_object_gap_is_the_signed_clearance():
    # penetrating (the boxes above): minus Pd; apart by 1 cm along x; touching: 0 and in contact
    m = E.sample_metrics(make_rec(), make_rec(), n_samples=200)
    assert m["hand_object_gap_cm"] == pytest.approx(-0.5, abs=1e-9)
    for hand_hi_x, gap, contact in ((0.0, 1.0, 0.0), (0.007, 0.3, 0.0), (0.01, 0.0, 1.0)):
        r = make_rec(hand_lo=(-0.02, 0.005, 0.005), hand_hi=(hand_hi_x, 0.015, 0.015))
        m = E.sample_metrics(r, r, n_samples=200)
        assert m["hand_object_gap_cm"] == pytest.approx(gap, abs=1e-9)
        assert m["in_contact"] == contact and m["penetration_depth_cm"] == 0.0
    agg = E.evaluate_reconstructions([make_rec()], [make_rec()], n_samples=200)
    assert agg.per_sample["hand_object_gap_cm"][0] == pytest.approx(-0.5, abs=1e-9)


def test_hand_root_frame_ignores_a_global_shift_camera_frame_does_not():
    gt = make_rec()
    t = np.array([0.03, -0.04, 0.0])  # 5 cm
    pred = gt.translated(t)
    root = E.sample_metrics(pred, gt, frame="hand_root", n_samples=2000, contact=False)
    same = E.sample_metrics(gt, gt, frame="hand_root", n_samples=2000, contact=False)
    assert root["cd_hand_cm2"] == pytest.approx(same["cd_hand_cm2"], rel=1e-9)  # the sampling floor, as for gt itself
    assert root["hand_joint_error_cm"] == pytest.approx(0, abs=1e-12)
    assert root["object_center_error_cm"] == pytest.approx(0.0, abs=1e-12)
    cam = E.sample_metrics(pred, gt, frame="camera", n_samples=2000, contact=False)
    assert cam["hand_joint_error_cm"] == pytest.approx(5.0)
    assert cam["object_center_error_cm"] == pytest.approx(5.0) and cam["box_corner_error_cm"] == pytest.approx(5.0)
    assert cam["cd_hand_cm2"] > 1.0
    with pytest.raises(ValueError, match="frame"):
        E.sample_metrics(pred, gt, frame="world")


def test_object_only_error_and_reference_metrics():
    gt = make_rec()
    t = np.array([0.0, 0.0, 0.012])
    pred = E.Reconstruction(gt.hand_vertices, gt.hand_faces, gt.object_vertices + t, gt.object_faces,
                            gt.joints, gt.corners + t)
    m = E.sample_metrics(pred, gt, n_samples=3000, seed=4, contact=False)
    assert m["object_center_error_cm"] == pytest.approx(1.2) and m["hand_joint_error_cm"] == 0.0
    ref = M.surface_metrics((pred.object_vertices - gt.joints[0], pred.object_faces),
                            (gt.object_vertices - gt.joints[0], gt.object_faces), (0.5, 1.0), n=3000, seed=4)
    assert m["cd_object_cm2"] == pytest.approx(ref.chamfer_cm2, rel=1e-12)
    assert m["fscore_object_5mm"] == ref.fscore[0.5] and m["fscore_object_10mm"] == ref.fscore[1.0]
    hand = E.sample_metrics(gt, gt, n_samples=3000, seed=4, contact=False)
    assert m["cd_hand_cm2"] == hand["cd_hand_cm2"]  # the hand is unchanged: the same samples


def test_object_center_prefers_the_given_centre():
    r = make_rec()
    assert np.allclose(r.center, r.corners.mean(0))
    r2 = E.Reconstruction(r.hand_vertices, r.hand_faces, r.object_vertices, r.object_faces, r.joints, r.corners,
                          object_center=r.corners.mean(0) + [0.01, 0, 0])
    m = E.sample_metrics(r2, r, n_samples=500, contact=False)
    assert m["object_center_error_cm"] == pytest.approx(1.0)


def test_sphere_chamfer_close_to_analytic():
    # two concentric spheres of radius 3 and 3.2 cm: every nearest distance is about 0.2 cm,
    # so CD ~ 2 * 0.2^2 = 0.08 cm^2, F@1mm = 0 and F@5mm = 1
    v, f = fibonacci_sphere(2000, 0.03)
    rec = lambda s: E.Reconstruction(v * s, f, v * s, f, np.zeros((21, 3)))  # noqa: E731
    m = E.sample_metrics(rec(32 / 30), rec(1.0), frame="camera", n_samples=20000, contact=False)
    assert m["cd_hand_cm2"] == pytest.approx(0.08, rel=0.05)
    assert m["fscore_hand_5mm"] == 1.0 and m["fscore_hand_1mm"] == 0.0


def test_aggregate_means_failures_and_contact_ratio():
    gt_a, gt_b = make_rec(seed=1), make_rec(seed=2, hand_lo=(-0.02, 0.005, 0.005), hand_hi=(0.0, 0.015, 0.015))
    pred_a = gt_a.translated([0.0, 0.0, 0.0])
    pred_b = E.Reconstruction(gt_b.hand_vertices, gt_b.hand_faces, gt_b.object_vertices, gt_b.object_faces,
                              gt_b.joints + [0.02, 0, 0], gt_b.corners)
    failed = E.Reconstruction(np.zeros((0, 3)), np.zeros((0, 3), int), gt_a.object_vertices, gt_a.object_faces,
                              gt_a.joints, gt_a.corners)
    res = E.evaluate_reconstructions([pred_a, pred_b, failed], [gt_a, gt_b, gt_a], n_samples=1000)
    assert res.samples == 3 and res.hand_failures == 1 and res.object_failures == 0
    # a, and the failed sample, are in contact / not; b is apart: Cr = 1 / 3
    assert res.contact_ratio_pct == pytest.approx(100 / 3)
    assert res.penetration_depth_cm == pytest.approx(0.25)  # mean of 0.5 (a) and 0 (b); failed is NaN
    assert math.isnan(res.per_sample["cd_hand_cm2"][2])
    # root-relative Eh: b's joints all moved by 2 cm except that the root moves too -> 0; all zero
    assert res.hand_joint_error_cm == pytest.approx(0.0, abs=1e-12)
    t = res.table()
    assert list(t) == [n for n, _ in E.TABLE_COLUMNS] and t["Cr"] == res.contact_ratio_pct
    assert set(res.to_dict()) >= {"samples", "hand_failures", "cd_hand_cm2"}
    text = E.metric_table({"ours": res})
    assert text.splitlines()[0].startswith("| | CDh | Fh@1") and "33.3%" in text
    with pytest.raises(ValueError, match="as many"):
        E.evaluate_reconstructions([pred_a], [gt_a, gt_b])
    with pytest.raises(ValueError, match="unknown columns"):
        E.metric_table({"ours": res}, columns=["CDx"])


def test_reconstruction_validation():
    r = make_rec()
    with pytest.raises(ValueError, match=r"joints: expected shape \(21, 3\)"):
        E.Reconstruction(r.hand_vertices, r.hand_faces, r.object_vertices, r.object_faces, np.zeros((20, 3)))
    with pytest.raises(ValueError, match="corners"):
        E.Reconstruction(r.hand_vertices, r.hand_faces, r.object_vertices, r.object_faces, r.joints, np.zeros((4, 3)))
    with pytest.raises(ValueError, match="NaN"):
        E.Reconstruction(r.hand_vertices * np.nan, r.hand_faces, r.object_vertices, r.object_faces, r.joints)
    empty = E.Reconstruction(np.zeros((0, 3)), np.zeros((0, 3)), r.object_vertices, r.object_faces, r.joints)
    with pytest.raises(ValueError, match="ground truth"):
        E.sample_metrics(r, empty)


def test_sdf_bounds_cube():
    b = E.sdf_bounds(np.array([[0.0, 0, 0], [0.1, 0.02, 0.04]]), torch.tensor([[0.05, -0.01, 0.0]]), pad=0.01)
    side = b[1] - b[0]
    assert np.allclose(side, 0.12) and np.allclose(0.5 * (b[0] + b[1]), [0.05, 0.005, 0.02])
    with pytest.raises(ValueError, match="finite"):
        E.sdf_bounds(np.full((2, 3), np.nan))


def test_ground_truth_from_synthetic_sample(synth_dataset):
    from hoikit.data import HOIDataset

    ds = HOIDataset(synth_dataset("rgbd"))
    s = ds[0]
    g = E.ground_truth_from_sample(s)
    assert g.hand_vertices.shape == (778, 3) and is_watertight(g.hand_faces) and is_watertight(g.object_faces)
    R = s.cam_R if s.cam_R is not None else np.eye(3)
    t = s.cam_t if s.cam_t is not None else np.zeros(3)
    assert np.allclose(g.joints, s.joints_3d @ np.asarray(R).T + t, atol=1e-6)
    # corners: the tight box in the view-canonical frame (the network's labels), around the centre
    from hoikit.pipelines.rgbd_recon import canonical_object_box

    np.testing.assert_allclose(g.corners, canonical_object_box(g.object_vertices, g.center, g.joints[0]), atol=1e-12)
    assert np.linalg.norm(g.corners.mean(0) - g.center) < 0.01
    m = E.sample_metrics(g, g, n_samples=2000)
    assert m["cd_hand_cm2"] == pytest.approx(sampling_floor_cm2(g.hand_vertices, g.hand_faces, 2000), rel=0.15)
    assert m["cd_object_cm2"] == pytest.approx(sampling_floor_cm2(g.object_vertices, g.object_faces, 2000), rel=0.15)
    assert m["penetration_depth_cm"] < 0.3  # the data engine rejects grasps deeper than 2 mm


def test_reconstructions_from_real_network_output():
    from hoikit.pipelines.rgbd_recon.config import RGBDReconConfig
    from hoikit.pipelines.rgbd_recon.model import RGBDReconNet

    torch.manual_seed(0)
    cfg = RGBDReconConfig()
    net = RGBDReconNet(cfg).eval()
    S = cfg.image_size
    K = torch.tensor([[[80.0, 0, S / 2], [0, 80.0, S / 2], [0, 0, 1]]])
    with torch.no_grad():
        out = net(torch.rand(1, 3, S, S), 0.4 + 0.1 * torch.rand(1, 1, S, S), K)
    (gcn,) = E.reconstructions_from_output(net, out, "gcn")
    assert gcn.hand_vertices.shape == (778, 3) and gcn.object_vertices.shape == (1000, 3)
    assert np.allclose(gcn.joints, out.joints[0].double().numpy())
    (sdf,) = E.reconstructions_from_output(net, out, "sdf", resolution=20)
    if not sdf.hand_empty:  # an untrained decoder may or may not cross zero inside the cube
        b = E.sdf_bounds(gcn.hand_vertices, gcn.object_vertices, gcn.joints, gcn.corners)
        assert (sdf.hand_vertices >= b[0] - 1e-9).all() and (sdf.hand_vertices <= b[1] + 1e-9).all()
    m = E.evaluate_reconstructions([gcn, sdf], [gcn, gcn], n_samples=500)
    assert m.samples == 2 and m.cd_hand_cm2 >= 0.0
    with pytest.raises(ValueError, match="mesher"):
        E.reconstructions_from_output(net, out, "voxels")


def test_mesh_resolution_is_bounded():
    assert E.check_mesh_resolution(3) == 3 and E.check_mesh_resolution(np.int64(E.MAX_MESH_RESOLUTION)) == 512
    with pytest.raises(ValueError, match=r"--resolution 100000: expected an integer in 3\.\.512 grid points per axis "
                                         r"\(a 100000\^3 grid has 1e\+15 points, about 2\.61e\+07 GiB densely\)"):
        E.check_mesh_resolution(100000, "--resolution")
    for bad in (2, 0, 64.0, True, "128"):
        with pytest.raises(ValueError, match="resolution .*expected an integer in 3..512"):
            E.check_mesh_resolution(bad)
