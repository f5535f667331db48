"""Hand keypoints in every view of a calibrated rig, for the keypoint initialisation of Qu et al. (ICCV 2023, A.1, A.6).

Qu et al. initialise the hand from a 2D keypoint estimator run on each view, triangulated. On small
views (a hand of 30-50 px in a 192 px image) MediaPipe finds nothing in the whole image, so
:func:`detect_views` gives :func:`hoikit.detect.detect_hands` a box per view (it crops squares
around the box, upscales them to at least 256 px and retries, as for a photo), in passes:

1. ``full``: the whole view, the photo schedule of ``detect_hands``;
2. ``rig``: the projection of a cube of half-side ``region_radius`` about the region the hand is
   in (:func:`region_boxes`): the object's position when it is known, else the point the cameras
   look at (:func:`rig_centre`, nearest to every optical axis);
3. ``views``: once some views have found the hand, its joints triangulated from them (one view:
   the monocular fit of :func:`hoikit.detect.reconstruct_hand`) and projected into the views still
   without a hand give a tight box there (:func:`joint_boxes`).

Each box is also shown rotated about its centre by ``rotations`` (degrees; MediaPipe's palm
detector finds upright hands more often); the keypoints are rotated back.

With three or more views that found a hand, views whose keypoints disagree with the others'
triangulation are dropped (:func:`consistent_views`).

Side. MediaPipe labels the side of a hand from its crop, and on small rendered hands it often
gives the mirrored label to keypoints that lie on the hand (the 21 points come in the same order for
either side). When the hand's side is known (``side``), a view's detection of that side is preferred
and one of the other side is kept as the same hand: the triangulation uses only the 2D keypoints,
and the one-view fit takes the known side's model with the world landmarks mirrored in depth (a
hand mirrored along the viewing axis is a hand of the other side with the same 2D keypoints).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import torch
from torch import Tensor

from ...geometry import project
from .views import ObservedViews

__all__ = ["ViewDetectConfig", "ViewDetection", "MultiViewDetections", "rig_centre", "region_boxes", "joint_boxes",
           "consistent_views", "rotate_points", "detect_views"]

Box = tuple[float, float, float, float]


@dataclass
class ViewDetectConfig:
    """Settings of :func:`detect_views`."""

    region_radius: float = 0.12
    """Half-side of the cube about the hand's region projected into the ``rig`` boxes, metres (a
    hand's reach about the object it holds)."""
    rotations: tuple[int, ...] = (0, 90, 270, 180)
    """Rotations of the view about each box's centre tried in turn, degrees (counter-clockwise)."""
    max_reprojection: float = 0.15
    """A view agrees with a triangulation when its median reprojection error is at most this
    fraction of the longer side of its keypoints' box (:func:`consistent_views`)."""
    size_range: tuple[float, float] = (0.5, 1.5)
    """Accepted ratios of a triangulated hand's summed bone length to the hand's (when known; MediaPipe's
    keypoints of a small hand triangulate to 0.6-0.95 of its true size)."""
    max_hands: int = 2
    """Hands MediaPipe may return per view (the one of ``side``, else the best scored, is kept)."""


@dataclass
class ViewDetection:
    """What :func:`detect_views` tried and found in one view.

    Attributes:
        view: position of the view in the :class:`ObservedViews`.
        tried: ``(pass, box)`` pairs in order: pass ``full`` (box None), ``rig`` or ``views``;
            box ``(x, y, w, h)`` pixels.
        detection: the kept :class:`hoikit.detect.HandDetection` (keypoints in the view's pixels),
            or None.
        source: ``pass@rotation`` that found it (``"rig@90"``), or None.
        used: the view's keypoints entered the triangulation.
    """

    view: int
    tried: list[tuple[str, Box | None]] = field(default_factory=list)
    detection: object | None = None
    source: str | None = None
    used: bool = False


