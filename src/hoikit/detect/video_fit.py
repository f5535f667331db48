"""3D hands from video: detection per frame, tracking, one shape per track, temporal smoothing.

:func:`reconstruct_video` runs, for each frame, MediaPipe Hands on the full frame and, for every
live track it did not find, on crops around the track's predicted box (the crops of
:func:`hoikit.detect.detection_attempts` with a box); :class:`hoikit.detect.HandTracker` gives
the hands stable identities and one side each; then every tracked hand is fitted with
:func:`hoikit.detect.fit_hands` in one of three modes (:attr:`VideoConfig.smoothing`):

- ``"none"``: every frame fitted on its own, as ``predict hand`` fits a photo (shape free,
  15 iterations from the world-landmark initialisation). The per-frame baseline.
- ``"causal"`` (live input): the keypoints and world landmarks of each track pass through a 1€
  filter (Casiez et al., CHI 2012) before the fit; each frame's fit starts from the track's previous
  fit (:attr:`VideoConfig.steps_tracked` iterations); the track's shape is the mean of its first
  :attr:`VideoConfig.shape_frames` fits and fixed from then on. Uses only past frames.
- ``"offline"`` (files): each track is first fitted frame by frame; its shape is the mean of those
  fits; then its poses and translations over all frames of its span are refined jointly by a
  windowed Gauss-Newton fit of the per-frame energy plus a smoothness term on the joints'
  accelerations,

      E = sum_t E_t(theta_t, t_t)  +  w_s sum_t mean_j |J_{t-1,j} - 2 J_{t,j} + J_{t+1,j}|^2  (mm^2),

  in the way the video stage of Qu et al. (ICCV 2023) adds a temporal smoothness loss to its
  per-frame fitting losses (Levenberg-Marquardt over windows of :attr:`VideoConfig.window`
  frames, forward-difference Jacobians). Frames where the detector lost the hand for at most
  :attr:`VideoConfig.max_fill` frames keep the priors and the smoothness term only, so the fit
  carries the hand through them; a longer loss splits the track into pieces fitted apart.

Everything is in the camera frame (metres, pixels), the camera fixed over the video.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Iterable

import numpy as np
import torch
from torch import Tensor

from ..geometry.camera import project
from .mediapipe_hands import Attempt, HandDetection, detect_hands, detection_attempts
from .reconstruct import (
    _DIR_BONES, ReconstructConfig, _energy_residual, _joints_model, _one_thread, _world_in_camera, as_intrinsics,
    fit_hands, hand_model,
)
from .smoothing import OneEuroFilter
from .tracking import HandTracker, TrackerConfig, keypoint_cost

__all__ = ["VideoConfig", "HandTrack", "VideoHands", "reconstruct_video", "smooth_track", "SMOOTHING_MODES"]

SMOOTHING_MODES = ("none", "causal", "offline")


@dataclass
class VideoConfig:
    """Settings of :func:`reconstruct_video`. Defaults chosen on validation sequences of the
    ``sequence`` preset (``benchmarks/bm_video.py``)."""

    smoothing: str = "causal"
    """"none", "causal" or "offline" (module doc)."""
    max_hands: int = 2
    """At most this many hands per frame."""
    min_confidence: float = 0.5
    """Palm-detector threshold of the full-frame attempt."""
    redetect: bool = True
    """Try crops around the predicted box of each live track the full frame missed."""
    steps_tracked: int = 3
    """LM iterations of a causal fit started from the track's previous fit."""
    shape_frames: int = 10
    """Causal: a track's shape is the mean of its first this many fits, then fixed."""
    min_cutoff: float = 1.0
    """1€ filter cut-off at zero speed, Hz (causal)."""
    beta: float = 0.02
    """1€ filter speed coefficient, per pixel/s of the keypoints (world landmarks: per 0.002 m/s) (causal)."""
    smooth_weight: float = 0.5
    """w_s of the offline fit, per mm^2 of mean squared joint acceleration (frames^-2)."""
    smooth_steps: int = 4
    """Gauss-Newton iterations of the offline fit per window."""
    window: int = 24
    """Frames per window of the offline fit (consecutive windows share two frames)."""
    max_fill: int = 6
    """Offline: the longest run of lost frames the fit carries a track through; a longer gap splits
    the track's span into pieces fitted apart, and its frames get no hand."""
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    reconstruct: ReconstructConfig = field(default_factory=ReconstructConfig)

    def __post_init__(self):
        if self.smoothing not in SMOOTHING_MODES:
            raise ValueError(f"smoothing must be one of {', '.join(SMOOTHING_MODES)}, got {self.smoothing!r}")
        if not isinstance(self.max_fill, int) or self.max_fill < 0:
            raise ValueError(f"VideoConfig.max_fill must be an int >= 0, got {self.max_fill!r}")
        for name in ("max_hands", "steps_tracked", "shape_frames", "smooth_steps"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"VideoConfig.{name} must be an int >= 1, got {v!r}")
        if not isinstance(self.window, int) or self.window < 4:
            raise ValueError(f"VideoConfig.window must be an int >= 4, got {self.window!r}")
        for name in ("min_cutoff", "smooth_weight"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"VideoConfig.{name} must be a positive number, got {v!r}")
        if not (np.isfinite(self.beta) and self.beta >= 0):
            raise ValueError(f"VideoConfig.beta must be a number >= 0, got {self.beta!r}")


