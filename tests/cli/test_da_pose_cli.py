"""``hoikit eval da-pose`` and ``hoikit predict da-pose`` end to end with a 2-step cpu-tiny checkpoint
trained on the tiny generated folders; the crop geometry; and the errors bad inputs get."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import torch
import trimesh
from PIL import Image

from hoikit.data.transforms import crop_camera, square_box
from hoikit.data.transforms import crop_image as crop_square
from hoikit.pipelines.da_pose.api import MIN_BBOX_SIDE, photo_box
from hoikit.cli.main import main
from hoikit.geometry.camera import project
from hoikit.pipelines.da_pose import DAPosePipeline
from hoikit.train import Trainer, get_pipeline, load_checkpoint, save_checkpoint


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """Many small ops on a shared 2-core machine: one intra-op thread (as tests/pipelines); restored afterwards."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def folders(synth_dataset):
    return {"hand": synth_dataset("hand-only"), "paired": synth_dataset("paired")}


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory, folders):
    """A cpu-tiny checkpoint after 2 training steps (refinement shortened to 2 steps for speed)."""
    out = tmp_path_factory.mktemp("da_pose_run")
    preset = get_pipeline("da_pose").preset("cpu-tiny")
    spec = ",".join(f"{k}={v}" for k, v in folders.items())
    pc = preset.pipeline.replace(train_data=spec, refine_steps=2)
    cfg = dataclasses.replace(preset, out_dir=str(out), tensorboard=False, pipeline=pc)
    res = Trainer(cfg, lambda c: DAPosePipeline(c.pipeline), name="da_pose").fit()
    assert res.finished and res.checkpoint is not None
    return res.checkpoint


@pytest.fixture(scope="module")
def photo(tmp_path_factory, folders):
    """A 200x150 'photo' with a generated 64x64 HOI crop pasted at (100, 40), and that crop's box."""
    from hoikit.data import HOIDataset

    d = tmp_path_factory.mktemp("photo")
    s = HOIDataset(folders["paired"])[0]
    img = np.full((150, 200, 3), 90, np.uint8)
    img[40:104, 100:164] = s.rgb
    Image.fromarray(img).save(d / "hand.png")
    return d / "hand.png", (100, 40, 64, 64)


def _help(argv, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv + ["--help"])
    assert e.value.code == 0
    return capsys.readouterr().out


def test_commands_are_wired(capsys):
    assert "da-pose" in _help(["eval"], capsys) and "metrics" in _help(["eval"], capsys)
    assert "da-pose" in _help(["predict"], capsys) and "hand" in _help(["predict"], capsys)
    for flag in ("--ckpt", "--data", "--out", "--no-refine", "--batch-size"):
        assert flag in _help(["eval", "da-pose"], capsys)
    for flag in ("--ckpt", "--image", "--bbox", "--K", "--out", "--fov", "--context"):
        assert flag in _help(["predict", "da-pose"], capsys)


def _finite_fractions(m: dict) -> None:
    for k, v in m.items():
        assert v is not None and math.isfinite(v), k
        if k.startswith(("pck", "auc")):
            assert 0.0 <= v <= 1.0, k