@dataclass
class MultiViewDetections:
    """Per-view detections of one frame and the hand's joints they give.

    Attributes:
        views: one :class:`ViewDetection` per view.
        joints: (21, 3) world joints, metres: triangulated from the used views (two or more), or the
            one used view's monocular fit; None when no view found the hand.
        side: the hand's side the detections are read as.
    """

    views: list[ViewDetection]
    joints: Tensor | None
    side: str

    @property
    def detected(self) -> list[int]:
        """Positions of the views with a detection."""
        return [d.view for d in self.views if d.detection is not None]

    @property
    def used(self) -> list[int]:
        """Positions of the views whose keypoints gave :attr:`joints`."""
        return [d.view for d in self.views if d.used]

    def summary(self, view_ids=None) -> dict:
        """JSON-ready: views tried, detected and used (dataset view ids when ``view_ids`` is given),
        and per view the pass that found the hand and its MediaPipe label."""
        ids = list(range(len(self.views))) if view_ids is None else list(view_ids)
        return {"views": ids, "detected": [ids[i] for i in self.detected], "used": [ids[i] for i in self.used],
                "per_view": [{"view": ids[d.view], "source": d.source,
                              "label": None if d.detection is None else d.detection.side,
                              "boxes": [[p, None if b is None else [round(float(x), 1) for x in b]] for p, b in d.tried]}
                             for d in self.views]}

    def describe(self) -> str:
        """One line per view: the passes and boxes tried and what was found."""
        lines = []
        for d in self.views:
            tried = ", ".join(p if b is None else f"{p} box ({', '.join(f'{x:.0f}' for x in b)})" for p, b in d.tried)
            found = f"found ({d.source}, labelled {d.detection.side})" if d.detection is not None else "no hand"
            lines.append(f"view {d.view}: {found}; tried {tried}")
        return "\n".join(lines)


def rig_centre(cam_R: Tensor, cam_t: Tensor) -> Tensor:
    """(3,) world point nearest, in least squares, to every camera's optical axis (where a ring rig looks).

    Args:
        cam_R: (V, 3, 3), cam_t: (V, 3) world-to-camera extrinsics, V >= 2 with non-parallel axes.
    """
    if cam_R.dim() != 3 or cam_R.shape[1:] != (3, 3) or cam_t.shape != (cam_R.shape[0], 3) or cam_R.shape[0] < 2:
        raise ValueError(f"expected cam_R (V, 3, 3) and cam_t (V, 3) with V >= 2, got {tuple(cam_R.shape)}, {tuple(cam_t.shape)}")
    R, t = cam_R.double(), cam_t.double()
    c = -(R.transpose(1, 2) @ t[..., None])[..., 0]  # camera centres (V, 3)
    d = R[:, 2]  # optical axes in world (V, 3)
    P = torch.eye(3, dtype=torch.float64) - d[:, :, None] * d[:, None, :]  # projectors off each axis
    x = torch.linalg.lstsq(P.sum(0), (P @ c[..., None])[..., 0].sum(0)).solution
    return x.to(cam_R.dtype)


def _boxes_of(points: Tensor, K: Tensor, cam_R: Tensor, cam_t: Tensor) -> list[Box | None]:
    """(x, y, w, h) boxes of (N, 3) world points in each view (edges of the pixels: u + 0.5); None
    where a point is behind the camera."""
    pc = points.double()[None] @ cam_R.double().transpose(1, 2) + cam_t.double()[:, None]  # (V, N, 3)
    uv = project(pc, K.double())
    out: list[Box | None] = []
    for v in range(len(K)):
        if (pc[v, :, 2] <= 1e-6).any():
            out.append(None)
            continue
        lo, hi = uv[v].min(0).values + 0.5, uv[v].max(0).values + 0.5
        out.append((float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1])))
    return out


def region_boxes(views: ObservedViews, centre: Tensor, radius: float) -> list[Box | None]:
    """Boxes of the cube of half-side ``radius`` about ``centre`` in every view.

    The box of a cube's 8 projected corners holds the projection of everything in the cube (the
    projection of a convex body is the hull of its corners' projections).

    Args:
        views: the calibrated views.
        centre: (3,) world point, metres.
        radius: half-side, metres (> 0).

    Returns:
        one ``(x, y, w, h)`` box per view, pixels; None where the cube reaches behind the camera.
    """
    if tuple(centre.shape) != (3,):
        raise ValueError(f"centre must be a (3,) world point, got shape {tuple(centre.shape)}")
    if not radius > 0:
        raise ValueError(f"radius must be > 0 metres, got {radius}")
    s = torch.tensor([-1.0, 1.0], dtype=torch.float64) * radius
    corners = torch.cartesian_prod(s, s, s) + centre.double()
    return _boxes_of(corners, views.K, views.cam_R, views.cam_t)