@dataclass
class HandTrack:
    """One tracked hand over the frames where it has a fit.

    Attributes:
        track_id: the tracker's identity. side: "right" or "left" (the track's vote).
        frames: (T,) int frame indices, increasing.
        detected: (T,) bool, False where the offline fit carried the hand through a lost frame.
        keypoints_2d: (T, 21, 2) detected keypoints, pixels (NaN where not detected).
        pose: (T, 48) axis-angle. shape: (S,) one shape. trans: (T, 3) metres.
        joints_3d: (T, 21, 3) camera frame, metres. joints_2d: (T, 21, 2) their projection, pixels.
        reprojection_px: (T,) mean distance of joints_2d to the detected keypoints (NaN where not detected).
    """

    track_id: int
    side: str
    frames: np.ndarray
    detected: np.ndarray
    keypoints_2d: np.ndarray
    pose: np.ndarray
    shape: np.ndarray
    trans: np.ndarray
    joints_3d: np.ndarray
    joints_2d: np.ndarray
    reprojection_px: np.ndarray

    def __len__(self) -> int:
        return len(self.frames)

    def vertices(self) -> np.ndarray:
        """(T, V, 3) float32 mesh vertices, camera frame, metres."""
        m = hand_model(self.side)
        with torch.no_grad():
            out = m(torch.as_tensor(self.pose, dtype=torch.float32),
                    torch.as_tensor(self.shape, dtype=torch.float32)[None].expand(len(self), -1),
                    torch.as_tensor(self.trans, dtype=torch.float32))
        return out.vertices.numpy()

    def to_dict(self) -> dict:
        """JSON-ready record (NaN as None)."""
        def arr(a):
            a = np.asarray(a, dtype=np.float64)
            return np.where(np.isfinite(a), a, np.nan).round(6).tolist()
        kp = [None if not d else k for d, k in zip(self.detected, arr(self.keypoints_2d))]
        rp = [None if not np.isfinite(r) else round(float(r), 4) for r in self.reprojection_px]
        return {"track_id": self.track_id, "side": self.side, "frames": self.frames.tolist(),
                "detected": self.detected.tolist(), "keypoints_2d": kp, "pose": arr(self.pose),
                "shape": arr(self.shape), "trans": arr(self.trans), "joints_3d": arr(self.joints_3d),
                "joints_2d": arr(self.joints_2d), "reprojection_px": rp}


