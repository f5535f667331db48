"""2D hand keypoints, metric world landmarks and handedness from MediaPipe Hands, with retries.

MediaPipe Hands (Zhang et al., "MediaPipe Hands: On-device Real-time Hand Tracking", CVPR
Workshops 2020): a palm detector proposes hand boxes, a landmark network regresses 21 keypoints
per box (image coordinates, plus "world" coordinates in metres about the hand's approximate
geometric centre) and a handedness label. ``mediapipe==0.10.14`` ships both models in its wheel
(``mediapipe.solutions.hands``), so this runs offline; it is the optional extra
``pip install 'hoikit[mediapipe]'``.

Facts this module relies on (tests in ``tests/detect/``):

* MediaPipe's 21 landmarks come in hoikit's keypoint order (wrist; thumb CMC, MCP, IP, tip; index
  MCP, PIP, DIP, tip; middle; ring; pinky = little), the OpenPose / FreiHAND order
  (``hoikit.hand.joints.KEYPOINT_ORDERS["mediapipe"]`` is the identity; checked against
  ``mediapipe.solutions.hands.HandLandmark``).
* Normalised landmark coordinates are divided by the processed image's width and height, 0 and 1
  at its edges, so the OpenCV pixel-centre coordinate of hoikit is ``u = x W - 0.5`` (consistent
  with mirrored photos: ``u + u_mirror - (W - 1)`` averages -0.3 px over the development crops,
  where a centre-based reading would give +-1 px).
* Handedness: MediaPipe labels hands *assuming a mirrored (selfie) image* (its documentation); on an
  ordinary, unmirrored photo its "Left" is the person's right hand. :attr:`HandDetection.side` is
  the true side of the hand in the photo given to :func:`detect_hands` (label swapped for an
  unmirrored view, kept for an attempt that mirrored the image itself).
* World landmarks are in metres about the hand's centre, axes aligned with the camera (x right,
  y down, z away from the camera, as OpenCV; their x-y rotation to the 2D keypoints is within a few
  degrees on the crops); a mirrored view negates x. Their chirality follows the handedness label.

Robustness: the detector is run on a schedule of *attempts* (:func:`detection_attempts`): the
image as is, then with context padding (the palm detector misses hands that fill or leave a crop),
mirrored, at a lower detection threshold, and, for large photos, on overlapping tiles; with a
``bbox``, square crops around the box at several context scales come first. The first attempt that
finds a hand wins and is recorded in :attr:`HandDetection.attempt`. No hand is an empty result,
never an exception; its :attr:`Detections.attempts` lists what was tried.
"""

from __future__ import annotations

import contextlib
import os
import threading
import warnings
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from .image import as_rgb_array

__all__ = [
    "HandDetection", "Detections", "Attempt", "detect_hands", "detection_attempts",
    "MediaPipeUnavailable", "require_mediapipe", "mediapipe_available", "MEDIAPIPE_VERSION", "INSTALL_HINT",
    "PALM_KEYPOINTS",
]

#: The MediaPipe release whose wheel carries the hand models (newer ones ship none).
MEDIAPIPE_VERSION = "0.10.14"
#: What to run when MediaPipe is missing.
INSTALL_HINT = f"pip install 'hoikit[mediapipe]'  (or: pip install mediapipe=={MEDIAPIPE_VERSION})"
#: Wrist and the five finger roots: keypoints that move with the palm.
PALM_KEYPOINTS = (0, 1, 5, 9, 13, 17)


class MediaPipeUnavailable(ImportError):
    """MediaPipe (the optional extra ``hoikit[mediapipe]``) is not installed or does not import."""


def require_mediapipe():
    """Import and return ``mediapipe``; raise :class:`MediaPipeUnavailable` saying how to install it."""
    os.environ.setdefault("GLOG_minloglevel", "2")  # quiet the C++ graph's INFO/WARNING lines
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import mediapipe as mp
            from mediapipe.python.solutions import hands  # noqa: F401
    except ImportError as e:
        raise MediaPipeUnavailable(f"hand detection needs MediaPipe {MEDIAPIPE_VERSION}, which is not installed "
                                   f"({e}); install it with: {INSTALL_HINT}") from e
    return mp


