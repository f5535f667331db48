"""EgoDexter, "ED" (Mueller et al., ICCV 2017): egocentric RGB-D (Intel RealSense SR300) of hands
interacting with objects in clutter, 3D fingertip annotations; Fig. 4(b-c) of Baek et al. (CVPR 2020).

Published format (the dataset page handtracker.mpi-inf.mpg.de/projects/OccludedHands/EgoDexter.htm;
layout, cameras and conventions as in Hao Meng's published ED reader and Mueller et al.'s SR300
calibration)::

    ROOT/data/<SEQ>/color/*.png              640 x 480 colour frames (sorted by name)
    ROOT/data/<SEQ>/depth/*.png              depth frames (depth camera)
    ROOT/data/<SEQ>/color_on_depth/*.png     colour registered to the depth camera
    ROOT/data/<SEQ>/annotation.txt_3D.txt    one line per frame: 5 "x, y, z;" groups (thumb, index,
                                             middle, ring, little), millimetres, depth camera
                                             (OpenCV axes); 0, 0, 0 = not annotated
    ROOT/data/<SEQ>/annotation.txt           the same fingertips in depth pixels "u, v;" (-1 = none)

with the sequences Desk, Fruits, Kitchen, Rotunda (3,190 frames, 1,485 with annotations). The tips
move to the colour camera with the depth -> colour extrinsics ``ED_DEPTH_TO_COLOR`` (mm); colour
intrinsics ``ED_COLOR_K``, depth intrinsics ``ED_DEPTH_K``. The hand is a left hand.

Split: ``test`` = the fingertip-annotated subset Baek et al. evaluate on (frames with at least one
annotated tip; ``annotated_only=False`` keeps all 3,190). Depth is not read (not registered to the
colour camera).
"""

from __future__ import annotations

import numpy as np

from ._common import check_split, require_file
from ._fingertips import FingertipDataset

__all__ = ["open_ed", "EgoDexterDataset", "ED_COLOR_K", "ED_DEPTH_K", "ED_DEPTH_TO_COLOR"]

ED_COLOR_K = np.array([[617.173, 0.0, 315.453], [0.0, 617.173, 242.259], [0.0, 0.0, 1.0]])
ED_DEPTH_K = np.array([[475.62, 0.0, 311.125], [0.0, 475.62, 245.965], [0.0, 0.0, 1.0]])
#: Depth-camera -> colour-camera extrinsics [R | t], t in millimetres.
ED_DEPTH_TO_COLOR = np.array([[1.0000, 0.00090442, -0.0074, 20.2365], [-0.00071933, 0.9997, 0.0248, 1.2846],
                              [0.0075, -0.0248, 0.9997, 5.7360]])
_SPLITS = {"test": "test", "evaluation": "test"}


class EgoDexterDataset(FingertipDataset):
    """The EgoDexter fingertip subset as :class:`HOISample`; see the module docstring (use :func:`open_ed`)."""

    name = "ed"
    K, E = ED_COLOR_K, ED_DEPTH_TO_COLOR

    def __init__(self, root, split="test", annotated_only=True):
        split = check_split("ed", split, _SPLITS)
        super().__init__(root, split, {"annotated_only": bool(annotated_only)})
        data = self._data_dir(self.root, "EgoDexter", "point --root at the EgoDexter folder holding data/")
        seqs = sorted(p.name for p in data.iterdir() if p.is_dir())
        if not seqs:
            raise FileNotFoundError(f"EgoDexter: expected sequence folders (Desk, Fruits, Kitchen, Rotunda) in {data}")
        self._collect(data, seqs, lambda s: require_file(s / "annotation.txt_3D.txt", f"ED 3D fingertips of {s.name}"))

    def _valid(self, tips_mm: np.ndarray) -> np.ndarray:
        return np.isfinite(tips_mm).all(1) & (np.abs(tips_mm).max(1) > 1e-6)

    def _to_opencv(self, tips_mm: np.ndarray) -> np.ndarray:
        return tips_mm


def open_ed(root, split: str = "test", annotated_only: bool = True) -> EgoDexterDataset:
    """Open the EgoDexter test set (fingertips in hoikit's slots 4, 8, 12, 16, 20).

    Args:
        root: the EgoDexter folder (holding ``data/``), or its ``data`` folder.
        split: ``"test"``.
        annotated_only: keep only frames with at least one annotated fingertip (Baek et al.'s subset).

    Returns:
        an :class:`EgoDexterDataset` of single-view :class:`HOISample` (colour camera, metres).
    """
    return EgoDexterDataset(root, split, annotated_only)