@dataclass
class VideoHands:
    """Result of :func:`reconstruct_video`.

    Attributes:
        tracks: the :class:`HandTrack` list, by id. num_frames: frames read. fps: frame rate.
        size: (H, W). K: (3, 3) intrinsics used. smoothing: the mode.
        timings: seconds spent per stage ("read", "detect", "fit", "smooth") and "total".
        duplicates_dropped: detections the tracker dropped as repeats of a hand.
        detections_per_frame: (num_frames,) hands the detector found in each frame.
    """

    tracks: list[HandTrack]
    num_frames: int
    fps: float
    size: tuple[int, int]
    K: np.ndarray
    smoothing: str
    timings: dict
    duplicates_dropped: int
    detections_per_frame: np.ndarray

    def in_frame(self, i: int) -> list[tuple[HandTrack, int]]:
        """(track, row) of every hand with a fit in frame ``i``."""
        out = []
        for t in self.tracks:
            k = np.searchsorted(t.frames, i)
            if k < len(t.frames) and t.frames[k] == i:
                out.append((t, int(k)))
        return out

    def to_dict(self) -> dict:
        """The tracks file: every track's per-frame joints, pose, shape and translation."""
        return {"format": "hoikit.video_hands", "version": 1, "num_frames": self.num_frames, "fps": self.fps,
                "image_size": list(self.size), "K": np.asarray(self.K).tolist(), "smoothing": self.smoothing,
                "timings_s": {k: round(v, 4) for k, v in self.timings.items()},
                "duplicates_dropped": self.duplicates_dropped,
                "detections_per_frame": self.detections_per_frame.tolist(),
                "units": {"joints_2d": "px", "joints_3d": "m (camera frame, OpenCV axes)", "trans": "m",
                          "pose": "rad (axis-angle, MANO layout)"},
                "tracks": [t.to_dict() for t in self.tracks]}


# ----------------------------------------------------------------------------- per-track state
@dataclass
class _Obs:
    frame: int
    kp: np.ndarray          # (21, 2) as detected
    world: np.ndarray       # (21, 3)
    kp_f: np.ndarray        # filtered (causal) or as detected
    world_f: np.ndarray
    pose: np.ndarray | None = None
    shape: np.ndarray | None = None
    trans: np.ndarray | None = None


@dataclass
class _TrackState:
    track_id: int
    side: str
    obs: list[_Obs] = field(default_factory=list)
    kp_filter: OneEuroFilter | None = None
    world_filter: OneEuroFilter | None = None
    fixed_shape: np.ndarray | None = None


def _frame_of(item, i: int, fps: float):
    if hasattr(item, "rgb"):
        return int(getattr(item, "index", i)), float(getattr(item, "time_s", i / fps)), item.rgb
    return i, i / fps, item


def _detect(rgb: np.ndarray, tracker: HandTracker, cfg: VideoConfig) -> list[HandDetection]:
    H, W = rgb.shape[:2]
    full = [Attempt("full", (0.0, 0.0, float(W), float(H)), False, cfg.min_confidence)]
    dets = list(detect_hands(rgb, max_hands=cfg.max_hands, min_confidence=cfg.min_confidence, attempts=full))
    if not cfg.redetect:
        return dets
    for t in tracker.live():
        pred = t.predict(tracker.config.velocity_decay)
        if any(keypoint_cost(pred, d.keypoints_2d.double().numpy(), float(np.ptp(t.keypoints, 0).max())) <= tracker.config.max_cost
               for d in dets):
            continue
        x, y, w, h = t.box(tracker.config.velocity_decay)
        if w < 4 or h < 4 or x + w <= 0 or y + h <= 0 or x >= W or y >= H:
            continue
        crops = [a for a in detection_attempts((H, W), (x, y, w, h), cfg.min_confidence) if a.name in ("bbox1.5", "bbox2.2")]
        dets += list(detect_hands(rgb, max_hands=1, min_confidence=cfg.min_confidence, attempts=crops))
    return dets


def _fit_one(side: str, kp: np.ndarray, world: np.ndarray, K: Tensor, cfg: VideoConfig, init=None, fixed_shape=None,
             steps=None):
    m = hand_model(side)
    f = fit_hands(m, torch.as_tensor(kp, dtype=torch.float64)[None], torch.as_tensor(world, dtype=torch.float64)[None],
                  K[None].double(), cfg.reconstruct,
                  init=None if init is None else tuple(torch.as_tensor(a, dtype=torch.float64)[None] for a in init),
                  fixed_shape=None if fixed_shape is None else torch.as_tensor(fixed_shape, dtype=torch.float64),
                  steps=steps)
    return f.pose[0].double().numpy(), f.shape[0].double().numpy(), f.trans[0].double().numpy()