def mediapipe_available() -> bool:
    """True when :func:`require_mediapipe` succeeds."""
    try:
        require_mediapipe()
        return True
    except MediaPipeUnavailable:
        return False


@dataclass(frozen=True)
class Attempt:
    """One way of showing the image to the detector.

    Attributes:
        name: short label, recorded in the result ("full", "pad0.25", "bbox1.5+flip", ...).
        box: (x0, y0, w, h) region of the image, pixels with x0, y0 at the region's top-left edge;
            it may reach outside the image (the outside is padded black).
        flip: mirror the view horizontally.
        min_confidence: palm-detector score threshold.
        tiles: split the box into this many overlapping tiles per side (1: no tiling).
    """

    name: str
    box: tuple[float, float, float, float]
    flip: bool = False
    min_confidence: float = 0.5
    tiles: int = 1


@dataclass
class HandDetection:
    """One detected hand.

    Attributes:
        keypoints_2d: (21, 2) float32 pixels of the input image, hoikit keypoint order, OpenCV
            pixel-centre convention.
        world_landmarks: (21, 3) float32 metres, root-relative (wrist at the origin), axes of the
            camera (x right, y down, z forward); MediaPipe's metric estimate of the hand's shape.
        side: "right" or "left", the true side in the given (unmirrored) image.
        score: palm-detector confidence in [0, 1].
        handedness_score: confidence of the side, in [0.5, 1].
        attempt: name of the :class:`Attempt` that found the hand.
        image_size: (H, W) of the input image.
    """

    keypoints_2d: Tensor
    world_landmarks: Tensor
    side: str
    score: float
    handedness_score: float
    attempt: str
    image_size: tuple[int, int]

    @property
    def box(self) -> tuple[float, float, float, float]:
        """(x0, y0, w, h) box of the keypoints, pixels."""
        lo = self.keypoints_2d.min(0).values
        hi = self.keypoints_2d.max(0).values
        return (float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1]))

    def to_dict(self) -> dict:
        """JSON-ready summary."""
        return {"side": self.side, "score": self.score, "handedness_score": self.handedness_score,
                "attempt": self.attempt, "keypoints_2d": self.keypoints_2d.tolist(),
                "world_landmarks": self.world_landmarks.tolist(), "image_size": list(self.image_size)}


class Detections(list):
    """A ``list[HandDetection]`` that also says which attempts were tried (all of them when empty)."""

    def __init__(self, items=(), attempts: list[str] | None = None, image_size: tuple[int, int] = (0, 0)):
        super().__init__(items)
        self.attempts: list[str] = list(attempts or [])
        self.image_size = image_size


def _check_bbox(bbox, H: int, W: int) -> tuple[float, float, float, float] | None:
    if bbox is None:
        return None
    b = np.asarray(bbox.detach().cpu() if isinstance(bbox, Tensor) else bbox, dtype=np.float64).reshape(-1)
    if b.shape != (4,) or not np.isfinite(b).all():
        raise ValueError(f"bbox must be 4 finite numbers (x, y, w, h) in pixels, got {bbox!r}")
    x, y, w, h = (float(v) for v in b)
    box = f"(x, y, w, h) = ({x:g}, {y:g}, {w:g}, {h:g})"
    if w < 4 or h < 4:
        raise ValueError(f"bbox {box} is smaller than 4 x 4 pixels")
    if x + w <= 0 or y + h <= 0 or x >= W or y >= H:
        raise ValueError(f"bbox {box} lies outside the {W}x{H} image")
    return x, y, w, h