def test_eval_end_to_end(tmp_path, ckpt, folders, capsys):
    out = tmp_path / "eval"
    assert main(["eval", "da-pose", "--ckpt", str(ckpt), "--data", str(folders["paired"]), "--out", str(out),
                 "--batch-size", "2", "--report", "2"]) == 0
    text = capsys.readouterr().out
    assert "mean joint error (mm)" in text and "refined" in text and "[0.60, 1.00]" in text
    for f in ("metrics.json", "pck.png", "pck2d.png", "report.html"):
        assert (out / f).is_file() and (out / f).stat().st_size > 0, f
    d = json.loads((out / "metrics.json").read_text())
    assert d["samples"] == 3 and d["step"] == 2 and d["refine"] is True and d["image_size"] == 64
    assert set(d["metrics"]) == {"refined", "no_refine", "init_mesh", "init_refined"}
    for m in d["metrics"].values():
        _finite_fractions(m)
        for k in ("mpjpe_mm", "mpjpe_root_mm", "auc3d_20_50", "pck3d_20mm", "pck3d_50mm", "mpjpe_tips_mm",
                  "auc3d_tips_20_50", "err2d_px", "auc2d_0_30", "err2d_tips_px"):
            assert k in m
    assert [b["bin"] for b in d["by_occlusion"]] == ["[0.00, 0.10)", "[0.10, 0.30)", "[0.30, 0.60)", "[0.60, 1.00]"]
    assert sum(b["count"] for b in d["by_occlusion"]) == 3 and d["unbinned"] == 0
    assert len(d["curves"]["refined"]["pck3d"]) == len(d["thresholds"]["pck3d"])
    assert d["seconds_per_frame"] > 0
    # per-sample errors (for paired comparisons) average to the table's numbers
    ps = d["per_sample"]
    assert set(ps) == {"refined", "no_refine", "init_mesh", "init_refined", "occlusion"} and len(ps["occlusion"]) == 3
    for v in ("refined", "init_mesh"):
        for k in ("mpjpe_mm", "mpjpe_root_mm", "mpjpe_pa_mm"):
            assert np.mean(ps[v][k]) == pytest.approx(d["metrics"][v][k], rel=1e-6), (v, k)
    png = np.asarray(Image.open(out / "pck.png"))
    assert png.shape[0] > 200 and png.std() > 5
    html = (out / "report.html").read_text()
    assert html.count("<h2>example") == 2 and "data:image/png;base64," in html and "Plotly.newPlot" in html


def test_eval_without_refinement_and_on_hand_only_data(tmp_path, ckpt, folders, capsys):
    out = tmp_path / "e"
    assert main(["eval", "da-pose", "--ckpt", str(ckpt), "--data", f"hand={folders['hand']}", "--out", str(out),
                 "--no-refine", "--limit", "2", "--report", "0"]) == 0
    capsys.readouterr()
    d = json.loads((out / "metrics.json").read_text())
    assert d["refine"] is False and set(d["metrics"]) == {"no_refine", "init_mesh"} and d["samples"] == 2
    assert [b["count"] for b in d["by_occlusion"]][0] == 2  # hand-only scenes: nothing occludes the hand
    assert not (out / "report.html").exists()
    for m in d["metrics"].values():
        _finite_fractions(m)


def test_eval_with_a_benchmark_protocol(tmp_path, ckpt, folders, capsys):
    """--protocol scores the final joints with hoikit.metrics.protocols (FreiHAND: root- and
    Procrustes-aligned errors), which can only be below the table's unaligned error."""
    out = tmp_path / "p"
    assert main(["eval", "da-pose", "--ckpt", str(ckpt), "--data", str(folders["paired"]), "--out", str(out),
                 "--protocol", "freihand", "--report", "0"]) == 0
    assert "protocol freihand (refined)" in capsys.readouterr().out
    d = json.loads((out / "metrics.json").read_text())
    pm = d["protocol"]["metrics"]
    assert d["protocol"]["name"] == "freihand" and pm["samples"] == 3
    assert all(np.isfinite(v) for v in pm.values())
    # aligned errors can only be smaller than the unaligned error of the same predictions
    aligned = [v for k, v in pm.items() if "mpjpe" in k and "mm" in k]
    assert aligned and max(aligned) <= d["metrics"]["refined"]["mpjpe_mm"] + 1e-6


