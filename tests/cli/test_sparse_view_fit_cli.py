"""``hoikit fit sparse-view``: a frame and a video on tiny synthetic datasets."""

import argparse
import json

import numpy as np
import pytest
import torch
from PIL import Image

from hoikit.cli.sparse_view_fit import add_fit_parser


def run(argv):
    p = argparse.ArgumentParser(prog="hoikit")
    sub = p.add_subparsers(dest="cmd", required=True)
    fit = sub.add_parser("fit")
    add_fit_parser(fit.add_subparsers(dest="fit_cmd", required=True))
    args = p.parse_args(argv)
    return args.func(args)


def test_fit_frame_writes_poses_metrics_and_strip(synth_dataset, tmp_path, capsys):
    data = synth_dataset("multiview")
    out = tmp_path / "fit"
    assert run(["fit", "sparse-view", "--data", str(data), "--out", str(out), "--views", "2", "--iterations", "4",
                "--rays", "64"]) == 0
    text = capsys.readouterr().out
    assert "hand_mpjpe_mm" in text and "heldout_psnr" in text
    m = json.loads((out / "metrics.json").read_text())
    assert m["mode"] == "frame" and len(m["fit_views"]) == 2
    for tag in ("before", "after"):
        assert {"hand_mpjpe_mm", "object_rotation_deg", "object_translation_mm", "heldout_psnr", "heldout_ssim",
                "penetration_depth_cm", "intersection_volume_cm3"} <= set(m[tag])
    assert m["before"]["object_rotation_deg"] == pytest.approx(10.0, abs=1e-3)
    # the reference: the scene's fields at the true pose (an initialisation without noise)
    assert {"in_contact", "penetration_depth_cm", "intersection_volume_cm3"} == set(m["ground_truth"])
    assert m["ground_truth"]["intersection_volume_cm3"] != m["before"]["intersection_volume_cm3"]
    assert "ground truth: in_contact" in text
    p = json.loads((out / "poses.json").read_text())
    fr = p["frames"][0]
    assert len(fr["theta"]) == 36 and len(fr["object"]) == 9 and np.array(fr["joints"]).shape == (21, 3)
    assert fr["theta"] != fr["init"]["theta"]
    img = np.asarray(Image.open(out / "fit_strip.png"))
    assert img.shape[0] >= 480 and img.shape[1] == img.shape[0] // 3 * 3  # 3 rows x 3 columns of square views
    assert img.std() > 10  # something was drawn
    html = (out / "report.html").read_text()  # the strip embedded and the before / after table
    assert html.count("data:image/png;base64,") == 1 and "hand_mpjpe_mm" in html
    assert f"{m['after']['hand_mpjpe_mm']:.4g}"[:4] in html