def detection_attempts(image_size: tuple[int, int], bbox=None, min_confidence: float = 0.5) -> list[Attempt]:
    """The schedule of attempts :func:`detect_hands` tries, in order.

    Without a bbox: the full image; padded by 25 % of its longer side on every side (hands that
    fill or leave the frame); mirrored; mirrored and padded; padded by 50 % at the threshold
    ``min(min_confidence, 0.3)``; and for images at least 384 px on their shorter side, 2 x 2
    overlapping tiles of 60 % of each side.

    With a bbox (x, y, w, h): square crops centred on the box, of side 1.5, 2.2 and 1.15 times its
    longer side; the 1.5 and 2.2 crops mirrored; the 3.0 crop at the lower threshold; then the
    full-image schedule.
    """
    H, W = image_size
    low = min(min_confidence, 0.3)
    out: list[Attempt] = []
    if bbox is not None:
        x, y, w, h = _check_bbox(bbox, H, W)
        cx, cy, s = x + w / 2.0, y + h / 2.0, max(w, h)
        sq = lambda k: (cx - k * s / 2.0, cy - k * s / 2.0, k * s, k * s)  # noqa: E731
        out += [Attempt(f"bbox{k}", sq(k), False, min_confidence) for k in (1.5, 2.2, 1.15)]
        out += [Attempt(f"bbox{k}+flip", sq(k), True, min_confidence) for k in (1.5, 2.2)]
        out.append(Attempt(f"bbox3.0@{low}", sq(3.0), False, low))
    S = max(H, W)
    pad = lambda f: (-f * S, -f * S, W + 2 * f * S, H + 2 * f * S)  # noqa: E731
    out += [
        Attempt("full", (0.0, 0.0, float(W), float(H)), False, min_confidence),
        Attempt("pad0.25", pad(0.25), False, min_confidence),
        Attempt("flip", (0.0, 0.0, float(W), float(H)), True, min_confidence),
        Attempt("pad0.25+flip", pad(0.25), True, min_confidence),
        Attempt(f"pad0.5@{low}", pad(0.5), False, low),
    ]
    if min(H, W) >= 384:
        out.append(Attempt("tiles2x2", (0.0, 0.0, float(W), float(H)), False, min_confidence, tiles=2))
    return out


# ----------------------------------------------------------------------------- the MediaPipe graph
#: Lines MediaPipe's C++ side prints on every start (TFLite, absl): dropped from the process's stderr.
_NATIVE_NOISE = ("Created TensorFlow Lite XNNPACK delegate", "All log messages before absl::InitializeLog",
                 "inference_feedback_manager", "Feedback manager requires a model")


@contextlib.contextmanager
def _filtered_native_stderr():
    """Route file descriptor 2 into a temporary file while MediaPipe runs, then pass on every line
    but its start-up chatter (:data:`_NATIVE_NOISE`), so real native errors still reach the user."""
    import sys
    import tempfile

    try:
        fd = sys.stderr.fileno()
    except (AttributeError, ValueError, OSError):  # no real stderr (captured, notebook): leave it
        yield
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), fd)
        try:
            yield
        finally:
            os.dup2(saved, fd)
            os.close(saved)
            tmp.seek(0)
            kept = [ln for ln in tmp.read().decode("utf-8", "replace").splitlines()
                    if ln.strip() and not any(n in ln for n in _NATIVE_NOISE)]
            if kept:
                print("\n".join(kept), file=sys.stderr)


_ENGINES: dict = {}  # one graph per (max_hands, threshold, complexity); a graph runs one image at a time
_LOCK = threading.Lock()


def _engine(max_hands: int, min_confidence: float, model_complexity: int):
    """A cached static-image MediaPipe Hands graph that also outputs the palm detections."""
    key = (max_hands, round(float(min_confidence), 4), model_complexity)
    with _LOCK:
        if key not in _ENGINES:
            require_mediapipe()
            from mediapipe.python.solution_base import SolutionBase
            from mediapipe.python.solutions import hands as mp_hands

            with warnings.catch_warnings(), _filtered_native_stderr():
                warnings.simplefilter("ignore")
                _ENGINES[key] = SolutionBase(
                    binary_graph_path=mp_hands._BINARYPB_FILE_PATH,
                    side_inputs={"model_complexity": model_complexity, "num_hands": max_hands, "use_prev_landmarks": False},
                    calculator_params={
                        "palmdetectioncpu__TensorsToDetectionsCalculator.min_score_thresh": float(min_confidence),
                        "handlandmarkcpu__ThresholdingCalculator.threshold": 0.5,
                    },
                    outputs=["multi_hand_landmarks", "multi_hand_world_landmarks", "multi_handedness", "palm_detections"],
                )
        return _ENGINES[key]