def test_eval_on_a_converted_real_dataset_at_another_size(tmp_path, ckpt, capsys):
    """RHD's 320x320 images, converted with `hoikit data convert`, are cropped around their joints to
    the model's 64x64 and scored with the official RHD protocol; 2D errors stay in RHD's pixels."""
    from tests.data.adapters.test_rhd import write_rhd

    root = tmp_path / "RHD_published_v2"
    write_rhd(root, ids=(0, 1, 2))
    conv = tmp_path / "rhd_store"
    assert main(["data", "convert", "--from", "rhd", "--root", str(root), "--split", "evaluation", "--out", str(conv),
                 "--set", "depth=false", "--no-progress"]) == 0
    out = tmp_path / "eval_rhd"
    assert main(["eval", "da-pose", "--ckpt", str(ckpt), "--data", str(conv), "--out", str(out), "--protocol", "rhd",
                 "--report", "0", "--no-refine"]) == 0
    assert "protocol rhd" in capsys.readouterr().out
    d = json.loads((out / "metrics.json").read_text())
    assert d["samples"] == 3 and d["protocol"]["metrics"]["samples"] == 3
    m = d["metrics"]["no_refine"]
    _finite_fractions(m)
    # the 2D error is measured in RHD's 320-pixel frame: the 64-pixel crop's K maps it back, so it is
    # the projection of the 3D prediction through RHD's own K, not through the crop's
    from hoikit.data import HOIDataset
    from hoikit.pipelines.da_pose import load_net
    from hoikit.pipelines.da_pose.evaluate import EvalDataset, run_evaluation

    ds = EvalDataset(str(conv), 64)
    s, raw = ds[0], HOIDataset(conv)[0]
    assert s["rgb"].shape == (64, 64, 3) and raw.rgb.shape == (320, 320, 3)
    assert np.allclose(s["joints_2d_full"], raw.joints_2d) and np.allclose(s["K_full"], raw.K)
    assert np.allclose(project(torch.from_numpy(raw.joints_3d[None]).double(), torch.from_numpy(s["K"][None]).double())[0],
                       s["joints_2d"], atol=1e-3)
    run = run_evaluation(load_net(ckpt)[0], ds, refine=False)
    assert np.allclose(run.arrays["gt2d"], np.stack([HOIDataset(conv)[i].joints_2d for i in range(3)]), atol=1e-4)
    assert np.allclose(run.arrays["K"][:, 0, 0], np.stack([HOIDataset(conv)[i].K for i in range(3)])[:, 0, 0])


def test_eval_errors_are_clear(tmp_path, ckpt, folders, synth_dataset, capsys):
    def err(argv):
        assert main(argv) == 2
        return capsys.readouterr().err

    base = ["eval", "da-pose", "--out", str(tmp_path / "o")]
    assert "no checkpoint at" in err(base + ["--ckpt", str(tmp_path / "none.pt"), "--data", str(folders["paired"])])
    (tmp_path / "junk.pt").write_text("not a checkpoint")
    assert "corrupt or truncated" in err(base + ["--ckpt", str(tmp_path / "junk.pt"), "--data", str(folders["paired"])])
    c = load_checkpoint(ckpt)
    c.pop("format")
    cfg = json.loads(c["config"])
    cfg["pipeline"] = {"_class": "tests.train.toy.ToyConfig", "width": 4}
    save_checkpoint({**c, "config": json.dumps(cfg)}, tmp_path / "other.pt")
    assert "not a da_pose model" in err(base + ["--ckpt", str(tmp_path / "other.pt"), "--data", str(folders["paired"])])
    small = synth_dataset("hoi", image_size=32)
    assert "holds 32x32 images but the model takes 64x64" in err(base + ["--ckpt", str(ckpt), "--data", str(small),
                                                                          "--crop", "none"])
    assert "does not exist" in err(base + ["--ckpt", str(ckpt), "--data", str(tmp_path / "missing")])
    assert "--batch-size" in err(base + ["--ckpt", str(ckpt), "--data", str(folders["paired"]), "--batch-size", "0"])


