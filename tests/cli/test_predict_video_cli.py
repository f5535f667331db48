"""``hoikit predict hand --video / --frames / --camera``: argument errors (no MediaPipe needed) and an
end-to-end run on a video made of a real hand crop moving over a background (MediaPipe + the real
images), and one without a hand."""

import json

import numpy as np
import pytest

import hoikit.detect as detect
from hoikit.cli.main import main
from hoikit.detect import open_video, write_video
from hoikit.export import read_bvh, read_gltf_sequence


def test_video_arguments_are_checked_before_any_work(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(detect, "require_mediapipe", lambda: None)
    out = str(tmp_path / "out")
    write_video(tmp_path / "v.mp4", [np.zeros((48, 64, 3), np.uint8)] * 3, 10.0)
    cases = [
        (["--video", str(tmp_path / "missing.mp4")], "missing.mp4"),
        (["--video", str(tmp_path / "v.mp4"), "--bbox", "1,2,3,4"], "--bbox applies to photos"),
        (["--video", str(tmp_path / "v.mp4"), "--K", "sidecar"], "--K sidecar applies to photos"),
        (["--camera", "0"], "--camera needs --max-frames"),
        (["--video", str(tmp_path / "v.mp4"), "--max-hands", "0"], "--max-hands"),
        (["--image", str(tmp_path / "a.png"), "--smoothing", "causal"], "--smoothing applies to --video"),
        (["--camera", "0", "--max-frames", "5", "--smoothing", "offline"], "camera"),
    ]
    (tmp_path / "notes.mp4").write_text("not a video")
    cases.append((["--video", str(tmp_path / "notes.mp4")], "notes.mp4"))
    for argv, msg in cases:
        assert main(["predict", "hand", *argv, "--out", out]) == 2, argv
        err = capsys.readouterr().err
        assert msg in err and "Traceback" not in err, (argv, err)


def _moving_hand_video(path, crop, T=16):
    H, W = 240, 320
    frames = []
    for t in range(T):
        c = np.full((H, W, 3), 40, np.uint8)
        x, y = 20 + 4 * t, 8 + int(round(4 * np.sin(t / 3)))
        c[y:y + 224, x:x + 224] = crop[:H - y, :W - x]
        frames.append(c)
    write_video(path, frames, 24.0)
    return frames


def test_predict_hand_on_a_video_end_to_end(mediapipe, hand_crops, tmp_path, capsys):
    crop = dict((i, rgb) for i, rgb, _ in hand_crops)["119"]
    _moving_hand_video(tmp_path / "hand.mp4", crop)
    out = tmp_path / "out"
    assert main(["predict", "hand", "--video", str(tmp_path / "hand.mp4"), "--out", str(out), "--quiet"]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert line.startswith("hoikit predict hand: 16 frames, 16 with a hand, 1 track(s)") and "offline smoothing" in line
    s = json.loads((out / "summary.json").read_text())
    assert s["tracks"] == 1 and s["sides"] == {"0": "right"} and s["track_lengths"] == {"0": 16}
    doc = json.loads((out / "tracks.json").read_text())
    tr = doc["tracks"][0]
    j2, det = np.asarray(tr["joints_2d"]), np.asarray(tr["keypoints_2d"])
    assert np.linalg.norm(j2 - det, axis=-1).mean() < 4.0  # the fits follow the detected hand
    # the hand moves 4 px per frame to the right: so does the fitted wrist
    assert 40 < j2[-1, 0, 0] - j2[0, 0, 0] < 80
    assert s["mean_jitter_mm_per_frame2"]["0"] < 3.0
    assert len(list((out / "frames").glob("frame_*.json"))) == 16
    ov = open_video(out / "overlay.mp4")
    assert ov.num_frames == 16 and ov.size == (240, 320)
    ov.close()
    assert read_bvh(out / "track0_right.bvh").num_frames == 16
    assert read_gltf_sequence(out / "track0_right.glb").vertices.shape == (16, 778, 3)
    assert (out / "report.html").is_file() and (out / "jitter.png").is_file()


def test_a_video_without_hands_is_exit_1(mediapipe, tmp_path, capsys):
    write_video(tmp_path / "blank.mp4", [np.full((120, 160, 3), 128, np.uint8)] * 4, 10.0)
    out = tmp_path / "out"
    assert main(["predict", "hand", "--video", str(tmp_path / "blank.mp4"), "--out", str(out), "--quiet"]) == 1
    assert "no hand found in any of the 4 frames" in capsys.readouterr().err
    assert json.loads((out / "tracks.json").read_text())["tracks"] == []
    assert open_video(out / "overlay.mp4").num_frames == 4


@pytest.mark.parametrize("smoothing", ["none", "causal"])
def test_frames_folder_with_other_smoothings(mediapipe, hand_crops, tmp_path, capsys, smoothing):
    from PIL import Image

    crop = dict((i, rgb) for i, rgb, _ in hand_crops)["119"]
    frames = _moving_hand_video(tmp_path / "tmp.mp4", crop, T=6)
    d = tmp_path / "frames"
    d.mkdir()
    for t, f in enumerate(frames):
        Image.fromarray(f).save(d / f"f{t}.png")
    out = tmp_path / "out"
    assert main(["predict", "hand", "--frames", str(d), "--smoothing", smoothing, "--fps", "12", "--out", str(out),
                 "--quiet", "--no-overlay", "--no-exports", "--no-report"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["smoothing"] == smoothing and s["fps"] == 12.0 and s["tracks"] == 1
    assert not (out / "overlay.mp4").exists() and not (out / "report.html").exists()
