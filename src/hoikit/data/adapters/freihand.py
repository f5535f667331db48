"""FreiHAND (Zimmermann et al., ICCV 2019): single right hands, some holding objects, green screen.

Published format (``FreiHAND_pub_v2``; ``utils/fh_utils.py`` and ``utils/model.py`` of
lmb-freiburg/freihand)::

    ROOT/training/rgb/00000000.jpg ...   224 x 224; 4 x 32,560 images: id + 32560 * k for the
                                         sample versions k = gs, hom, sample, auto
    ROOT/training/mask/00000000.jpg      32,560 hand masks (JPEG, thresholded at 128)
    ROOT/training_K.json                 32,560 x (3, 3) intrinsics, pixels
    ROOT/training_xyz.json               32,560 x (21, 3) joints, metres, camera frame, hoikit order
    ROOT/training_mano.json              32,560 x (1, 61): pose (48) | shape (10) | uv_root (2) | scale (1)
    ROOT/training_verts.json             32,560 x (778, 3) MANO vertices, metres
    ROOT/evaluation/rgb/00000000.jpg     3,960 images; evaluation_K.json (+ in v2 evaluation_xyz.json,
                                         evaluation_verts.json, evaluation_mano.json)

The MANO pose is for MANO with ``flat_hand_mean=False`` (``HandModel(use_mean_pca=False,
use_mean_pose=True)`` in the toolbox); the translation is not stored: the toolbox places the hand
so that keypoint 9 (middle MCP) lands on the annotated root, which the adapter reproduces with the
annotated ``xyz[9]``. Cameras are OpenCV.

Splits: ``training`` (``sample_version`` ``"gs"`` (default) / ``"hom"`` / ``"sample"`` /
``"auto"``, or ``"all"`` for all 130,240 images) and ``evaluation`` (3,960; ground truth only in
the v2 release, else the samples carry ``rgb`` and ``K`` and predictions go to CodaLab).
"""

from __future__ import annotations

import os

import numpy as np

from ..schema import HOISample
from ._common import AdapterDataset, DatasetFormatError, check_split, f32, load_json, project_points, read_mask, read_rgb, require_dir, require_file
from ._mano import ManoBank

__all__ = ["open_freihand", "FreiHANDDataset", "SAMPLE_VERSIONS", "FREIHAND_TIP_VERTEX_IDS"]

SAMPLE_VERSIONS = ("gs", "hom", "sample", "auto")
#: The toolbox's fingertip vertices (``kpId2vertices`` of ``utils/mano_utils.py``).
FREIHAND_TIP_VERTEX_IDS = (744, 320, 443, 555, 672)
_SPLITS = {"training": "training", "train": "training", "evaluation": "evaluation", "test": "evaluation"}