def test_crop_and_its_intrinsics_agree():
    # one bright pixel (centre (u, v), hoikit's pixel centres at integers): the crop shows it where its K projects it
    img = np.zeros((120, 160, 3), np.uint8)
    u, v = 70, 50
    img[v, u] = 255
    box = (60.0, 40.0, 64.0 / 3)  # 3x up-sampling: the pixel lands on the crop pixel (3 (u - x0) + 1, ...)
    crop = crop_square(img, box, 64)
    iy, ix = np.unravel_index(np.argmax(crop[..., 0]), crop.shape[:2])
    assert (ix, iy) == (31, 31)
    K = np.array([[300.0, 0, 80.0], [0, 300.0, 60.0], [0, 0, 1]])
    X = torch.tensor([[[(u - 80.0) / 300.0 * 0.5, (v - 60.0) / 300.0 * 0.5, 0.5]]], dtype=torch.float64)
    assert torch.allclose(project(X, torch.from_numpy(K)[None])[0, 0], torch.tensor([u, v], dtype=torch.float64))
    assert torch.allclose(project(X, crop_camera(K, box, 64))[0, 0], torch.tensor([31.0, 31.0], dtype=torch.float64))
    # the crop covers exactly its box: the whole image down-sampled stays uniform (antialiased, no border)
    small = crop_square(np.full((64, 64, 3), 200, np.uint8), (0.0, 0.0, 64.0), 16)
    assert small.shape == (16, 16, 3) and np.all(small == 200)
    # and its centre pixel sees the image centre
    Kc = crop_camera(K, (0.0, 0.0, 64.0), 16)[0].numpy()
    assert np.allclose(np.linalg.inv(Kc) @ [7.5, 7.5, 1], np.linalg.inv(K) @ [31.5, 31.5, 1])
    # outside the image is black
    pad = crop_square(np.full((20, 20, 3), 255, np.uint8), (-20.0, 0.0, 40.0), 40)
    assert pad[20, 5].max() == 0 and pad[5, 30].min() == 255


def test_square_box():
    assert square_box((100, 200)) == (0.0, -50.0, 200.0)  # whole image, centred
    assert square_box((100, 200), (10, 20, 30, 40), 1.5) == pytest.approx((-5.0, 10.0, 60.0))
    with pytest.raises(ValueError, match="holds no pixel"):
        square_box((100, 200), (300, 20, 30, 40))
    with pytest.raises(ValueError, match="holds no pixel"):
        square_box((100, 200), (-50, 20, 50.5, 40))


def test_photo_box_refuses_boxes_too_small_to_show_a_hand():
    assert photo_box((100, 200), (10, 20, 30, 40), 1.5) == square_box((100, 200), (10, 20, 30, 40), 1.5)
    assert photo_box((100, 200)) == square_box((100, 200))
    assert photo_box((100, 200), (0, 0, MIN_BBOX_SIDE, 1), 1.4)[2] == pytest.approx(1.4 * MIN_BBOX_SIDE)
    with pytest.raises(ValueError, match=r"--bbox 0,0,1,1: the box is 1x1 px, too small to show a hand; fix: .* at "
                                         f"least {MIN_BBOX_SIDE} px"):
        photo_box((100, 200), (0, 0, 1, 1))
    with pytest.raises(ValueError, match="--bbox nan,0,10,10: expected finite"):
        photo_box((100, 200), (float("nan"), 0, 10, 10))
    with pytest.raises(ValueError, match="--bbox 300,20,30,40: the box holds no pixel of the 200x100 image"):
        photo_box((100, 200), (300, 20, 30, 40))


