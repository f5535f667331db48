"""Shared pieces of the dataset adapters: the base ``Dataset``, file checks with clear errors,
image / pickle / JSON readers, frame conventions and small geometry helpers.

Every adapter returns :class:`hoikit.data.HOISample` in hoikit's conventions (DESIGN.md): metres,
OpenCV camera frame (x right, y down, z forward), row-vector points ``x @ R.T + t``, 21 keypoints in
hoikit's (FreiHAND / OpenPose) order. Single-view samples have ``cam_R = I``, ``cam_t = 0``, so
their 3D fields are camera coordinates.
"""

from __future__ import annotations

import io
import itertools
import json
import pickle
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from ..schema import HOISample

__all__ = [
    "DatasetFormatError", "AdapterDataset", "require_dir", "require_file", "read_rgb", "read_image_raw",
    "read_mask", "load_pickle", "load_json", "f32", "OPENGL_TO_OPENCV", "box_corners", "rodrigues",
    "project_points", "check_split", "tips_to_21", "register_depth",
]

#: HO3D / ObMan (Blender) cameras look down -z with y up (OpenGL); ``x_cv = x_gl @ F.T`` with this F.
OPENGL_TO_OPENCV = np.diag([1.0, -1.0, -1.0])


class DatasetFormatError(ValueError):
    """A dataset directory or file that does not match the published format (what was expected where)."""


def require_dir(path: Path, what: str, hint: str = "") -> Path:
    """``path`` if it is a directory, else a FileNotFoundError naming what was expected there."""
    path = Path(path)
    if not path.is_dir():
        msg = f"{what}: expected the directory {path}, which does not exist"
        raise FileNotFoundError(msg + (f"; {hint}" if hint else ""))
    return path


def require_file(path: Path, what: str, hint: str = "") -> Path:
    """``path`` if it is a file, else a FileNotFoundError naming what was expected there."""
    path = Path(path)
    if not path.is_file():
        msg = f"{what}: expected the file {path}, which does not exist"
        raise FileNotFoundError(msg + (f"; {hint}" if hint else ""))
    return path


def check_split(dataset: str, split: str, aliases: dict[str, str]) -> str:
    """Canonical split name of ``split`` (``aliases`` maps every accepted name to the canonical one)."""
    if split not in aliases:
        raise ValueError(f"{dataset}: unknown split {split!r}; choose one of {sorted(aliases)}")
    return aliases[split]


def f32(x) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(x, dtype=np.float32))


# ----------------------------------------------------------------------------- images
def _open_image(path: Path):
    from PIL import Image

    require_file(path, "image")
    try:
        im = Image.open(path)
        im.load()
    except OSError as e:
        raise DatasetFormatError(f"{path} is not a readable image ({e})") from e
    return im