class FreiHANDDataset(AdapterDataset):
    """A FreiHAND split as :class:`HOISample`; see the module docstring (use :func:`open_freihand`)."""

    name = "freihand"

    def __init__(self, root, split="evaluation", sample_version="gs", mano=None, vertices=False):
        split = check_split("freihand", split, _SPLITS)
        if sample_version not in SAMPLE_VERSIONS + ("all",):
            raise ValueError(f"freihand: sample_version must be one of {SAMPLE_VERSIONS + ('all',)}, got {sample_version!r}")
        if split == "evaluation" and sample_version != "gs":
            raise ValueError("freihand: the evaluation split has only the 'gs' sample version")
        super().__init__(root, split, {"sample_version": sample_version, "mano": mano, "vertices": bool(vertices)})
        hint = "point --root at the unzipped FreiHAND_pub_v2 folder holding training/, evaluation/ and the *.json files"
        require_dir(self.root, "FreiHAND root", hint)
        self.rgb_dir = require_dir(self.root / split / "rgb", f"FreiHAND {split} images", hint)
        self.K = load_json(require_file(self.root / f"{split}_K.json", f"FreiHAND {split} intrinsics", hint))
        n = len(self.K)
        self.xyz = self.mano_params = None
        xyz_p, mano_p = self.root / f"{split}_xyz.json", self.root / f"{split}_mano.json"
        if split == "training" or xyz_p.is_file():
            self.xyz = load_json(require_file(xyz_p, f"FreiHAND {split} joints", hint))
        if split == "training" or mano_p.is_file():
            self.mano_params = load_json(require_file(mano_p, f"FreiHAND {split} MANO parameters", hint))
        for nm, arr in (("xyz", self.xyz), ("mano", self.mano_params)):
            if arr is not None and len(arr) != n:
                raise DatasetFormatError(f"FreiHAND size mismatch: {split}_{nm}.json holds {len(arr)} entries but "
                                         f"{split}_K.json {n} (files of different releases?)")
        # numpy copies: a fraction of the memory of the JSON lists (and cheap to pickle to workers)
        self.K = self._array(self.K, (n, 3, 3), f"{split}_K.json")
        if self.xyz is not None:
            self.xyz = self._array(self.xyz, (n, 21, 3), f"{split}_xyz.json")
        if self.mano_params is not None:
            self.mano_params = self._array(self.mano_params, (n, 61), f"{split}_mano.json", flat=True)
        self.num_unique = n
        per_entry = 4 if split == "training" else 1  # training: 4 image versions per annotation
        images = sum(1 for e in os.scandir(self.rgb_dir) if e.name.endswith(".jpg"))
        if images > per_entry * n:
            raise DatasetFormatError(f"FreiHAND size mismatch: {split}_K.json holds {n} entries but {split}/rgb holds "
                                     f"{images} images (expected at most {per_entry * n}); the annotations and images "
                                     f"come from different releases or a partial download: {hint}")
        if split == "training":
            require_dir(self.root / "training" / "mask", "FreiHAND training masks", hint)
        versions = list(range(4)) if sample_version == "all" else [SAMPLE_VERSIONS.index(sample_version)]
        self._items = [(v, i) for v in versions for i in range(n)]
        self.mano = None if mano is None else ManoBank(mano)

    @staticmethod
    def _array(lst, shape, name, flat=False) -> np.ndarray:
        try:
            a = np.asarray(lst, dtype=np.float64)
        except ValueError as e:
            raise DatasetFormatError(f"FreiHAND {name}: entries of unequal shapes ({e})") from e
        if flat:
            a = a.reshape(a.shape[0], -1) if a.ndim >= 2 else a
        if a.shape != shape:
            what = "pose 48, shape 10, uv_root 2, scale 1" if flat else "the published layout"
            raise DatasetFormatError(f"FreiHAND {name} has shape {a.shape}, expected {shape} ({what})")
        return a

    def _verts(self):
        if "verts" not in self._cache:
            p = require_file(self.root / f"{self.split}_verts.json", f"FreiHAND {self.split} vertices")
            v = load_json(p)
            if len(v) != self.num_unique:
                raise DatasetFormatError(f"{p} holds {len(v)} entries, expected {self.num_unique}")
            self._cache["verts"] = v
        return self._cache["verts"]

    def _load(self, item, index: int) -> HOISample:
        v, i = item
        img_id = i + self.num_unique * v
        K = self.K[i]
        out = dict(rgb=read_rgb(self.rgb_dir / f"{img_id:08d}.jpg"), K=f32(K), cam_R=np.eye(3, dtype=np.float32),
                   cam_t=np.zeros(3, dtype=np.float32), hand_side="right", sample_id=img_id, source=self.source)
        if self.split == "training":
            out["mask_hand"] = read_mask(self.root / "training" / "mask" / f"{i:08d}.jpg")
        xyz = None
        if self.xyz is not None:
            xyz = self.xyz[i]
            out["joints_3d"], out["joints_2d"] = f32(xyz), f32(project_points(xyz, K))
        if self.options["vertices"]:
            out["hand_vertices"] = f32(self._verts()[i])
        if self.mano_params is not None:
            theta = self.mano_params[i]
            out["hand_shape"] = f32(theta[48:58])
            if self.mano is not None:
                pose = self.mano.pose_add_mean(theta[:48], "right")
                out["hand_pose"] = f32(pose)
                if xyz is not None:
                    verts, joints = self.mano.forward(pose, theta[48:58], None, "right")
                    trans = xyz[9] - joints[9]
                    out["hand_trans"] = f32(trans)
                    if "hand_vertices" not in out:
                        out["hand_vertices"] = f32(verts + trans)
        return HOISample(**out)


def open_freihand(root, split: str = "evaluation", sample_version: str = "gs", mano=None,
                  vertices: bool = False) -> FreiHANDDataset:
    """Open a FreiHAND split.

    Args:
        root: the unzipped FreiHAND folder (``FreiHAND_pub_v2``).
        split: ``"training"`` or ``"evaluation"``.
        sample_version: training image version (``"gs"``, ``"hom"``, ``"sample"``, ``"auto"`` or
            ``"all"``).
        mano: MANO model folder or file; enables ``hand_pose`` (flat-mean axis-angle),
            ``hand_trans`` and MANO ``hand_vertices``.
        vertices: read ``hand_vertices`` from ``<split>_verts.json`` (large: loaded once, on first use).

    Returns:
        a :class:`FreiHANDDataset` of single-view :class:`HOISample` (camera frame, metres).
    """
    return FreiHANDDataset(root, split, sample_version, mano, vertices)
