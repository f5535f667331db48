"""da_pose evaluation: analytic values of the metric function, occlusion binning, checkpoint
loading, and a run on a generated folder cross-checked against the pipeline's own evaluate()."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from hoikit.pipelines.da_pose import DAPoseConfig, DAPoseNet, DAPosePipeline, collate
from hoikit.pipelines.da_pose.data import DomainDataset
from hoikit.pipelines.da_pose.evaluate import (
    OCCLUSION_BINS, VARIANTS, EvalDataset, config_from_checkpoint, evaluate_predictions, joint_metrics, metric_table,
    net_from_checkpoint, occlusion_levels, occlusion_table, procrustes_error_mm, run_evaluation,
)
from hoikit.metrics.pose import mpjpe
from hoikit.train import TrainConfig, config_to_dict

TIPS = (4, 8, 12, 16, 20)


def hands(n=6, seed=0):
    """Hand-sized random joints half a metre in front of the camera, and their projection."""
    rng = np.random.default_rng(seed)
    j = rng.normal(scale=0.04, size=(n, 21, 3)) + np.array([0.0, 0.0, 0.5])
    uv = 500.0 * j[..., :2] / j[..., 2:] + 128.0
    return j, uv


def test_perfect_prediction_scores_zero_error_and_full_pck():
    j, uv = hands()
    m = joint_metrics(j, j, uv, uv)
    for k, v in m.items():
        if k in ("mpjpe_pa_mm", "rot_err_median_deg"):  # the official Procrustes fit's 1e-8 guard: ~1e-6
            assert v == pytest.approx(0.0, abs=1e-3), k
        elif k.startswith(("mpjpe", "err2d")):
            assert v == pytest.approx(0.0, abs=1e-9), k
        else:
            assert v == pytest.approx(1.0), k
    # every family is there, with its fingertip and root-relative forms
    for k in ("mpjpe_mm", "mpjpe_root_mm", "mpjpe_tips_mm", "mpjpe_root_tips_mm", "auc3d_20_50", "auc3d_root_20_50",
              "auc3d_tips_20_50", "pck3d_20mm", "pck3d_50mm", "pck3d_tips_30mm", "err2d_px", "err2d_tips_px",
              "auc2d_0_30", "auc2d_tips_0_30", "pck2d_10px"):
        assert k in m


def test_constant_10mm_offset():
    j, uv = hands()
    off = j + np.array([0.0, 0.006, 0.008])  # |(0, 6, 8)| = 10 mm
    m = joint_metrics(off, j, pck_mm=(5, 15))
    assert m["mpjpe_mm"] == pytest.approx(10.0) and m["mpjpe_tips_mm"] == pytest.approx(10.0)
    assert m["pck3d_5mm"] == 0.0 and m["pck3d_15mm"] == 1.0
    assert m["auc3d_20_50"] == pytest.approx(1.0)  # every threshold of 21-50 mm is above 10 mm
    # a rigid offset is what the root-relative alignment removes
    assert m["mpjpe_root_mm"] == pytest.approx(0.0, abs=1e-9) and m["pck3d_root_5mm"] == 1.0


def test_auc_of_a_30mm_offset_by_hand():
    # Z&B thresholds t_k = 50 k / 19, k = 8..19: the PCK steps from 0 (k <= 11, t < 30) to 1 (k >= 12);
    # the trapezoids give 0.5 + 7 intervals out of 11.
    j, _ = hands()
    m = joint_metrics(j + np.array([0.03, 0.0, 0.0]), j)
    assert m["auc3d_20_50"] == pytest.approx(7.5 / 11)
    assert m["pck3d_20mm"] == 0.0 and m["pck3d_40mm"] == 1.0


def test_2d_offset_and_fingertip_subset():
    j, uv = hands()
    m = joint_metrics(j, j, uv + np.array([3.0, 4.0]), uv, pck_px=(4, 6))  # 5 px
    assert m["err2d_px"] == pytest.approx(5.0) and m["pck2d_4px"] == 0.0 and m["pck2d_6px"] == 1.0
    # thresholds linspace(0, 30, 20), step 30/19: 0 below 5 px (k <= 3), 1 from k = 4 on
    assert m["auc2d_0_30"] == pytest.approx((0.5 + 15) / 19)
    tips = j.copy()
    tips[:, TIPS] += np.array([0.025, 0.0, 0.0])
    m = joint_metrics(tips, j)
    assert m["mpjpe_tips_mm"] == pytest.approx(25.0) and m["mpjpe_mm"] == pytest.approx(25.0 * 5 / 21)
    assert m["pck3d_tips_20mm"] == 0.0 and m["pck3d_tips_30mm"] == 1.0
    assert m["pck3d_20mm"] == pytest.approx(16 / 21) and m["pck3d_30mm"] == 1.0


def test_valid_mask_excludes_unannotated_joints():
    j, _ = hands()
    bad = j.copy()
    bad[:, 3] = np.nan  # unannotated in the prediction too: allowed where not valid
    valid = np.ones((len(j), 21), bool)
    valid[:, 3] = False
    m = joint_metrics(bad, j, valid=valid)
    assert m["mpjpe_mm"] == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(ValueError, match="NaN"):
        joint_metrics(bad, j)
    # with a ragged mask the mean is EvalUtil's (per joint, then over joints), as hoikit.metrics.mpjpe
    rng = np.random.default_rng(1)
    noisy = j + rng.normal(scale=0.01, size=j.shape)
    ragged = rng.random((len(j), 21)) > 0.4
    ragged[0] = True
    m = joint_metrics(noisy, j, valid=ragged)
    assert m["mpjpe_mm"] == pytest.approx(mpjpe(noisy, j, visible=ragged))
    assert m["mpjpe_tips_mm"] == pytest.approx(mpjpe(noisy, j, visible=ragged, joints=TIPS))
    # root-relative numbers use the samples whose wrist is annotated
    ok = ragged[:, 0]
    assert 0 < ok.sum() < len(j)
    assert m["mpjpe_root_mm"] == pytest.approx(mpjpe(noisy[ok], j[ok], "root", visible=ragged[ok]))
    no_wrist = ragged.copy()
    no_wrist[:, 0] = False
    m = joint_metrics(noisy, j, valid=no_wrist)
    assert math.isnan(m["mpjpe_root_mm"]) and math.isnan(m["auc3d_root_20_50"]) and np.isfinite(m["mpjpe_mm"])
    with pytest.raises(ValueError, match="no joint"):
        joint_metrics(noisy, j, valid=np.zeros((len(j), 21), bool))


def test_bad_inputs_are_named():
    j, uv = hands()
    with pytest.raises(ValueError, match=r"gt3d must have shape \(6, 21, 3\)"):
        joint_metrics(j, j[:3])
    with pytest.raises(ValueError, match="pred3d must have shape"):
        joint_metrics(j[..., :2], j)
    with pytest.raises(ValueError, match="both pred2d and gt2d"):
        joint_metrics(j, j, uv)
    with pytest.raises(ValueError, match="no samples"):
        joint_metrics(np.zeros((0, 21, 3)), np.zeros((0, 21, 3)))
    with pytest.raises(ValueError, match="pred2d must hold the variants"):
        evaluate_predictions(j, {"refined": j}, uv, {"other": uv})
    with pytest.raises(ValueError, match="increasing"):
        evaluate_predictions(j, {"refined": j}, occlusion=np.zeros(6), bins=(0.0, 0.5, 0.5))
    with pytest.raises(ValueError, match="occlusion must have shape"):
        evaluate_predictions(j, {"refined": j}, occlusion=np.zeros(5))


def test_occlusion_levels_from_masks():
    full = np.zeros((3, 1, 8, 8), np.uint8)
    full[:2, 0, :2, :5] = 1  # 10 pixels
    vis = full.copy()
    vis[0, 0, 0, :3] = 0  # 3 of 10 hidden
    vis[1, 0, 5, 5] = 1  # a visible pixel outside the full silhouette does not count
    occ = occlusion_levels(vis, full)
    assert occ[0] == pytest.approx(0.3) and occ[1] == 0.0 and math.isnan(occ[2])  # empty silhouette: unknown
    assert occlusion_levels(torch.from_numpy(vis[:, 0]).float(), torch.from_numpy(full[:, 0]).float())[0] == pytest.approx(0.3)
    with pytest.raises(ValueError, match="same shape"):
        occlusion_levels(vis, full[:, :, :4])


def test_occlusion_bins_hold_their_samples():
    n = 7
    j, uv = hands(n)
    occ = np.array([0.0, 0.05, 0.1, 0.3, 0.6, 1.0, np.nan])
    per_sample_mm = np.arange(1, n + 1, dtype=float)  # sample i is off by i + 1 mm along x
    pred = j + per_sample_mm[:, None, None] * np.array([1e-3, 0.0, 0.0])
    ev = evaluate_predictions(j, {"refined": pred, "init_mesh": j}, uv, {"refined": uv, "init_mesh": uv}, occlusion=occ)
    assert [b["bin"] for b in ev.by_occlusion] == ["[0.00, 0.10)", "[0.10, 0.30)", "[0.30, 0.60)", "[0.60, 1.00]"]
    assert [b["count"] for b in ev.by_occlusion] == [2, 1, 1, 2] and ev.unbinned == 1
    means = [b["metrics"]["refined"]["mpjpe_mm"] for b in ev.by_occlusion]
    assert means == pytest.approx([1.5, 3.0, 4.0, 5.5])
    assert ev.metrics["refined"]["mpjpe_mm"] == pytest.approx(per_sample_mm.mean())
    assert ev.metrics["init_mesh"]["mpjpe_mm"] == pytest.approx(0.0, abs=1e-9)
    assert len(ev.curves["refined"]["pck3d"]) == len(ev.thresholds["pck3d"]) == 12
    assert len(ev.curves["refined"]["pck2d"]) == len(ev.thresholds["pck2d"]) == 20
    d = json.loads(json.dumps(ev.to_dict()))  # JSON-clean
    assert d["samples"] == n
    # an empty bin has no metrics
    ev = evaluate_predictions(j, {"refined": j}, occlusion=np.zeros(n))
    assert [b["count"] for b in ev.by_occlusion] == [n, 0, 0, 0] and ev.by_occlusion[1]["metrics"] is None
    assert OCCLUSION_BINS == (0.0, 0.1, 0.3, 0.6, 1.0)
    header, rows = metric_table(ev)
    assert header == ["metric", "refined"] and rows[0][0] == "mean joint error (mm)"
    oh, orows = occlusion_table(ev)
    assert oh[:2] == ["occlusion", "samples"] and orows[1][2] is None


def _ckpt(cfg: DAPoseConfig, net: DAPoseNet) -> dict:
    return {"config": json.dumps(config_to_dict(TrainConfig(pipeline=cfg))), "modules": {"net": net.state_dict()}, "step": 0}


def test_config_and_net_come_back_from_a_checkpoint_dict():
    cfg = DAPoseConfig(refine_steps=3, fpe_widths=(8, 16, 16), hme_hidden=(32,))
    net = DAPoseNet(cfg)
    ck = _ckpt(cfg, net)
    assert config_from_checkpoint(ck) == cfg  # tuples restored from JSON lists
    net2 = net_from_checkpoint(ck)
    assert not net2.training
    for (k, a), (_, b) in zip(net.state_dict().items(), net2.state_dict().items()):
        assert torch.equal(a, b), k
    bad = json.loads(ck["config"])
    bad["pipeline"] = {"_class": "tests.train.toy.ToyConfig", "width": 3}
    with pytest.raises(ValueError, match="not a da_pose model"):
        config_from_checkpoint({**ck, "config": json.dumps(bad)})
    with pytest.raises(ValueError, match="no pipeline config"):
        config_from_checkpoint({"config": "{}"})
    other = DAPoseNet(DAPoseConfig())  # weights of another size
    with pytest.raises(ValueError, match="do not fit its config"):
        net_from_checkpoint({**ck, "modules": {"net": other.state_dict()}})
    with pytest.raises(ValueError, match="no 'net' module"):
        net_from_checkpoint({**ck, "modules": {}})


@pytest.fixture(scope="module")
def paired(synth_dataset):
    return synth_dataset("paired")


def test_run_on_a_folder_matches_the_pipelines_evaluate(paired):
    torch.manual_seed(0)
    cfg = DAPoseConfig(refine_steps=2)
    net = DAPoseNet(cfg).eval()
    ds = EvalDataset(str(paired), cfg.image_size)
    s = ds[0]
    assert {"rgb", "K", "joints_2d", "joints_3d", "mask_hand", "mask_hand_full"} <= set(s)
    run = run_evaluation(net, ds, batch_size=2, keep=2)
    ev = run.evaluation
    assert ev.samples == len(ds) == 3 and list(ev.metrics) == list(VARIANTS)
    for v, m in ev.metrics.items():
        assert all(np.isfinite(x) for x in m.values()), v
        assert all(0.0 <= x <= 1.0 for k, x in m.items() if k.startswith(("pck", "auc"))), v
    assert sum(b["count"] for b in ev.by_occlusion) + ev.unbinned == 3 and ev.unbinned == 0
    assert run.arrays["pred3d_refined"].shape == (3, 21, 3) and run.arrays["occlusion"].shape == (3,)
    assert run.examples["rgb"].shape == (2, 3, 64, 64) and run.examples["vertices"].shape == (2, 778, 3)
    assert run.examples["energy"].shape == (3, 2)
    # the same numbers as DAPosePipeline.evaluate on the same net (an independent implementation)
    pipe = DAPosePipeline(cfg)
    pipe.net = net
    loader = torch.utils.data.DataLoader(DomainDataset(paired, None, 64), batch_size=2, collate_fn=collate)
    ref = pipe.evaluate(loader, None)
    assert ev.metrics["refined"]["mpjpe_mm"] == pytest.approx(ref["mpjpe_mm"], rel=1e-5)
    assert ev.metrics["no_refine"]["mpjpe_mm"] == pytest.approx(ref["mpjpe_mm_norefine"], rel=1e-5)
    assert ev.metrics["init_mesh"]["mpjpe_mm"] == pytest.approx(ref["mpjpe_mm_init"], rel=1e-5)
    assert ev.metrics["refined"]["mpjpe_root_mm"] == pytest.approx(ref["mpjpe_root_mm"], rel=1e-5)
    assert ev.metrics["refined"]["auc3d_20_50"] == pytest.approx(ref["auc_20_50"], abs=1e-9)
    assert ev.metrics["refined"]["err2d_px"] == pytest.approx(ref["err2d_px"], rel=1e-5)
    # init_refined: the x path's p descended on the peaks of g_FPE(x)'s heatmaps, by hand
    from hoikit.nn.heatmaps import heatmap_argmax
    from hoikit.pipelines.da_pose import refine_params

    from hoikit.pipelines.da_pose.evaluate import _collate

    b = _collate([ds[i] for i in range(3)])
    x, K = b["rgb"], b["K"]
    with torch.no_grad():
        f = net.fpe(x)
        px = net.hme(f.features, f.heatmaps)
        pk = heatmap_argmax(f.heatmaps, cfg.downsample)
        want = net.hme.decode(refine_params(net.hme, px, pk.points, K, 64, 2, cfg.refine_gamma).params, K, 64).joints
    assert np.allclose(run.arrays["pred3d_init_refined"], want.double().numpy(), atol=1e-6)
    assert not np.allclose(run.arrays["pred3d_init_refined"], run.arrays["pred3d_init_mesh"], atol=1e-6)
    # g_FPE's own 2D estimate: the peaks of h against the labels (these crops are the frames: K_full = K)
    e = (pk.points.double() - b["joints_2d"].double()).norm(dim=-1)
    for v in ev.metrics:
        assert ev.metrics[v]["err2d_heatmaps_x_px"] == pytest.approx(float(e.mean()), rel=1e-5)
        assert ev.metrics[v]["err2d_heatmaps_x_median_px"] == pytest.approx(float(e.median()), rel=1e-2)
    # without refinement: no refined column, the others unchanged
    run2 = run_evaluation(net, ds, batch_size=3, refine=False)
    assert list(run2.evaluation.metrics) == ["no_refine", "init_mesh"]
    assert run2.evaluation.metrics["no_refine"]["mpjpe_mm"] == pytest.approx(ev.metrics["no_refine"]["mpjpe_mm"], rel=1e-5)


def test_crop_to_frame_pixels_is_the_same_ray():
    from hoikit.geometry import intrinsics_from_fov, project
    from hoikit.geometry.camera import crop_intrinsics
    from hoikit.pipelines.da_pose.evaluate import crop_to_frame_pixels

    K = intrinsics_from_fov(50.0, (200, 160)).double().reshape(1, 3, 3)
    Kc = crop_intrinsics(K, torch.tensor([[30.0, 20.0, 130.0, 120.0]], dtype=torch.float64), (64, 64))
    X = torch.tensor([[[0.03, -0.02, 0.5], [-0.05, 0.04, 0.7]]], dtype=torch.float64)
    assert torch.allclose(crop_to_frame_pixels(project(X, Kc), Kc, K), project(X, K), atol=1e-9)


def test_eval_dataset_refuses_unfit_folders(paired, synth_dataset):
    with pytest.raises(ValueError, match="holds 64x64 images but the model takes 128x128"):
        EvalDataset(str(paired), 128, crop="none")
    with pytest.raises(ValueError, match="crop must be"):
        EvalDataset(str(paired), 128, crop="centre")
    up = EvalDataset(str(paired), 128)  # crop="auto": cropped around the joints and resized
    assert up[0]["rgb"].shape == (128, 128, 3) and up[0]["K_full"].shape == (3, 3)
    hand = synth_dataset("hand-only")
    ds = EvalDataset(f"hoi={paired},hand={hand}", 64)
    assert len(ds) == 6
    s = ds[4]  # hand-only: nothing occludes the hand, its mask is the full silhouette
    assert np.array_equal(s["mask_hand_full"], s["mask_hand"])
    with pytest.raises(ValueError, match="batch_size"):
        run_evaluation(DAPoseNet(DAPoseConfig()), ds, batch_size=0)
    with pytest.raises(ValueError, match="empty"):
        run_evaluation(DAPoseNet(DAPoseConfig()), torch.utils.data.Subset(ds, []))


def test_exported_weights_load_like_the_checkpoint(tmp_path, synth_dataset):
    """The slim weights file (config + g only) rebuilds the same network as the training checkpoint."""
    import dataclasses

    import torch

    from hoikit.pipelines.da_pose import load_net
    from hoikit.pipelines.da_pose import DAPosePipeline
    from hoikit.pipelines.da_pose.weights import export_weights, read_weights, resolve_checkpoint
    from hoikit.train import Trainer, get_pipeline

    preset = get_pipeline("da-pose").preset("cpu-tiny")
    pc = preset.pipeline.replace(train_data=f"hand={synth_dataset('hand-only')}", refine_steps=1)
    cfg = dataclasses.replace(preset, steps=1, batch_size=2, out_dir=str(tmp_path / "run"), tensorboard=False, pipeline=pc)
    res = Trainer(cfg, lambda c: DAPosePipeline(c.pipeline), name="da_pose").fit()
    w = export_weights(res.checkpoint, tmp_path / "w.pt", meta={"notes": "test"})
    assert read_weights(w)["meta"] == {"notes": "test"} and read_weights(res.checkpoint) is None
    assert w.stat().st_size < 0.6 * res.checkpoint.stat().st_size  # no optimiser state, no discriminators
    a, sa = load_net(res.checkpoint)
    b, sb = load_net(w)
    assert sa == sb == 1
    for (ka, va), (kb, vb) in zip(a.state_dict().items(), b.state_dict().items()):
        assert ka == kb and torch.equal(va, vb)
    assert resolve_checkpoint(tmp_path / "x.pt") == tmp_path / "x.pt"
    # pipeline_changes: a test-time recipe stored instead of the run's, the weights untouched
    from hoikit.pipelines.da_pose import REFINEMENTS

    w2 = export_weights(res.checkpoint, tmp_path / "w2.pt", pipeline_changes=REFINEMENTS["eq6"])
    c, _ = load_net(w2)
    assert a.cfg.refine_optimizer == "adam" and a.cfg.refine_steps == 1  # the run's (cpu-tiny, shortened)
    assert all(getattr(c.cfg, k) == v for k, v in REFINEMENTS["eq6"].items())
    assert c.cfg.replace(**{k: getattr(a.cfg, k) for k in REFINEMENTS["eq6"]}) == a.cfg
    for (ka, va), (kc, vc) in zip(a.state_dict().items(), c.state_dict().items()):
        assert ka == kc and torch.equal(va, vc)
    with pytest.raises(ValueError, match="no_such_field"):
        export_weights(res.checkpoint, tmp_path / "w3.pt", pipeline_changes={"no_such_field": 1})
    with pytest.raises(ValueError, match=r"unknown fields \['note'\]"):  # one metadata schema for every pipeline
        export_weights(res.checkpoint, tmp_path / "w3.pt", meta={"note": "test"})
    assert not (tmp_path / "w3.pt").exists()


def test_procrustes_and_rotation_errors_split_articulation_from_orientation():
    """A prediction that is the truth turned by 40 degrees about its centroid: the Procrustes-aligned
    error is 0 and the rotation error is 40 degrees, while the plain error is not 0."""
    from scipy.spatial.transform import Rotation

    j, _ = hands()
    R = Rotation.from_rotvec([0.0, np.radians(40.0), 0.0]).as_matrix()
    c = j.mean(1, keepdims=True)
    turned = (j - c) @ R.T + c
    m = joint_metrics(turned, j)
    assert m["mpjpe_pa_mm"] == pytest.approx(0.0, abs=1e-3)
    assert m["rot_err_median_deg"] == pytest.approx(40.0, abs=1e-4)
    assert m["mpjpe_mm"] > 5.0


def test_per_sample_errors_skip_unannotated_joints_and_a_missing_wrist():
    from hoikit.pipelines.da_pose.evaluate import EvalRun

    j, _ = hands()
    pred = j + 0.01  # every joint 10 mm * sqrt(3) off
    valid = np.ones(j.shape[:2], bool)
    valid[0, 0] = False  # sample 0 has no wrist label: no root-relative error for it
    valid[1, 5:] = False
    valid[2, 2:] = False  # two joints: no similarity fit
    run = EvalRun(evaluation=None, arrays={"gt3d": j, "pred3d_refined": pred, "valid": valid}, examples={}, seconds=0.0)
    ps = run.per_sample()["refined"]
    assert ps["mpjpe_mm"] == pytest.approx([10 * np.sqrt(3)] * len(j))
    assert ps["mpjpe_root_mm"][0] is None and ps["mpjpe_root_mm"][1] == pytest.approx(0.0, abs=1e-9)
    # a translated hand is undone by the similarity fit; the samples with >= 3 joints average to the metric's
    assert ps["mpjpe_pa_mm"][2] is None and ps["mpjpe_pa_mm"][0] == pytest.approx(0.0, abs=1e-4)  # the fit's 1e-8 guard
    scale = j.copy()
    scale[:, :, 0] *= 1.3  # not a similarity: a per-sample Procrustes error that the mean must reproduce
    ps2 = EvalRun(evaluation=None, arrays={"gt3d": j, "pred3d_refined": scale}, examples={}, seconds=0.0).per_sample()
    assert np.mean(ps2["refined"]["mpjpe_pa_mm"]) == pytest.approx(procrustes_error_mm(scale, j, np.ones(j.shape[:2], bool)))
    assert min(ps2["refined"]["mpjpe_pa_mm"]) > 0.1


def test_parameter_spread_by_hand_and_in_a_run(paired):
    """Mean squares of p's articulation and shape entries; every variant of an evaluation carries
    them, and the x path's equal those of its parameters recomputed from g_HME(f, h)."""
    from hoikit.pipelines.da_pose import ParamLayout
    from hoikit.pipelines.da_pose.evaluate import _collate, parameter_spread

    lay = ParamLayout(45, 10, 3)
    p = np.zeros((2, lay.dim))
    p[:, :3], p[:, -3:] = 9.0, 9.0  # rotation and camera do not count
    p[0, 3:48] = 0.3
    p[1, 48:58] = 2.0
    got = parameter_spread(p, lay)
    assert got["param_articulation_ms"] == pytest.approx(0.09 / 2) and got["param_shape_ms"] == pytest.approx(2.0)
    assert np.isnan(parameter_spread(np.zeros((1, 6 + 6 + 0 + 3)), ParamLayout(6, 0, 6))["param_shape_ms"])
    torch.manual_seed(0)
    net = DAPoseNet(DAPoseConfig()).eval()
    ds = EvalDataset(str(paired), 64)
    run = run_evaluation(net, ds, batch_size=2, refine=False)
    assert set(run.evaluation.metrics) == {"no_refine", "init_mesh"}
    x = _collate([ds[i] for i in range(len(ds))])["rgb"]
    with torch.no_grad():
        fpe = net.fpe(x)
        want = parameter_spread(net.hme(fpe.features, fpe.heatmaps).double().numpy(), net.hme.layout)
    for k, v in want.items():
        assert run.evaluation.metrics["init_mesh"][k] == pytest.approx(v, rel=1e-5)