def test_predict_end_to_end(tmp_path, ckpt, photo, capsys):
    path, (bx, by, bw, bh) = photo
    out = tmp_path / "pred"
    K = "180,180,100,75"
    assert main(["predict", "da-pose", "--ckpt", str(ckpt), "--image", str(path), "--bbox", f"{bx},{by},{bw},{bh}",
                 "--context", "1.0", "--K", K, "--out", str(out), "--report"]) == 0
    assert "hoikit predict da-pose" in capsys.readouterr().out
    for suffix in ("crop.png", "x_prime.png", "x_dprime.png", "z.png", "overlay.png", "mesh.obj", "joints.json",
                   "report.html"):
        assert (out / f"hand_{suffix}").is_file(), suffix
    for name in ("crop", "x_prime", "x_dprime", "z"):
        assert np.asarray(Image.open(out / f"hand_{name}.png")).shape == (64, 64, 3)
    crop = np.asarray(Image.open(out / "hand_crop.png"))
    src = np.asarray(Image.open(path))[by:by + bh, bx:bx + bw]
    assert np.abs(crop.astype(int) - src.astype(int)).mean() < 1.0  # context 1: the pasted crop itself
    ov = np.asarray(Image.open(out / "hand_overlay.png"))
    assert ov.shape[0] % 150 == 0 and ov.shape[1] % 200 == 0 and ov.shape[0] >= 450
    d = json.loads((out / "hand_joints.json").read_text())
    for k in ("joints_2d", "joints_3d", "joints_3d_no_refine", "K", "K_crop", "crop_box", "bbox", "joint_names",
              "refine_energy", "files", "parameter_spread", "warning"):
        assert k in d, k
    assert set(d["parameter_spread"]) == {"param_articulation_ms", "param_shape_ms"}
    j3, j2 = np.array(d["joints_3d"]), np.array(d["joints_2d"])
    assert j3.shape == (21, 3) and j2.shape == (21, 2) and np.isfinite(j3).all() and (j3[:, 2] > 0).all()
    Km = np.array(d["K"])
    assert np.allclose(Km, [[180, 0, 100], [0, 180, 75], [0, 0, 1]]) and d["K_source"] == "--K"
    uv = j3 @ Km.T
    assert np.allclose(uv[:, :2] / uv[:, 2:], j2, atol=1e-6)  # 2D = the 3D joints seen through the photo's K
    Kc = np.array(d["K_crop"])
    uv = j3 @ Kc.T
    assert np.allclose(np.array(d["joints_2d_crop"]), uv[:, :2] / uv[:, 2:], atol=1e-3)  # and through the crop's
    x0, y0, side, _ = d["crop_box"]
    assert np.allclose(Kc, crop_camera(Km, (x0, y0, side), 64)[0].numpy())
    mesh = trimesh.load(out / "hand_mesh.obj", process=False)
    assert len(mesh.vertices) == 778 and (np.asarray(mesh.vertices)[:, 2] > 0).all()


def test_predict_whole_image_with_default_camera(tmp_path, ckpt, photo, capsys):
    path, _ = photo
    assert main(["predict", "da-pose", "--ckpt", str(ckpt), "--image", str(path), "--out", str(tmp_path), "--no-refine"]) == 0
    capsys.readouterr()
    d = json.loads((tmp_path / "hand_joints.json").read_text())
    assert d["bbox"] is None and d["crop_box"] == [0.0, -25.0, 200.0, 200.0] and d["refined"] is False
    assert "65 deg" in d["K_source"]
    f = 0.5 * 200 / math.tan(math.radians(32.5))
    assert np.allclose(d["K"], [[f, 0, 99.5], [0, f, 74.5], [0, 0, 1]])  # centre of a 200x150 image
    assert not (tmp_path / "hand_report.html").exists()


def test_predict_errors_are_clear(tmp_path, ckpt, photo, capsys):
    path, _ = photo

    def err(*extra, image=path):
        argv = ["predict", "da-pose", "--ckpt", str(ckpt), "--image", str(image), "--out", str(tmp_path / "o"), *extra]
        assert main(argv) == 2
        return capsys.readouterr().err

    (tmp_path / "notes.png").write_text("these are notes, not pixels")
    assert "not an image" in err(image=tmp_path / "notes.png")
    Image.fromarray(np.zeros((8, 12, 3), np.uint8)).save(tmp_path / "tiny.png")
    e = err(image=tmp_path / "tiny.png")
    assert "12x8 pixels" in e and "16 px" in e
    assert "no such image" in err(image=tmp_path / "missing.jpg")
    assert "holds no pixel" in err("--bbox", "500,500,40,40")
    assert "positive" in err("--bbox", "10,10,0,40")
    assert "x,y,w,h" in err("--bbox", "10,10,40")
    assert "fx,fy,cx,cy" in err("--K", "100,100")
    assert "--fov" in err("--fov", "200")
    assert "--context" in err("--context", "0")
    assert not (tmp_path / "o").exists()  # nothing written on an error


