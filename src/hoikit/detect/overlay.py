"""Overlay of reconstructed hands on the photo: the mesh (OpenGL, through K) and the skeletons."""

from __future__ import annotations

import numpy as np
import torch

from ..render.skeleton import FINGER_COLORS, draw_skeleton_on

__all__ = ["draw_overlay", "FINGER_COLORS", "SIDE_COLORS"]

#: Mesh albedo per side, RGB in [0, 1].
SIDE_COLORS = {"right": (0.55, 0.75, 1.0), "left": (1.0, 0.7, 0.45)}

_RENDERERS: dict = {}


def _render_meshes(recs, size, K):
    """(H, W, 3) uint8 shaded colour and (H, W) bool coverage of the hands' meshes."""
    from ..render import GLRenderer, Lights, MeshInstance

    H, W = size
    if (W, H) not in _RENDERERS:
        if len(_RENDERERS) > 4:  # a folder of many sizes: keep a few contexts
            for r in _RENDERERS.values():
                r.close()
            _RENDERERS.clear()
        _RENDERERS[(W, H)] = GLRenderer(W, H, znear=0.01, zfar=50.0)
    meshes = []
    for r in recs:
        v = r.vertices.detach().cpu().double().numpy()
        col = np.tile(np.asarray(SIDE_COLORS[r.side]), (len(v), 1))
        meshes.append(MeshInstance(v, r.faces.cpu().numpy(), colors=col))
    lights = Lights(ambient=0.35, directions=((0.0, -0.3, -1.0), (0.5, -0.8, -0.3)), intensities=(0.6, 0.3))
    out = _RENDERERS[(W, H)].render(meshes, np.asarray(K, dtype=np.float64), lights=lights, depth=False)
    return out.rgb, out.mask > 0


def _painter(recs, size, K):
    """Fallback without OpenGL: flat-shaded triangles, far to near (painter's algorithm, Pillow)."""
    from PIL import Image, ImageDraw

    H, W = size
    img = Image.new("RGB", (W, H))
    cov = Image.new("L", (W, H))
    d, dc = ImageDraw.Draw(img), ImageDraw.Draw(cov)
    K = np.asarray(K, dtype=np.float64)
    for r in recs:
        v = r.vertices.detach().cpu().double().numpy()
        f = r.faces.cpu().numpy()
        z = np.clip(v[:, 2], 1e-3, None)
        uv = np.stack([K[0, 0] * v[:, 0] / z + K[0, 2], K[1, 1] * v[:, 1] / z + K[1, 2]], -1)
        n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
        shade = 0.35 + 0.65 * np.abs(n[:, 2])
        base = np.asarray(SIDE_COLORS[r.side])
        for i in np.argsort(-v[f].mean(1)[:, 2]):
            c = tuple(int(255 * x) for x in np.clip(base * shade[i], 0, 1))
            pts = [tuple(p) for p in uv[f[i]]]
            d.polygon(pts, fill=c)
            dc.polygon(pts, fill=255)
    return np.asarray(img), np.asarray(cov) > 0


def draw_overlay(rgb: np.ndarray, recs, K=None, alpha: float = 0.6, detections=None) -> np.ndarray:
    """The photo with each hand's mesh blended in and its skeletons drawn.

    Args:
        rgb: (H, W, 3) uint8 photo.
        recs: :class:`hoikit.detect.HandReconstruction` list (may be empty); anything with
            ``vertices``, ``faces``, ``side``, ``joints_2d`` and ``detection`` (None: no detected
            keypoints to draw) does.
        K: (3, 3) intrinsics (default: the first reconstruction's).
        alpha: opacity of the mesh.
        detections: extra :class:`HandDetection` to draw (keypoints only), e.g. when fitting failed.

    Returns:
        (H, W, 3) uint8 image: mesh at ``alpha``, the fitted skeleton (reprojected joints) in finger
        colours, the detector's keypoints as white dots.
    """
    from PIL import Image, ImageDraw

    H, W = rgb.shape[:2]
    out = rgb.astype(np.float32)
    if recs:
        K = recs[0].K if K is None else K
        K = K.detach().cpu().numpy() if isinstance(K, torch.Tensor) else np.asarray(K)
        try:
            mesh, cov = _render_meshes(recs, (H, W), K)
        except RuntimeError:  # no EGL here: the slower Pillow painter
            mesh, cov = _painter(recs, (H, W), K)
        out[cov] = (1 - alpha) * out[cov] + alpha * mesh[cov].astype(np.float32)
    img = Image.fromarray(np.clip(out + 0.5, 0, 255).astype(np.uint8))
    draw = ImageDraw.Draw(img)
    s = max(H, W)
    lw, rad = max(1, round(s / 300)), max(1.5, s / 250)
    skeletons = [(r.joints_2d.detach().cpu().numpy(), None if r.detection is None else r.detection.keypoints_2d.numpy())
                 for r in recs]
    skeletons += [(None, d.keypoints_2d.numpy()) for d in (detections or [])]
    for fitted, detected in skeletons:
        if fitted is not None:
            draw_skeleton_on(draw, fitted, lw, rad, dots=False)
        if detected is not None:
            draw_skeleton_on(draw, detected, lw, rad, bones=False)
    return np.asarray(img)
