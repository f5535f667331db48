"""Dexter+Object, "DO" (Sridhar et al., ECCV 2016): one hand manipulating a cuboid, Creative Senz3D
RGB-D, 3D fingertip annotations; the main HOI benchmark of Baek et al. (CVPR 2020, Fig. 4(a)).

Published format (the dataset page handtracker.mpi-inf.mpg.de/projects/RealtimeHO/dexter+object.htm;
layout, cameras and conventions as in Hao Meng's and Dreher's published DO readers)::

    ROOT/data/<SEQ>/color/*.png                 640 x 480 colour frames (sorted by name)
    ROOT/data/<SEQ>/depth/*.png                 320 x 240 depth frames (depth camera)
    ROOT/data/<SEQ>/annotations/<SEQ>3D.txt     one line per frame: 5 "x, y, z" groups (thumb, index,
                                                middle, ring, little) separated by ';', millimetres,
                                                depth camera with x and y pointing left and up;
                                                z = 32001 marks a missing fingertip
    ROOT/data/<SEQ>/annotations/<SEQ>2D.txt     the same fingertips in depth-image pixels "u, v"

with the six sequences Grasp1, Grasp2, Occlusion, Rigid, Pinch, Rotate (3,145 frames). The
annotations move to the colour camera by negating x and y (OpenCV axes) and applying the depth ->
colour extrinsics ``DO_DEPTH_TO_COLOR`` (mm); colour intrinsics ``DO_COLOR_K``, depth intrinsics
``DO_DEPTH_K``. The hand is a left hand.

Split: ``test``, all frames of the six sequences (DO has no training split); tips with z = 32001
are not annotated (``joints_valid`` False). ``annotated_only=True`` drops frames without any
annotated tip. Depth is not read: it is a 320 x 240 map of another camera (not registered).
"""

from __future__ import annotations

import numpy as np

from ._common import check_split, require_file
from ._fingertips import FingertipDataset

__all__ = ["open_do", "DexterObjectDataset", "DO_SEQUENCES", "DO_COLOR_K", "DO_DEPTH_K", "DO_DEPTH_TO_COLOR"]

DO_SEQUENCES = ("Grasp1", "Grasp2", "Occlusion", "Rigid", "Pinch", "Rotate")
DO_COLOR_K = np.array([[587.45209, 0.0, 325.0], [0.0, 600.67456, 249.0], [0.0, 0.0, 1.0]])
DO_DEPTH_K = np.array([[224.502, 0.0, 160.0], [0.0, 230.494, 120.0], [0.0, 0.0, 1.0]])
#: Depth-camera (OpenCV axes) -> colour-camera extrinsics [R | t], t in millimetres.
DO_DEPTH_TO_COLOR = np.array([[0.9999, 0.0034, 0.0161, 19.0473], [-0.0033, 1.0000, -0.0079, -1.8514],
                              [-0.0162, 0.0079, 0.9998, -4.7501]])
DO_MISSING = 32001.0
_SPLITS = {"test": "test", "evaluation": "test"}


class DexterObjectDataset(FingertipDataset):
    """The Dexter+Object test set as :class:`HOISample`; see the module docstring (use :func:`open_do`)."""

    name = "do"
    K, E = DO_COLOR_K, DO_DEPTH_TO_COLOR

    def __init__(self, root, split="test", annotated_only=False):
        split = check_split("do", split, _SPLITS)
        super().__init__(root, split, {"annotated_only": bool(annotated_only)})
        data = self._data_dir(self.root, "Dexter+Object", "point --root at the Dexter+Object folder holding data/")
        self._collect(data, DO_SEQUENCES, lambda s: require_file(s / "annotations" / f"{s.name}3D.txt",
                                                                 f"DO 3D fingertips of {s.name}"))

    def _valid(self, tips_mm: np.ndarray) -> np.ndarray:
        return np.isfinite(tips_mm).all(1) & (tips_mm[:, 2] != DO_MISSING)

    def _to_opencv(self, tips_mm: np.ndarray) -> np.ndarray:
        return tips_mm * np.array([-1.0, -1.0, 1.0])


def open_do(root, split: str = "test", annotated_only: bool = False) -> DexterObjectDataset:
    """Open the Dexter+Object test set (fingertips in hoikit's slots 4, 8, 12, 16, 20).

    Args:
        root: the Dexter+Object folder (holding ``data/``), or its ``data`` folder.
        split: ``"test"``.
        annotated_only: drop frames without any annotated fingertip.

    Returns:
        a :class:`DexterObjectDataset` of single-view :class:`HOISample` (colour camera, metres).
    """
    return DexterObjectDataset(root, split, annotated_only)