def reconstruct_video(
    frames: Iterable,
    K=None,
    config: VideoConfig | None = None,
    fps: float = 30.0,
    progress: Callable[[int, int], None] | None = None,
    detector: Callable[[np.ndarray, HandTracker], list[HandDetection]] | None = None,
) -> VideoHands:
    """Detect, track and fit the hands of a video (module doc).

    Args:
        frames: an iterable of (H, W, 3) uint8 RGB frames, or of objects with ``rgb``, ``index``
            and ``time_s`` (:class:`hoikit.detect.video.Frame`); every frame the same size.
        K: (3, 3) intrinsics or (fx, fy, cx, cy), pixels; default from ``config.reconstruct.fov_deg``.
        config: :class:`VideoConfig`.
        fps: frame rate of plain arrays (timestamps ``index / fps``).
        progress: called as ``progress(frames_done, hands_in_frame)`` after each frame.
        detector: ``detector(rgb (H, W, 3) uint8, tracker) -> list[HandDetection]``, called once
            per frame in order (``tracker.live()`` holds the tracks so far); default: MediaPipe
            on the full frame and on crops around the tracks it missed (module doc).

    Returns:
        :class:`VideoHands`.

    Raises:
        ValueError: frames of different sizes, a bad K, no frames.
    """
    cfg = config or VideoConfig()
    tracker = HandTracker(cfg.tracker)
    states: dict[int, _TrackState] = {}
    timings = {"read": 0.0, "detect": 0.0, "fit": 0.0, "smooth": 0.0}
    t_all = time.perf_counter()
    size = None
    Km = None
    n_det: list[int] = []
    n = 0
    it = iter(frames)
    while True:
        t0 = time.perf_counter()
        try:
            item = next(it)
        except StopIteration:
            break
        idx, ts, rgb = _frame_of(item, n, fps)
        rgb = np.ascontiguousarray(rgb)
        timings["read"] += time.perf_counter() - t0
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"frame {idx}: expected an (H, W, 3) uint8 RGB array, got {rgb.dtype} {rgb.shape}")
        if size is None:
            size = rgb.shape[:2]
            Km = as_intrinsics(K, size, cfg.reconstruct.fov_deg).double()
        elif rgb.shape[:2] != size:
            raise ValueError(f"frame {idx} is {rgb.shape[1]}x{rgb.shape[0]}, the video's first frame "
                             f"{size[1]}x{size[0]}: a video's frames must all have one size")
        t0 = time.perf_counter()
        dets = _detect(rgb, tracker, cfg) if detector is None else list(detector(rgb, tracker))
        tracked = tracker.update(dets, n)
        timings["detect"] += time.perf_counter() - t0
        n_det.append(len(tracked))
        t0 = time.perf_counter()
        for td in tracked:
            st = states.get(td.track_id)
            if st is None:
                st = states[td.track_id] = _TrackState(td.track_id, td.side)
            d = td.detection
            kp, world = d.keypoints_2d.double().numpy(), d.world_landmarks.double().numpy()
            ob = _Obs(n, kp, world, kp, world)
            if cfg.smoothing == "causal":
                if st.kp_filter is None or (st.obs and n - st.obs[-1].frame > 1):
                    st.kp_filter = OneEuroFilter(cfg.min_cutoff, cfg.beta)
                    st.world_filter = OneEuroFilter(cfg.min_cutoff, cfg.beta * 500.0)
                ob.kp_f, ob.world_f = st.kp_filter(kp, ts), st.world_filter(world, ts)
            side_changed = td.side != st.side
            st.side = td.side
            prev = next((o for o in reversed(st.obs) if o.pose is not None), None)
            if cfg.smoothing == "causal" and prev is not None and not side_changed:
                ob.pose, ob.shape, ob.trans = _fit_one(st.side, ob.kp_f, ob.world_f, Km, cfg, init=(prev.pose, prev.shape, prev.trans),
                                                       fixed_shape=st.fixed_shape, steps=cfg.steps_tracked)
            else:
                ob.pose, ob.shape, ob.trans = _fit_one(st.side, ob.kp_f, ob.world_f, Km, cfg,
                                                       fixed_shape=st.fixed_shape if cfg.smoothing == "causal" else None)
            st.obs.append(ob)
            if cfg.smoothing == "causal" and st.fixed_shape is None and len(st.obs) >= cfg.shape_frames:
                st.fixed_shape = np.mean([o.shape for o in st.obs], 0)
        timings["fit"] += time.perf_counter() - t0
        n += 1
        if progress is not None:
            progress(n, len(tracked))
    if size is None:
        raise ValueError("the video has no frames")
    t0 = time.perf_counter()
    tracks = []
    for tid in sorted(states):
        st = states[tid]
        if cfg.smoothing == "offline":
            tracks.append(_offline_track(st, Km, cfg))
        else:
            tracks.append(_frame_track(st, Km))
    timings["smooth"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_all
    return VideoHands(tracks=tracks, num_frames=n, fps=float(fps), size=tuple(size), K=Km.float().numpy(), smoothing=cfg.smoothing,
                      timings=timings, duplicates_dropped=tracker.duplicates_dropped,
                      detections_per_frame=np.asarray(n_det, dtype=np.int64))


def _posed(side: str, pose: np.ndarray, shape: np.ndarray, trans: np.ndarray, K: Tensor):
    m = hand_model(side)
    T = len(pose)
    shape = np.tile(shape, (T, 1)) if shape.ndim == 1 else shape
    with torch.no_grad():
        J = m(torch.tensor(pose, dtype=torch.float32), torch.tensor(shape, dtype=torch.float32),
              torch.tensor(trans, dtype=torch.float32)).joints.double()
        j2 = project(J, K.double()[None].expand(T, 3, 3))
    return J.numpy(), j2.numpy()


def _frame_track(st: _TrackState, K: Tensor) -> HandTrack:
    obs = st.obs
    pose = np.stack([o.pose for o in obs])
    shapes = np.stack([o.shape for o in obs])
    trans = np.stack([o.trans for o in obs])
    J, j2 = _posed(st.side, pose, shapes, trans, K)
    kp = np.stack([o.kp for o in obs])
    shape = st.fixed_shape if st.fixed_shape is not None else shapes.mean(0)
    return HandTrack(st.track_id, st.side, np.array([o.frame for o in obs]), np.ones(len(obs), bool), kp, pose, shape,
                     trans, J, j2, np.linalg.norm(j2 - kp, axis=-1).mean(-1))


def _offline_track(st: _TrackState, K: Tensor, cfg: VideoConfig) -> HandTrack:
    obs = st.obs
    shape = np.mean([o.shape for o in obs], 0)
    # pieces of the span: runs of frames whose gaps are at most max_fill frames long
    pieces, cur = [], [obs[0]]
    for o in obs[1:]:
        if o.frame - cur[-1].frame - 1 > cfg.max_fill:
            pieces.append(cur)
            cur = []
        cur.append(o)
    pieces.append(cur)
    parts = [_offline_piece(p, shape, st.side, K, cfg) for p in pieces]
    cat = lambda i: np.concatenate([p[i] for p in parts])  # noqa: E731
    frames, detected, kp, pose, trans = (cat(i) for i in range(5))
    J, j2 = _posed(st.side, pose, shape, trans, K)
    rep = np.where(detected, np.linalg.norm(j2 - np.nan_to_num(kp), axis=-1).mean(-1), np.nan)
    return HandTrack(st.track_id, st.side, frames, detected, kp, pose, shape, trans, J, j2, rep)


def _offline_piece(obs: list, shape: np.ndarray, side: str, K: Tensor, cfg: VideoConfig):
    """(frames, detected, keypoints (NaN where lost), pose, trans) of one gap-bounded piece, smoothed."""
    first, last = obs[0].frame, obs[-1].frame
    T = last - first + 1
    frames = np.arange(first, last + 1)
    detected = np.zeros(T, bool)
    kp = np.full((T, 21, 2), np.nan)
    world = np.zeros((T, 21, 3))
    pose = np.zeros((T, 48))
    trans = np.zeros((T, 3))
    for o in obs:
        k = o.frame - first
        detected[k], kp[k], world[k], pose[k], trans[k] = True, o.kp, o.world, o.pose, o.trans
    # frames the detector lost: start from the neighbouring detected frames, linearly interpolated
    idx = np.flatnonzero(detected)
    kp_data = kp.copy()  # their data terms are switched off; any finite placeholder does
    for a in np.flatnonzero(~detected):
        j = np.searchsorted(idx, a)
        lo, hi = idx[j - 1], idx[j]
        f = (a - lo) / (hi - lo)
        pose[a] = (1 - f) * pose[lo] + f * pose[hi]
        trans[a] = (1 - f) * trans[lo] + f * trans[hi]
        world[a] = (1 - f) * world[lo] + f * world[hi]
        kp_data[a] = (1 - f) * kp[lo] + f * kp[hi]
    pose, trans = smooth_track(side, kp_data, world, detected, pose, shape, trans, K, cfg)
    return frames, detected, kp, pose, trans


def smooth_track(
    side: str,
    keypoints_2d: np.ndarray,
    world_landmarks: np.ndarray,
    detected: np.ndarray,
    pose: np.ndarray,
    shape: np.ndarray,
    trans: np.ndarray,
    K,
    config: VideoConfig | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The offline fit of one track (module doc): per-frame energies plus the acceleration term.

    Args:
        side: "right" or "left".
        keypoints_2d: (T, 21, 2) pixels (any finite values where not ``detected``).
        world_landmarks: (T, 21, 3) metres, root-relative.
        detected: (T,) bool; frames without a detection keep the priors and the smoothness term only.
        pose: (T, 48), shape: (S,), trans: (T, 3): the starting point (the per-frame fits); the
            shape stays fixed.
        K: (3, 3) intrinsics.
        config: :class:`VideoConfig` (``smooth_weight``, ``smooth_steps``, ``window``, ``reconstruct``).

    Returns:
        (pose (T, 48), trans (T, 3)) float64.
    """
    cfg = config or VideoConfig()
    T = len(pose)
    if T < 3:
        return np.asarray(pose, np.float64), np.asarray(trans, np.float64)
    with _one_thread():
        return _smooth(side, keypoints_2d, world_landmarks, detected, pose, shape, trans, K, cfg)


def _smooth(side, keypoints_2d, world_landmarks, detected, pose, shape, trans, K, cfg):
    dt = torch.float64
    model = hand_model(side)
    m = _joints_model(model, dt)
    S = model.num_betas
    T = len(pose)
    Kt = as_intrinsics(K, (1, 1)).to(dt) if not isinstance(K, Tensor) else K.to(dt)
    uv_all = torch.as_tensor(keypoints_2d, dtype=dt)
    W_all = _world_in_camera(torch.as_tensor(world_landmarks, dtype=dt), uv_all, Kt.expand(T, 3, 3), cfg.reconstruct)
    det_all = torch.as_tensor(np.asarray(detected, bool))
    n_data = 42 + 3 * len(_DIR_BONES) + 1
    shape_t = torch.as_tensor(shape, dtype=dt).reshape(1, S)
    x = torch.cat([torch.as_tensor(pose, dtype=dt), torch.as_tensor(trans, dtype=dt)], 1).clone()
    ws = cfg.smooth_weight ** 0.5 * 1000.0 / 21 ** 0.5  # residual in mm, mean over the joints

    def make(lo: int, hi: int):
        n = hi - lo
        uv, W = uv_all[lo:hi], W_all[lo:hi]
        res = _energy_residual(m, uv, W, Kt.expand(n, 3, 3).contiguous(), cfg.reconstruct)
        dmask = det_all[lo:hi].to(dt)

        def full(xw: Tensor) -> tuple[Tensor, Tensor]:
            k = xw.shape[0] // n
            sh = shape_t.expand(xw.shape[0], S)
            xx = torch.cat([xw[:, :48], sh, xw[:, 48:]], 1)
            r = res(xx)
            col = torch.ones_like(r)
            col[:, :n_data] = dmask.repeat_interleave(k)[:, None]
            J = m(xw[:, :48], sh, xw[:, 48:]).joints.reshape(xw.shape[0], 63)
            return r * col, J

        return full

    step = cfg.window - 2
    lo = 0
    while lo < T - 2:
        hi = min(lo + cfg.window, T)
        fixed = 2 if lo > 0 else 0  # the previous window's last two frames stay where they are
        x[lo:hi] = _gauss_newton_window(make(lo, hi), x[lo:hi].clone(), fixed, ws, cfg.smooth_steps)
        if hi == T:
            break
        lo += step
    return x[:, :48].numpy(), x[:, 48:].numpy()


def _gauss_newton_window(fn, x: Tensor, fixed: int, ws: float, steps: int, h: float = 1e-6) -> Tensor:
    """Levenberg-Marquardt on sum_t |r_t(x_t)|^2 + |ws (J_{t-1} - 2 J_t + J_{t+1})|^2 for one window.

    ``fn(x (N, P)) -> (r (N, R), J (N, 63))`` evaluates rows grouped per frame; the Jacobians come
    from forward differences, one batched call per iteration. The first ``fixed`` frames stay."""
    n, P = x.shape
    dt = x.dtype
    eye = torch.eye(P, dtype=dt)
    D = torch.zeros(n - 2, n, dtype=dt)
    for k in range(n - 2):
        D[k, k], D[k, k + 1], D[k, k + 2] = 1.0, -2.0, 1.0
    D = D * ws

    def cost(r, J):
        return float((r * r).sum() + ((D @ J) ** 2).sum())

    r, J = fn(x)
    c = cost(r, J)
    lam = 1e-3
    free = torch.ones(n, dtype=torch.bool)
    free[:fixed] = False
    for _ in range(steps):
        xp = (x[:, None, :] + h * eye[None]).reshape(n * P, P)
        rp, Jp = fn(xp)
        Ar = (rp.view(n, P, -1) - r[:, None]) / h            # (n, P, R): d r_t / d x_t, transposed
        AJ = (Jp.view(n, P, 63) - J[:, None]) / h            # (n, P, 63)
        H = torch.zeros(n * P, n * P, dtype=dt)
        g = torch.zeros(n * P, dtype=dt)
        for t in range(n):
            H[t * P:(t + 1) * P, t * P:(t + 1) * P] += Ar[t] @ Ar[t].T
            g[t * P:(t + 1) * P] += Ar[t] @ r[t]
        # smoothness rows: s = D J (n-2, 63); ds/dx_t = D[:, t] AJ[t]^T
        G = torch.zeros((n - 2) * 63, n * P, dtype=dt)
        for t in range(n):
            G[:, t * P:(t + 1) * P] = torch.kron(D[:, t:t + 1].contiguous(), AJ[t].T.contiguous())
        s = (D @ J).reshape(-1)
        H += G.T @ G
        g += G.T @ s
        sel = free.repeat_interleave(P)
        Hf, gf = H[sel][:, sel], g[sel]
        dH = torch.diagonal(Hf)
        while True:
            A = Hf + lam * torch.diag(dH + 1e-6)
            dx = torch.zeros(n * P, dtype=dt)
            dx[sel] = torch.linalg.solve(A, -gf)
            cand = x + dx.view(n, P)
            rc, Jc = fn(cand)
            cc = cost(rc, Jc)
            if cc < c:
                x, r, J, c = cand, rc, Jc, cc
                lam = max(lam * 0.3, 1e-7)
                break
            lam *= 10.0
            if lam > 1e6:
                return x
    return x