def joint_boxes(joints: Tensor, views: ObservedViews) -> list[Box | None]:
    """Boxes of (21, 3) world joints projected into every view (None where one is behind the camera)."""
    if joints.dim() != 2 or joints.shape[1] != 3:
        raise ValueError(f"joints must be (N, 3) world points, got shape {tuple(joints.shape)}")
    return _boxes_of(joints, views.K, views.cam_R, views.cam_t)


def consistent_views(uv: Tensor, K: Tensor, cam_R: Tensor, cam_t: Tensor, max_reprojection: float = 0.15,
                     centre: Tensor | None = None, max_distance: float | None = None,
                     hand_size: float | None = None, size_range: tuple[float, float] = (0.5, 1.5)) -> list[int]:
    """Positions of the views to triangulate from: the largest set that agrees (RANSAC over view pairs).

    Every pair of views is triangulated (Fischler & Bolles' RANSAC, exhaustive over the V(V-1)/2
    pairs); a view agrees with a pair's joints when its median reprojection error is at most
    ``max_reprojection`` of the longer side of its keypoints' box. A pair is a candidate when both
    its views agree, its joints' centre lies within ``max_distance`` of ``centre`` (when given) and
    its summed bone length is within ``size_range`` times ``hand_size`` (when given). The candidate
    with the most agreeing views wins (ties: the smaller mean ratio); its agreeing views are returned.

    Args:
        uv: (V, 21, 2) keypoints, pixels, hoikit order. K: (V, 3, 3). cam_R: (V, 3, 3), cam_t: (V, 3).
        max_reprojection: the largest agreeing ratio.
        centre: optional (3,) world point the hand is near, metres; max_distance: metres.
        hand_size: optional summed length of the hand's 20 bones, metres.
        size_range: the accepted ratios of a pair's hand size to ``hand_size``.

    Returns:
        sorted positions into the V views; empty when no pair is a candidate (a single view: [0]).
    """
    from .fit_init import bone_lengths, triangulate

    V = uv.shape[0]
    if uv.dim() != 3 or uv.shape[1:] != (21, 2):
        raise ValueError(f"uv must be (V, 21, 2) keypoints, got shape {tuple(uv.shape)}")
    if V == 1:
        return [0]
    size = (uv.max(1).values - uv.min(1).values).max(-1).values.double().clamp_min(1.0)  # (V,)
    best, best_key = [], None
    for i in range(V):
        for j in range(i + 1, V):
            X = triangulate(uv[[i, j]], K[[i, j]], cam_R[[i, j]], cam_t[[i, j]]).double()
            if centre is not None and max_distance is not None and float((X.mean(0) - centre.double()).norm()) > max_distance:
                continue
            if hand_size is not None and not size_range[0] <= float(bone_lengths(X).sum()) / hand_size <= size_range[1]:
                continue
            pc = X[None] @ cam_R.double().transpose(1, 2) + cam_t.double()[:, None]
            ok = pc[..., 2].min(-1).values > 0
            ratio = (project(pc, K.double()) - uv.double()).norm(dim=-1).median(-1).values / size
            agree = [k for k in range(V) if ok[k] and ratio[k] <= max_reprojection]
            if i not in agree or j not in agree:
                continue
            key = (len(agree), -float(ratio[agree].mean()))
            if best_key is None or key > best_key:
                best, best_key = agree, key
    return best


def rotate_points(points: Tensor, centre: tuple[float, float], angle_deg: float) -> Tensor:
    """(N, 2) pixels of a view rotated counter-clockwise (as shown) by ``angle_deg`` about ``centre``,
    mapped back to the pixels of the unrotated view (pixel centres at integers, y down)."""
    a = math.radians(angle_deg)
    c, s = math.cos(a), math.sin(a)
    p = points.double() - torch.tensor(centre, dtype=torch.float64)
    back = torch.stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1]], -1)
    return (back + torch.tensor(centre, dtype=torch.float64)).to(points.dtype)


