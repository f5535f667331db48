"""``hoikit predict hand``: argument errors and missing MediaPipe (no MediaPipe needed), and an
end-to-end run on real crops (MediaPipe + the real images)."""

import json

import numpy as np
import pytest
import trimesh
from PIL import Image

import hoikit.detect as detect
from hoikit.cli.main import main
from hoikit.cli.predict import parse_bbox, parse_K


def _help(argv, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv + ["--help"])
    assert e.value.code == 0
    return capsys.readouterr().out


def test_predict_is_a_command_group_with_hand(capsys):
    assert "predict" in _help([], capsys)
    assert "hand" in _help(["predict"], capsys)
    out = _help(["predict", "hand"], capsys)
    for flag in ("--image", "--dir", "--K", "--bbox", "--out"):
        assert flag in out


def test_parse_K_and_bbox(tmp_path):
    K = parse_K("500,510,120.5,110")
    assert np.allclose(K, [[500, 0, 120.5], [0, 510, 110], [0, 0, 1]])
    np.save(tmp_path / "K.npy", K)
    assert np.allclose(parse_K(str(tmp_path / "K.npy")), K)
    assert parse_K(None) is None and parse_K("sidecar") == "sidecar"
    assert parse_bbox("10, 20, 30, 40") == (10.0, 20.0, 30.0, 40.0)
    with pytest.raises(ValueError, match="fx,fy,cx,cy"):
        parse_K("500,500,120")
    with pytest.raises(ValueError, match="positive"):
        parse_K("-5,500,1,1")
    with pytest.raises(ValueError, match="x,y,w,h"):
        parse_bbox("a,b,c,d")
    with pytest.raises(ValueError, match="positive"):
        parse_bbox("1,2,0,4")


def test_without_mediapipe_the_command_says_how_to_install(tmp_path, capsys, monkeypatch):
    def missing():
        raise detect.MediaPipeUnavailable(f"hand detection needs MediaPipe; install it with: {detect.INSTALL_HINT}")

    monkeypatch.setattr(detect, "require_mediapipe", missing)
    Image.fromarray(np.zeros((64, 64, 3), np.uint8)).save(tmp_path / "a.png")
    assert main(["predict", "hand", "--image", str(tmp_path / "a.png"), "--out", str(tmp_path / "out")]) == 2
    assert "pip install 'hoikit[mediapipe]'" in capsys.readouterr().err


def test_bad_inputs_get_clear_messages(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(detect, "require_mediapipe", lambda: None)  # these fail before detection
    out = str(tmp_path / "out")
    assert main(["predict", "hand", "--image", str(tmp_path / "missing.jpg"), "--out", out]) == 2
    assert "no such image" in capsys.readouterr().err
    (tmp_path / "notes.jpg").write_text("hello")
    assert main(["predict", "hand", "--image", str(tmp_path / "notes.jpg"), "--out", out]) == 2
    assert "not an image file" in capsys.readouterr().err
    assert main(["predict", "hand", "--dir", str(tmp_path / "nowhere"), "--out", out]) == 2
    assert "no such folder" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "K.npy").write_bytes(b"")
    assert main(["predict", "hand", "--dir", str(empty), "--out", out]) == 2
    assert "no images in" in capsys.readouterr().err
    assert main(["predict", "hand", "--image", str(tmp_path / "notes.jpg"), "--K", "1,2", "--out", out]) == 2
    assert "fx,fy,cx,cy" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # --image and --dir are exclusive
        main(["predict", "hand", "--image", "a.jpg", "--dir", str(tmp_path), "--out", out])


def test_predict_hand_end_to_end_on_real_photos(mediapipe, hand_crops, real_images, tmp_path, capsys):
    src = real_images / "hand_crops"
    d = tmp_path / "in"
    d.mkdir()
    for idn in ("119", "3698"):  # links, not copies: the photos stay outside the repository
        (d / f"{idn}_img.jpg").symlink_to(src / f"{idn}_img.jpg")
        (d / f"{idn}_K.npy").symlink_to(src / f"{idn}_K.npy")
    rgb = np.asarray(Image.open(src / "538_img.jpg").convert("RGB"))
    Image.fromarray(np.dstack([rgb, np.full(rgb.shape[:2], 255, np.uint8)]), "RGBA").save(d / "rgba.png")
    # MediaPipe needs colour on most crops (8 of the 20 are found in gray); 3927 is one of them.
    gray = np.asarray(Image.open(src / "3927_img.jpg").convert("L"))
    Image.fromarray(gray).save(d / "gray.png")
    Image.fromarray(np.full((200, 300, 3), 128, np.uint8)).save(d / "blank.png")
    (d / "broken.jpg").write_text("not a photo")
    out = tmp_path / "out"
    assert main(["predict", "hand", "--dir", str(d), "--K", "sidecar", "--out", str(out)]) == 0
    cap = capsys.readouterr()
    assert "skipped" in cap.err and "broken.jpg" in cap.err and "not an image file" in cap.err
    assert "grayscale" in cap.err and "alpha" in cap.err
    assert "no hand found in" in cap.err and "blank.png" in cap.err
    assert "6/6 |" in cap.err and "blank.png: 0 hand(s)" in cap.err  # progress lines when not on a terminal
    summary_line = cap.out.strip().splitlines()[-1]
    assert summary_line.startswith("hoikit predict hand: 4/5 images with a hand (80% detection rate)") and "s/image" in summary_line
    s = json.loads((out / "summary.json").read_text())
    assert s["with_hand"] == 4 and s["readable"] == 5 and s["images"] == 6
    rec = json.loads((out / "119_img_hand0_right.json").read_text())
    for key in ("joints_2d", "joints_3d", "detected_2d", "pose", "shape", "trans", "K", "side", "detection"):
        assert key in rec
    assert rec["side"] == "right" and rec["detection"]["attempt"] == "full"
    assert np.allclose(rec["K"], np.load(src / "119_K.npy"), atol=1e-3)  # the sidecar K was used
    j2, det = np.asarray(rec["joints_2d"]), np.asarray(rec["detected_2d"])
    assert np.linalg.norm(j2 - det, axis=1).mean() < 2.5 and np.asarray(rec["joints_3d"]).shape == (21, 3)
    assert 0.2 < rec["trans"][2] < 1.5
    mesh = trimesh.load(out / "119_img_hand0_right.obj", process=False)
    assert len(mesh.vertices) == 778 and np.allclose(mesh.vertices.mean(0), np.asarray(rec["joints_3d"]).mean(0), atol=0.05)
    ov = np.asarray(Image.open(out / "119_img_overlay.png"))
    photo = np.asarray(Image.open(src / "119_img.jpg").convert("RGB"))
    assert ov.shape == photo.shape
    changed = np.abs(ov.astype(int) - photo.astype(int)).sum(-1) > 30
    assert 0.05 < changed.mean() < 0.6  # the mesh is drawn over the hand, not over everything
    x0, y0 = np.min(det, 0)
    x1, y1 = np.max(det, 0)
    inside = changed[int(y0):int(y1) + 1, int(x0):int(x1) + 1].mean()
    assert inside > 0.3 and inside > changed.mean()  # ... where the hand is
    assert (out / "blank_overlay.png").is_file() and not list(out.glob("blank_hand*"))

    # One image, no hand: exit status 1 and the attempts in the message.
    assert main(["predict", "hand", "--image", str(d / "blank.png"), "--out", str(out)]) == 1
    assert "tried 5 attempts" in capsys.readouterr().err
