"""Video hands on synthetic sequences with ground truth: accuracy, jitter, identities, speed.

    .venv/bin/python benchmarks/bm_video.py [--sequences 4] [--length 60] [--seed 0] [--hands 1]
        [--modes none causal offline] [--json out.json] [--set smooth_weight=0.5 ...]

The videos are the ``sequence`` preset (approach, grasp, move together; the object hides part of the
hand for part of the time) rendered by its calibrated rig at 480 x 480; view 0 and view 1 of each
sequence are two videos of a fixed camera. Each frame is placed on a black 640 x 480 canvas (the
principal point moves with it). ``--hands 2`` puts two sequences side by side, each scaled to
320 x 320, the second mirrored (a left hand): two hands per 640 x 480 frame.

Per mode of :func:`hoikit.detect.reconstruct_video` (``none``: every frame fitted alone; ``causal``:
1€-filtered inputs, warm-started fits, a fixed shape per track; ``offline``: the windowed fit with
the acceleration term), against the ground truth:

- coverage: share of (hand, frame) pairs with a fitted hand matched to the true one (nearest in 2D);
- MPJPE (camera frame) and root-relative MPJPE, mm, over the covered pairs of that mode, and over the
  pairs that every mode covers (``common``), so the modes compare on the same frames;
- jitter: the mean norm of the joints' second difference ``|J_{t-1} - 2 J_t + J_{t+1}|``, mm/frame^2,
  over consecutive covered triplets (the truth's own on the same triplets beside it);
- identity switches: changes of the track id matched to a true hand between its covered frames,
  and the handedness accuracy of those pairs;
- speed: frames per second of the whole loop (reading excluded), detection and fitting ms per frame.

Seeds: choose settings on ``--seed 100`` (validation), report ``--seed 0`` (test).

``--speed`` times the three modes with MediaPipe on 640 x 480 videos of real hand crops
(``../shared/real_images``), one and two hands per frame, where the detector finds every hand.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from hoikit.detect import require_mediapipe
from hoikit.detect.video_fit import SMOOTHING_MODES, VideoConfig, reconstruct_video


def make_videos(root: Path, sequences: int, length: int, seed: int, size: int = 800) -> list[dict]:
    """Render the sequences; returns one dict per video: frames (T, H, W, 3) uint8 at ``size``,
    K (3, 3), joints (T, 21, 3) camera frame, joints_2d (T, 21, 2), side, visible (T, 21)."""
    from hoikit.data import HOIDataset
    from hoikit.data.synth.generate import generate

    d = root / f"seq_{seed}_{sequences}_{length}_{size}"
    generate(d, sequences * length, preset="sequence", seed=seed, progress=False, workers=2,
             image_size=size, num_views=2, sequence_length=length)
    ds = HOIDataset(d)
    videos = []
    for q in range(sequences):
        samples = [ds[q * length + f] for f in range(length)]
        for v in range(2):
            R, t = samples[0].cam_R[v].astype(np.float64), samples[0].cam_t[v].astype(np.float64)
            videos.append(dict(
                frames=np.stack([s.rgb[v] for s in samples]), K=samples[0].K[v].astype(np.float64),
                joints=np.stack([s.joints_3d.astype(np.float64) @ R.T + t for s in samples]),
                joints_2d=np.stack([s.joints_2d[v].astype(np.float64) for s in samples]),
                visible=np.stack([s.joint_visible[v] for s in samples]), side=samples[0].hand_side,
                name=f"seq{q}_view{v}"))
    return videos


def on_canvas(videos: list[dict], W: int = 640, H: int = 480) -> list[dict]:
    """An H x W window of each video, fixed over the video and centred on the hand's mean position
    (the camera's principal point moves with it; black where the window leaves the render)."""
    out = []
    for v in videos:
        T, h, w = v["frames"].shape[:3]
        c = v["joints_2d"].reshape(-1, 2).mean(0)
        ox = int(np.clip(round(c[0] - W / 2), min(0, w - W), max(0, w - W)))
        oy = int(np.clip(round(c[1] - H / 2), min(0, h - H), max(0, h - H)))
        fr = np.zeros((T, H, W, 3), np.uint8)
        sx0, sy0, sx1, sy1 = max(ox, 0), max(oy, 0), min(ox + W, w), min(oy + H, h)
        fr[:, sy0 - oy:sy1 - oy, sx0 - ox:sx1 - ox] = v["frames"][:, sy0:sy1, sx0:sx1]
        K = v["K"].copy()
        K[0, 2] -= ox
        K[1, 2] -= oy
        j2 = v["joints_2d"] - [ox, oy]
        out.append(dict(frames=fr, K=K, hands=[dict(joints=v["joints"], joints_2d=j2, side=v["side"], K=K, visible=v["visible"])],
                        name=v["name"]))
    return out


def two_hands(videos: list[dict], W: int = 640, H: int = 480) -> list[dict]:
    """Pairs of videos side by side at half size, the second mirrored (a left hand). Each half is
    its own camera (the scaled intrinsics, offset by the half); the frame's camera is the left
    half's, so 3D errors are scored for the left half's hand only, 2D ones for both."""
    from PIL import Image

    out = []
    for a, b in zip(videos[0::2], videos[1::2]):
        T = min(len(a["frames"]), len(b["frames"]))
        S = a["frames"].shape[1]
        s = W // 2
        k = s / S
        oy = (H - s) // 2
        fr = np.zeros((T, H, W, 3), np.uint8)
        hands = []
        for v, ox, mirror in ((a, 0, False), (b, s, True)):
            for t in range(T):
                im = np.asarray(Image.fromarray(v["frames"][t]).resize((s, s), Image.BILINEAR))
                fr[t, oy:oy + s, ox:ox + s] = im[:, ::-1] if mirror else im
            K, J, j2 = v["K"].copy(), v["joints"][:T].copy(), v["joints_2d"][:T].copy()
            side = v["side"]
            if mirror:  # u' = S - 1 - u is X -> -X with the principal point mirrored
                J[..., 0] = -J[..., 0]
                K[0, 2] = (S - 1) - K[0, 2]
                j2[..., 0] = (S - 1) - j2[..., 0]
                side = "left" if side == "right" else "right"
            # scaling the image by k (pixel centres): u' = k (u + 0.5) - 0.5, then the offset
            K[:2, :2] *= k
            K[:2, 2] = k * (K[:2, 2] + 0.5) - 0.5 + np.array([ox, oy])
            j2 = k * (j2 + 0.5) - 0.5 + np.array([ox, oy])
            hands.append(dict(joints=J, joints_2d=j2, side=side, K=K, visible=v["visible"][:T]))
        out.append(dict(frames=fr, K=hands[0]["K"], hands=hands, name=f"{a['name']}+{b['name']}"))
    return out


def evaluate(res, video: dict) -> list[list]:
    """Match fitted hands to the true ones per frame (nearest in 2D, within half the hand's size):
    per true hand, per frame, None or the matched fit's joints, 2D error, track id and side."""
    T = len(video["frames"])
    out = []
    for gt in video["hands"]:
        rows = []
        for t in range(T):
            best = None
            for tr, k in res.in_frame(t):
                e2 = float(np.linalg.norm(tr.joints_2d[k] - gt["joints_2d"][t], axis=-1).mean())
                size = float(np.ptp(gt["joints_2d"][t], 0).max())
                if e2 < 0.5 * size and (best is None or e2 < best[0]):
                    best = (e2, tr, k)
            if best is None:
                rows.append(None)
                continue
            e2, tr, k = best
            rows.append(dict(J=tr.joints_3d[k], e2=e2, track=tr.track_id, side=tr.side))
        out.append(rows)
    return out


class SimulatedDetector:
    """Detections made from the ground truth with a per-frame detector's errors, so that the modes
    are compared on the tracking and smoothing alone (``--detector simulated``).

    Per frame and true hand: missed when fewer than ``min_visible`` of its 21 joints are visible (the
    object hides it) or with probability ``p_miss``; else the true keypoints plus a whole-hand offset
    (std ``sigma_hand`` of the hand's size; the ~3 px whole-hand jitter reported for per-frame
    pipelines at hand sizes of 150 px is 0.02) and per-joint noise (``sigma_joint``); world
    landmarks: the true root-relative joints scaled by a per-video factor (std 0.1: the scatter of
    MediaPipe's metric scale) with per-joint noise (``sigma_world_m``); the side label flipped with
    probability ``p_flip``; a duplicate of the hand added with probability ``p_duplicate``."""

    def __init__(self, video: dict, seed: int, min_visible: int = 10, p_miss: float = 0.05, sigma_hand: float = 0.02,
                 sigma_joint: float = 0.015, sigma_world_m: float = 0.004, p_flip: float = 0.1, p_duplicate: float = 0.05):
        self.v, self.rng, self.t = video, np.random.default_rng(seed), 0
        self.p = dict(min_visible=min_visible, p_miss=p_miss, sigma_hand=sigma_hand, sigma_joint=sigma_joint,
                      sigma_world_m=sigma_world_m, p_flip=p_flip, p_duplicate=p_duplicate)
        self.scale = [float(np.clip(1 + 0.1 * self.rng.standard_normal(), 0.8, 1.25)) for _ in video["hands"]]

    def __call__(self, rgb, tracker):
        from hoikit.detect import HandDetection

        t, p, rng = self.t, self.p, self.rng
        self.t += 1
        H, W = rgb.shape[:2]
        out = []
        for h, gt in enumerate(self.v["hands"]):
            vis = gt["visible"][t] if "visible" in gt else np.ones(21, bool)
            draws = rng.standard_normal((21, 2)), rng.standard_normal(2), rng.standard_normal((21, 3)), rng.random(4)
            if vis.sum() < p["min_visible"] or draws[3][0] < p["p_miss"]:
                continue
            size = float(np.ptp(gt["joints_2d"][t], 0).max())
            kp = gt["joints_2d"][t] + size * (p["sigma_hand"] * draws[1] + p["sigma_joint"] * draws[0])
            J = gt["joints"][t]
            world = (J - J[:1]) * self.scale[h] + p["sigma_world_m"] * draws[2]
            world -= world[:1]
            flip = draws[3][1] < p["p_flip"]
            side = ({"right": "left", "left": "right"}[gt["side"]]) if flip else gt["side"]
            conf = 0.55 + 0.25 * draws[3][2] if flip else 0.7 + 0.29 * draws[3][2]
            d = HandDetection(torch.as_tensor(kp, dtype=torch.float32), torch.as_tensor(world, dtype=torch.float32), side,
                              0.9, float(conf), "simulated", (H, W))
            out.append(d)
            if draws[3][3] < p["p_duplicate"]:
                out.append(HandDetection(d.keypoints_2d + torch.as_tensor(rng.standard_normal((21, 2)) * 0.01 * size, dtype=torch.float32), d.world_landmarks, d.side,
                                         0.6, d.handedness_score, "simulated-duplicate", (H, W)))
        return out


def summarise(scored: list[list], videos: list[dict], common: dict | None = None) -> dict:
    """Coverage, 2D / 3D errors, jitter, identity switches and handedness over the matched pairs
    (only those every mode matched when ``common`` is given)."""
    err, rr, e2, jit, jit_gt, cov, n, sw, side_ok = [], [], [], [], [], 0, 0, 0, []
    for vi, (s, v) in enumerate(zip(scored, videos)):
        for h_i, rows in enumerate(s):
            gt = v["hands"][h_i]
            in3d = np.allclose(gt["K"], v["K"])
            use = [r is not None and (common is None or common[vi][h_i][t]) for t, r in enumerate(rows)]
            ids = []
            for t, r in enumerate(rows):
                n += 1
                if not use[t]:
                    continue
                cov += 1
                e2.append(r["e2"])
                ids.append(r["track"])
                side_ok.append(r["side"] == gt["side"])
                if in3d:
                    err.append(np.linalg.norm(r["J"] - gt["joints"][t], axis=-1).mean() * 1000)
                    rr.append(np.linalg.norm((r["J"] - r["J"][:1]) - (gt["joints"][t] - gt["joints"][t][:1]), axis=-1).mean() * 1000)
            sw += int(sum(a != b for a, b in zip(ids, ids[1:])))
            if not in3d:
                continue
            for t in range(1, len(rows) - 1):
                if use[t - 1] and use[t] and use[t + 1]:
                    a = rows[t - 1]["J"] - 2 * rows[t]["J"] + rows[t + 1]["J"]
                    g = gt["joints"][t - 1] - 2 * gt["joints"][t] + gt["joints"][t + 1]
                    jit.append(np.linalg.norm(a, axis=-1).mean() * 1000)
                    jit_gt.append(np.linalg.norm(g, axis=-1).mean() * 1000)
    f = lambda x: float(np.mean(x)) if x else float("nan")  # noqa: E731
    return {"coverage": cov / max(n, 1), "err_2d_px": f(e2), "mpjpe_mm": f(err), "rr_mpjpe_mm": f(rr), "jitter_mm_f2": f(jit),
            "jitter_gt_mm_f2": f(jit_gt), "id_switches": sw, "handedness_acc": f(side_ok), "pairs": cov}


REAL = Path(__file__).resolve().parents[2] / "shared" / "real_images"


def crop_videos(T: int = 60, W: int = 640, H: int = 480, crops=("119", "3698")) -> dict[int, np.ndarray]:
    """Speed inputs: real 224 px hand crops (``../shared/real_images/hand_crops``) gliding over a
    grey 640 x 480 frame; {1: one hand, 2: the second crop mirrored beside it (a left hand)}."""
    from hoikit.detect import load_image

    imgs = [load_image(REAL / "hand_crops" / f"{c}_img.jpg").rgb for c in crops]
    out = {}
    for n in (1, 2):
        fr = np.full((T, H, W, 3), 90, np.uint8)
        for t in range(T):
            for i in range(n):
                im = imgs[i] if i == 0 else imgs[i][:, ::-1]
                x = int(60 + 300 * i + 40 * np.sin(t / 10 + i))
                y = int(100 + 60 * np.sin(t / 14 + 2 * i))
                fr[t, y:y + 224, x:x + 224] = im
        out[n] = fr
    return out


def speed(args) -> int:
    """Frames per second of the whole loop with MediaPipe on the crop videos, per mode and hand count."""
    rows = {}
    for n, frames in crop_videos().items():
        for mode in args.modes:
            res = reconstruct_video(frames, config=VideoConfig(smoothing=mode))
            tm, F = res.timings, res.num_frames
            rows[f"{n} hand(s), {mode}"] = dict(
                fps=F / tm["total"], detect_ms=1000 * tm["detect"] / F, fit_ms=1000 * tm["fit"] / F,
                smooth_ms=1000 * tm["smooth"] / F, hands_per_frame=float(res.detections_per_frame.mean()),
                tracks=len(res.tracks))
            r = rows[f"{n} hand(s), {mode}"]
            print(f"{n} hand(s) {mode:8} {r['fps']:5.1f} frames/s  detect {r['detect_ms']:5.1f} ms  fit {r['fit_ms']:5.1f} ms  "
                  f"smooth {r['smooth_ms']:5.1f} ms/frame  {r['hands_per_frame']:.2f} hands/frame  {r['tracks']} track(s)", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps({"meta": {"machine": platform.processor() or platform.machine(),
                                                        "threads": args.threads, "torch": torch.__version__}, "speed": rows}, indent=1))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sequences", type=int, default=4)
    ap.add_argument("--length", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--hands", type=int, choices=(1, 2), default=1)
    ap.add_argument("--modes", nargs="+", choices=SMOOTHING_MODES, default=list(SMOOTHING_MODES))
    ap.add_argument("--detector", choices=("mediapipe", "simulated"), default="mediapipe",
                    help="MediaPipe on the frames, or detections simulated from the truth (SimulatedDetector)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--data", default=None, help="folder to keep the rendered sequences in (default: a temporary one)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="a VideoConfig field")
    ap.add_argument("--json", default=None)
    ap.add_argument("--speed", action="store_true", help="time the modes with MediaPipe on 640 x 480 videos of real hand "
                                                          "crops (one and two hands) instead")
    args = ap.parse_args(argv)
    require_mediapipe()
    torch.set_num_threads(args.threads)
    if args.speed:
        return speed(args)
    over = {}
    for kv in args.set:
        k, v = kv.split("=", 1)
        over[k] = type(getattr(VideoConfig(), k))(v)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.data) if args.data else Path(tmp)
        t0 = time.perf_counter()
        raw = make_videos(root, args.sequences, args.length, args.seed)
        videos = on_canvas(raw) if args.hands == 1 else two_hands(raw)
        print(f"{len(videos)} videos of {args.length} frames, {args.hands} hand(s) each, 640x480, seed {args.seed} "
              f"(rendered in {time.perf_counter() - t0:.0f} s)", flush=True)
    results, scored = {}, {}
    for mode in args.modes:
        cfg = replace(VideoConfig(smoothing=mode), **over)
        sc, tim = [], {"detect": 0.0, "fit": 0.0, "smooth": 0.0, "total": 0.0}
        frames = 0
        for vi, v in enumerate(videos):
            det = SimulatedDetector(v, seed=args.seed * 1000 + vi) if args.detector == "simulated" else None
            res = reconstruct_video(v["frames"], K=v["K"], config=cfg, detector=det)
            for k in tim:
                tim[k] += res.timings[k]
            frames += res.num_frames
            sc.append(evaluate(res, v))
        scored[mode] = sc
        results[mode] = {"fps": frames / tim["total"], "detect_ms": 1000 * tim["detect"] / frames,
                         "fit_ms": 1000 * tim["fit"] / frames, "smooth_ms": 1000 * tim["smooth"] / frames}
        print(f"  {mode}: {results[mode]['fps']:.1f} frames/s", flush=True)
    # pairs every mode covers
    common = {vi: [[all(scored[m][vi][h][t] is not None for m in args.modes) for t in range(len(v["frames"]))]
                   for h in range(len(v["hands"]))] for vi, v in enumerate(videos)}
    print(f"\n{'mode':8} {'fps':>5} {'det ms':>7} {'fit ms':>7} {'cover':>6} {'2D px':>6} {'MPJPE':>6} {'RR':>6} {'jitter':>7} {'(gt)':>6} "
          f"{'IDsw':>5} {'side':>5} | common: {'MPJPE':>6} {'RR':>6} {'jitter':>7} {'(gt)':>6}")
    for mode in args.modes:
        a = summarise(scored[mode], videos)
        c = summarise(scored[mode], videos, common)
        results[mode].update(all=a, common=c)
        r = results[mode]
        print(f"{mode:8} {r['fps']:5.1f} {r['detect_ms']:7.1f} {r['fit_ms'] + r['smooth_ms']:7.1f} {a['coverage']:6.2f} {a['err_2d_px']:6.1f} "
              f"{a['mpjpe_mm']:6.1f} {a['rr_mpjpe_mm']:6.1f} {a['jitter_mm_f2']:7.2f} {a['jitter_gt_mm_f2']:6.2f} {a['id_switches']:5d} "
              f"{a['handedness_acc']:5.2f} |         {c['mpjpe_mm']:6.1f} {c['rr_mpjpe_mm']:6.1f} {c['jitter_mm_f2']:7.2f} {c['jitter_gt_mm_f2']:6.2f}")
    meta = {"machine": platform.processor() or platform.machine(), "threads": args.threads, "torch": torch.__version__,
            "args": vars(args), "videos": len(videos), "frames_per_video": args.length}
    if args.json:
        Path(args.json).write_text(json.dumps({"meta": meta, "results": results}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
