"""``predict_video``: a video file, a folder of frames or a webcam in; tracks, meshes and exports out.

The library function behind ``hoikit predict hand --video / --frames / --camera``. Into ``out``:

- ``tracks.json``: :meth:`VideoHands.to_dict` (every track's joints 2D / 3D, pose, shape and
  translation per frame) plus the source;
- ``frames/frame_<n>.json``: per frame read (``n`` counts the frames read; ``source_frame`` is its
  number in the file), its hands (track id, side, joints, pose, shape, trans), as ``predict hand``
  writes per photo;
- ``overlay.mp4``: the video with each hand's mesh, fitted skeleton, detected keypoints and
  track label drawn;
- ``track<id>_<side>.bvh`` / ``.glb``: per track, the 16 joints' local rotations as a BVH and the
  mesh sequence as an animated glTF (:mod:`hoikit.export`), over the track's frames (a frame the
  track misses holds its previous pose);
- ``report.html``: the summary, the jitter plot (each track's mean joint acceleration per frame)
  and a strip of overlay frames;
- ``summary.json``.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..jobs.files import atomic_write_json
from .video_fit import VideoConfig, VideoHands, reconstruct_video

__all__ = ["predict_video", "draw_video_frame", "jitter_per_frame"]


@dataclass
class _Drawn:
    """What :func:`hoikit.detect.draw_overlay` draws of one hand in one frame."""

    vertices: torch.Tensor
    faces: torch.Tensor
    side: str
    joints_2d: torch.Tensor
    detection: object | None


@dataclass
class _Keypoints:
    keypoints_2d: torch.Tensor


def jitter_per_frame(track) -> np.ndarray:
    """(T,) mean norm of the joints' second difference at each frame of a track, mm/frame^2
    (NaN at its first and last frame and next to a gap in its frames)."""
    J = track.joints_3d * 1000.0
    f = track.frames
    out = np.full(len(f), np.nan)
    for k in range(1, len(f) - 1):
        if f[k - 1] == f[k] - 1 and f[k + 1] == f[k] + 1:
            out[k] = float(np.linalg.norm(J[k - 1] - 2 * J[k] + J[k + 1], axis=-1).mean())
    return out


def draw_video_frame(rgb: np.ndarray, res: VideoHands, i: int, verts: dict) -> np.ndarray:
    """(H, W, 3) uint8 overlay of frame ``i``: meshes, skeletons, detected keypoints, track labels.

    ``verts`` maps a track id to its (T, V, 3) vertices (:meth:`HandTrack.vertices`)."""
    from PIL import Image, ImageDraw

    from .overlay import SIDE_COLORS, draw_overlay
    from .reconstruct import hand_model

    drawn, labels = [], []
    for tr, k in res.in_frame(i):
        det = _Keypoints(torch.as_tensor(tr.keypoints_2d[k], dtype=torch.float32)) if tr.detected[k] else None
        drawn.append(_Drawn(torch.as_tensor(verts[tr.track_id][k]), hand_model(tr.side).faces, tr.side,
                            torch.as_tensor(tr.joints_2d[k], dtype=torch.float32), det))
        labels.append((tr.joints_2d[k][0], f"{tr.track_id} {tr.side[0].upper()}" + ("" if tr.detected[k] else " (held)"),
                       SIDE_COLORS[tr.side]))
    img = draw_overlay(rgb, drawn, K=res.K) if drawn else rgb.copy()
    if labels:
        im = Image.fromarray(img)
        d = ImageDraw.Draw(im)
        for (x, y), text, col in labels:
            c = tuple(int(255 * v) for v in col)
            d.rectangle([x + 6, y + 4, x + 10 + 7 * len(text), y + 18], fill=(0, 0, 0))
            d.text((x + 8, y + 5), text, fill=c)
        img = np.asarray(im)
    return img


def _frame_records(res: VideoHands) -> list[list[dict]]:
    out: list[list[dict]] = [[] for _ in range(res.num_frames)]
    for tr in res.tracks:
        for k, f in enumerate(tr.frames):
            out[f].append({"track_id": tr.track_id, "side": tr.side, "detected": bool(tr.detected[k]),
                           "joints_2d": tr.joints_2d[k].round(3).tolist(), "joints_3d": tr.joints_3d[k].round(6).tolist(),
                           "detected_2d": tr.keypoints_2d[k].round(3).tolist() if tr.detected[k] else None,
                           "pose": tr.pose[k].round(6).tolist(), "shape": tr.shape.round(6).tolist(),
                           "trans": tr.trans[k].round(6).tolist(),
                           "reprojection_px": None if not np.isfinite(tr.reprojection_px[k]) else round(float(tr.reprojection_px[k]), 4)})
    return out


def _dense(track) -> tuple[np.ndarray, np.ndarray]:
    """(pose (N, 48), trans (N, 3)) over the track's span, a missed frame holding the previous one."""
    f0, f1 = int(track.frames[0]), int(track.frames[-1])
    N = f1 - f0 + 1
    pose, trans = np.zeros((N, 48)), np.zeros((N, 3))
    k = 0
    for n in range(N):
        if k + 1 < len(track.frames) and track.frames[k + 1] <= f0 + n:
            k += 1
        pose[n], trans[n] = track.pose[k], track.trans[k]
    return pose, trans


