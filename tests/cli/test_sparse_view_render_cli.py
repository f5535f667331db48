"""``hoikit render sparse-view`` (hoikit.cli.sparse_view) on a 2-step cpu-tiny model."""

import argparse
import base64
import dataclasses
import json

import numpy as np
import pytest
import torch
from PIL import Image

from hoikit.cli.sparse_view import add_render_parser
from hoikit.pipelines.sparse_view import read_cameras, turntable_cameras
from hoikit.data import HOIDataset
from hoikit.train import Trainer, get_pipeline


@pytest.fixture(scope="module")
def trained(synth_dataset, tmp_path_factory):
    data = synth_dataset("multiview", content="hand")
    e = get_pipeline("sparse_view")
    base = e.preset("cpu-tiny")
    out = tmp_path_factory.mktemp("sv_model")
    cfg = dataclasses.replace(base, out_dir=str(out), tensorboard=False,
                              pipeline=base.pipeline.replace(train_data=str(data), eval_views=()))
    res = Trainer(cfg, e.factory, name="sparse_view").fit()
    return res.checkpoint, data


def parse(argv):
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="cmd")
    add_render_parser(sub)
    return p.parse_args(argv)


def test_render_turntable_and_dataset_cameras(trained, tmp_path):
    ckpt, data = trained
    args = parse(["sparse-view", "--model", str(ckpt), "--pose", str(data), "--camera", "turntable:2", "--size", "16",
                  "--samples", "8", "--out", str(tmp_path / "tt")])
    assert args.func(args) == 0
    strip = np.asarray(Image.open(tmp_path / "tt" / "strip.png"))
    assert strip.shape == (16, 32, 3) and (tmp_path / "tt" / "mask_01.png").is_file()
    gif = Image.open(tmp_path / "tt" / "views.gif")  # the turntable as an animation: one frame per view
    assert gif.n_frames == 2 and gif.size == (16, 16)
    gif.seek(1)
    assert np.abs(np.asarray(gif.convert("RGB")).astype(int) - strip[:, 16:].astype(int)).mean() < 8  # palette quantisation
    page = (tmp_path / "tt" / "report.html").read_text()  # the page embeds the animation itself
    assert base64.b64encode((tmp_path / "tt" / "views.gif").read_bytes()).decode() in page and "turntable:2" in page
    args = parse(["sparse-view", "--model", str(ckpt), "--pose", str(data), "--camera", "data", "--samples", "8",
                  "--out", str(tmp_path / "dv")])
    assert args.func(args) == 0
    mask = np.asarray(Image.open(tmp_path / "dv" / "mask_00.png"))
    assert mask.shape == (64, 64) and mask.max() > 128  # the hand is in the data camera's view


def test_pose_json_and_camera_json(trained, tmp_path):
    ckpt, data = trained
    s = HOIDataset(data)[0]
    (tmp_path / "pose.json").write_text(json.dumps({"hand": {"joints": np.asarray(s.joints_3d).tolist()}}))
    K = np.asarray(s.K[0]).tolist()
    R, t = np.asarray(s.cam_R[0]), np.asarray(s.cam_t[0])
    c2w = np.eye(4)
    c2w[:3, :3], c2w[:3, 3] = R.T, -R.T @ t
    (tmp_path / "cam.json").write_text(json.dumps({"K": K, "cam_to_world": c2w.tolist(), "size": [64, 64]}))
    args = parse(["sparse-view", "--model", str(ckpt), "--pose", str(tmp_path / "pose.json"), "--camera",
                  str(tmp_path / "cam.json"), "--samples", "8", "--out", str(tmp_path / "js")])
    assert args.func(args) == 0
    a = np.asarray(Image.open(tmp_path / "js" / "view_00.png"))
    args = parse(["sparse-view", "--model", str(ckpt), "--pose", str(data), "--camera", "data", "--samples", "8",
                  "--out", str(tmp_path / "dv")])
    args.func(args)
    b = np.asarray(Image.open(tmp_path / "dv" / "view_00.png"))
    assert np.abs(a.astype(int) - b.astype(int)).max() <= 2  # same pose and camera either way
    with pytest.raises(ValueError, match="at least one camera"):
        read_cameras("turntable:0", 16, torch.zeros(3))
    with pytest.raises(FileNotFoundError, match="turntable:N"):
        read_cameras("nonsense.json", 16, torch.zeros(3))


def test_turntable_cameras_look_at_the_centre():
    c = torch.tensor([0.1, -0.2, 0.5])
    K, c2w = turntable_cameras(c, 4, 32)
    for M in c2w:
        p_cam = (c - M[:3, 3]) @ M[:3, :3]
        assert abs(p_cam[0]) < 1e-6 and abs(p_cam[1]) < 1e-6 and abs(p_cam[2] - 0.45) < 1e-5
        torch.testing.assert_close(M[:3, :3] @ M[:3, :3].T, torch.eye(3), atol=1e-6, rtol=0)
        assert torch.det(M[:3, :3]) > 0
