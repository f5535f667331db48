"""``hoikit predict rgbd-recon`` / ``hoikit eval rgbd-recon``: input loading and validation without a
model, and both commands end to end with a 2-step cpu-tiny checkpoint."""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np
import pytest
import torch
import trimesh
from PIL import Image

from hoikit.cli import rgbd_recon as R
from hoikit.geometry.camera import project

K = np.array([[100.0, 0, 40.0], [0, 110.0, 30.0], [0, 0, 1]])


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _png16(path, a):
    Image.fromarray(np.asarray(a, np.uint16)).save(path)
    return path


# ----------------------------------------------------------------------------- depth loading
def test_depth_npy_float_metres_and_int_millimetres(tmp_path):
    d = np.full((6, 8), 0.5, np.float32)
    d[0, 0] = 0
    np.save(tmp_path / "m.npy", d)
    out, scale = R.load_depth(tmp_path / "m.npy")
    assert scale == 1.0 and out.dtype == np.float32 and np.array_equal(out, d)
    np.save(tmp_path / "mm.npy", (d * 1000).astype(np.uint16)[..., None])
    out, scale = R.load_depth(tmp_path / "mm.npy")
    assert scale == 0.001 and out.shape == (6, 8) and np.allclose(out, d)


def test_depth_png16_default_and_explicit_scale(tmp_path):
    p = _png16(tmp_path / "d.png", np.full((5, 7), 432))
    out, scale = R.load_depth(p)
    assert scale == 0.001 and np.allclose(out, 0.432)
    out, _ = R.load_depth(p, depth_scale=0.0005)  # e.g. a sensor storing 0.5 mm units
    assert np.allclose(out, 0.216)


@pytest.mark.parametrize("mode", ["L", "RGB"])
def test_depth_8bit_or_colour_png_rejected(tmp_path, mode):
    Image.new(mode, (8, 6), 100 if mode == "L" else (100, 100, 100)).save(tmp_path / "d.png")
    with pytest.raises(ValueError, match="16-bit"):
        R.load_depth(tmp_path / "d.png")


def test_depth_nan_empty_negative_and_units(tmp_path):
    d = np.full((4, 4), 0.6)
    d[1, 1] = np.nan
    np.save(tmp_path / "nan.npy", d)
    with pytest.raises(ValueError, match="--nan-as-missing"):
        R.load_depth(tmp_path / "nan.npy")
    out, _ = R.load_depth(tmp_path / "nan.npy", nan_as_missing=True)
    assert out[1, 1] == 0 and out[0, 0] == pytest.approx(0.6)
    np.save(tmp_path / "zero.npy", np.zeros((4, 4)))
    with pytest.raises(ValueError, match="no measurement"):
        R.load_depth(tmp_path / "zero.npy")
    np.save(tmp_path / "mm_float.npy", np.full((4, 4), 600.0))  # millimetres saved as float
    with pytest.raises(ValueError, match="--depth-scale 0.001"):
        R.load_depth(tmp_path / "mm_float.npy")
    np.save(tmp_path / "neg.npy", -np.ones((4, 4)))
    with pytest.raises(ValueError, match="negative"):
        R.load_depth(tmp_path / "neg.npy")
    with pytest.raises(ValueError, match="depth-scale must be a positive"):
        R.load_depth(tmp_path / "zero.npy", depth_scale=-1)
    with pytest.raises(FileNotFoundError, match="--depth"):
        R.load_depth(tmp_path / "missing.png")
    (tmp_path / "junk.png").write_bytes(b"not an image")
    with pytest.raises(ValueError, match="not a readable image"):
        R.load_depth(tmp_path / "junk.png")


def test_load_rgb(tmp_path):
    Image.new("RGBA", (8, 6), (10, 20, 30, 40)).save(tmp_path / "a.png")
    rgb = R.load_rgb(tmp_path / "a.png")
    assert rgb.shape == (6, 8, 3) and rgb.dtype == np.uint8 and tuple(rgb[0, 0]) == (10, 20, 30)
    with pytest.raises(FileNotFoundError, match="--rgb"):
        R.load_rgb(tmp_path / "b.png")


