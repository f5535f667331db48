"""The da_pose report (hoikit.pipelines.da_pose.report): per-example images, overlays, 3D views and
the metrics tables, opening in headless Chromium without console errors."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

from hoikit.pipelines.da_pose import DAPoseConfig, DAPoseNet, RandomHOIDataset, collate, infer
from hoikit.pipelines.da_pose.evaluate import evaluate_predictions
from hoikit.pipelines.da_pose.report import da_pose_report

from .chromium import chromium_path, load_page


@pytest.fixture(scope="module")
def batch():
    torch.manual_seed(0)
    cfg = DAPoseConfig(refine_steps=2)
    net = DAPoseNet(cfg).eval()
    b = collate([RandomHOIDataset(3, 64, seed=1)[i] for i in range(3)])
    pred = infer(net, b["rgb"], b["K"])
    return b, pred


def test_report_content(tmp_path, batch):
    b, pred = batch
    gt = b["joints_3d"].double().numpy()
    j3 = {"refined": pred.joints.double().numpy(), "init_mesh": pred.joints_x.double().numpy()}
    ev = evaluate_predictions(gt, j3, occlusion=np.array([0.0, 0.2, 0.7]))
    path = da_pose_report(b["rgb"], pred, tmp_path / "rep.html", metrics=ev, gt_joints_2d=b["joints_2d"],
                          names=["first", "second"], max_examples=2)
    html = path.read_text()
    assert html.count("<h2>") == 3 and "<h2>first</h2>" in html and "<h2>second</h2>" in html
    assert len(re.findall(r'<img class="px"', html)) == 2 * 6  # x, x', x'', z and two overlays per example
    assert html.count("Plotly.newPlot") == 2
    assert "mean joint error (mm)" in html and "by occlusion level" in html and "[0.60, 1.00]" in html
    # without metrics: examples only; a dict of prediction fields works too
    fields = {k: getattr(pred, k) for k in ("x_prime", "x_dprime", "z", "joints_2d", "heatmap_joints", "vertices",
                                            "joints", "energy")}
    html = da_pose_report(b["rgb"], fields, tmp_path / "r2.html").read_text()
    assert html.count("<h2>") == 3 and "mean joint error" not in html


@pytest.mark.skipif(chromium_path() is None, reason="headless Chromium not installed "
                    "(Debian: apt-get install -y chromium; `make test` installs it)")
def test_report_opens_in_chromium(tmp_path, batch):
    b, pred = batch
    ev = evaluate_predictions(b["joints_3d"].double().numpy(), {"refined": pred.joints.double().numpy()})
    path = da_pose_report(b["rgb"], pred, tmp_path / "rep.html", metrics=ev, max_examples=1)
    r = load_page(path, clip_selector=".js-plotly-plot")
    assert r.errors == [] and r.plots_ready
    assert [u for u in r.requests if not u.startswith(("file:", "data:"))] == []
    assert r.screenshot.std() > 20 and len(r.clips) == 1 and r.clips[0].std() > 10
