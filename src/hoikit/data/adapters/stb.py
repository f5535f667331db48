"""STB, the Stereo Hand Pose Tracking Benchmark (Zhang et al., ICIP 2017): one subject's left hand,
hand only, 12 sequences of 1,500 frames, a stereo pair (Point Grey Bumblebee2, "BB") and an Intel
RealSense F200 colour + depth camera ("SK").

Published format (the dataset's readme.txt, as quoted by the STB readers of hand_shape_pose
(Ge et al. 2019), chainer-hand-pose and Spurr et al.'s ``create_db.m``)::

    ROOT/images/B1Counting/SK_color_0.png ...    640 x 480 RGB of the F200 colour camera
    ROOT/images/B1Counting/SK_depth_0.png ...    F200 depth (depth camera), value = R + 256 G
    ROOT/images/B1Counting/BB_left_0.png, BB_right_0.png   640 x 480 stereo pair
    ROOT/labels/B1Counting_SK.mat                ``handPara (3, 21, 1500)``, millimetres, F200 depth camera
    ROOT/labels/B1Counting_BB.mat                ``handPara (3, 21, 1500)``, millimetres, left BB camera

Joint order of ``handPara``: palm centre, then little, ring, middle, index, thumb, each from the
MCP to the tip (``loc_bn_palm_L``, ``loc_bn_pinky_L_01..04``, ...). Cameras (readme):

* SK colour: fx 607.92271, fy 607.88192, cx 314.78337, cy 236.42484; the depth camera fx
  475.62768, fy 474.77709, cx 336.41179, cy 238.77962; rotation vector [0.00531, -0.01196, 0.00301]
  and translation [-24.0381, -0.4563, -1.2326] mm take colour-camera coordinates to depth-camera
  ones, so labels move to the colour camera with ``x_c = (x_d - t) @ R`` (Rodrigues(R)).
* BB: fx = fy 822.79041, cx 318.47345, cy 250.31296, baseline 120.054 mm: the right camera sees
  ``x_r = x_l - (120.054, 0, 0)`` mm.

The root keypoint is the **palm centre**, not the wrist. ``root_joint="palm"`` (default) keeps it
in slot 0 of hoikit's order, as Zimmermann & Brox's STB evaluation does (the ``stb`` protocol's
root-relative 20-50 mm AUC that Baek et al., CVPR 2020, report in Fig. 4(d)); ``root_joint="wrist"``
replaces it by the wrist extrapolated as ``2 palm - ring MCP`` (``palm2wrist`` of Ge et al.).

Splits (Zimmermann & Brox 2017): ``train`` = B2-B6 Counting and Random (15,000 frames), ``test`` =
B1Counting and B1Random (3,000 frames). (Baek et al. write "15,000 testing frames"; hoikit follows
the split its compared methods use.)
"""

from __future__ import annotations

import numpy as np

from ..schema import HOISample
from ._common import (
    AdapterDataset, DatasetFormatError, check_split, f32, project_points, read_image_raw, read_rgb, register_depth,
    require_dir, require_file, rodrigues,
)

__all__ = ["open_stb", "STBDataset", "STB_SEQUENCES", "STB_TO_HOIKIT", "SK_K", "SK_DEPTH_K", "BB_K"]

STB_SEQUENCES = {
    "train": tuple(f"B{i}{kind}" for i in range(2, 7) for kind in ("Counting", "Random")),
    "test": ("B1Counting", "B1Random"),
}
_SPLITS = {"train": "train", "training": "train", "test": "test", "evaluation": "test"}
#: hoikit keypoint index of each position of STB's order.
STB_TO_HOIKIT = (0, 17, 18, 19, 20, 13, 14, 15, 16, 9, 10, 11, 12, 5, 6, 7, 8, 1, 2, 3, 4)
SK_K = np.array([[607.92271, 0.0, 314.78337], [0.0, 607.88192, 236.42484], [0.0, 0.0, 1.0]])
SK_DEPTH_K = np.array([[475.62768, 0.0, 336.41179], [0.0, 474.77709, 238.77962], [0.0, 0.0, 1.0]])
SK_ROT_VEC = (0.00531, -0.01196, 0.00301)
SK_TRANS_MM = (-24.0381, -0.4563, -1.2326)
BB_K = np.array([[822.79041, 0.0, 318.47345], [0.0, 822.79041, 250.31296], [0.0, 0.0, 1.0]])
BB_BASELINE_MM = 120.054
_CAMERAS = {"SK": ("SK", "SK_color"), "BB_left": ("BB", "BB_left"), "BB_right": ("BB", "BB_right")}


def _to_camera(xyz_mm: np.ndarray, camera: str) -> np.ndarray:
    """Labels (N, 21, 3) mm in their file's frame -> the chosen camera, metres."""
    if camera == "SK":
        x = (xyz_mm - np.asarray(SK_TRANS_MM)) @ rodrigues(SK_ROT_VEC)
    elif camera == "BB_right":
        x = xyz_mm - np.array([BB_BASELINE_MM, 0.0, 0.0])
    else:
        x = xyz_mm
    return x / 1000.0


