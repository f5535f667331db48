"""Hands tracked across video frames: stable identities, one handedness per track, no duplicates.

A per-frame detector (MediaPipe Hands here) gives each frame's hands with no memory: its hands
come in any order, a hand seen twice (two crops, a partial hand on the fingers of another) gives
two detections, and the left / right label flips on frames where the hand is seen edge-on or
mirrored. :class:`HandTracker` turns those detections into tracks:

- **Association**: each live track predicts its keypoints with a constant-velocity model; the cost
  of giving detection ``d`` to track ``k`` is the median distance of their 21 keypoints over the
  track's hand size (the longer side of its keypoint box). The assignment minimising the summed
  cost (Hungarian algorithm, ``scipy.optimize.linear_sum_assignment``) is kept where the cost is
  below :attr:`TrackerConfig.max_cost`; the cost ignores the detector's side label, so a flipped
  label does not break a track.
- **Duplicates**: before association, detections whose keypoints lie within
  :attr:`TrackerConfig.duplicate_cost` of a better-scored detection of the same frame are dropped.
- **Handedness**: each track sums the log-odds of its detections' side labels
  (``log(p / (1 - p))`` for the label's confidence ``p``, signed by the label) and takes the sign:
  one side per track, decided by all its frames so far and stable against single flipped frames.
- **Lifetime**: a track unmatched for more than :attr:`TrackerConfig.max_missed` frames ends;
  unmatched detections start new tracks.

Pure Python / NumPy state; the keypoints are those of :class:`hoikit.detect.HandDetection`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .mediapipe_hands import HandDetection

__all__ = ["TrackerConfig", "Track", "TrackedDetection", "HandTracker", "keypoint_cost"]


@dataclass
class TrackerConfig:
    """Settings of :class:`HandTracker`."""

    max_cost: float = 0.6
    """Largest association cost (median keypoint distance over hand size) of a match."""
    duplicate_cost: float = 0.15
    """Detections of one frame closer than this (same measure) are one hand: the better-scored stays."""
    max_missed: int = 15
    """Frames a track lives on without a detection."""
    velocity_decay: float = 0.5
    """Fraction of the last velocity kept per missed frame in the prediction."""
    max_log_odds: float = 4.0
    """Cap on one frame's handedness vote (a label of confidence p votes log(p / (1 - p)))."""

    def __post_init__(self):
        for name in ("max_cost", "duplicate_cost", "max_log_odds"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"TrackerConfig.{name} must be a positive number, got {v!r}")
        if not isinstance(self.max_missed, int) or self.max_missed < 0:
            raise ValueError(f"TrackerConfig.max_missed must be an int >= 0, got {self.max_missed!r}")
        if not 0.0 <= self.velocity_decay <= 1.0:
            raise ValueError(f"TrackerConfig.velocity_decay must be in [0, 1], got {self.velocity_decay!r}")


def _size(kp: np.ndarray) -> float:
    """Longer side of the keypoint box, pixels (at least 1)."""
    return max(float(np.ptp(kp, axis=0).max()), 1.0)


def keypoint_cost(a: np.ndarray, b: np.ndarray, size: float | None = None) -> float:
    """Median distance of two (21, 2) keypoint sets over ``size`` (default: ``a``'s box size)."""
    s = _size(a) if size is None else max(float(size), 1.0)
    return float(np.median(np.linalg.norm(a - b, axis=-1))) / s


@dataclass
class Track:
    """One tracked hand.

    Attributes:
        track_id: stable identity, 0, 1, ... in order of appearance.
        keypoints: (21, 2) float64 last matched keypoints, pixels.
        velocity: (21, 2) float64 pixels per frame.
        side_log_odds: summed handedness votes (> 0: right).
        first_frame, last_frame: frames of its first and last match.
        hits: matched frames. missed: frames since the last match.
    """

    track_id: int
    keypoints: np.ndarray
    velocity: np.ndarray
    side_log_odds: float
    first_frame: int
    last_frame: int
    hits: int = 1
    missed: int = 0

    @property
    def side(self) -> str:
        """The track's side: the sign of its summed votes (ties: right)."""
        return "right" if self.side_log_odds >= 0 else "left"

    def predict(self, decay: float) -> np.ndarray:
        """(21, 2) keypoints expected in the next frame (constant velocity, damped while missed)."""
        k = sum(decay ** i for i in range(self.missed + 1))
        return self.keypoints + self.velocity * k

    def box(self, decay: float = 0.5) -> tuple[float, float, float, float]:
        """(x, y, w, h) box of the predicted keypoints, pixels."""
        p = self.predict(decay)
        lo, hi = p.min(0), p.max(0)
        return float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1])


