import numpy as np
import pytest
import torch
import trimesh

from hoikit.geometry import axis_angle_to_matrix
from hoikit.hand import HandModel
from hoikit.metrics import evaluate


@pytest.fixture(scope="module")
def hands():
    hand = HandModel(dtype=torch.float64)
    g = torch.Generator().manual_seed(0)
    pose = 0.3 * torch.randn(4, 48, generator=g, dtype=torch.float64)
    out = hand(pose, trans=torch.tensor([[0.0, 0.0, 0.5]], dtype=torch.float64).expand(4, 3))
    return hand, out.joints.numpy(), out.vertices.numpy(), hand.faces.numpy()


def test_freihand_and_ho3d_are_similarity_invariant(hands):
    _, J, V, F = hands
    R = axis_angle_to_matrix(torch.tensor([0.3, -0.5, 1.0], dtype=torch.float64)).numpy()
    pj, pv = 1.3 * J @ R.T + 0.1, 1.3 * V @ R.T + 0.1
    m, curves = evaluate({"joints": pj, "vertices": pv}, {"joints": J, "vertices": V}, "freihand")
    assert m["pa_mpjpe_mm"] < 1e-4 and m["pa_mpvpe_mm"] < 1e-4  # mm; the official +1e-8 on the norms
    # PCK at the 0 mm threshold is 0 for any non-zero error, so the AUC is 1 - 0.5/99.
    assert m["pa_mpjpe_auc"] == pytest.approx(1 - 0.5 / 99) and m["vertex_fscore_5mm"] == 1.0
    assert set(curves) == {"pa_mpjpe", "pa_mpvpe"}
    # HO3D's scale-translation alignment does not undo the rotation.
    m2, _ = evaluate({"joints": pj}, {"joints": J}, "ho3d")
    assert m2["pa_mpjpe_mm"] < 1e-4 and m2["st_mpjpe_mm"] > 10.0


def test_known_offsets(hands):
    _, J, _, _ = hands
    shifted = J + np.array([0.003, 0.004, 0.0])
    m, _ = evaluate({"joints": shifted}, {"joints": J}, "stb")
    assert abs(m["rr_mpjpe_mm"]) < 1e-9 and m["rr_mpjpe_auc"] == pytest.approx(1.0)
    m, _ = evaluate({"joints": shifted}, {"joints": J}, "obman")
    assert m["hand_joint_error_cm"] == pytest.approx(0.5)


def test_obman_mesh_and_contact_metrics(hands):
    hand, J, V, F = hands
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.03)
    far = np.asarray(sphere.vertices) + V[0].mean(0) + np.array([0.0, 0.0, 0.3])
    near = np.asarray(sphere.vertices) + V[1].mean(0)  # a ball around the second hand's centroid: penetration
    pred = {"joints": J[:2], "vertices": V[:2], "faces": F,
            "object_vertices": np.stack([far, near]), "object_faces": np.asarray(sphere.faces),
            "object_center": np.stack([far.mean(0), near.mean(0)])}
    gt = dict(pred)
    gt["object_center"] = pred["object_center"] + np.array([0.01, 0.0, 0.0])
    m, _ = evaluate(pred, gt, "obman", n_samples=5000)
    # identical meshes score the floor of two independent 5000-point samples: 2 / (pi rho), rho = n / area
    area = np.mean([trimesh.Trimesh(v * 100, F, process=False).area for v in V[:2]])
    assert m["hand_chamfer_cm2"] == pytest.approx(2 * area / (np.pi * 5000), rel=0.1)
    assert m["hand_fscore_1mm"] == pytest.approx(1 - np.exp(-np.pi * 5000 / area * 0.1**2), abs=0.03)
    assert m["object_fscore_10mm"] == 1.0
    assert m["object_center_error_cm"] == pytest.approx(1.0)
    assert m["contact_ratio_pct"] == pytest.approx(50.0)
    assert m["penetration_depth_cm"] > 0.5 and m["intersection_volume_cm3"] > 1.0


def test_bad_protocol_and_shapes(hands):
    _, J, _, _ = hands
    with pytest.raises(ValueError, match="unknown protocol"):
        evaluate({"joints": J}, {"joints": J}, "coco")
    with pytest.raises(ValueError, match=r"\(N, 21, 3\)"):
        evaluate({"joints": J[:, :20]}, {"joints": J[:, :20]}, "stb")


# ----------------------------------------------------------------------------- rhd, do, ed (dataset adapters)
def _tips_visible(n, missing=()):
    vis = np.zeros((n, 21), dtype=bool)
    vis[:, [4, 8, 12, 16, 20]] = True
    for i, j in missing:
        vis[i, j] = False
    return vis