def test_eval_with_the_depth_held_during_refinement(tmp_path, ckpt, folders, capsys):
    runs = {}
    for name, extra in (("eq6", ["--refinement", "eq6"]), ("held", ["--refinement", "eq6", "--refine-hold-depth"]),
                        ("adam", ["--refinement", "adam"]), ("adam24", ["--refinement", "adam24"]), ("own", []),
                        ("lm", ["--refinement", "lm"]), ("lm-fingers", ["--refinement", "lm-fingers"])):
        out = tmp_path / name
        assert main(["eval", "da-pose", "--ckpt", str(ckpt), "--data", str(folders["paired"]), "--out", str(out),
                     "--limit", "2", "--report", "0", *extra]) == 0
        runs[name] = json.loads((out / "metrics.json").read_text())
    printed = capsys.readouterr().out
    assert "fingers held at prox 0.1" in printed  # the lm-fingers run's banner
    assert runs["eq6"]["refine_depth"] is True and runs["held"]["refine_depth"] is False
    assert runs["lm-fingers"]["refinement"] == {**runs["lm"]["refinement"], "refine_prox_articulation": 0.1}
    assert runs["lm-fingers"]["metrics"]["no_refine"] == runs["lm"]["metrics"]["no_refine"]
    assert runs["lm-fingers"]["metrics"]["refined"] != runs["lm"]["metrics"]["refined"]
    prox = {"refine_prox": 1e-3, "refine_prox_articulation": None}
    assert runs["eq6"]["refinement"] == {"refine_optimizer": "gd", "refine_steps": 50, "refine_gamma": 0.01,
                                         "refine_confidence": False, "refine_depth": True, "refine_starts": 1, **prox}
    # the checkpoint's own: the cpu-tiny preset's recipe (adam), with the fixture's 2 steps
    assert runs["own"]["refinement"] == {**runs["adam"]["refinement"], "refine_steps": 2}
    assert runs["adam"]["refinement"] == {"refine_optimizer": "adam", "refine_steps": 100, "refine_gamma": 0.02,
                                          "refine_confidence": True, "refine_depth": False, "refine_starts": 1, **prox}
    assert runs["adam24"]["refinement"] == {**runs["adam"]["refinement"], "refine_starts": 24}
    assert runs["adam24"]["metrics"]["no_refine"] == runs["adam"]["metrics"]["no_refine"]
    assert runs["adam"]["metrics"]["no_refine"] == runs["eq6"]["metrics"]["no_refine"]
    assert runs["adam"]["metrics"]["refined"] != runs["held"]["metrics"]["refined"]
    # the same p(0), a different p(T)
    assert runs["eq6"]["metrics"]["no_refine"] == runs["held"]["metrics"]["no_refine"]
    assert runs["eq6"]["metrics"]["refined"] != runs["held"]["metrics"]["refined"]
    # `hoikit eval compare` pairs the two per sample: only the refined output differs.
    assert main(["eval", "compare", str(tmp_path / "eq6"), str(tmp_path / "held")]) == 0
    out = capsys.readouterr().out
    assert "| refined/mpjpe_mm |" in out and "| refined/mpjpe_root_mm |" in out
    assert "no_refine/mpjpe_mm" in out.split("left out")[1] and "init_mesh/mpjpe_mm" in out.split("left out")[1]


def test_implausible_hands_are_named():
    """The predict warning names the part of p that is out of the training hands' range."""
    from hoikit.pipelines.da_pose import implausible_hand

    assert implausible_hand({"param_articulation_ms": 0.3, "param_shape_ms": 0.9}) is None
    w = implausible_hand({"param_articulation_ms": 2.6, "param_shape_ms": 26.2})
    assert "articulation mean square 2.60" in w and "mean square 26.2" in w and "prior" in w
    w = implausible_hand({"param_articulation_ms": 0.1, "param_shape_ms": 12.0})
    assert "articulation mean square" not in w and "mean square 12.0" in w