@dataclass
class TrackedDetection:
    """A detection given to a track: ``side`` is the track's side, ``detection.side`` the label of this frame."""

    track_id: int
    side: str
    detection: HandDetection
    new: bool = False


@dataclass
class HandTracker:
    """Associates each frame's detections with tracks (module doc). Call :meth:`update` once per frame."""

    config: TrackerConfig = field(default_factory=TrackerConfig)
    tracks: list[Track] = field(default_factory=list)
    ended: list[Track] = field(default_factory=list)
    frame: int = -1
    next_id: int = 0
    duplicates_dropped: int = 0

    def _vote(self, d: HandDetection) -> float:
        p = min(max(float(d.handedness_score), 1e-6), 1 - 1e-6)
        v = min(math.log(p / (1 - p)), self.config.max_log_odds)
        return v if d.side == "right" else -v

    def dedupe(self, detections: list[HandDetection]) -> list[HandDetection]:
        """Drop detections on top of a better-scored one (same hand seen twice); best first."""
        keep: list[HandDetection] = []
        for d in sorted(detections, key=lambda d: -(d.score + d.handedness_score)):
            kp = d.keypoints_2d.double().numpy()
            if any(keypoint_cost(k.keypoints_2d.double().numpy(), kp) < self.config.duplicate_cost for k in keep):
                self.duplicates_dropped += 1
                continue
            keep.append(d)
        return keep

    def live(self) -> list[Track]:
        """Tracks alive after the last update."""
        return list(self.tracks)

    def update(self, detections: list[HandDetection], frame: int | None = None) -> list[TrackedDetection]:
        """Give this frame's detections to tracks.

        Args:
            detections: the frame's :class:`HandDetection` list (any order, duplicates allowed).
            frame: frame index (default: the previous one + 1); must increase.

        Returns:
            One :class:`TrackedDetection` per kept detection, in track-id order.
        """
        from scipy.optimize import linear_sum_assignment

        frame = self.frame + 1 if frame is None else int(frame)
        if frame <= self.frame:
            raise ValueError(f"frame indices must increase: got {frame} after {self.frame}")
        self.frame = frame
        dets = self.dedupe(list(detections))
        kps = [d.keypoints_2d.double().numpy() for d in dets]
        cfg = self.config
        matched: dict[int, int] = {}
        if self.tracks and dets:
            C = np.full((len(self.tracks), len(dets)), np.inf)
            for i, t in enumerate(self.tracks):
                pred, s = t.predict(cfg.velocity_decay), _size(t.keypoints)
                for j, kp in enumerate(kps):
                    C[i, j] = keypoint_cost(pred, kp, s)
            finite = np.where(np.isfinite(C), C, 1e9)
            rows, cols = linear_sum_assignment(finite)
            matched = {int(j): int(i) for i, j in zip(rows, cols) if C[i, j] <= cfg.max_cost}
        out: list[TrackedDetection] = []
        hit = set()
        for j, d in enumerate(dets):
            if j in matched:
                t = self.tracks[matched[j]]
                steps = t.missed + 1
                t.velocity = (kps[j] - t.keypoints) / steps
                t.keypoints, t.last_frame, t.missed = kps[j], frame, 0
                t.hits += 1
                t.side_log_odds += self._vote(d)
                hit.add(id(t))
                out.append(TrackedDetection(t.track_id, t.side, d))
            else:
                t = Track(self.next_id, kps[j], np.zeros_like(kps[j]), self._vote(d), frame, frame)
                self.next_id += 1
                self.tracks.append(t)
                hit.add(id(t))
                out.append(TrackedDetection(t.track_id, t.side, d, new=True))
        alive = []
        for t in self.tracks:
            if id(t) not in hit:
                t.missed += 1
            (alive if t.missed <= cfg.max_missed else self.ended).append(t)
        self.tracks = alive
        return sorted(out, key=lambda o: o.track_id)