# ----------------------------------------------------------------------------- validation and resizing
def test_check_inputs_errors_name_the_fix():
    rgb, depth = np.zeros((60, 80, 3), np.uint8), np.ones((60, 80), np.float32)
    assert np.array_equal(R.check_inputs(rgb, depth, K), K)
    with pytest.raises(ValueError, match="--K fx,fy,cx,cy is required"):
        R.check_inputs(rgb, depth, None)
    with pytest.raises(ValueError, match="80x60 but --depth is 40x30.*registered"):
        R.check_inputs(rgb, np.ones((30, 40)), K)
    bad = K.copy()
    bad[0, 2] = 500
    with pytest.raises(ValueError, match="principal point"):
        R.check_inputs(rgb, depth, bad)
    with pytest.raises(ValueError, match="3x3"):
        R.check_inputs(rgb, depth, np.eye(2))
    with pytest.raises(ValueError, match=r"--depth: expected an \(H, W\) depth map in metres, got none"):
        R.check_inputs(rgb, None, K)
    with pytest.raises(ValueError, match=r"got shape \(\)"):
        R.check_inputs(rgb, np.asarray(None, np.float32), K)  # a missing depth read as an array
    nan = K.copy()
    nan[0, 0] = np.nan
    with pytest.raises(ValueError, match="--K: expected finite intrinsics with positive focal lengths"):
        R.check_inputs(rgb, depth, nan)
    with pytest.raises(ValueError, match=r"--rgb is 1x1 pixels; fix: give a frame of at least 16 px a side"):
        R.check_inputs(np.zeros((1, 1, 3), np.uint8), np.ones((1, 1), np.float32),
                       np.array([[1.0, 0, 0.5], [0, 1, 0.5], [0, 0, 1]]))


def test_prepare_inputs_scales_intrinsics_with_the_image():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (60, 80, 3), dtype=np.uint8)
    depth = rng.choice([0.0, 0.4, 0.5, 0.7], (60, 80)).astype(np.float32)
    x, d, Kc = R.prepare_inputs(rgb, depth, K, 32)
    assert x.shape == (1, 3, 32, 32) and d.shape == (1, 1, 32, 32) and Kc.shape == (1, 3, 3)
    assert 0 <= x.min() and x.max() <= 1
    assert np.isin(d.numpy(), np.float32([0.0, 0.4, 0.5, 0.7])).all()  # nearest neighbour: no blended depths
    p = torch.tensor([[[0.03, -0.02, 0.5]]], dtype=torch.float64)
    u_full = project(p, torch.as_tensor(K)[None])[0, 0].numpy()
    u_small = project(p, Kc.double())[0, 0].numpy()
    # pixel centres at integers: u' = (u + 0.5) * S / W - 0.5 on each axis
    assert np.allclose(u_small, (u_full + 0.5) * [32 / 80, 32 / 60] - 0.5, atol=1e-5)
    x2, d2, K2 = R.prepare_inputs(rgb[:32, :32], depth[:32, :32], K, 32)
    assert torch.equal(K2[0].double(), torch.as_tensor(K)) and torch.equal(d2[0, 0], torch.from_numpy(depth[:32, :32]))


def _recon():
    from hoikit.pipelines.rgbd_recon.evaluate import Reconstruction

    v = np.array([[0.0, 0, 0.5], [0.02, 0, 0.5], [0, 0.02, 0.5], [0, 0, 0.52]])
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    joints = np.column_stack([np.linspace(-0.02, 0.02, 21), np.zeros(21), np.full(21, 0.5)])
    corners = np.array([[x, y, z] for x in (-0.01, 0.01) for y in (-0.01, 0.01) for z in (0.49, 0.51)])
    return Reconstruction(v, f, v + [0.01, 0, 0], f, joints, corners)


def test_write_outputs_roundtrip(tmp_path):
    rec = _recon()
    files = R.write_outputs(tmp_path, "f", np.zeros((60, 80, 3), np.uint8), K, rec, rec, "obj", {"note": 1})
    assert set(files) == {"hand", "object", "hand_sdf", "object_sdf", "overlay", "pred"}
    m = trimesh.load(files["hand"], process=False)
    assert np.allclose(m.vertices, rec.hand_vertices) and np.array_equal(m.faces, rec.hand_faces)
    doc = json.loads((tmp_path / "f_pred.json").read_text())
    assert np.allclose(doc["joints_3d"], rec.joints) and doc["note"] == 1
    assert np.allclose(doc["joints_2d"][0], [100 * -0.02 / 0.5 + 40, 30])
    assert np.allclose(doc["object_center"], rec.corners.mean(0))
    with pytest.raises(ValueError, match="ply"):
        R.write_outputs(tmp_path, "f", np.zeros((60, 80, 3), np.uint8), K, rec, None, "stl")


# ----------------------------------------------------------------------------- end to end
@pytest.fixture(scope="module")
def data(synth_dataset):
    return synth_dataset("rgbd")


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory, data):
    from hoikit.pipelines.rgbd_recon import RGBDReconPipeline
    from hoikit.train import Trainer, get_pipeline

    out = tmp_path_factory.mktemp("rgbd_run")
    preset = get_pipeline("rgbd-recon").preset("cpu-tiny")
    cfg = dataclasses.replace(preset, out_dir=str(out), tensorboard=False,
                              pipeline=preset.pipeline.replace(train_data=str(data)))
    res = Trainer(cfg, lambda c: RGBDReconPipeline(c.pipeline), name="rgbd_recon").fit()
    assert res.finished and res.checkpoint is not None
    return res.checkpoint


