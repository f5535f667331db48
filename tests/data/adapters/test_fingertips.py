"""Dexter+Object and EgoDexter adapters on fixtures in their published layouts (fingertip text files)."""

from __future__ import annotations

import numpy as np
import pytest

from hoikit.data.adapters import DatasetFormatError, open_do, open_ed
from hoikit.data.adapters.dexter_object import DO_COLOR_K, DO_DEPTH_K, DO_DEPTH_TO_COLOR, DO_SEQUENCES
from hoikit.data.adapters.ego_dexter import ED_COLOR_K, ED_DEPTH_K, ED_DEPTH_TO_COLOR
from hoikit.hand.joints import FINGERTIPS

from .conftest import assert_round_trip, project, read_image, save_image, smooth_image

FRAMES = 2


def _tips_mm(rng):
    """5 fingertips (thumb .. little), millimetres, OpenCV depth-camera axes."""
    return np.array([0.0, 0.0, 450.0]) + rng.normal(0, 30, (5, 3))


def write_do(root):
    """data/<SEQ>/{color,depth,annotations}; tip 2 of Grasp2 frame 1 is missing (z = 32001)."""
    rng = np.random.default_rng(13)
    truth = {}
    for s, seq in enumerate(DO_SEQUENCES):
        d = root / "data" / seq
        l3, l2 = [], []
        for f in range(FRAMES):
            save_image(d / "color" / f"image_{f:05d}.png", smooth_image(480, 640, 7 * s + f))
            save_image(d / "depth" / f"image_{f:05d}.png", np.full((240, 320), 500, np.uint16))
            p = _tips_mm(rng)
            raw = p * [-1.0, -1.0, 1.0]  # DO's depth-camera axes: x left, y up
            uv = project(p, DO_DEPTH_K)
            missing = seq == "Grasp2" and f == 1
            l3.append("; ".join(("0, 0, 32001" if missing and k == 2 else f"{x:.4f}, {y:.4f}, {z:.4f}")
                                for k, (x, y, z) in enumerate(raw)))
            l2.append("; ".join(f"{u:.4f}, {v:.4f}" for u, v in uv))
            truth[(seq, f)] = dict(p=np.round(raw, 4) * [-1, -1, 1], missing=missing)
        (d / "annotations").mkdir(parents=True)
        (d / "annotations" / f"{seq}3D.txt").write_text("\n".join(l3) + "\n")
        (d / "annotations" / f"{seq}2D.txt").write_text("\n".join(l2) + "\n")
    return truth


def write_ed(root, seqs=("Desk", "Fruits")):
    """data/<SEQ>/{color,depth,color_on_depth} + annotation.txt(_3D.txt); frame 1 of Desk is unannotated."""
    rng = np.random.default_rng(17)
    truth = {}
    for s, seq in enumerate(seqs):
        d = root / "data" / seq
        l3, l2 = [], []
        for f in range(FRAMES + 1):
            save_image(d / "color" / f"image_{f:05d}.png", smooth_image(480, 640, 5 * s + f))
            save_image(d / "depth" / f"image_{f:05d}.png", np.full((480, 640), 500, np.uint16))
            save_image(d / "color_on_depth" / f"image_{f:05d}.png", smooth_image(480, 640, 9))
            p = _tips_mm(rng)
            none = seq == "Desk" and f == 1
            if none:
                p[:] = 0
            if seq == "Fruits" and f == 0:
                p[4] = 0  # the little finger not annotated
            uv = np.where((p == 0).all(1, keepdims=True), -1.0, project(np.where(p == 0, 1, p), ED_DEPTH_K))
            l3.append("".join(f"{x:.4f}, {y:.4f}, {z:.4f};" for x, y, z in p))
            l2.append("".join(f"{u:.4f}, {v:.4f};" for u, v in uv))
            truth[(seq, f)] = dict(p=np.round(p, 4))
        d.joinpath("annotation.txt_3D.txt").write_text("\n".join(l3) + "\n")
        d.joinpath("annotation.txt").write_text("\n".join(l2) + "\n")
    return truth


@pytest.fixture(scope="module")
def do_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("dexter_object")
    return root, write_do(root)


@pytest.fixture(scope="module")
def ed_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("EgoDexter")
    return root, write_ed(root)


def _back_to_depth(tips_color_m, E):
    """Colour-camera tips -> depth camera (inverse of the depth -> colour extrinsics), mm."""
    return (tips_color_m * 1000.0 - E[:, 3]) @ np.linalg.inv(E[:, :3]).T


