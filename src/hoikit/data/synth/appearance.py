"""Appearance randomisation: skin tones, lights, procedural backgrounds and a depth-sensor model."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...render.scene import Lights

__all__ = ["SKIN_TONES", "skin_colors", "random_lights", "procedural_background", "BackgroundFolder", "depth_sensor_noise"]

#: Linear RGB albedos spanning light to dark skin (roughly Fitzpatrick I-VI, from published
#: skin-colour measurements), in [0, 1].
SKIN_TONES = np.array([
    [0.96, 0.80, 0.69], [0.92, 0.73, 0.60], [0.85, 0.64, 0.50], [0.76, 0.55, 0.41],
    [0.65, 0.45, 0.32], [0.53, 0.36, 0.25], [0.42, 0.28, 0.19], [0.32, 0.21, 0.15],
])


def skin_colors(rng: np.random.Generator, vertices: np.ndarray) -> np.ndarray:
    """Per-vertex skin albedo: a random tone, a mild tint and a low-frequency blotch pattern.

    Args:
        vertices: (V, 3) the hand's rest or posed vertices (drive the pattern), metres.

    Returns:
        (V, 3) float32 colours in [0, 1].
    """
    a, b = rng.integers(0, len(SKIN_TONES), 2)
    w = rng.random()
    tone = (1 - w) * SKIN_TONES[a] + w * SKIN_TONES[b]
    tone = tone * rng.uniform(0.9, 1.1) + rng.normal(0, 0.02, 3)
    k = rng.normal(0, 60.0, (3, 3))  # spatial frequencies, 1/m
    phase = rng.uniform(0, 2 * np.pi, 3)
    blotch = np.sin(vertices @ k.T + phase).mean(1, keepdims=True) * 0.06
    return np.clip(tone[None] * (1 + blotch), 0, 1).astype(np.float32)


def random_lights(rng: np.random.Generator) -> Lights:
    """Ambient in [0.25, 0.5] and 1-3 directional lights from the camera's hemisphere."""
    n = int(rng.integers(1, 4))
    dirs = []
    for _ in range(n):
        d = rng.standard_normal(3)
        d[2] = -abs(d[2]) - 0.3  # towards the camera (surfaces facing it are lit)
        dirs.append(tuple(d / np.linalg.norm(d)))
    total = rng.uniform(0.55, 0.9)
    w = rng.dirichlet(np.ones(n)) * total
    return Lights(ambient=float(rng.uniform(0.25, 0.5)), directions=tuple(dirs), intensities=tuple(float(x) for x in w))


def procedural_background(rng: np.random.Generator, size: tuple[int, int]) -> np.ndarray:
    """Clutter: a colour gradient, 8-20 random rectangles / discs / bars, and fine noise.

    Rectangles and discs are drawn inside their bounding boxes only (a full-image mask per shape
    cost ~20 ms a background at 256x256).

    Returns:
        (H, W, 3) uint8.
    """
    H, W = size
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    c0, c1 = rng.random(3).astype(np.float32), rng.random(3).astype(np.float32)
    ang = rng.uniform(0, 2 * np.pi)
    g = (np.cos(ang) * xx / W + np.sin(ang) * yy / H)
    g = (g - g.min()) / max(float(np.ptp(g)), 1e-6)
    img = c0 * (1 - g[..., None]) + c1 * g[..., None]
    for _ in range(int(rng.integers(8, 21))):
        col = (rng.random(3) * rng.uniform(0.6, 1.0)).astype(np.float32)
        kind = rng.integers(0, 3)
        cx, cy = rng.uniform(0, W), rng.uniform(0, H)
        if kind == 0:
            w, h = rng.uniform(0.05, 0.5) * W, rng.uniform(0.05, 0.5) * H
            x0, x1 = int(np.ceil(cx - w / 2)), int(np.ceil(cx + w / 2))
            y0, y1 = int(np.ceil(cy - h / 2)), int(np.ceil(cy + h / 2))
            img[max(y0, 0):max(y1, 0), max(x0, 0):max(x1, 0)] = col
        elif kind == 1:
            r = rng.uniform(0.03, 0.25) * min(H, W)
            x0, x1 = max(int(cx - r), 0), min(int(cx + r) + 2, W)
            y0, y1 = max(int(cy - r), 0), min(int(cy + r) + 2, H)
            sub = img[y0:y1, x0:x1]
            sub[(xx[y0:y1, x0:x1] - cx) ** 2 + (yy[y0:y1, x0:x1] - cy) ** 2 < r * r] = col
        else:
            t = rng.uniform(0, np.pi)
            width = rng.uniform(0.01, 0.06) * min(H, W)
            img[np.abs((xx - cx) * np.sin(t) - (yy - cy) * np.cos(t)) < width] = col
    img += rng.standard_normal(img.shape, dtype=np.float32) * 0.02
    return (np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8)