def test_mean_pose_fingers_reference(paired):
    """Every variant also scores its own hands with the articulation at 0 (mean-pose fingers, same
    rotation, shape and camera) after Procrustes; the x path's equals hoikit.metrics' Procrustes
    error of those hands recomputed from g_HME, and differs from the variant's own error."""
    from hoikit.metrics import mpjpe
    from hoikit.pipelines.da_pose import ParamLayout
    from hoikit.pipelines.da_pose.evaluate import SUMMARY_ROWS, _collate, without_articulation

    lay = ParamLayout(45, 10, 6)
    p = torch.arange(2 * lay.dim, dtype=torch.float64).reshape(2, lay.dim) + 1
    q = without_articulation(p, lay)
    assert (q[:, 6:51] == 0).all() and torch.equal(q[:, :6], p[:, :6]) and torch.equal(q[:, 51:], p[:, 51:])
    assert (p[:, 6:51] != 0).all()  # the input is not changed in place
    torch.manual_seed(0)
    net = DAPoseNet(DAPoseConfig()).eval()
    last = [m for m in net.hme.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():  # an untrained g_HME's fingers are near the mean pose: bend them
        last.bias[3:48] += 0.5
    ds = EvalDataset(str(paired), 64)
    run = run_evaluation(net, ds, batch_size=2, refine=False)
    b = _collate([ds[i] for i in range(len(ds))])
    with torch.no_grad():
        fpe = net.fpe(b["rgb"])
        p0 = without_articulation(net.hme(fpe.features, fpe.heatmaps), net.hme.layout)
        j0 = net.hme.decode(p0, b["K"], 64).joints.double().numpy()
    m = run.evaluation.metrics["init_mesh"]
    want = mpjpe(j0, b["joints_3d"].double().numpy(), align="procrustes")
    assert m["mpjpe_pa_no_articulation_mm"] == pytest.approx(want, rel=1e-5)
    assert abs(m["mpjpe_pa_no_articulation_mm"] - m["mpjpe_pa_mm"]) > 0.1
    assert "mpjpe_pa_no_articulation_mm" in [k for k, _ in SUMMARY_ROWS]