def read_rgb(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB of a JPG/PNG (grey or RGBA images are converted)."""
    im = _open_image(Path(path))
    return np.ascontiguousarray(np.asarray(im.convert("RGB"), dtype=np.uint8))


def read_image_raw(path: Path) -> np.ndarray:
    """The stored pixel values: (H, W) uint16 for 16-bit grey PNGs, (H, W) or (H, W, C) uint8 otherwise."""
    im = _open_image(Path(path))
    if im.mode in ("I;16", "I;16B", "I;16L", "I"):
        return np.asarray(im, dtype=np.int64).astype(np.uint16)
    if im.mode == "P":
        im = im.convert("RGB")
    return np.asarray(im)


def read_mask(path: Path, threshold: int = 127) -> np.ndarray:
    """(H, W) uint8 {0, 1} mask of a grey (or RGB, first channel) image: value > ``threshold``."""
    a = read_image_raw(Path(path))
    if a.ndim == 3:
        a = a[..., 0]
    return (a > threshold).astype(np.uint8)


# ----------------------------------------------------------------------------- annotation files
class _DataUnpickler(pickle.Unpickler):
    """Unpickles annotation files (numpy arrays, scalars, builtin containers) and nothing else.

    Handles Python-2 pickles (``numpy.core`` on numpy 2, ``copy_reg``, ``__builtin__``).
    """

    _BUILTINS = {"object", "set", "frozenset", "tuple", "list", "dict", "int", "float", "complex", "bytes",
                 "str", "bytearray", "slice", "bool", "range"}

    def find_class(self, module: str, name: str):
        if module.startswith("numpy"):
            if module.startswith("numpy.core") and not hasattr(np, "core"):
                module = module.replace("numpy.core", "numpy._core", 1)
            return super().find_class(module, name)
        if module in ("__builtin__", "builtins") and name in self._BUILTINS:
            return super().find_class("builtins", name)
        if module in ("copy_reg", "copyreg") and name == "_reconstructor":
            return super().find_class("copyreg", name)
        if module == "_codecs" and name == "encode":
            return super().find_class(module, name)
        if module == "collections" and name == "OrderedDict":
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refusing to load {module}.{name} from an annotation file")


def load_pickle(path: Path, what: str = "annotation file") -> Any:
    """Contents of a (Python 2 or 3) annotation pickle holding numpy arrays and builtins only."""
    path = require_file(Path(path), what)
    data = path.read_bytes()
    try:
        return _DataUnpickler(io.BytesIO(data), encoding="latin1").load()
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError, ImportError) as e:
        raise DatasetFormatError(f"{path} is not a readable {what} pickle ({e})") from e


def load_json(path: Path, what: str = "annotation file") -> Any:
    path = require_file(Path(path), what)
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DatasetFormatError(f"{path} is not valid JSON ({e})") from e


# ----------------------------------------------------------------------------- geometry
def rodrigues(rotvec) -> np.ndarray:
    """(3, 3) rotation matrix of an axis-angle vector (Rodrigues' formula, float64)."""
    v = np.asarray(rotvec, dtype=np.float64).reshape(3)
    theta = float(np.linalg.norm(v))
    if theta < 1e-12:
        return np.eye(3)
    k = v / theta
    Kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(theta) * Kx + (1.0 - np.cos(theta)) * (Kx @ Kx)


def project_points(points: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(N, 2) pixels of (N, 3) camera-frame points (OpenCV pinhole, float64)."""
    p = np.asarray(points, dtype=np.float64) @ np.asarray(K, dtype=np.float64).T
    return p[:, :2] / p[:, 2:3]


def register_depth(depth: np.ndarray, K_depth: np.ndarray, R: np.ndarray, t: np.ndarray, K_color: np.ndarray,
                   size: tuple[int, int]) -> np.ndarray:
    """Re-project a depth map into another camera (for sensors whose depth is not registered).

    Every valid depth pixel is lifted to 3D with ``K_depth``, moved into the colour camera with
    ``x_c = x_d @ R.T + t`` (metres), projected with ``K_color`` to the nearest pixel of an image of
    ``size = (H, W)``; the nearest point wins (z-buffer). Pixels nothing lands on stay 0.

    Returns:
        (H, W) float32 depth in metres, z in the colour camera.
    """
    depth = np.asarray(depth, dtype=np.float64)
    v, u = np.nonzero(depth > 0)
    z = depth[v, u]
    Kd, Kc = np.asarray(K_depth, dtype=np.float64), np.asarray(K_color, dtype=np.float64)
    R, t = np.asarray(R, dtype=np.float64), np.asarray(t, dtype=np.float64)
    x, y = (u - Kd[0, 2]) / Kd[0, 0] * z, (v - Kd[1, 2]) / Kd[1, 1] * z
    X, Y, Z = (R[i, 0] * x + R[i, 1] * y + R[i, 2] * z + t[i] for i in range(3))
    front = Z > 1e-6
    X, Y, Z = X[front], Y[front], Z[front]
    uc = np.rint((Kc[0, 0] * X + Kc[0, 1] * Y) / Z + Kc[0, 2]).astype(np.int64)
    vc = np.rint(Kc[1, 1] * Y / Z + Kc[1, 2]).astype(np.int64)
    H, W = size
    ok = (uc >= 0) & (uc < W) & (vc >= 0) & (vc < H)
    pix, z = vc[ok] * W + uc[ok], Z[ok]
    order = np.lexsort((z, pix))  # by pixel, nearest first
    first = np.unique(pix[order], return_index=True)[1]
    out = np.zeros(H * W)
    out[pix[order][first]] = z[order][first]
    return out.reshape(H, W).astype(np.float32)


def box_corners(lo, hi) -> np.ndarray:
    """The 8 corners of the axis-aligned box [lo, hi] in hoikit's order (that of
    ``hoikit.data.synth.objects.box_corners``): corner ``4 i + 2 j + l`` is ``(x_i, y_j, z_l)`` with
    index 0 = lo, 1 = hi. (8, 3) float64."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    return np.array(list(itertools.product(*zip(lo, hi))), dtype=np.float64)


def tips_to_21(tips: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Place 5 fingertips (thumb, index, middle, ring, little) into hoikit's 21-keypoint layout.

    Returns ``(joints (21, D) float32, annotated (21,) bool)``: the fingertip slots 4, 8, 12, 16, 20
    hold the tips; every other slot (and every unannotated tip) is 0 with ``annotated`` False.
    """
    from ...hand.joints import FINGERTIPS

    tips = np.asarray(tips, dtype=np.float64)
    out = np.zeros((21, tips.shape[1]), dtype=np.float32)
    ann = np.zeros(21, dtype=bool)
    for k, j in enumerate(FINGERTIPS):
        if valid[k]:
            out[j] = tips[k]
            ann[j] = True
    return out, ann


# ----------------------------------------------------------------------------- base dataset
class AdapterDataset(torch.utils.data.Dataset):
    """Base of every adapter: a random-access ``Dataset`` of :class:`HOISample` with ``len``.

    Subclasses set ``name``, build ``self._items`` (one entry per sample, picklable) in their
    constructor and implement ``_load(item, index) -> HOISample``. ``options`` are the keyword
    arguments that shape the samples (stored in a converted dataset's manifest). Lazily built
    caches live in ``self._cache`` and are dropped when the dataset is pickled (DataLoader workers,
    ``hoikit data convert --workers``).
    """

    name = "adapter"

    def __init__(self, root: str | Path, split: str, options: dict | None = None):
        self.root = Path(root)
        self.split = split
        self.options = dict(options or {})
        self._items: Sequence = []
        self._cache: dict = {}

    def __len__(self) -> int:
        return len(self._items)

    def __getitem__(self, index: int) -> HOISample:
        if not isinstance(index, (int, np.integer)) or isinstance(index, bool):
            raise TypeError(f"index must be an int, got {type(index).__name__}")
        n = len(self._items)
        i = int(index) + n if index < 0 else int(index)
        if not 0 <= i < n:
            raise IndexError(f"index {index} out of range for {self.name}:{self.split} with {n} samples")
        return self._load(self._items[i], i).validate()

    def _load(self, item, index: int) -> HOISample:  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def source(self) -> str:
        return f"{self.name}:{self.split}"

    def describe(self) -> dict:
        """JSON-able description (the manifest's ``meta`` of a converted dataset)."""
        opts = {k: (str(v) if isinstance(v, Path) else v) for k, v in self.options.items()}
        return {"source": self.name, "split": self.split, "root": str(self.root), "config": opts,
                "num_samples": len(self)}

    def __getstate__(self):
        d = self.__dict__.copy()
        d["_cache"] = {}
        return d

    def __repr__(self) -> str:
        return f"{type(self).__name__}(root={str(self.root)!r}, split={self.split!r}, samples={len(self)})"