class BackgroundFolder:
    """Random crops of the images in a folder (JPG/PNG), resized to the sample size.

    Args:
        folder: directory of images (searched recursively).

    Raises:
        FileNotFoundError: the folder is missing or holds no image.
    """

    EXTS = (".jpg", ".jpeg", ".png", ".bmp")

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise FileNotFoundError(f"background folder {self.folder} does not exist")
        self.files = sorted(p for p in self.folder.rglob("*") if p.suffix.lower() in self.EXTS)
        if not self.files:
            raise FileNotFoundError(f"background folder {self.folder} holds no {'/'.join(self.EXTS)} image")

    def sample(self, rng: np.random.Generator, size: tuple[int, int]) -> np.ndarray:
        from PIL import Image

        H, W = size
        p = self.files[int(rng.integers(len(self.files)))]
        try:
            with Image.open(p) as im:
                im = im.convert("RGB")
                w, h = im.size
                s = rng.uniform(0.3, 1.0) * min(w, h)
                x0, y0 = rng.uniform(0, w - s), rng.uniform(0, h - s)
                im = im.resize((W, H), Image.BILINEAR, box=(x0, y0, x0 + s, y0 + s))
                return np.asarray(im, dtype=np.uint8).copy()
        except OSError as e:
            raise ValueError(f"background image {p} cannot be read ({e}); remove it from the folder") from e


def depth_sensor_noise(depth: np.ndarray, rng: np.random.Generator, edge_holes: float = 0.5,
                       edge_jump: float = 0.02, quant_disparity: float = 1.0 / 8.0, baseline_f: float = 0.075 * 580.0,
                       dropout: float = 0.002) -> np.ndarray:
    """A structured-light / ToF depth-sensor model applied to a clean depth map.

    * axial noise growing with distance, sigma(z) = 0.0012 + 0.0019 (z - 0.4)^2 m (Nguyen, Izadi
      and Lovell 2012, Kinect noise model);
    * quantisation in disparity, d = b f / z rounded to ``quant_disparity`` pixels (Kinect-style
      1/8 sub-pixel disparity, baseline x focal ``baseline_f``);
    * holes at depth discontinuities (pixels next to a jump larger than ``edge_jump`` metres are
      dropped with probability ``edge_holes``) and random dropouts.

    Args:
        depth: (H, W) float32 metres, 0 = empty.

    Returns:
        (H, W) float32 noisy depth, 0 = no measurement.
    """
    z = depth.astype(np.float64)
    valid = z > 0
    sigma = 0.0012 + 0.0019 * (z - 0.4) ** 2
    zn = z + rng.standard_normal(z.shape) * sigma
    zn = np.where(valid, np.maximum(zn, 1e-3), 0.0)
    disp = baseline_f / np.where(valid, zn, 1.0)
    disp = np.round(disp / quant_disparity) * quant_disparity
    zn = np.where(valid, baseline_f / np.maximum(disp, 1e-6), 0.0)
    pad = np.pad(z, 1, mode="edge")
    jump = np.zeros_like(z, dtype=bool)
    for dy, dx in ((0, 1), (2, 1), (1, 0), (1, 2)):
        jump |= np.abs(pad[dy:dy + z.shape[0], dx:dx + z.shape[1]] - z) > edge_jump
    holes = (jump & (rng.random(z.shape) < edge_holes)) | (rng.random(z.shape) < dropout)
    zn[holes] = 0.0
    return zn.astype(np.float32)