def _detect_in(img: np.ndarray, box: Box | None, angle: int, max_hands: int):
    """``detect_hands`` on the view (or its box), the view rotated by ``angle`` about the box's centre;
    keypoints and world landmarks mapped back to the unrotated view."""
    from PIL import Image

    from ...detect import detect_hands

    if box is None or angle % 360 == 0:
        return list(detect_hands(img, bbox=box, max_hands=max_hands))
    x, y, w, h = box
    ce = (x + w / 2.0, y + h / 2.0)  # pixel edges (Pillow's rotation centre)
    s = max(w, h)
    sq = (ce[0] - s / 2.0, ce[1] - s / 2.0, s, s)  # square: the same region at any quarter turn
    rot = np.asarray(Image.fromarray(img).rotate(angle, resample=Image.BILINEAR, center=ce))
    cc = (ce[0] - 0.5, ce[1] - 0.5)  # the centre in pixel-centre coordinates
    out = []
    for d in detect_hands(np.ascontiguousarray(rot), bbox=sq, max_hands=max_hands):
        wl = d.world_landmarks.double()
        wxy = rotate_points(wl[:, :2], (0.0, 0.0), angle)
        out.append(replace(d, keypoints_2d=rotate_points(d.keypoints_2d, cc, angle),
                           world_landmarks=torch.cat([wxy, wl[:, 2:]], -1).to(d.world_landmarks.dtype),
                           attempt=f"{d.attempt}@rot{angle}"))
    return out


def _inside(d, box: Box | None) -> bool:
    """The detection's keypoint centre lies in the square of 1.5 times ``box``'s longer side about
    its centre, the first crop ``detect_hands`` tries (any detection without a box)."""
    if box is None:
        return True
    x, y, w, h = box
    r = 0.75 * max(w, h)
    c = d.keypoints_2d.double().mean(0) + 0.5
    return abs(float(c[0]) - (x + w / 2.0)) <= r and abs(float(c[1]) - (y + h / 2.0)) <= r


def _pick(found: list, side: str | None, box: Box | None = None):
    found = [d for d in found if _inside(d, box)]
    if not found:
        return None
    same = [d for d in found if side is None or d.side == side]
    return max(same or found, key=lambda d: d.score)


def _image(views: ObservedViews, v: int) -> np.ndarray:
    img = (views.rgb[v].permute(1, 2, 0).clamp(0, 1) * 255).round().to(torch.uint8).cpu().numpy()
    return np.ascontiguousarray(img)


def _try(rec: ViewDetection, img: np.ndarray, tag: str, box: Box | None, cfg: ViewDetectConfig, side: str | None) -> bool:
    rec.tried.append((tag, box))
    for angle in ((0,) if box is None else cfg.rotations):
        d = _pick(_detect_in(img, box, int(angle), cfg.max_hands), side, box)
        if d is not None:
            rec.detection, rec.source = d, f"{tag}@{int(angle)}"
            return True
    return False


def _mono_joints(views: ObservedViews, v: int, det, side: str | None, centre: Tensor | None) -> Tensor:
    """(21, 3) world joints of view ``v``'s monocular fit of ``det`` with the ``side`` hand model
    (default: the detection's label), moved along the camera ray through the joints' centre to the
    depth of ``centre`` when given (a single view's depth from the hand's size is the weakest part
    of its fit; the hand holds the object at ``centre``)."""
    from ...detect import reconstruct_hand

    if side is not None and det.side != side:  # the mirrored label: the same 2D keypoints, mirrored in depth
        wl = det.world_landmarks.clone()
        wl[:, 2] = -wl[:, 2]
        det = replace(det, side=side, world_landmarks=wl)
    rec = reconstruct_hand(None, K=views.K[v].cpu(), detections=[det])[0]
    Jc = torch.as_tensor(rec.joints_3d).to(views.K.dtype)
    if centre is not None:
        z = float((centre.to(Jc.dtype) @ views.cam_R[v].T + views.cam_t[v])[2])
        m = Jc.mean(0)
        if z > 0 and float(m[2]) > 0:
            Jc = Jc + m * (z / float(m[2]) - 1.0)
    return (Jc - views.cam_t[v]) @ views.cam_R[v]