def _view(rgb: np.ndarray, box, flip: bool) -> np.ndarray:
    """The pixels of ``box`` (padded black outside the image), upsampled to >= 256 px, mirrored if asked."""
    from PIL import Image

    x0, y0, w, h = box
    H, W = rgb.shape[:2]
    xi0, yi0 = int(round(x0)), int(round(y0))
    xi1, yi1 = int(round(x0 + w)), int(round(y0 + h))
    if (xi0, yi0, xi1, yi1) == (0, 0, W, H):
        v = rgb
    else:
        v = np.zeros((yi1 - yi0, xi1 - xi0, 3), np.uint8)
        sx0, sy0, sx1, sy1 = max(xi0, 0), max(yi0, 0), min(xi1, W), min(yi1, H)
        if sx1 > sx0 and sy1 > sy0:
            v[sy0 - yi0:sy1 - yi0, sx0 - xi0:sx1 - xi0] = rgb[sy0:sy1, sx0:sx1]
    side = min(v.shape[:2])
    if side < 256:  # the landmark net samples its 224 px input from this view: give it the detail
        k = 256.0 / side
        v = np.asarray(Image.fromarray(v).resize((int(round(v.shape[1] * k)), int(round(v.shape[0] * k))), Image.BILINEAR))
    if flip:
        v = v[:, ::-1]
    return np.ascontiguousarray(v)


def _int_box(box) -> tuple[int, int, int, int]:
    x0, y0, w, h = box
    xi0, yi0 = int(round(x0)), int(round(y0))
    return xi0, yi0, int(round(x0 + w)) - xi0, int(round(y0 + h)) - yi0


def _run(rgb: np.ndarray, box, flip: bool, engine, attempt: str) -> list[HandDetection]:
    H, W = rgb.shape[:2]
    view = _view(rgb, box, flip)
    with warnings.catch_warnings(), _filtered_native_stderr():
        warnings.simplefilter("ignore")
        res = engine.process({"image": view})
    if not res.multi_hand_landmarks:
        return []
    bx, by, bw, bh = _int_box(box)
    palms = []
    for d in res.palm_detections or []:
        r = d.location_data.relative_bounding_box
        palms.append((r.xmin + r.width / 2.0, r.ymin + r.height / 2.0, float(d.score[0]) if d.score else 0.0))
    out = []
    for lm, wl, hd in zip(res.multi_hand_landmarks, res.multi_hand_world_landmarks, res.multi_handedness):
        n = np.array([[p.x, p.y] for p in lm.landmark], dtype=np.float64)  # normalised, in the view
        w = np.array([[p.x, p.y, p.z] for p in wl.landmark], dtype=np.float64)
        # Palm score: the palm detection whose box centre is nearest this hand's palm keypoints.
        score = 0.0
        if palms:
            c = n[list(PALM_KEYPOINTS)].mean(0)
            score = min(palms, key=lambda p: (p[0] - c[0]) ** 2 + (p[1] - c[1]) ** 2)[2]
        if flip:
            n[:, 0] = 1.0 - n[:, 0]
            w[:, 0] = -w[:, 0]
        uv = np.stack([bx + n[:, 0] * bw - 0.5, by + n[:, 1] * bh - 0.5], -1)
        cls = hd.classification[0]
        label = cls.label.lower()  # MediaPipe's label assumes a mirrored image
        mirrored_view = flip  # the photo itself is taken as unmirrored
        side = label if mirrored_view else ("right" if label == "left" else "left")
        out.append(HandDetection(
            keypoints_2d=torch.as_tensor(uv, dtype=torch.float32),
            world_landmarks=torch.as_tensor(w - w[:1], dtype=torch.float32),
            side=side, score=score, handedness_score=float(cls.score), attempt=attempt, image_size=(H, W)))
    return out