def _jitter_figure(res: VideoHands, path: Path) -> Path | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..report.mesh_figure import save_figure

    if not res.tracks:
        return None
    fig, ax = plt.subplots(figsize=(8, 3))
    for tr in res.tracks:
        ax.plot(tr.frames, jitter_per_frame(tr), lw=1.2, label=f"track {tr.track_id} ({tr.side})")
    ax.set_xlabel("frame")
    ax.set_ylabel("mean joint acceleration\n(mm / frame²)")
    ax.set_title(f"jitter ({res.smoothing} smoothing)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def predict_video(
    source,
    out,
    K=None,
    config: VideoConfig | None = None,
    fps: float | None = None,
    max_frames: int | None = None,
    start: int = 0,
    step: int = 1,
    overlay: bool = True,
    exports: bool = True,
    report: bool = True,
    progress: bool = True,
    stream=None,
    detector=None,
) -> dict:
    """Reconstruct the hands of a video and write the outputs of the module doc into ``out``.

    Args:
        source: a video file, a folder of frames, or a camera index (see :func:`hoikit.detect.video.open_video`).
        out: output folder (made).
        K: (3, 3) intrinsics or (fx, fy, cx, cy), pixels; default from ``config.reconstruct.fov_deg``.
        config: :class:`VideoConfig`; a camera allows ``smoothing`` "none" or "causal" only.
        fps: frame rate of a folder of frames (default 30) or override of the container's.
        max_frames, start, step: which frames to read (a camera needs ``max_frames``).
        overlay, exports, report: write ``overlay.mp4``, the BVH / glTF files, ``report.html``.
        progress: draw a progress bar on ``stream`` (default stderr).
        detector: a per-frame detector for :func:`reconstruct_video` (default MediaPipe).

    Returns:
        the summary written to ``out/summary.json``.

    Raises:
        hoikit.detect.video.VideoError: an unreadable, empty or inconsistent source.
        ValueError: offline smoothing of a live camera, a camera without ``max_frames``.
    """
    from ..export import write_hand_bvh, write_hand_gltf
    from ..jobs import ProgressBar
    from .reconstruct import hand_model
    from .video import VideoWriter, open_video

    cfg = config or VideoConfig()
    out = Path(out)
    stream = stream or sys.stderr
    src = open_video(source, fps=fps, max_frames=max_frames, start=start, step=step)
    live = src.kind == "camera"
    if live and cfg.smoothing == "offline":
        src.close()
        raise ValueError("offline smoothing needs every frame first; a live camera takes smoothing 'causal' or 'none'")
    if live and max_frames is None:
        src.close()
        raise ValueError("a camera runs until max_frames frames are read; give max_frames (--max-frames N)")
    out.mkdir(parents=True, exist_ok=True)
    kept: list = []
    total = src.num_frames if src.num_frames is not None else (max_frames or 0)
    bar = ProgressBar(max(total, 1), stream=stream, enabled=progress, label="video", unit="frames")

    def frames():
        for f in src:
            if live:
                kept.append(f)
            yield f

    def tick(done: int, hands: int) -> None:
        bar.advance(1, f"frame {done}: {hands} hand(s)")

    t0 = time.perf_counter()
    rate = src.fps / (1 if live else step)  # the rate of the frames read (every step-th of the file's)
    with src:
        res = reconstruct_video(frames(), K=K, config=cfg, fps=rate, progress=tick, detector=detector)
    bar.close()
    t_rec = time.perf_counter() - t0
    doc = res.to_dict()
    doc["source"] = {"kind": src.kind, "name": src.name, "start": start, "step": step}
    atomic_write_json(out / "tracks.json", doc)
    fdir = out / "frames"
    fdir.mkdir(exist_ok=True)
    width = max(4, len(str(res.num_frames - 1)))
    for i, hands in enumerate(_frame_records(res)):
        atomic_write_json(fdir / f"frame_{i:0{width}d}.json", {"frame": i, "source_frame": start + i * step if not live else i,
                                                           "time_s": i / res.fps, "hands": hands})
    files = {"tracks": str(out / "tracks.json"), "frames": str(fdir)}

    verts = {tr.track_id: tr.vertices() for tr in res.tracks}
    strip = []
    if overlay:
        every = max(1, res.num_frames // 6)
        with VideoWriter(out / "overlay.mp4", res.fps) as w:
            again = kept if live else open_video(source, fps=fps, max_frames=max_frames, start=start, step=step)
            for i, f in enumerate(again):
                img = draw_video_frame(f.rgb, res, i, verts)
                w.write(img)
                if i % every == 0 and len(strip) < 6:
                    strip.append((i, img))
            if not live:
                again.close()
        files["overlay"] = str(out / "overlay.mp4")
    if exports:
        for tr in res.tracks:
            pose, trans = _dense(tr)
            m = hand_model(tr.side)
            base = out / f"track{tr.track_id}_{tr.side}"
            write_hand_bvh(base.with_suffix(".bvh"), m, torch.as_tensor(pose, dtype=torch.float32),
                           torch.as_tensor(tr.shape, dtype=torch.float32), torch.as_tensor(trans, dtype=torch.float32), fps=res.fps)
            write_hand_gltf(base.with_suffix(".glb"), m, torch.as_tensor(pose, dtype=torch.float32),
                            torch.as_tensor(tr.shape, dtype=torch.float32), torch.as_tensor(trans, dtype=torch.float32), fps=res.fps)
        files["exports"] = [str(out / f"track{t.track_id}_{t.side}{s}") for t in res.tracks for s in (".bvh", ".glb")]
    det_frames = int((res.detections_per_frame > 0).sum())
    summary = {
        "source": doc["source"], "frames": res.num_frames, "fps": res.fps, "image_size": list(res.size),
        "smoothing": res.smoothing, "frames_with_hand": det_frames, "tracks": len(res.tracks),
        "track_lengths": {t.track_id: len(t) for t in res.tracks},
        "sides": {t.track_id: t.side for t in res.tracks},
        "duplicates_dropped": res.duplicates_dropped,
        "processing_fps": res.num_frames / max(res.timings["total"], 1e-9),
        "timings_s": {k: round(v, 3) for k, v in res.timings.items()}, "seconds": round(t_rec, 3),
        "mean_jitter_mm_per_frame2": {t.track_id: (float(np.nanmean(jitter_per_frame(t))) if np.isfinite(jitter_per_frame(t)).any() else None)
                                      for t in res.tracks},
        "files": files,
    }
    if report:
        from ..report.html import Image, Row, Section, Table, Text, write_report

        fig = _jitter_figure(res, out / "jitter.png")
        rows = [["frames", res.num_frames], ["frames with a hand", det_frames], ["tracks", len(res.tracks)],
                ["smoothing", res.smoothing], ["processing", f"{summary['processing_fps']:.1f} frames/s"],
                ["duplicates dropped", res.duplicates_dropped]]
        trows = [[t.track_id, t.side, int(t.frames[0]), int(t.frames[-1]), int(t.detected.sum()),
                  summary["mean_jitter_mm_per_frame2"][t.track_id],
                  float(np.nanmean(t.reprojection_px)) if np.isfinite(t.reprojection_px).any() else None] for t in res.tracks]
        sections = [Section("Video", [Table(rows, header=["", "value"])]),
                    Section("Tracks", [Table(trows, header=["track", "side", "first", "last", "detected frames",
                                                            "jitter mm/frame²", "reprojection px"])])]
        if fig is not None:
            sections.append(Section("Jitter", [Image(str(fig), "mean joint acceleration per frame, per track")]))
        if strip:
            sections.append(Section("Frames", [Row([Image(img, f"frame {i}", width=320) for i, img in strip])]))
        sections.append(Section("Files", [Text(", ".join(Path(v).name if isinstance(v, str) else f"{len(v)} exports"
                                                         for v in files.values()))]))
        write_report(out / "report.html", sections, title="hoikit predict hand: video",
                     subtitle=f"{src.name}, {res.num_frames} frames", parts=False)
        files["report"] = str(out / "report.html")
    atomic_write_json(out / "summary.json", summary)
    return summary