class STBDataset(AdapterDataset):
    """An STB split as :class:`HOISample`; see the module docstring (use :func:`open_stb`)."""

    name = "stb"

    def __init__(self, root, split="test", camera="SK", root_joint="palm", depth=False):
        split = check_split("stb", split, _SPLITS)
        if camera not in _CAMERAS:
            raise ValueError(f"stb: camera must be one of {sorted(_CAMERAS)}, got {camera!r}")
        if root_joint not in ("palm", "wrist"):
            raise ValueError(f"stb: root_joint must be 'palm' or 'wrist', got {root_joint!r}")
        if depth and camera != "SK":
            raise ValueError("stb: depth exists only for the SK (RealSense) camera")
        super().__init__(root, split, {"camera": camera, "root_joint": root_joint, "depth": bool(depth)})
        hint = "point --root at the STB folder holding images/ and labels/"
        require_dir(self.root, "STB root", hint)
        labels, images = require_dir(self.root / "labels", "STB labels", hint), require_dir(self.root / "images", "STB images", hint)
        self.joints = []
        items = []
        kind = _CAMERAS[camera][0]
        for si, seq in enumerate(STB_SEQUENCES[split]):
            require_dir(images / seq, f"STB images of {seq}", hint)
            mat = require_file(labels / f"{seq}_{kind}.mat", f"STB {kind} labels of {seq}", hint)
            xyz = self._read_mat(mat)
            cam = _to_camera(xyz, camera)
            if root_joint == "wrist":
                ring_mcp = cam[:, 5]
                cam = cam.copy()
                cam[:, 0] = 2.0 * cam[:, 0] - ring_mcp
            hk = np.empty_like(cam)
            hk[:, list(STB_TO_HOIKIT)] = cam
            self.joints.append(hk)
            items += [(si, seq, i) for i in range(len(hk))]
        self._items = items
        self.K = {"SK": SK_K, "BB_left": BB_K, "BB_right": BB_K}[camera]

    @staticmethod
    def _read_mat(path) -> np.ndarray:
        from scipy.io import loadmat

        try:
            m = loadmat(str(path))
        except (ValueError, OSError, TypeError) as e:
            raise DatasetFormatError(f"{path} is not a readable MATLAB file ({e})") from e
        hp = m.get("handPara")
        if hp is None or hp.ndim != 3 or hp.shape[:2] != (3, 21):
            raise DatasetFormatError(f"{path}: expected 'handPara' of shape (3, 21, frames), got "
                                     f"{None if hp is None else hp.shape}")
        return np.asarray(hp, dtype=np.float64).transpose(2, 1, 0)

    def _load(self, item, index: int) -> HOISample:
        si, seq, i = item
        d = self.root / "images" / seq
        j = self.joints[si][i]
        prefix = _CAMERAS[self.options["camera"]][1]
        out = dict(rgb=read_rgb(d / f"{prefix}_{i}.png"), K=f32(self.K), cam_R=np.eye(3, dtype=np.float32),
                   cam_t=np.zeros(3, dtype=np.float32), joints_3d=f32(j), joints_2d=f32(project_points(j, self.K)),
                   hand_side="left", sample_id=index, sequence_id=si, frame_index=i, source=self.source)
        if self.options["depth"]:
            raw = read_image_raw(d / f"SK_depth_{i}.png")
            if raw.ndim != 3:
                raise DatasetFormatError(f"{d / f'SK_depth_{i}.png'} must be a 3-channel STB depth PNG (R + 256 G)")
            dep = (raw[..., 0].astype(np.float64) + 256.0 * raw[..., 1]) / 1000.0
            R = rodrigues(SK_ROT_VEC)  # x_c = (x_d - t) @ R = x_d @ (R.T).T - t @ R
            out["depth"] = register_depth(dep, SK_DEPTH_K, R.T, -(np.asarray(SK_TRANS_MM) / 1000.0) @ R, SK_K,
                                          out["rgb"].shape[:2])
        return HOISample(**out)


def open_stb(root, split: str = "test", camera: str = "SK", root_joint: str = "palm", depth: bool = False) -> STBDataset:
    """Open an STB split.

    Args:
        root: the STB folder (``images/``, ``labels/``).
        split: ``"train"`` (B2-B6) or ``"test"`` (B1).
        camera: ``"SK"`` (RealSense colour), ``"BB_left"`` or ``"BB_right"``.
        root_joint: ``"palm"`` (STB's own root, Zimmermann & Brox's protocol) or ``"wrist"``.
        depth: read the SK depth, re-projected into the colour camera (it is not registered).

    Returns:
        an :class:`STBDataset` of single-view :class:`HOISample` (camera frame, metres).
    """
    return STBDataset(root, split, camera, root_joint, depth)
