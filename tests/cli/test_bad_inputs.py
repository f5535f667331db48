"""Every command against a bank of bad inputs: each ends with exit status 2 and one line on stderr
that names the flag (or ``--set`` key), no traceback, and leaves nothing behind: no output file or
folder, no temporary file, the inputs untouched."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from hoikit.cli.main import main
from hoikit.data import HOIDataset, write_dataset
from tests.fs import can_write

TINY = ["--set", "image_size=48", "--set", "sdf_inside=20", "--set", "sdf_outside=20", "--set", "sdf_uniform=10",
        "--set", "num_objects=3", "--no-progress"]
GEN = ["data", "generate", "--preset", "paired", "--num", "1"]
PHOTO = ["--image", "{photo}"]
RGBD = ["predict", "rgbd-recon", "--rgb", "{photo}", "--depth", "{depth}", "--K", "50,50,40,30"]
CMP = ["eval", "compare", "{m1}", "{m2}"]
NO_CUDA = not torch.cuda.is_available()


class _NoDepth:
    """The paired samples without their depth maps (a converted RGB-only dataset)."""

    def __init__(self, root):
        self.ds = HOIDataset(root)

    def __call__(self, i):
        return dataclasses.replace(self.ds[i], depth=None, depth_hand_only=None)


@pytest.fixture(scope="module")
def bank(tmp_path_factory, synth_dataset):
    """The inputs, made once: tiny datasets, files and folders, each named for ``{key}`` in a case."""
    d = tmp_path_factory.mktemp("bank")
    paths = {"paired": synth_dataset("paired"), "rgbd": synth_dataset("rgbd"), "mv": synth_dataset("multiview"),
             "file": d / "a_file", "dir": d / "a_dir", "text": d / "notes.txt"}
    paths["file"].write_text("not a folder")
    paths["dir"].mkdir()
    paths["text"].write_text("hello")
    write_dataset(d / "nodepth", 2, _NoDepth(paths["paired"]), shard_size=2, meta={"source": "test"}, progress=False)
    paths["nodepth"] = d / "nodepth"
    ro = d / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    paths["ro"] = ro if not can_write(ro) else Path("/sys")  # a superuser writes anywhere but in /sys
    Image.fromarray(np.full((60, 80, 3), 90, np.uint8)).save(d / "photo.png")
    Image.fromarray(np.zeros((1, 1, 3), np.uint8)).save(d / "one.png")
    np.save(d / "depth.npy", np.full((60, 80), 0.5, np.float32))
    np.save(d / "one_depth.npy", np.full((1, 1), 0.5, np.float32))
    cam = {"K": [[0, 0, 24], [0, 0, 24], [0, 0, 1]], "cam_to_world": np.eye(4).tolist(), "size": [48, 48]}
    (d / "cam0.json").write_text(json.dumps(cam))
    (d / "cams.json").write_text("[]")
    (d / "pose0.json").write_text("")
    (d / "pose_none.json").write_text("{}")
    ps = {"cd": [0.1, 0.2, 0.3, 0.25], "f": [1.0, 2.0, 1.5, 1.7]}
    for name, off in (("m1", 0.0), ("m2", 0.1)):
        doc = {"data": "d", "samples": 4, "metrics": {"gcn": {"per_sample": {k: [x + off for x in v] for k, v in ps.items()}}}}
        (d / f"{name}.json").write_text(json.dumps(doc))
    g = np.random.default_rng(0).normal(size=(3, 21, 3)) * 0.05 + [0, 0, 0.5]
    np.savez(d / "gt.npz", joints=g)
    for name, j in (("nan_wrist", 0), ("nan_tip", 4)):
        p = g.copy()
        p[1, j] = np.nan
        np.savez(d / f"{name}.npz", joints=p)
    (d / "empty.npz").write_bytes(b"")
    np.save(d / "joints.npy", g)
    frei = d / "frei"  # FreiHAND's layout with intrinsics for 1 of its 2 evaluation images
    (frei / "evaluation" / "rgb").mkdir(parents=True)
    (frei / "evaluation_K.json").write_text(json.dumps([[[500, 0, 112], [0, 500, 112], [0, 0, 1]]]))
    for k in range(2):
        Image.fromarray(np.zeros((32, 32, 3), np.uint8)).save(frei / "evaluation" / "rgb" / f"{k:08d}.jpg")
    for k in ("photo", "one", "depth", "one_depth", "cam0", "cams", "pose0", "pose_none", "m1", "m2", "gt",
              "nan_wrist", "nan_tip", "empty", "joints"):
        paths[k] = next(d.glob(f"{k}.*"))
    paths["frei"] = frei
    yield paths
    ro.chmod(0o700)


# (id, argv with {key} placeholders, what stderr must name[, more substrings it must hold])
CASES = [
    # --- output paths: an existing file, under a file, a folder where a file goes, an unwritable folder
    ("hand-demo-out-file", ["hand", "demo", "--out", "{file}"], "--out"),
    ("hand-demo-out-unwritable", ["hand", "demo", "--out", "{ro}/demo"], "--out"),
    ("hand-template-out-under-file", ["hand", "template", "--out", "{file}/t.npz"], "--out"),
    ("hand-template-out-folder", ["hand", "template", "--out", "{dir}"], "--out"),
    ("generate-out-file", [*GEN, "--out", "{file}", *TINY], "--out"),
    ("generate-out-under-file", [*GEN, "--out", "{file}/ds", *TINY], "--out"),
    ("generate-out-unwritable", [*GEN, "--out", "{ro}/ds", *TINY], "--out"),
    ("show-out-folder", ["data", "show", "{paired}", "--out", "{dir}"], "--out"),
    ("show-out-under-file", ["data", "show", "{paired}", "--out", "{file}/s.png"], "--out"),
    ("show-out-unwritable", ["data", "show", "{paired}", "--out", "{ro}/s.png"], "--out"),
    ("show-out-gif", ["data", "show", "{paired}", "--out", "{tmp}/s.gif"], "--out", ".png"),
    ("stats-out-folder", ["data", "stats", "{paired}", "--out", "{dir}"], "--out"),
    ("stats-out-unwritable", ["data", "stats", "{paired}", "--out", "{ro}/st.png"], "--out"),
    ("stats-out-json", ["data", "stats", "{paired}", "--out", "{tmp}/st.json"], "--out"),
    ("convert-out-file", ["data", "convert", "--from", "freihand", "--root", "{frei}", "--out", "{file}"], "--out"),
    ("train-out-dir-file", ["train", "da_pose", "--preset", "cpu-tiny", "--steps", "1", "--out-dir", "{file}"], "--out-dir"),
    ("train-out-dir-unwritable", ["train", "da_pose", "--preset", "cpu-tiny", "--steps", "1", "--out-dir", "{ro}/run"],
     "--out-dir"),
    ("eval-metrics-out-file", ["eval", "metrics", "--pred", "{gt}", "--gt", "{gt}", "--protocol", "freihand", "--out", "{file}"],
     "--out"),
    ("eval-compare-json-folder", [*CMP, "--json", "{dir}"], "--json"),
    ("eval-compare-json-under-file", [*CMP, "--json", "{file}/c.json"], "--json"),
    ("eval-ablation-plot-gif", ["eval", "ablation", "{m1}", "{m2}", "--plot", "{tmp}/f.gif"], "--plot"),
    ("eval-da-pose-out-file", ["eval", "da-pose", "--data", "{paired}", "--out", "{file}"], "--out"),
    ("eval-rgbd-out-file", ["eval", "rgbd-recon", "--data", "{rgbd}", "--out", "{file}"], "--out"),
    ("predict-hand-out-file", ["predict", "hand", *PHOTO, "--out", "{file}"], "--out"),
    ("predict-da-pose-out-file", ["predict", "da-pose", *PHOTO, "--out", "{file}"], "--out"),
    ("predict-da-pose-out-unwritable", ["predict", "da-pose", *PHOTO, "--out", "{ro}/p"], "--out"),
    ("predict-rgbd-out-file", [*RGBD, "--out", "{file}"], "--out"),
    ("fit-out-unwritable", ["fit", "sparse-view", "--data", "{mv}", "--out", "{ro}", "--iterations", "1"], "--out"),
    ("fit-out-file", ["fit", "sparse-view", "--data", "{mv}", "--out", "{file}", "--iterations", "1"], "--out"),
    ("render-out-file", ["render", "sparse-view", "--model", "shipped:hand", "--pose", "{mv}", "--out", "{file}"], "--out"),
    ("report-out-under-file", ["report", "combine", "--out", "{file}/r.html", "{dir}"], "--out"),
    # --- devices
    ("predict-da-pose-device-bogus", ["predict", "da-pose", *PHOTO, "--device", "bogus", "--out", "{tmp}/o"], "--device"),
    ("predict-da-pose-device-cuda99", ["predict", "da-pose", *PHOTO, "--device", "cuda:99", "--out", "{tmp}/o"], "--device"),
    pytest.param("predict-da-pose-device-cuda", ["predict", "da-pose", *PHOTO, "--device", "cuda", "--out", "{tmp}/o"],
                 "--device", marks=pytest.mark.skipif(not NO_CUDA, reason="CUDA is available")),
    ("predict-rgbd-device-bogus", [*RGBD, "--device", "bogus", "--out", "{tmp}/o"], "--device"),
    ("eval-da-pose-device-bogus", ["eval", "da-pose", "--data", "{paired}", "--device", "bogus", "--out", "{tmp}/o"],
     "--device"),
    pytest.param("eval-rgbd-device-cuda", ["eval", "rgbd-recon", "--data", "{rgbd}", "--device", "cuda", "--out", "{tmp}/o"],
                 "--device", marks=pytest.mark.skipif(not NO_CUDA, reason="CUDA is available")),
    ("train-device-bogus", ["train", "da_pose", "--preset", "cpu-tiny", "--device", "bogus", "--dry-run"], "device"),
    pytest.param("train-device-cuda", ["train", "da_pose", "--preset", "cpu-tiny", "--device", "cuda", "--steps", "1",
                                       "--out-dir", "{tmp}/run"], "device",
                 marks=pytest.mark.skipif(not NO_CUDA, reason="CUDA is available")),
    # --- cameras, boxes, frames
    ("rgbd-K-nan", [*RGBD[:-1], "nan,1,1,1", "--out", "{tmp}/o"], "--K"),
    ("rgbd-K-inf", [*RGBD[:-1], "50,inf,40,30", "--out", "{tmp}/o"], "--K"),
    ("rgbd-frame-1x1", ["predict", "rgbd-recon", "--rgb", "{one}", "--depth", "{one_depth}", "--K", "1,1,0.5,0.5",
                        "--out", "{tmp}/o"], "--rgb"),
    ("rgbd-resolution-huge", [*RGBD, "--resolution", "100000", "--out", "{tmp}/o"], "--resolution", "GiB"),
    ("rgbd-resolution-2", [*RGBD, "--resolution", "2", "--out", "{tmp}/o"], "--resolution"),
    ("eval-rgbd-resolution-huge", ["eval", "rgbd-recon", "--data", "{rgbd}", "--resolution", "100000", "--out", "{tmp}/o"],
     "--resolution"),
    ("da-pose-bbox-nan", ["predict", "da-pose", *PHOTO, "--bbox", "nan,0,10,10", "--out", "{tmp}/o"], "--bbox"),
    ("da-pose-bbox-1px", ["predict", "da-pose", *PHOTO, "--bbox", "0,0,1,1", "--out", "{tmp}/o"], "--bbox", "16 px"),
    ("da-pose-bbox-outside", ["predict", "da-pose", *PHOTO, "--bbox", "500,500,40,40", "--out", "{tmp}/o"], "--bbox"),
    ("da-pose-image-folder", ["predict", "da-pose", "--image", "{dir}", "--out", "{tmp}/o"], "--image", "!--dir"),
    ("hand-image-folder", ["predict", "hand", "--image", "{dir}", "--out", "{tmp}/o"], "--image", "--dir"),
    ("hand-bbox-outside", ["predict", "hand", *PHOTO, "--bbox", "1000,0,10,10", "--out", "{tmp}/o"], "--bbox",
     "(1000, 0, 10, 10)", "!np.float64"),
    # --- data generate: --set values and counts
    ("set-image-size-abc", [*GEN, "--out", "{tmp}/ds", *TINY, "--set", "image_size=abc"], "image_size"),
    ("set-image-size-float", [*GEN, "--out", "{tmp}/ds", *TINY, "--set", "image_size=64.5"], "image_size"),
    ("set-image-size-huge", [*GEN, "--out", "{tmp}/ds", *TINY, "--set", "image_size=100000"], "image_size", "GiB of memory",
     "GiB of disk"),
    ("set-crop-shift-nan", [*GEN, "--out", "{tmp}/ds", *TINY, "--set", "crop_shift=nan"], "crop_shift"),
    ("set-sdf-inside-negative", [*GEN, "--out", "{tmp}/ds", *TINY, "--set", "sdf_inside=-1"], "sdf_inside"),
    ("set-distance-reversed", [*GEN, "--out", "{tmp}/ds", *TINY, "--set", "distance=[0.7,0.35]"], "distance", "reversed"),
    ("set-fill-above-1", [*GEN, "--out", "{tmp}/ds", *TINY, "--set", "fill=[0.5,1.5]"], "fill"),
    ("set-families-unknown", [*GEN, "--out", "{tmp}/ds", *TINY, "--set", "families=mugg"], "families"),
    ("set-families-empty", [*GEN, "--out", "{tmp}/ds", *TINY, "--set", "families=[]"], "families"),
    ("set-left-prob-2", [*GEN, "--out", "{tmp}/ds", *TINY, "--set", "left_prob=2"], "left_prob"),
    ("set-paired-1", [*GEN, "--out", "{tmp}/ds", *TINY, "--set", "paired=1"], "paired"),
    ("generate-workers-0", [*GEN, "--out", "{tmp}/ds", *TINY, "--workers", "0"], "--workers"),
    ("generate-workers-negative", [*GEN, "--out", "{tmp}/ds", *TINY, "--workers", "-1"], "--workers"),
    ("generate-shard-size-0", [*GEN, "--out", "{tmp}/ds", *TINY, "--shard-size", "0"], "--shard-size"),
    ("generate-num-0", ["data", "generate", "--preset", "paired", "--num", "0", "--out", "{tmp}/ds", *TINY], "--num"),
    # --- data show / stats / convert
    ("show-index-99", ["data", "show", "{paired}", "--index", "99", "--out", "{tmp}/s.png"], "--index"),
    ("show-index-too-negative", ["data", "show", "{paired}", "--index", "-99", "--out", "{tmp}/s.png"], "--index"),
    ("stats-limit-negative", ["data", "stats", "{paired}", "--limit", "-1", "--out", "{tmp}/st.png"], "--limit"),
    ("stats-limit-0", ["data", "stats", "{paired}", "--limit", "0", "--out", "{tmp}/st.png"], "--limit"),
    ("convert-K-shorter-than-images", ["data", "convert", "--from", "freihand", "--root", "{frei}", "--split", "evaluation",
                                       "--out", "{tmp}/c", "--no-progress"], "--root", "holds 1 entries", "holds 2 images"),
    ("convert-workers-0", ["data", "convert", "--from", "freihand", "--root", "{frei}", "--out", "{tmp}/c", "--workers", "0"],
     "--workers"),
    ("convert-shard-size-0", ["data", "convert", "--from", "freihand", "--root", "{frei}", "--out", "{tmp}/c",
                              "--shard-size", "0"], "--shard-size"),
    # --- eval
    ("eval-rgbd-no-depth", ["eval", "rgbd-recon", "--data", "{nodepth}", "--out", "{tmp}/o"], "--data", "depth"),
    ("eval-metrics-empty-npz", ["eval", "metrics", "--pred", "{empty}", "--gt", "{gt}", "--protocol", "do", "--out", "{tmp}/o"],
     "--pred", "empty"),
    ("eval-metrics-npy-pred", ["eval", "metrics", "--pred", "{joints}", "--gt", "{gt}", "--protocol", "do", "--out", "{tmp}/o"],
     "--pred", ".npy"),
    ("eval-metrics-npy-gt", ["eval", "metrics", "--pred", "{gt}", "--gt", "{joints}", "--protocol", "ed", "--out", "{tmp}/o"],
     "--gt"),
    ("eval-metrics-do-nan-wrist", ["eval", "metrics", "--pred", "{nan_wrist}", "--gt", "{gt}", "--protocol", "do",
                                   "--out", "{tmp}/o"], "pred", "NaN"),
    ("eval-metrics-ed-nan-tip", ["eval", "metrics", "--pred", "{nan_tip}", "--gt", "{gt}", "--protocol", "ed",
                                 "--out", "{tmp}/o"], "pred", "joint 4"),
    ("compare-resamples-huge", [*CMP, "--resamples", "1000000000"], "--resamples", "GiB"),
    ("compare-resamples-1", [*CMP, "--resamples", "1"], "--resamples", "at least 100"),
    ("compare-resamples-negative", [*CMP, "--resamples", "-1"], "--resamples"),
    ("compare-level-2", [*CMP, "--level", "2"], "--level"),
    ("compare-level-2-equal-docs", ["eval", "compare", "{m1}", "{m1}", "--level", "2"], "--level"),
    ("ablation-level-0", ["eval", "ablation", "{m1}", "{m2}", "--level", "0"], "--level"),
    ("ablation-resamples-0", ["eval", "ablation", "{m1}", "{m2}", "--resamples", "0"], "--resamples"),
    # --- train
    ("train-betas-one", ["train", "da_pose", "--preset", "cpu-tiny", "--betas", "0.9", "--dry-run"], "betas"),
    ("train-betas-above-1", ["train", "da_pose", "--preset", "cpu-tiny", "--betas", "0.9,1.5", "--dry-run"], "betas"),
    # --- render / fit sparse-view
    ("render-model-text", ["render", "sparse-view", "--model", "{text}", "--pose", "{mv}", "--out", "{tmp}/o"], "--model"),
    ("render-index-99", ["render", "sparse-view", "--model", "shipped:hand", "--pose", "{mv}", "--index", "99",
                         "--out", "{tmp}/o"], "--index"),
    ("render-size-0", ["render", "sparse-view", "--model", "shipped:hand", "--pose", "{mv}", "--size", "0", "--out", "{tmp}/o"],
     "--size"),
    ("render-size-negative", ["render", "sparse-view", "--model", "shipped:hand", "--pose", "{mv}", "--size", "-5",
                              "--out", "{tmp}/o"], "--size"),
    ("render-camera-zero-focal", ["render", "sparse-view", "--model", "shipped:hand", "--pose", "{mv}", "--camera", "{cam0}",
                                  "--out", "{tmp}/o"], "--camera", "focal"),
    ("render-camera-empty-list", ["render", "sparse-view", "--model", "shipped:hand", "--pose", "{mv}", "--camera", "{cams}",
                                  "--out", "{tmp}/o"], "--camera"),
    ("render-camera-turntable-x", ["render", "sparse-view", "--model", "shipped:hand", "--pose", "{mv}", "--camera",
                                   "turntable:x", "--out", "{tmp}/o"], "--camera"),
    ("render-pose-empty-file", ["render", "sparse-view", "--model", "shipped:hand", "--pose", "{pose0}", "--out", "{tmp}/o"],
     "--pose", "empty"),
    ("render-pose-no-part", ["render", "sparse-view", "--model", "shipped:hand", "--pose", "{pose_none}", "--out", "{tmp}/o"],
     "--pose"),
    ("fit-model-text", ["fit", "sparse-view", "--data", "{mv}", "--model", "{text}", "--object-model", "{text}",
                        "--out", "{tmp}/o"], "--model"),
    ("fit-object-model-text", ["fit", "sparse-view", "--data", "{mv}", "--model", "shipped:hand", "--object-model", "{text}",
                               "--out", "{tmp}/o"], "--object-model"),
    ("fit-object-model-without-model", ["fit", "sparse-view", "--data", "{mv}", "--object-model", "shipped:object",
                                        "--out", "{tmp}/o"], "--object-model", "--model"),
    ("fit-index-99", ["fit", "sparse-view", "--data", "{mv}", "--index", "99", "--out", "{tmp}/o"], "--index"),
    ("fit-frames-abc", ["fit", "sparse-view", "--data", "{mv}", "--video", "--frames", "abc", "--out", "{tmp}/o"], "--frames"),
]


def _ids(cases):
    return [c.values[0] if hasattr(c, "values") else c[0] for c in cases]


def _snapshot(roots) -> dict:
    """Every file (with its size) and folder under ``roots``."""
    out = {}
    for r in roots:
        r = Path(r)
        if r.is_dir() and r != Path("/sys"):
            for p in sorted(r.rglob("*")):
                out[str(p)] = p.stat().st_size if p.is_file() else "dir"
    return out


@pytest.mark.parametrize("case", [c.values[1:] if hasattr(c, "values") else c[1:] for c in CASES], ids=_ids(CASES))
def test_bad_input_exits_2_with_one_line_naming_the_flag(case, bank, tmp_path, capsys):
    argv, flag, *more = case
    keys = {**{k: str(v) for k, v in bank.items()}, "tmp": str(tmp_path)}
    argv = [a.format(**keys) for a in argv]
    roots = [tmp_path, bank["file"].parent, bank["paired"], bank["rgbd"], bank["mv"]]
    before = _snapshot(roots)
    capsys.readouterr()
    rc = main(argv)
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    assert flag in lines[0], lines[0]
    for s in more:
        if s.startswith("!"):
            assert s[1:] not in lines[0], lines[0]
        else:
            assert s in lines[0], lines[0]
    assert _snapshot(roots) == before  # nothing written, nothing left behind
    assert bank["file"].read_text() == "not a folder"


# ----------------------------------------------------------------------------- what stays valid
def test_negative_indices_count_from_the_end_and_figures_take_their_suffix_format(bank, tmp_path, capsys):
    n = len(HOIDataset(bank["paired"]))
    assert main(["data", "show", str(bank["paired"]), "--index", "-1", "--out", str(tmp_path / "last.jpg")]) == 0
    assert main(["data", "show", str(bank["paired"]), "--index", str(n - 1), "--out", str(tmp_path / "last.png")]) == 0
    assert (tmp_path / "last.jpg").read_bytes()[:3] == b"\xff\xd8\xff"  # JPEG bytes for a .jpg
    assert (tmp_path / "last.png").read_bytes()[:4] == b"\x89PNG"
    a = np.asarray(Image.open(tmp_path / "last.jpg").convert("RGB"), float)
    b = np.asarray(Image.open(tmp_path / "last.png").convert("RGB"), float)
    assert a.shape == b.shape and np.abs(a - b).mean() < 8  # the same sheet: the last sample either way
    assert sorted(p.name for p in tmp_path.iterdir()) == ["last.jpg", "last.png"]


def test_a_single_family_name_is_a_one_element_list(tmp_path, capsys):
    out = tmp_path / "ds"
    assert main([*GEN, "--out", str(out), *TINY, "--set", "families=mug"]) == 0
    ds = HOIDataset(out)
    assert ds.manifest["config"]["families"] == ["mug"] and ds[0].object_family == "mug"