def _parser():
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="cmd", required=True)
    R.configure_predict(sub.add_parser("predict"))
    R.add_eval_parser(sub)
    return p


def test_predict_end_to_end(tmp_path, data, ckpt):
    from hoikit.data import HOIDataset

    s = HOIDataset(data)[0]
    Image.fromarray(s.rgb).save(tmp_path / "frame.png")
    _png16(tmp_path / "frame_depth.png", np.round(s.depth * 1000))
    k = s.K
    args = _parser().parse_args(["predict", "--rgb", str(tmp_path / "frame.png"), "--depth", str(tmp_path / "frame_depth.png"),
                                 "--K", f"{k[0, 0]},{k[1, 1]},{k[0, 2]},{k[1, 2]}", "--ckpt", str(ckpt),
                                 "--out", str(tmp_path / "out"), "--resolution", "16"])
    assert args.func(args) == 0
    doc = json.loads((tmp_path / "out" / "frame_pred.json").read_text())
    assert np.asarray(doc["joints_3d"]).shape == (21, 3) and np.asarray(doc["box_corners_3d"]).shape == (8, 3)
    assert doc["depth_scale"] == 0.001 and doc["step"] == 2
    hand = trimesh.load(tmp_path / "out" / "frame_hand.ply", process=False)
    assert hand.vertices.shape == (778, 3)
    assert (tmp_path / "out" / "frame_overlay.png").is_file()
    # the same call with a depth of another size fails before the model runs
    _png16(tmp_path / "small.png", np.full((10, 10), 500))
    bad = _parser().parse_args(["predict", "--rgb", str(tmp_path / "frame.png"), "--depth", str(tmp_path / "small.png"),
                                "--K", "50,50,32,32", "--ckpt", str(ckpt)])
    with pytest.raises(ValueError, match="registered"):
        bad.func(bad)
    nok = _parser().parse_args(["predict", "--rgb", str(tmp_path / "frame.png"), "--depth",
                                str(tmp_path / "frame_depth.png"), "--ckpt", str(ckpt)])
    with pytest.raises(ValueError, match="--K fx,fy,cx,cy is required"):
        nok.func(nok)


def test_eval_end_to_end(tmp_path, data, ckpt, capsys):
    from hoikit.pipelines.rgbd_recon.weights import export_weights

    w = export_weights(ckpt, tmp_path / "w.pt", meta={"notes": "test"})  # the slim file evaluates the same
    args = _parser().parse_args(["rgbd-recon", "--ckpt", str(w), "--data", str(data), "--out", str(tmp_path),
                                 "--limit", "2", "--resolution", "16", "--samples", "500", "--report", "1"])
    assert args.func(args) == 0
    doc = json.loads((tmp_path / "metrics.json").read_text())
    gcn = doc["metrics"]["gcn"]
    assert gcn["samples"] == 2 and gcn["table"]["CDh"] > 0 and np.isfinite(gcn["table"]["Eh"])
    assert np.mean(gcn["per_sample"]["hand_joint_error_cm"]) == pytest.approx(gcn["table"]["Eh"])  # per sample, for subsets
    printed = capsys.readouterr().out
    assert "sdf" in doc["metrics"] and "| gcn meshes |" in printed
    gap = np.median(gcn["per_sample"]["hand_object_gap_cm"]) * 10  # the printed median, mm
    assert f"gcn: hand-object gap (smallest signed distance of a hand vertex to the object, mm) median {gap:+.1f}" in printed
    assert gcn["table"]["Pd"] == pytest.approx(np.mean([max(0.0, -g) for g in gcn["per_sample"]["hand_object_gap_cm"]]))
    page = (tmp_path / "report.html").read_text()
    assert "Sample 0" in page and "Sample 1" not in page and "ground truth" in page and page.count("<h2>") == 2
    assert (tmp_path / "contact.png").is_file()
    # A document compared with itself: every per-sample score of both meshers is found, and equal.
    from hoikit.metrics import compare_per_sample
    same = compare_per_sample(doc, doc)
    assert not same.rows and "gcn/cd_hand_cm2" in same.identical and "sdf/intersection_volume_cm3" in same.identical
    # Each frame's occlusion is recorded beside the scores, so comparisons can be restricted to occluded frames.
    from hoikit.data import HOIDataset
    from hoikit.metrics import sample_mask
    from hoikit.pipelines.rgbd_recon.batch import object_occluded_joints
    frames = [HOIDataset(data)[i] for i in range(2)]
    occ = [int(object_occluded_joints(s.joints_2d, s.joint_visible, s.mask_object).sum()) for s in frames]
    hidden = [int((~np.asarray(s.joint_visible, bool)).sum()) for s in frames]
    rgbw = doc["per_sample"].pop("rgb_weight")  # the adaptive fusion's mask (Eq. 3) is a weight in (0, 1)
    assert len(rgbw) == 2 and all(0.0 < x < 1.0 for x in rgbw)
    assert doc["per_sample"] == {"occluded_joints": occ, "hidden_joints": hidden}
    assert all(o <= h for o, h in zip(occ, hidden)) and max(hidden) > 0
    assert sample_mask(doc, f"hidden_joints>={max(hidden)}").tolist() == [h == max(hidden) for h in hidden]
    with pytest.raises(ValueError, match="--report"):
        bad = _parser().parse_args(["rgbd-recon", "--ckpt", str(w), "--data", str(data), "--report", "-1"])
        bad.func(bad)


