"""DexYCB (Chao et al., CVPR 2021): 10 subjects grasping 20 YCB objects, 8 RGB-D cameras.

Published format (the dataset's README and ``dex_ycb_toolkit/dex_ycb.py`` of NVlabs/dex-ycb-toolkit)::

    ROOT/20200709-subject-01/20200709_141754/meta.yml           per sequence: serials, num_frames,
                                                                ycb_ids, ycb_grasp_ind, mano_sides,
                                                                mano_calib
    ROOT/<subject>/<sequence>/<serial>/color_000000.jpg          640 x 480 RGB
    ROOT/<subject>/<sequence>/<serial>/aligned_depth_to_color_000000.png   uint16, millimetres
    ROOT/<subject>/<sequence>/<serial>/labels_000000.npz         seg, pose_y, pose_m, joint_3d, joint_2d
    ROOT/calibration/intrinsics/<serial>_640x480.yml             color: {fx, fy, ppx, ppy}
    ROOT/calibration/mano_<mano_calib>/mano.yml                  betas (10)
    ROOT/models/<ycb name>/textured_simple.obj                   object meshes, metres

``labels_*.npz``: ``seg (480, 640) uint8`` (0 background, 1-21 YCB object id, 255 hand),
``pose_y (num_obj, 3, 4)`` object-to-camera ``[R | t]`` (metres), ``pose_m (1, 51)`` MANO pose
(``[:, :48]`` global axis-angle + 45 PCA coefficients for manopth's ``ManoLayer(use_pca=True,
ncomps=45, flat_hand_mean=False)``, ``[:, 48:51]`` translation; all 0 without a hand),
``joint_3d (1, 21, 3)`` metres and ``joint_2d (1, 21, 2)`` pixels in hoikit's order (the
toolkit's ``_MANO_JOINTS``; all -1 without a hand). Cameras are OpenCV (RealSense colour).

Splits are the toolkit's: ``<setup>_<train|val|test>`` with setups ``s0`` (seen subjects, views
and objects: sequences ``i % 5 != 4`` train, ``i % 5 == 4`` val (subjects 1-2) / test (3-10)),
``s1`` (unseen subjects), ``s2`` (unseen views), ``s3`` (unseen objects). A split enumerates
(sequence, camera, frame) in the toolkit's order, so sample indices match the toolkit's.

``filtered=True`` (default for ``s0_train`` / ``s0_test``) gives the version of the Sensors 2026
RGB-D paper (Sec. 4.1, from AlignSDF / gSDF): right hands only, videos resampled to 6 fps (frames
``f % 5 == 0``), frames without hand-object interaction removed: 29,656 training and 5,928 test
samples. The exact lists are gSDF's ``datasets/dexycb/splits/{train_s0_29k,test_s0_5k}.json``
(toolkit indices), read from ``ROOT/splits/`` or ``split_file``. Without them the rule is applied
here (gSDF's ``cocoify_dexycb.py`` test-set rule): keep a frame when the grasped object's mesh comes
within ``contact_mm`` (5 mm) of the MANO hand mesh, which needs ``mano`` and the object meshes;
gSDF's training list was made from the frames it had SDF samples for, so it may differ slightly.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..schema import HOISample
from ._common import (
    AdapterDataset, DatasetFormatError, box_corners, f32, load_json, read_image_raw, read_rgb, require_dir,
    require_file,
)
from ._mano import ManoBank
from ._yaml import load_yaml

__all__ = ["open_dexycb", "DexYCBDataset", "SUBJECTS", "SERIALS", "YCB_CLASSES", "FILTERED_SPLIT_FILES", "toolkit_split"]

SUBJECTS = (
    "20200709-subject-01", "20200813-subject-02", "20200820-subject-03", "20200903-subject-04",
    "20200908-subject-05", "20200918-subject-06", "20200928-subject-07", "20201002-subject-08",
    "20201015-subject-09", "20201022-subject-10",
)
SERIALS = ("836212060125", "839512060362", "840412060917", "841412060263", "932122060857", "932122060861",
           "932122061900", "932122062010")
YCB_CLASSES = {
    1: "002_master_chef_can", 2: "003_cracker_box", 3: "004_sugar_box", 4: "005_tomato_soup_can",
    5: "006_mustard_bottle", 6: "007_tuna_fish_can", 7: "008_pudding_box", 8: "009_gelatin_box",
    9: "010_potted_meat_can", 10: "011_banana", 11: "019_pitcher_base", 12: "021_bleach_cleanser", 13: "024_bowl",
    14: "025_mug", 15: "035_power_drill", 16: "036_wood_block", 17: "037_scissors", 18: "040_large_marker",
    19: "051_large_clamp", 20: "052_extra_large_clamp", 21: "061_foam_brick",
}
FILTERED_SPLIT_FILES = {"s0_train": "train_s0_29k.json", "s0_test": "test_s0_5k.json"}
_H, _W = 480, 640


def toolkit_split(setup: str, split: str) -> tuple[list[int], list[int], list[int]]:
    """(subject indices, serial indices, sequence indices) of a toolkit setup and split."""
    all_subj, all_ser = list(range(10)), list(range(8))
    table = {
        ("s0", "train"): (all_subj, all_ser, [i for i in range(100) if i % 5 != 4]),
        ("s0", "val"): ([0, 1], all_ser, [i for i in range(100) if i % 5 == 4]),
        ("s0", "test"): (list(range(2, 10)), all_ser, [i for i in range(100) if i % 5 == 4]),
        ("s1", "train"): ([0, 1, 2, 3, 4, 5, 9], all_ser, list(range(100))),
        ("s1", "val"): ([6], all_ser, list(range(100))),
        ("s1", "test"): ([7, 8], all_ser, list(range(100))),
        ("s2", "train"): (all_subj, [0, 1, 2, 3, 4, 5], list(range(100))),
        ("s2", "val"): (all_subj, [6], list(range(100))),
        ("s2", "test"): (all_subj, [7], list(range(100))),
        ("s3", "train"): (all_subj, all_ser, [i for i in range(100) if i // 5 not in (3, 7, 11, 15, 19)]),
        ("s3", "val"): (all_subj, all_ser, [i for i in range(100) if i // 5 in (3, 19)]),
        ("s3", "test"): (all_subj, all_ser, [i for i in range(100) if i // 5 in (7, 11, 15)]),
    }
    if (setup, split) not in table:
        raise ValueError(f"dexycb: unknown split {setup}_{split}; choose <s0|s1|s2|s3>_<train|val|test>")
    return table[(setup, split)]


class DexYCBDataset(AdapterDataset):
    """A DexYCB split as :class:`HOISample`; see the module docstring (use :func:`open_dexycb`)."""

    name = "dexycb"

    def __init__(self, root, split="s0_test", filtered=None, split_file=None, mano=None, depth=True,
                 object_mesh=False, contact_mm=5.0):
        parts = str(split).split("_")
        if len(parts) != 2:
            raise ValueError(f"dexycb: split must look like s0_test (<setup>_<train|val|test>), got {split!r}")
        setup, sub = parts
        subj_i, ser_i, seq_i = toolkit_split(setup, sub)
        if filtered is None:
            filtered = split in FILTERED_SPLIT_FILES or split_file is not None
        super().__init__(root, split, {"filtered": bool(filtered), "split_file": split_file, "mano": mano,
                                       "depth": bool(depth), "object_mesh": bool(object_mesh),
                                       "contact_mm": float(contact_mm)})
        hint = "point --root at the DexYCB folder (DEX_YCB_DIR) holding the 10 subject folders, calibration/ and models/"
        require_dir(self.root, "DexYCB root", hint)
        calib = require_dir(self.root / "calibration", "DexYCB calibration", hint)
        self.mano = None if mano is None else ManoBank(mano)
        self.serials = [SERIALS[i] for i in ser_i]
        self.K = []
        for s in self.serials:
            intr = load_yaml(require_file(calib / "intrinsics" / f"{s}_{_W}x{_H}.yml", f"DexYCB intrinsics of camera {s}"))
            c = (intr or {}).get("color")
            if not isinstance(c, dict) or not all(k in c for k in ("fx", "fy", "ppx", "ppy")):
                raise DatasetFormatError(f"{calib / 'intrinsics' / (s + '_640x480.yml')} lacks color: fx, fy, ppx, ppy")
            self.K.append(f32([[c["fx"], 0, c["ppx"]], [0, c["fy"], c["ppy"]], [0, 0, 1]]))
        self.sequences, self.seq_meta = [], []
        mapping = []
        for si in subj_i:
            subj = require_dir(self.root / SUBJECTS[si], f"DexYCB subject {SUBJECTS[si]}", hint)
            seqs = sorted(p for p in os.listdir(subj) if (subj / p).is_dir())
            if len(seqs) != 100:
                raise DatasetFormatError(f"{subj} holds {len(seqs)} sequences; every DexYCB subject has 100 "
                                         "(an incomplete download or another version)")
            for qi in seq_i:
                q = f"{SUBJECTS[si]}/{seqs[qi]}"
                meta = load_yaml(require_file(self.root / q / "meta.yml", "DexYCB sequence meta"))
                for k in ("num_frames", "ycb_ids", "ycb_grasp_ind", "mano_sides", "mano_calib"):
                    if k not in (meta or {}):
                        raise DatasetFormatError(f"{self.root / q / 'meta.yml'} lacks {k!r}")
                mcal = load_yaml(require_file(calib / f"mano_{meta['mano_calib'][0]}" / "mano.yml", "DexYCB MANO calibration"))
                if "betas" not in (mcal or {}):
                    raise DatasetFormatError(f"{calib / ('mano_' + str(meta['mano_calib'][0])) / 'mano.yml'} lacks 'betas'")
                s = len(self.sequences)
                self.sequences.append(q)
                self.seq_meta.append({"ycb_ids": [int(i) for i in meta["ycb_ids"]],
                                      "grasp_ind": int(meta["ycb_grasp_ind"]), "side": str(meta["mano_sides"][0]),
                                      "betas": [float(b) for b in mcal["betas"]]})
                for c in range(len(self.serials)):
                    for f in range(int(meta["num_frames"])):
                        mapping.append((s, c, f))
        self.num_toolkit_samples = len(mapping)
        if filtered:
            keep = self._filtered_indices(split, split_file, mapping)
            self._items = [(i,) + mapping[i] for i in keep]
        else:
            self._items = [(i,) + m for i, m in enumerate(mapping)]

    # ------------------------------------------------------------------ filtering (the RGB-D paper's Sec. 4.1)
    def _filtered_indices(self, split, split_file, mapping) -> list[int]:
        path = None
        if split_file is not None:
            path = require_file(Path(split_file), "DexYCB filtered split list")
        elif split in FILTERED_SPLIT_FILES:
            cand = self.root / "splits" / FILTERED_SPLIT_FILES[split]
            path = cand if cand.is_file() else None
        if path is not None:
            ids = load_json(path, "DexYCB split list")
            if not isinstance(ids, list):
                raise DatasetFormatError(f"{path} must be a JSON list of toolkit sample indices like \"00000010\"")
            ids = sorted(int(i) for i in ids)
            if ids and ids[-1] >= len(mapping):
                raise DatasetFormatError(f"{path} refers to sample {ids[-1]} but {split} has {len(mapping)} samples here: "
                                         "the list belongs to another DexYCB copy or split")
            return ids
        if split not in FILTERED_SPLIT_FILES:
            raise ValueError(f"DexYCB has no filtered {split!r} split (the Sensors 2026 RGB-D paper filters s0_train "
                             "and s0_test); pass filtered=False or a split_file")
        if self.mano is None:
            raise FileNotFoundError(
                f"DexYCB filtered {split}: expected gSDF's list {self.root / 'splits' / FILTERED_SPLIT_FILES[split]} "
                "(or split_file=PATH); without it the hand-object contact filter needs mano=<MANO model folder>")
        return [i for i, (s, c, f) in enumerate(mapping) if f % 5 == 0 and self.seq_meta[s]["side"] == "right"
                and self._in_contact(s, c, f)]

    def _in_contact(self, s: int, c: int, f: int) -> bool:
        from scipy.spatial import cKDTree

        lab = self._labels(s, c, f)
        if np.all(lab["joint_3d"] == -1):
            return False
        m = self.seq_meta[s]
        verts = self._hand_vertices(lab, m)
        ov, _ = self._object_mesh(m["ycb_ids"][m["grasp_ind"]])
        P = np.asarray(lab["pose_y"][m["grasp_ind"]], dtype=np.float64)
        d, _ = cKDTree(verts).query(ov @ P[:, :3].T + P[:, 3])
        return bool(d.min() <= self.options["contact_mm"] / 1000.0)

    # ------------------------------------------------------------------ pieces
    def _dir(self, s: int, c: int) -> Path:
        return self.root / self.sequences[s] / self.serials[c]

    def _labels(self, s: int, c: int, f: int) -> dict:
        p = require_file(self._dir(s, c) / f"labels_{f:06d}.npz", "DexYCB labels")
        try:
            with np.load(p, allow_pickle=False) as z:
                lab = {k: z[k] for k in z.files}
        except (ValueError, OSError) as e:
            raise DatasetFormatError(f"{p} is not a readable npz ({e})") from e
        for k, shp in (("seg", (_H, _W)), ("pose_m", (1, 51)), ("joint_3d", (1, 21, 3)), ("joint_2d", (1, 21, 2))):
            if k not in lab or lab[k].shape != shp:
                raise DatasetFormatError(f"{p}: {k!r} must have shape {shp}, got "
                                         f"{None if k not in lab else lab[k].shape}")
        if "pose_y" not in lab or lab["pose_y"].ndim != 3 or lab["pose_y"].shape[1:] != (3, 4):
            raise DatasetFormatError(f"{p}: 'pose_y' must have shape (num_obj, 3, 4)")
        return lab

    def _object_mesh(self, ycb_id: int):
        key = ("mesh", ycb_id)
        if key not in self._cache:
            import trimesh

            p = require_file(self.root / "models" / YCB_CLASSES[ycb_id] / "textured_simple.obj", "DexYCB object model")
            m = trimesh.load(p, process=False, force="mesh")
            self._cache[key] = (np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64))
        return self._cache[key]

    def _hand_pose(self, lab: dict, m: dict) -> np.ndarray:
        return self.mano.pose_from_pca(lab["pose_m"][0, :48], m["side"], flat_hand_mean=False)

    def _hand_vertices(self, lab: dict, m: dict) -> np.ndarray:
        v, _ = self.mano.forward(self._hand_pose(lab, m), m["betas"], lab["pose_m"][0, 48:51], m["side"])
        return v

    def _load(self, item, index: int) -> HOISample:
        tk, s, c, f = item
        m = self.seq_meta[s]
        d = self._dir(s, c)
        lab = self._labels(s, c, f)
        ycb = m["ycb_ids"][m["grasp_ind"]]
        setup, sub = self.split.split("_")
        out = dict(
            rgb=read_rgb(d / f"color_{f:06d}.jpg"), K=self.K[c].copy(), cam_R=np.eye(3, dtype=np.float32),
            cam_t=np.zeros(3, dtype=np.float32), mask_hand=(lab["seg"] == 255).astype(np.uint8),
            mask_object=(lab["seg"] == ycb).astype(np.uint8), hand_side=m["side"], hand_shape=f32(m["betas"][:10]),
            object_id=int(ycb), object_family=YCB_CLASSES[ycb], sample_id=int(tk), sequence_id=int(s),
            frame_index=int(f), source=f"dexycb:{setup}:{sub}",
        )
        if self.options["depth"]:
            dep = read_image_raw(d / f"aligned_depth_to_color_{f:06d}.png")
            if dep.dtype != np.uint16 or dep.ndim != 2:
                raise DatasetFormatError(f"{d / f'aligned_depth_to_color_{f:06d}.png'} must be a 16-bit depth PNG (mm)")
            out["depth"] = (dep.astype(np.float32) / 1000.0).astype(np.float32)
        if not np.all(lab["joint_3d"] == -1):
            out["joints_3d"] = f32(lab["joint_3d"][0])
            out["joints_2d"] = f32(lab["joint_2d"][0])
            out["hand_trans"] = f32(lab["pose_m"][0, 48:51])
            if self.mano is not None:
                pose = self._hand_pose(lab, m)
                out["hand_pose"] = f32(pose)
                out["hand_vertices"] = f32(self.mano.forward(pose, m["betas"], lab["pose_m"][0, 48:51], m["side"])[0])
        P = np.asarray(lab["pose_y"][m["grasp_ind"]], dtype=np.float64)
        out["object_R"], out["object_t"] = f32(P[:, :3]), f32(P[:, 3])
        mesh = self.root / "models" / YCB_CLASSES[ycb] / "textured_simple.obj"
        if mesh.is_file():
            out["object_mesh_path"] = str(mesh)
            v, fc = self._object_mesh(ycb)
            out["object_corners"] = f32(box_corners(v.min(0), v.max(0)) @ P[:, :3].T + P[:, 3])
            if self.options["object_mesh"]:
                out["object_vertices"], out["object_faces"] = f32(v @ P[:, :3].T + P[:, 3]), fc.copy()
        return HOISample(**out)


def open_dexycb(root, split: str = "s0_test", filtered: bool | None = None, split_file=None, mano=None,
                depth: bool = True, object_mesh: bool = False, contact_mm: float = 5.0) -> DexYCBDataset:
    """Open a DexYCB split (toolkit order).

    Args:
        root: the DexYCB folder (``DEX_YCB_DIR``).
        split: ``"s0_train"``, ``"s0_val"``, ``"s0_test"`` (or another setup ``s1``-``s3``).
        filtered: the RGB-D paper's filtered version (default True for ``s0_train`` / ``s0_test``).
        split_file: gSDF-style JSON list of toolkit indices to keep.
        mano: MANO model folder or file; enables ``hand_pose`` (flat-mean axis-angle),
            ``hand_vertices`` and the contact filter.
        depth: read the aligned depth maps.
        object_mesh: load the posed object mesh into every sample.
        contact_mm: hand-object distance of the contact filter, millimetres.

    Returns:
        a :class:`DexYCBDataset` of single-view :class:`HOISample` (camera frame, metres).
    """
    return DexYCBDataset(root, split, filtered, split_file, mano, depth, object_mesh, contact_mm)
