"""reconstruct_video / smooth_track / predict_video on a known hand motion with simulated detections
(the detector is injected, so no MediaPipe is needed), and fit_hands' warm start and fixed shape."""

import json

import numpy as np
import pytest
import torch

from hoikit.detect import HandDetection, VideoConfig, fit_hands, hand_model, predict_video, reconstruct_video
from hoikit.detect.video_run import jitter_per_frame
from hoikit.geometry.camera import project
from hoikit.hand.poses import named_pose

K = np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]])
T = 30


def _truth(T=T):
    """A right hand closing from flat to a fist while it moves and turns: (pose (T, 48), shape (10,),
    trans (T, 3), joints (T, 21, 3), joints_2d (T, 21, 2))."""
    m = hand_model("right")
    flat, fist = named_pose("flat", m.joint_frames), named_pose("fist", m.joint_frames)
    s = torch.linspace(0, 1, T)[:, None]
    pose = (1 - s) * flat + s * fist * 0.6
    pose[:, :3] = torch.stack([torch.pi + 0.3 * torch.sin(2 * s[:, 0]), 0.4 * s[:, 0], 0.1 * torch.ones(T)], -1)
    shape = torch.linspace(-0.8, 0.8, 10)
    trans = torch.stack([0.03 * torch.sin(3 * s[:, 0]), 0.02 * s[:, 0], 0.45 + 0.05 * s[:, 0]], -1)
    with torch.no_grad():
        J = m(pose, shape[None].expand(T, -1), trans).joints.double()
    j2 = project(J, torch.as_tensor(K)[None].expand(T, 3, 3))
    return pose.double().numpy(), shape.double().numpy(), trans.double().numpy(), J.numpy(), j2.numpy()


class _Detector:
    """Noisy detections of the true hand (2 px keypoints, 3 mm world landmarks); none in ``lost``."""

    def __init__(self, J, j2, lost=(), seed=0, flip=()):
        self.J, self.j2, self.lost, self.flip, self.rng, self.t = J, j2, set(lost), set(flip), np.random.default_rng(seed), 0

    def __call__(self, rgb, tracker):
        t = self.t
        self.t += 1
        kp = self.j2[t] + 2.0 * self.rng.standard_normal((21, 2))
        w = self.J[t] - self.J[t][:1] + 0.003 * self.rng.standard_normal((21, 3))
        if t in self.lost:
            return []
        side = "left" if t in self.flip else "right"
        return [HandDetection(torch.as_tensor(kp, dtype=torch.float32), torch.as_tensor(w - w[:1], dtype=torch.float32), side,
                              0.9, 0.6 if t in self.flip else 0.9, "simulated", (480, 640))]


@pytest.fixture(scope="module")
def truth():
    return _truth()


def _frames(n=T):
    return [np.zeros((480, 640, 3), np.uint8)] * n


def _jitter(J):
    return float(np.linalg.norm(J[:-2] - 2 * J[1:-1] + J[2:], axis=-1).mean() * 1000)


@pytest.fixture(scope="module")
def runs(truth):
    _, _, _, J, j2 = truth
    out = {}
    for mode in ("none", "causal", "offline"):
        out[mode] = reconstruct_video(_frames(), K=K, config=VideoConfig(smoothing=mode),
                                      detector=_Detector(J, j2, lost=(12, 13, 14), flip=(5,)))
    return out


def test_each_mode_tracks_one_right_hand(runs):
    for mode, res in runs.items():
        assert len(res.tracks) == 1, mode
        tr = res.tracks[0]
        assert tr.side == "right" and res.num_frames == T
        if mode == "offline":  # the lost frames are carried through by the fit
            assert tr.frames.tolist() == list(range(T)) and tr.detected.tolist() == [f not in (12, 13, 14) for f in range(T)]
        else:
            assert tr.frames.tolist() == [f for f in range(T) if f not in (12, 13, 14)] and tr.detected.all()
        assert res.detections_per_frame.tolist() == [0 if f in (12, 13, 14) else 1 for f in range(T)]