def _overlap(a: HandDetection, b: HandDetection) -> float:
    """Area of the intersection of the keypoint boxes of a and b over the area of b's."""
    ax, ay, aw, ah = a.box
    bx, by, bw, bh = b.box
    iw = max(0.0, min(ax + aw, bx + bw) - max(ax, bx))
    ih = max(0.0, min(ay + ah, by + bh) - max(ay, by))
    return iw * ih / max(bw * bh, 1e-9)


def _dedupe(dets: list[HandDetection]) -> list[HandDetection]:
    """Drop hands that repeat a better-scored one: keypoints on top of it, or a box mostly inside
    its box (MediaPipe sometimes adds a partial hand on the fingers of a detected one; tiles
    see a hand twice). Two hands clasped into one box are therefore reported as one."""
    keep: list[HandDetection] = []
    for d in sorted(dets, key=lambda d: -(d.score + d.handedness_score)):
        size = float((d.keypoints_2d.max(0).values - d.keypoints_2d.min(0).values).max())
        same = lambda k: float((d.keypoints_2d - k.keypoints_2d).norm(dim=-1).median()) < 0.15 * size or _overlap(k, d) > 0.6  # noqa: E731
        if not any(same(k) for k in keep):
            keep.append(d)
    return keep


def detect_hands(image, bbox=None, max_hands: int = 2, min_confidence: float = 0.5, model_complexity: int = 1,
                 attempts: list[Attempt] | None = None) -> Detections:
    """Detect hands with MediaPipe Hands, retrying until an attempt finds one.

    Args:
        image: (H, W, 3) uint8 RGB array (or a float array / tensor in [0, 1], an RGB PIL image,
            or a path; see :func:`hoikit.detect.image.as_rgb_array`).
        bbox: optional (x, y, w, h) pixels: where the hand is (crops around it are tried first).
        max_hands: at most this many hands, best first.
        min_confidence: palm-detector threshold of the first attempts (later ones go lower).
        model_complexity: 0 (lite) or 1 (full) landmark network.
        attempts: the :class:`Attempt` schedule to try instead of :func:`detection_attempts`
            (video tracking tries the full frame and the crops around its tracks only).

    Returns:
        :class:`Detections`: a list of :class:`HandDetection` (empty when no attempt found a hand)
        with ``.attempts``, the names of the attempts tried.

    Raises:
        MediaPipeUnavailable: MediaPipe is not installed (the message says how to install it).
        ValueError: a bad image (grayscale, RGBA, wrong shape) or bbox.

    Not thread-safe (the MediaPipe graphs are shared); use one process per worker.
    """
    rgb = as_rgb_array(image)
    if not isinstance(max_hands, (int, np.integer)) or max_hands < 1:
        raise ValueError(f"max_hands must be a positive int, got {max_hands!r}")
    if not 0.0 < float(min_confidence) < 1.0:
        raise ValueError(f"min_confidence must be in (0, 1), got {min_confidence!r}")
    if model_complexity not in (0, 1):
        raise ValueError(f"model_complexity must be 0 or 1, got {model_complexity!r}")
    H, W = rgb.shape[:2]
    tried: list[str] = []
    if attempts is not None and (not len(attempts) or not all(isinstance(a, Attempt) for a in attempts)):
        raise ValueError("attempts must be a non-empty list of hoikit.detect.Attempt")
    for att in detection_attempts((H, W), bbox, min_confidence) if attempts is None else attempts:
        tried.append(att.name)
        eng = _engine(int(max_hands), att.min_confidence, model_complexity)
        if att.tiles == 1:
            found = _run(rgb, att.box, att.flip, eng, att.name)
        else:
            x0, y0, w, h = att.box
            tw, th = 0.6 * w, 0.6 * h
            found = []
            for i in range(att.tiles):
                for j in range(att.tiles):
                    ox = x0 + (w - tw) * i / (att.tiles - 1)
                    oy = y0 + (h - th) * j / (att.tiles - 1)
                    found += _run(rgb, (ox, oy, tw, th), att.flip, eng, att.name)
        found = _dedupe(found)
        if found:
            return Detections(found[:max_hands], tried, (H, W))
    return Detections([], tried, (H, W))