def test_do_fingertips(do_root):
    root, truth = do_root
    ds = open_do(root)
    assert len(ds) == len(DO_SEQUENCES) * FRAMES
    s = ds[3]  # Grasp2 frame 1: the middle fingertip is missing
    t = truth[("Grasp2", 1)]
    assert (s.sequence_id, s.frame_index, s.hand_side, s.source) == (1, 1, "left", "do:test")
    want_vis = np.zeros(21, bool)
    want_vis[list(FINGERTIPS)] = True
    want_vis[12] = False
    np.testing.assert_array_equal(s.joints_valid, want_vis)
    assert s.joint_visible is None
    tips = s.joints_3d[list(FINGERTIPS)]
    ok = [0, 1, 3, 4]
    np.testing.assert_allclose(tips[ok], ((t["p"] @ DO_DEPTH_TO_COLOR[:, :3].T + DO_DEPTH_TO_COLOR[:, 3]) / 1000)[ok], atol=1e-6)
    assert np.all(s.joints_3d[~want_vis] == 0)
    np.testing.assert_allclose(s.joints_2d[list(FINGERTIPS)][ok], project(tips[ok], DO_COLOR_K), atol=1e-3)
    # the chain (x, y flip + extrinsics) reproduces DO's own 2D labels in the depth image
    labels = np.loadtxt([ln.replace(";", ",") for ln in (root / "data" / "Grasp2" / "annotations" / "Grasp22D.txt").read_text().splitlines()],
                        delimiter=",").reshape(-1, 5, 2)
    np.testing.assert_allclose(project(_back_to_depth(tips[ok], DO_DEPTH_TO_COLOR), DO_DEPTH_K), labels[1][ok], atol=2e-3)
    np.testing.assert_array_equal(s.rgb, read_image(root / "data" / "Grasp2" / "color" / "image_00001.png"))
    assert s.depth is None


def test_ed_fingertip_subset(ed_root):
    root, truth = ed_root
    ds = open_ed(root)
    assert len(ds) == 2 * (FRAMES + 1) - 1  # Desk frame 1 has no annotation
    assert len(open_ed(root / "data", annotated_only=False)) == 2 * (FRAMES + 1)
    s = ds[2]  # Fruits frame 0, little finger unannotated
    assert (s.sequence_id, s.frame_index) == (1, 0)
    t = truth[("Fruits", 0)]
    assert list(s.joints_valid[list(FINGERTIPS)]) == [True, True, True, True, False]
    want = (t["p"] @ ED_DEPTH_TO_COLOR[:, :3].T + ED_DEPTH_TO_COLOR[:, 3]) / 1000
    np.testing.assert_allclose(s.joints_3d[list(FINGERTIPS)][:4], want[:4], atol=1e-6)
    labels = [[float(v) for v in g.split(",")] for g in (root / "data" / "Fruits" / "annotation.txt").read_text().splitlines()[0].split(";") if g]
    back = project(_back_to_depth(s.joints_3d[list(FINGERTIPS)][:4], ED_DEPTH_TO_COLOR), ED_DEPTH_K)
    np.testing.assert_allclose(back, np.array(labels)[:4], atol=2e-3)
    np.testing.assert_allclose(s.K, ED_COLOR_K, atol=1e-4)


def test_errors(do_root, tmp_path):
    root, _ = do_root
    with pytest.raises(FileNotFoundError, match="Grasp1"):
        open_do(tmp_path)
    bad = tmp_path / "data" / "Desk"
    save_image(bad / "color" / "a.png", np.zeros((4, 4, 3), np.uint8))
    bad.joinpath("annotation.txt_3D.txt").write_text("1, 2, 3; 4, 5, 6;\n")
    with pytest.raises(DatasetFormatError, match="5 fingertips"):
        open_ed(tmp_path)
    bad.joinpath("annotation.txt_3D.txt").write_text("1,2,3;" * 5 + "\n" + "1,2,3;" * 5 + "\n")
    with pytest.raises(DatasetFormatError, match="annotates 2 frames"):
        open_ed(tmp_path)
    with pytest.raises(ValueError, match="unknown split"):
        open_do(root, "train")


def test_round_trips(do_root, ed_root, tmp_path):
    assert_round_trip("do", do_root[0], "test", tmp_path, shard_size=5)
    assert_round_trip("ed", ed_root[0], "test", tmp_path, shard_size=5)