def test_weights_file_is_slim_and_loads_the_same_network(tmp_path, ckpt):
    from hoikit.pipelines.rgbd_recon.weights import SHIPPED, export_weights, read_weights, resolve_checkpoint

    w = export_weights(ckpt, tmp_path / "w.pt", meta={"seed": 0})
    assert read_weights(w)["meta"] == {"seed": 0} and read_weights(ckpt) is None
    assert w.stat().st_size < 0.6 * ckpt.stat().st_size  # no optimiser state
    (a, sa), (b, sb) = R.load_net(ckpt), R.load_net(w)
    assert sa == sb == 2
    for (ka, va), (kb, vb) in zip(a.state_dict().items(), b.state_dict().items()):
        assert ka == kb and torch.equal(va, vb)
    assert resolve_checkpoint(tmp_path / "x.pt") == tmp_path / "x.pt"
    if SHIPPED.is_file():
        assert resolve_checkpoint("shipped") == SHIPPED


def test_load_net_rejects_other_checkpoints(tmp_path, ckpt):
    from hoikit.train import load_checkpoint, save_checkpoint

    c = load_checkpoint(ckpt)
    cfg = json.loads(c["config"])
    cfg["pipeline"]["_class"] = "hoikit.pipelines.da_pose.config.DAPoseConfig"
    c["config"] = json.dumps(cfg)
    save_checkpoint(c, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not an rgbd-recon checkpoint"):
        R.load_net(tmp_path / "other.pt")
    net, step = R.load_net(ckpt)
    assert step == 2 and not net.training


def test_predict_and_eval_with_the_depth_refinement(tmp_path, data, ckpt):
    from hoikit.data import HOIDataset
    from hoikit.hand import HandModel

    s = HOIDataset(data)[0]
    Image.fromarray(s.rgb).save(tmp_path / "frame.png")
    np.save(tmp_path / "frame_depth.npy", np.asarray(s.depth, np.float32))
    k = s.K
    args = _parser().parse_args(["predict", "--rgb", str(tmp_path / "frame.png"), "--depth", str(tmp_path / "frame_depth.npy"),
                                 "--K", f"{k[0, 0]},{k[1, 1]},{k[0, 2]},{k[1, 2]}", "--ckpt", str(ckpt),
                                 "--out", str(tmp_path / "out"), "--no-sdf"])  # --refine depth: the default
    assert args.func(args) == 0
    doc = json.loads((tmp_path / "out" / "frame_pred.json").read_text())
    assert doc["refine"] == "depth" and doc["seconds_refine"] > 0 and doc["refine_hand_points"] >= 0
    ref = np.asarray(doc["refined"]["joints_3d"])
    assert ref.shape == (21, 3) and not np.allclose(ref, doc["joints_3d"])
    np.testing.assert_allclose(doc["refined"]["joints_2d"], project(torch.tensor(ref)[None], torch.tensor(k, dtype=torch.float64)[None])[0],
                               atol=1e-6)
    hand = trimesh.load(tmp_path / "out" / "frame_hand_refined.ply", process=False)
    np.testing.assert_array_equal(hand.faces, HandModel().faces.numpy())
    assert (tmp_path / "out" / "frame_object_refined.ply").is_file()
    ev = _parser().parse_args(["rgbd-recon", "--ckpt", str(ckpt), "--data", str(data), "--out", str(tmp_path / "ev"),
                               "--limit", "2", "--samples", "500", "--mesher", "gcn,refined"])
    assert ev.func(ev) == 0
    m = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    assert set(m["metrics"]) == {"gcn", "refined"} and m["refine"] == "depth" and m["seconds_refine_per_frame"] > 0
    assert m["metrics"]["refined"]["samples"] == 2 and np.isfinite(m["metrics"]["refined"]["table"]["Eh"])
    bad = _parser().parse_args(["rgbd-recon", "--ckpt", str(ckpt), "--data", str(data), "--mesher", "gcn,icp"])
    with pytest.raises(ValueError, match="gcn, sdf and refined"):
        bad.func(bad)
