"""``hoikit fit sparse-view``: a frame and a video on tiny synthetic datasets."""

import argparse
import json

import numpy as np
import pytest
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


def test_errors(synth_dataset, tmp_path):
    with pytest.raises(ValueError, match="object-model"):
        run(["fit", "sparse-view", "--data", str(synth_dataset("multiview")), "--out", str(tmp_path), "--model",
             str(tmp_path / "hand.pt"), "--iterations", "1"])
    with pytest.raises(ValueError, match="no sequences"):
        run(["fit", "sparse-view", "--data", str(synth_dataset("multiview")), "--out", str(tmp_path), "--video"])