def test_fit_video(synth_dataset, tmp_path, capsys):
    data = synth_dataset("sequence")
    out = tmp_path / "video"
    assert run(["fit", "sparse-view", "--data", str(data), "--out", str(out), "--video", "--sequence", "1", "--rays", "32",
                "--sweeps", "1", "--window-repeats", "1", "--window-steps", "2", "--no-contact"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["mode"] == "video" and m["frames"] == [4, 5, 6, 7]
    for tag in ("before", "after"):
        assert {"hand_jitter_mm", "contact_iou", "contact_drift_mm", "hand_mpjpe_mm"} <= set(m[tag])
    assert len(json.loads((out / "poses.json").read_text())["frames"]) == 4
    assert "penetration_depth_cm" not in m["after"]
    # the reference values of the true motion: its joint jitter from the labels themselves
    from hoikit.pipelines.sparse_view import load_sequence
    from hoikit.pipelines.sparse_view.fit_eval import jitter_mm

    J = torch.stack([fr.gt.joints for fr in load_sequence(data, 1)])
    assert m["ground_truth"]["hand_jitter_mm"] == pytest.approx(jitter_mm(J), rel=1e-9) and m["ground_truth"]["hand_jitter_mm"] > 0
    assert {"contact_iou", "contact_drift_mm", "contact_frames"} <= set(m["ground_truth"])
    cap = capsys.readouterr()
    assert "ground truth: hand_jitter_mm" in cap.out
    # progress on stderr: the window steps (1 sweep x 1 window x 1 repeat x 2 steps), then the scoring
    assert "fit [####################] 2/2" in cap.err and "rays/s | ETA" in cap.err
    assert "fit: scoring 4 frame(s) before and after (held-out views)" in cap.err
    # then a bar over the scoring's renders: every held-out view of 4 frames twice, the strip's fitting views twice
    from hoikit.pipelines.sparse_view import load_sequence as _ls

    V, F = _ls(data, 1)[0].views.num_views, len(m["fit_views"])
    n = 2 * 4 * (V - F) + 2 * F
    assert f"score [####################] {n}/{n}" in cap.err
    # the ablation of A.7: the same windows without the smoothness and stable-contact terms
    off = tmp_path / "video_off"
    assert run(["fit", "sparse-view", "--data", str(data), "--out", str(off), "--video", "--sequence", "1", "--rays", "32",
                "--sweeps", "1", "--window-repeats", "1", "--window-steps", "2", "--no-contact", "--no-video-losses"]) == 0
    fit_off = json.loads((off / "poses.json").read_text())["config"]["fit"]
    assert fit_off["w_smooth"] == fit_off["w_stable"] == 0.0
    assert json.loads((out / "poses.json").read_text())["config"]["fit"]["w_smooth"] > 0
    m_off = json.loads((off / "metrics.json").read_text())
    assert m_off["before"] == m["before"] and m_off["after"]["hand_jitter_mm"] != m["after"]["hand_jitter_mm"]


def test_fit_video_clip(synth_dataset, tmp_path):
    """--frames START:STOP fits a clip: frame positions in the sequence's order, as a Python slice."""
    data = synth_dataset("sequence")
    out = tmp_path / "clip"
    assert run(["fit", "sparse-view", "--data", str(data), "--out", str(out), "--video", "--sequence", "1", "--frames", "1:3",
                "--rays", "16", "--sweeps", "1", "--window-repeats", "1", "--window-steps", "1", "--no-contact",
                "--no-novel-views"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["frames"] == [5, 6] and len(m["per_frame"]) == 2
    assert "heldout_psnr" not in m["after"] and "hand_jitter_mm" not in m["after"]  # < 3 frames: no acceleration
    assert json.loads((out / "poses.json").read_text())["config"]["frames"] == [1, 3]
    for bad in ("2:2", "0:9", "3:1"):
        with pytest.raises(ValueError, match="start:stop"):
            run(["fit", "sparse-view", "--data", str(data), "--out", str(tmp_path / "b"), "--video", "--frames", bad])
    with pytest.raises(ValueError, match="--frames 0-3: expected START:STOP"):  # exit status 2 through the CLI
        run(["fit", "sparse-view", "--data", str(data), "--out", str(tmp_path / "b"), "--video", "--frames", "0-3"])
    with pytest.raises(ValueError, match="needs --video"):
        run(["fit", "sparse-view", "--data", str(data), "--out", str(tmp_path / "b"), "--frames", "0:2"])


def test_errors(synth_dataset, tmp_path):
    with pytest.raises(ValueError, match="object-model"):
        run(["fit", "sparse-view", "--data", str(synth_dataset("multiview")), "--out", str(tmp_path), "--model",
             str(tmp_path / "hand.pt"), "--iterations", "1"])
    with pytest.raises(ValueError, match="no sequences"):
        run(["fit", "sparse-view", "--data", str(synth_dataset("multiview")), "--out", str(tmp_path), "--video"])
    with pytest.raises(ValueError, match="strip_downsample must be an integer >= 1 that divides the image size 64x64"):
        run(["fit", "sparse-view", "--data", str(synth_dataset("multiview")), "--out", str(tmp_path), "--strip-downsample", "3"])


def test_mesh_silhouette_baseline(synth_dataset, tmp_path, capsys):
    data = synth_dataset("multiview")
    a, b = tmp_path / "scene", tmp_path / "mesh"
    common = ["--data", str(data), "--views", "2", "--iterations", "20", "--no-contact"]
    assert run(["fit", "sparse-view", "--out", str(a), "--rays", "32", *common]) == 0
    assert run(["fit", "sparse-view", "--out", str(b), "--method", "mesh-silhouette", *common]) == 0
    ma, mb = (json.loads((d / "metrics.json").read_text()) for d in (a, b))
    assert mb["method"] == "mesh-silhouette" and mb["fit_views"] == ma["fit_views"]
    # both start from the same initialisation; the baseline moves the object towards its masks
    assert mb["before"]["hand_mpjpe_mm"] == pytest.approx(ma["before"]["hand_mpjpe_mm"], rel=1e-6)
    assert mb["before"]["object_rotation_deg"] == pytest.approx(10.0, abs=1e-3)
    assert mb["after"]["object_vertex_mm"] < mb["before"]["object_vertex_mm"]
    assert "heldout_psnr" not in mb["after"]  # no colour: nothing to compare with the held-out views
    fr = json.loads((b / "poses.json").read_text())["frames"][0]
    assert len(fr["pose"]) == 48 and np.array(fr["joints"]).shape == (21, 3)
    # with contact metrics: the two meshes' penetration and intersection
    c = tmp_path / "mesh_contact"
    assert run(["fit", "sparse-view", "--data", str(data), "--out", str(c), "--views", "2", "--iterations", "2",
                "--method", "mesh-silhouette"]) == 0
    mc = json.loads((c / "metrics.json").read_text())
    assert {"in_contact", "penetration_depth_cm", "intersection_volume_cm3"} <= set(mc["after"])
    with pytest.raises(ValueError, match="single frames"):
        run(["fit", "sparse-view", "--data", str(synth_dataset("sequence")), "--out", str(tmp_path / "v"), "--video",
             "--method", "mesh-silhouette"])


def test_fit_with_trained_neural_models(synth_dataset, tmp_path):
    """The online stage with neural hand and object models trained (2 steps) on a hand-object sequence."""
    import dataclasses

    from hoikit.train import Trainer, get_pipeline

    data = synth_dataset("sequence", num=4, paired=True)
    e = get_pipeline("sparse_view")
    ckpts = {}
    for content in ("hand", "object"):
        base = e.preset("cpu-tiny")
        cfg = dataclasses.replace(base, out_dir=str(tmp_path / content), progress=False, tensorboard=False, eval_every=0,
                                  pipeline=base.pipeline.replace(train_data=str(data), content=content, samples=(0, 2), eval_views=(1,)))
        ckpts[content] = Trainer(cfg, e.factory, name="sparse_view").fit().checkpoint
    out = tmp_path / "fit"
    assert run(["fit", "sparse-view", "--data", str(data), "--out", str(out), "--index", "1", "--model", str(ckpts["hand"]),
                "--object-model", str(ckpts["object"]), "--views", "2", "--iterations", "3", "--rays", "32", "--no-contact"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert np.isfinite([m["after"]["hand_mpjpe_mm"], m["after"]["heldout_psnr"]]).all()
    assert m["after"]["object_rotation_deg"] != m["before"]["object_rotation_deg"]
    with pytest.raises(ValueError, match="hand checkpoint"):  # the two checkpoints swapped
        run(["fit", "sparse-view", "--data", str(data), "--out", str(out), "--model", str(ckpts["object"]),
             "--object-model", str(ckpts["hand"]), "--iterations", "1"])


def test_strip_reuses_the_scored_held_out_renders(synth_dataset, tmp_path):
    """The strip drawn from the scoring's held-out renders is the same PNG as one rendering them again."""
    from hoikit.pipelines.sparse_view.fit_eval import novel_view_metrics
    from hoikit.pipelines.sparse_view.fit_run import FitRunConfig, _init, load_fit_scene, write_strip
    from hoikit.pipelines.sparse_view.views import load_frame, split_views

    cfg = FitRunConfig()
    frame = load_frame(synth_dataset("multiview"), 0)
    fitv, held = split_views(frame.views, 2)
    scene = load_fit_scene(cfg, frame)
    h0, o0 = _init(cfg, frame, fitv, 0)
    h1, o1 = _init(FitRunConfig(seed=5), frame, fitv, 0)
    r0 = novel_view_metrics(scene, held, h0, o0)["rendered"][:1]
    r1 = novel_view_metrics(scene, held, h1, o1)["rendered"][:1]
    calls = []
    a = write_strip(scene, (fitv, held), (h0, o0), (h1, o1), tmp_path / "a.png", held_renders=(r0, r1),
                    on_view=lambda: calls.append(1))
    b = write_strip(scene, (fitv, held), (h0, o0), (h1, o1), tmp_path / "b.png")
    assert len(calls) == 2 * fitv.num_views  # only the fitting views were rendered
    assert np.array_equal(np.asarray(Image.open(a)), np.asarray(Image.open(b)))


def test_strip_downsample(synth_dataset, tmp_path):
    """At 1/2 size the strip's renders are the full-size renders' 2x2 averages up to edge
    aliasing, and the PNG's columns stay square."""
    from hoikit.geometry import crop_intrinsics
    from hoikit.pipelines.sparse_view.fit_run import FitRunConfig, _init, load_fit_scene, write_strip
    from hoikit.pipelines.sparse_view.scene import render_views
    from hoikit.pipelines.sparse_view.views import load_frame, split_views

    cfg = FitRunConfig()
    frame = load_frame(synth_dataset("multiview"), 0)
    fitv, held = split_views(frame.views, 2)
    scene = load_fit_scene(cfg, frame)
    h0, o0 = _init(cfg, frame, fitv, 0)
    calls = []
    path = write_strip(scene, (fitv, held), (h0, o0), (h0, o0), tmp_path / "s.png", on_view=lambda: calls.append(1),
                       downsample=2)
    assert len(calls) == 2 * (fitv.num_views + 1)
    img = np.asarray(Image.open(path))
    assert img.shape[0] >= 480 and img.shape[1] == img.shape[0] // 3 * (fitv.num_views + 1)
    H, W = fitv.image_size
    full = render_views(scene, h0, o0, fitv.K[:1], fitv.cam_to_world()[:1], H, W).rgb
    K_half = crop_intrinsics(fitv.K[:1], torch.tensor([[0.0, 0.0, W, H]], dtype=fitv.K.dtype), (H // 2, W // 2))
    half = render_views(scene, h0, o0, K_half, fitv.cam_to_world()[:1], H // 2, W // 2).rgb
    pooled = torch.nn.functional.avg_pool2d(full, 2)
    K_naive = fitv.K[:1].clone()
    K_naive[:, :2] /= 2  # the principal point not moved to the block centres: a quarter-pixel shift
    naive = render_views(scene, h0, o0, K_naive, fitv.cam_to_world()[:1], H // 2, W // 2).rgb
    err, err_naive = (half - pooled).abs().mean().item(), (naive - pooled).abs().mean().item()
    assert full.std() > 0.05 and err < 0.02 and err < err_naive
    # the strip's "initial" row, first column, is that half-size render (the PNG is a nearest-neighbour blow-up)
    s = img.shape[0] // (3 * (H // 2))
    cell = img[::s, ::s][H // 2:H, :W // 2].astype(int)
    want = (half[0].permute(1, 2, 0).numpy() * 255).round().astype(int)
    assert np.abs(cell - want).max() <= 1
    with pytest.raises(ValueError, match="divide the image size"):
        write_strip(scene, (fitv, held), (h0, o0), (h0, o0), tmp_path / "t.png", downsample=5)


def test_fit_from_detected_keypoints(synth_dataset, tmp_path, capsys):
    """``--init detect``: MediaPipe in every view of the frame (``--detect-views all``), triangulated."""
    pytest.importorskip("mediapipe")
    out = tmp_path / "det"
    assert run(["fit", "sparse-view", "--data", str(synth_dataset("multiview")), "--out", str(out), "--init", "detect",
                "--detect-views", "all", "--views", "2", "--iterations", "2", "--rays", "64", "--no-contact",
                "--no-novel-views", "--no-progress"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    d = m["detection"][0]
    assert d["views"] == [0, 1, 2] and len(d["used"]) >= 2 and set(d["used"]) <= set(d["detected"])
    assert f"frame 0: hand detected in views {d['detected']} of [0, 1, 2], triangulated from {d['used']}" in capsys.readouterr().out
    assert m["before"]["hand_mpjpe_mm"] < 60.0
    img = np.asarray(Image.open(out / "detections.png"))
    assert img.shape[1] == 3 * img.shape[0]  # the three views side by side