def _joints(views: ObservedViews, recs: list[ViewDetection], cfg: ViewDetectConfig, side: str | None,
            centre: Tensor | None, hand_size: float | None) -> Tensor | None:
    """The hand's world joints from the views with a detection (marks the views used)."""
    from .fit_init import triangulate

    for r in recs:
        r.used = False
    have = [r.view for r in recs if r.detection is not None]
    if not have:
        return None
    dt = views.K.dtype
    if len(have) >= 2:
        uv = torch.stack([recs[i].detection.keypoints_2d.to(dt) for i in have])
        keep = [have[k] for k in consistent_views(uv, views.K[have], views.cam_R[have], views.cam_t[have],
                                                  cfg.max_reprojection, centre, cfg.region_radius, hand_size,
                                                  cfg.size_range)]
        if len(keep) >= 2:
            for i in keep:
                recs[i].used = True
            uv = torch.stack([recs[i].detection.keypoints_2d.to(dt) for i in keep])
            return triangulate(uv, views.K[keep], views.cam_R[keep], views.cam_t[keep])
    best = max(have, key=lambda i: recs[i].detection.score)  # one view, or no pair near the centre
    recs[best].used = True
    return _mono_joints(views, best, recs[best].detection, side, centre)


def detect_views(views: ObservedViews, side: str | None = "right", centre: Tensor | None = None,
                 hand_size: float | None = None, config: ViewDetectConfig | None = None) -> MultiViewDetections:
    """Detect the hand in every view with MediaPipe, in the passes of the module docstring.

    Args:
        views: the calibrated views (V >= 1).
        side: the hand's side ("right" / "left"), or None to keep MediaPipe's label of each view.
        centre: (3,) world point the hand is near (the object's position), metres; default: the
            point the cameras look at (:func:`rig_centre`; with one view, no ``rig`` pass).
        hand_size: optional summed length of the hand's 20 bones, metres (known from the offline
            stage): triangulations of another size are rejected (``config.size_range``).
        config: :class:`ViewDetectConfig`.

    Returns:
        :class:`MultiViewDetections` (``joints`` None when no view found the hand).

    Raises:
        hoikit.detect.MediaPipeUnavailable: MediaPipe is not installed.
    """
    from ...detect import require_mediapipe

    cfg = config or ViewDetectConfig()
    if side not in ("right", "left", None):
        raise ValueError(f"side must be 'right', 'left' or None, got {side!r}")
    require_mediapipe()
    if hand_size is not None and not float(hand_size) > 0:
        raise ValueError(f"hand_size must be > 0 metres (the summed bone length), got {hand_size}")
    V = views.num_views
    imgs = [_image(views, v) for v in range(V)]
    recs = [ViewDetection(view=v) for v in range(V)]
    for v in range(V):
        _try(recs[v], imgs[v], "full", None, cfg, side)
    if centre is None and V >= 2:
        centre = rig_centre(views.cam_R, views.cam_t)
    if centre is not None:
        centre = torch.as_tensor(centre).to(views.K.dtype)
        boxes = region_boxes(views, centre, cfg.region_radius)
        for v in range(V):
            if recs[v].detection is None and boxes[v] is not None:
                _try(recs[v], imgs[v], "rig", boxes[v], cfg, side)
    J = _joints(views, recs, cfg, side, centre, hand_size)
    missing = [v for v in range(V) if recs[v].detection is None]
    if J is not None and missing:
        boxes = joint_boxes(J, views)
        found = [v for v in missing if boxes[v] is not None and _try(recs[v], imgs[v], "views", boxes[v], cfg, side)]
        if found:
            J = _joints(views, recs, cfg, side, centre, hand_size)
    if side is None:
        side = _pick([r.detection for r in recs if r.detection is not None], None)
        side = "right" if side is None else side.side
    return MultiViewDetections(views=recs, joints=J, side=side)