def test_rhd_root_relative_on_visible_joints(hands):
    _, J, _, _ = hands
    pred = J + np.array([0.05, -0.02, 0.1])  # a global offset: root-relative error 0
    pred[0, 7] += np.array([0.0, 0.03, 0.0])  # 30 mm on one joint of sample 0
    vis = np.ones((4, 21), dtype=bool)
    vis[0, 0] = False  # an occluded root still anchors the alignment (its 3D label exists)
    m, curves = evaluate({"joints": pred}, {"joints": J, "visible": vis}, "rhd")
    assert m["rr_mpjpe_mm"] == pytest.approx(30.0 / vis.sum(), abs=1e-9)
    assert m["rr_mpjpe_median_mm"] == pytest.approx(0.0, abs=1e-9)
    assert 0.99 < m["rr_mpjpe_auc"] < 1.0 and set(curves) == {"rr_mpjpe"}
    vis[0, 7] = False  # the bad joint not visible: perfect
    m, _ = evaluate({"joints": pred}, {"joints": J, "visible": vis}, "rhd")
    assert m["rr_mpjpe_mm"] == pytest.approx(0.0, abs=1e-9) and m["rr_mpjpe_auc"] == pytest.approx(1.0)
    uv = np.random.default_rng(0).random((4, 21, 2)) * 300
    m, curves = evaluate({"joints": J, "joints_2d": uv + [3.0, 4.0]}, {"joints": J, "joints_2d": uv}, "rhd")
    assert m["epe2d_px"] == pytest.approx(5.0) and "epe2d" in curves
    with pytest.raises(ValueError, match=r"\(N, 21, 2\)"):
        evaluate({"joints": J, "joints_2d": uv[:, :5]}, {"joints": J, "joints_2d": uv[:, :5]}, "rhd")


def test_fingertip_protocols_use_only_the_annotated_tips(hands):
    _, J, _, _ = hands
    gt = np.zeros_like(J)
    gt[:, [4, 8, 12, 16, 20]] = J[:, [4, 8, 12, 16, 20]]  # DO / ED: only the tips are labelled (0 elsewhere)
    vis = _tips_visible(4, missing=[(1, 12)])
    pred = J + np.array([0.0, 0.0, 0.04])  # 40 mm along z, the other joints wildly off on purpose
    pred[:, [0, 1, 5, 9]] += 1.0
    pred[1, 12] += 5.0  # a huge error at an unannotated tip
    for protocol in ("do", "ed"):
        m, curves = evaluate({"joints": pred}, {"joints": gt, "visible": vis}, protocol)
        assert m["tip_mpjpe_mm"] == pytest.approx(40.0)
        assert m["tip_mpjpe_auc"] == pytest.approx(np.mean(np.linspace(0, 100, 101) >= 40.0), abs=0.01)
        # translating onto the annotated tips' centroid removes a common offset
        assert m["tip_ca_mpjpe_mm"] == pytest.approx(0.0, abs=1e-9) and m["tip_ca_mpjpe_auc"] > 0.99
        assert set(curves) == {"tip_mpjpe", "tip_ca_mpjpe"}
        assert curves["tip_mpjpe"][0][-1] == 100.0
    uv = np.random.default_rng(1).random((4, 21, 2)) * 400
    m, _ = evaluate({"joints": pred, "joints_2d": uv + [6.0, 8.0]}, {"joints": gt, "visible": vis, "joints_2d": uv}, "ed")
    assert m["tip_epe2d_px"] == pytest.approx(10.0) and 0.0 < m["tip_epe2d_auc"] < 1.0
    with pytest.raises(ValueError, match="no annotated joint"):
        evaluate({"joints": pred}, {"joints": gt, "visible": np.zeros((4, 21), bool)}, "do")


@pytest.mark.parametrize("protocol", ["do", "ed", "freihand"])
@pytest.mark.parametrize("joint", [0, 4])  # the wrist, the thumb tip
def test_nan_at_a_visible_joint_is_rejected_as_by_the_other_protocols(hands, protocol, joint):
    _, J, _, _ = hands
    pred = J.copy()
    pred[1, joint] = np.nan
    msg = rf"pred contains NaN or inf at 1 visible joint\(s\) \(first: sample 1, joint {joint}\)"
    with pytest.raises(ValueError, match=msg):
        evaluate({"joints": pred}, {"joints": J}, protocol)
    with pytest.raises(ValueError, match=msg.replace("pred", "gt")):
        evaluate({"joints": J}, {"joints": pred}, protocol)
    vis = np.ones((4, 21), bool)
    vis[1, joint] = False  # unannotated there: allowed, as everywhere
    m, _ = evaluate({"joints": pred}, {"joints": J, "visible": vis}, protocol)
    assert all(np.isfinite(v) for v in m.values())


def test_protocol_names_match_the_adapters():
    from hoikit.data.adapters import ADAPTERS, PROTOCOL_OF
    from hoikit.metrics.protocols import PROTOCOLS

    assert set(PROTOCOL_OF) == set(ADAPTERS) and set(PROTOCOL_OF.values()) <= set(PROTOCOLS)