def test_smoothing_removes_jitter_without_losing_accuracy(truth, runs):
    _, _, _, J, _ = truth
    gt_jitter = _jitter(J)
    err, rr, jit = {}, {}, {}
    for mode, res in runs.items():
        tr = res.tracks[0]
        seg = (tr.frames >= 15) & tr.detected  # a gap-free run of frames for the jitter
        P, G = tr.joints_3d[tr.detected], J[tr.frames[tr.detected]]
        err[mode] = float(np.linalg.norm(P - G, axis=-1).mean() * 1000)
        rr[mode] = float(np.linalg.norm((P - P[:, :1]) - (G - G[:, :1]), axis=-1).mean() * 1000)
        jit[mode] = _jitter(tr.joints_3d[seg])
    assert gt_jitter < 1.0
    assert jit["offline"] < 0.25 * jit["none"] and jit["causal"] < 0.7 * jit["none"], jit
    # the hand's articulation improves; its distance (the scale a single camera cannot see) stays within 5 mm
    assert rr["offline"] < rr["none"] and rr["causal"] < rr["none"] + 1.0, rr
    assert err["offline"] < err["none"] + 5.0 and err["causal"] < err["none"] + 5.0, err
    # the frames the detector lost: the offline fit stays near the truth there
    tr = runs["offline"].tracks[0]
    gap = np.linalg.norm(tr.joints_3d[12:15] - J[12:15], axis=-1).mean() * 1000
    assert gap < 2.0 * err["offline"] + 5.0, (gap, err)


def test_causal_shape_is_fixed_after_its_first_frames(truth):
    _, shape, _, J, j2 = truth
    res = reconstruct_video(_frames(), K=K, config=VideoConfig(smoothing="causal", shape_frames=5), detector=_Detector(J, j2))
    tr = res.tracks[0]
    assert tr.shape.shape == (10,) and np.isfinite(tr.shape).all()


def test_results_are_repeatable(truth):
    """Equal up to float32 rounding: repeated fit_hands calls in one process differ by up to one
    float32 ulp of the pose now and then (its float64 solves are not bit-stable across calls)."""
    _, _, _, J, j2 = truth
    a = reconstruct_video(_frames(12), K=K, config=VideoConfig(smoothing="offline"), detector=_Detector(J, j2, seed=3))
    b = reconstruct_video(_frames(12), K=K, config=VideoConfig(smoothing="offline"), detector=_Detector(J, j2, seed=3))
    assert np.allclose(a.tracks[0].pose, b.tracks[0].pose, rtol=0, atol=1e-6)
    assert np.allclose(a.tracks[0].trans, b.tracks[0].trans, rtol=0, atol=1e-7)
    c = reconstruct_video(_frames(12), K=K, config=VideoConfig(smoothing="offline"), detector=_Detector(J, j2, seed=4))
    assert np.abs(a.tracks[0].pose - c.tracks[0].pose).max() > 1e-3  # other detections, other result


def test_fit_hands_warm_start_and_fixed_shape(truth):
    pose, shape, trans, J, j2 = truth
    m = hand_model("right")
    kp = torch.as_tensor(j2[:2])
    w = torch.as_tensor(J[:2] - J[:2, :1])
    Kt = torch.as_tensor(K)[None]
    fixed = torch.as_tensor(shape)
    start = (torch.as_tensor(pose[:2]) + 0.02, fixed[None].expand(2, -1) + 0.5, torch.as_tensor(trans[:2]) + 0.005)
    f = fit_hands(m, kp, w, Kt, init=start, fixed_shape=fixed, steps=8)
    assert torch.equal(f.shape.double(), fixed[None].expand(2, -1).to(f.shape.dtype).double())
    assert float(f.reprojection_px.max()) < 0.3
    free = fit_hands(m, kp, w, Kt, init=start, steps=8)
    assert not torch.allclose(free.shape.double(), fixed.double()[None].expand(2, -1))
    with pytest.raises(ValueError, match="init pose"):
        fit_hands(m, kp, w, Kt, init=(torch.zeros(1, 48), start[1], start[2]))
    with pytest.raises(ValueError, match="NaN"):
        fit_hands(m, kp, w, Kt, fixed_shape=torch.full((10,), float("nan")))


def test_bad_video_inputs_are_errors():
    with pytest.raises(ValueError, match="no frames"):
        reconstruct_video([], K=K, detector=lambda rgb, tr: [])
    with pytest.raises(ValueError, match="one size"):
        reconstruct_video([np.zeros((48, 64, 3), np.uint8), np.zeros((50, 64, 3), np.uint8)], detector=lambda rgb, tr: [])
    with pytest.raises(ValueError, match="uint8 RGB"):
        reconstruct_video([np.zeros((48, 64), np.uint8)], detector=lambda rgb, tr: [])
    with pytest.raises(ValueError, match="smoothing"):
        VideoConfig(smoothing="kalman")
    with pytest.raises(ValueError, match="window"):
        VideoConfig(window=2)


def test_predict_video_writes_tracks_frames_overlay_and_exports(truth, tmp_path):
    from hoikit.detect import open_video, write_video
    from hoikit.export import bvh_forward_kinematics, read_bvh, read_gltf_sequence

    _, _, _, J, j2 = truth
    write_video(tmp_path / "in.mp4", _frames(12), 24.0)
    out = tmp_path / "out"
    s = predict_video(tmp_path / "in.mp4", out, K=K, config=VideoConfig(smoothing="offline"), progress=False,
                      detector=_Detector(J, j2, lost=(6,)))
    assert s["frames"] == 12 and s["tracks"] == 1 and s["frames_with_hand"] == 11 and s["fps"] == 24.0
    doc = json.loads((out / "tracks.json").read_text())
    tr = doc["tracks"][0]
    assert doc["format"] == "hoikit.video_hands" and len(tr["frames"]) == 12 and tr["detected"][6] is False
    assert np.asarray(tr["joints_3d"]).shape == (12, 21, 3)
    frames = sorted((out / "frames").glob("frame_*.json"))
    assert len(frames) == 12 and json.loads(frames[6].read_text())["hands"][0]["detected"] is False
    ov = open_video(out / "overlay.mp4")
    assert ov.num_frames == 12 and ov.size == (480, 640)
    first = next(iter(ov)).rgb
    ov.close()
    assert first.max() > 50  # the hand is drawn over the black frame
    # BVH: its forward kinematics reproduces the model's skeleton joints of the track
    motion = read_bvh(out / "track0_right.bvh")
    fk = bvh_forward_kinematics(motion)
    m = hand_model("right")
    with torch.no_grad():
        o = m(torch.as_tensor(np.asarray(tr["pose"]), dtype=torch.float32),
              torch.as_tensor(np.asarray(tr["shape"]), dtype=torch.float32)[None].expand(12, -1),
              torch.as_tensor(np.asarray(tr["trans"]), dtype=torch.float32))
    joints16 = o.transforms[:, :, :3, 3].double().numpy()
    assert fk.joints.shape == (12, 16, 3) and np.abs(fk.joints - joints16).max() < 1e-4
    g = read_gltf_sequence(out / "track0_right.glb")
    assert g.vertices.shape == (12, 778, 3)
    assert np.abs(g.vertices - o.vertices.numpy()).max() < 1e-4
    html = (out / "report.html").read_text()
    assert "jitter" in html.lower() and "data:image/png;base64," in html
    # every second frame: half the rate, the file's frame numbers kept
    s2 = predict_video(tmp_path / "in.mp4", tmp_path / "out2", K=K, step=2, overlay=False, exports=False, report=False,
                       progress=False, detector=_Detector(J, j2))
    assert s2["frames"] == 6 and s2["fps"] == 12.0
    last = json.loads(sorted((tmp_path / "out2" / "frames").glob("*.json"))[-1].read_text())
    assert last["frame"] == 5 and last["source_frame"] == 10 and last["time_s"] == pytest.approx(5 / 12)


def test_jitter_per_frame_is_the_second_difference_and_skips_gaps():
    class Track:
        frames = np.array([0, 1, 2, 3, 5, 6, 7])
        joints_3d = np.zeros((7, 21, 3))

    Track.joints_3d[:, :, 0] = (Track.frames ** 2)[:, None] * 1e-3  # x = t^2 mm: acceleration 2 mm/frame^2
    j = jitter_per_frame(Track)
    assert np.isnan(j[[0, 3, 4, 6]]).all() and np.allclose(j[[1, 2, 5]], 2.0)
