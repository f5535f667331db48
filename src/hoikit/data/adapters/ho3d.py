"""HO-3D v2 / v3 (Hampali et al., CVPR 2020): a right hand manipulating YCB objects, RGB-D.

Published format (the dataset's README; ``vis_HO3D.py``, ``pred.py``, ``eval.py`` and
``utils/vis_utils.py`` of shreyashampali/ho3d)::

    ROOT/train.txt, ROOT/evaluation.txt          one "SEQ/0000" per line (the split lists)
    ROOT/{train,evaluation}/SEQ/rgb/0000.png     640 x 480 (v2: .png, v3: .jpg)
    ROOT/{train,evaluation}/SEQ/depth/0000.png   3 x uint8: depth = (R + 256 G) * 0.00012498664727900177 m
    ROOT/{train,evaluation}/SEQ/meta/0000.pkl    annotations (Python-2 pickle)

``meta`` keys: ``camMat (3, 3)``; ``handPose (48,)`` MANO full axis-angle pose used with
``flat_hand_mean=True``, ``handBeta (10,)``, ``handTrans (3,)``, ``handJoints3D (21, 3)`` in MANO's
order + fingertips (hoikit's ``"ho3d"`` order); ``objRot (3, 1)`` axis-angle, ``objTrans (3,)``,
``objName`` (YCB model name), ``objCorners3DRest (8, 3)``, ``objCorners3D (8, 3)``. All 3D values
are in metres in the **OpenGL** camera frame (x right, y up, z backwards); HO3D projects with
``K @ (x @ diag(1, -1, -1))`` (``project_3D_points(..., is_OpenGL_coords=True)``), so the adapter
maps everything through ``diag(1, -1, -1)`` into hoikit's OpenCV frame. Frames whose annotation
is missing hold ``None`` (the fields are left absent).

Splits: ``train`` and ``evaluation`` (the challenge split: 11,524 frames in v2, 20,137 in v3).
The evaluation ground truth is kept by the CodaLab server: its meta files hold only the root joint
(``handJoints3D (3,)``) and ``handBoundingBox``, so evaluation samples carry no joints unless the
ground-truth files ``evaluation_xyz.json`` / ``evaluation_verts.json`` (eval.py's names, the
evaluation order, OpenGL frame) are found in ROOT. Predictions are submitted with
:func:`ho3d_submission`. (Table 3 of Baek et al., CVPR 2020, uses the earlier HANDS 2019 Task 3
release of HO3D, with its OBJECT / EXTRAP test subsets scored by that challenge's server; that
release's format is not read here.)
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ...hand.joints import from_hoikit, to_hoikit
from ..schema import HOISample
from ._common import (
    OPENGL_TO_OPENCV, AdapterDataset, DatasetFormatError, box_corners, check_split, f32, load_json, load_pickle,
    project_points, read_image_raw, read_rgb, require_dir, require_file, rodrigues,
)
from ._mano import ManoBank, rotate_global

__all__ = ["open_ho3d", "HO3DDataset", "ho3d_submission", "HO3D_DEPTH_SCALE", "HO3D_SIZES"]

#: Metres per unit of HO3D's 16-bit depth (``read_depth_img`` of the HO3D scripts).
HO3D_DEPTH_SCALE = 0.00012498664727900177
#: ``db_size`` of the HO3D scripts: frames per split and version.
HO3D_SIZES = {("train", "v2"): 66034, ("train", "v3"): 78297, ("evaluation", "v2"): 11524, ("evaluation", "v3"): 20137}
_SPLITS = {"train": "train", "training": "train", "evaluation": "evaluation", "test": "evaluation"}
_EXT = {"v2": ".png", "v3": ".jpg"}


def _is_axis_aligned(c: np.ndarray, tol: float = 1e-6) -> bool:
    lo, hi = c.min(0), c.max(0)
    return bool(np.all(np.minimum(np.abs(c - lo), np.abs(c - hi)) < tol))


class HO3DDataset(AdapterDataset):
    """An HO-3D split as :class:`HOISample`; see the module docstring (use :func:`open_ho3d`)."""

    name = "ho3d"

    def __init__(self, root, split="evaluation", version=None, mano=None, ycb_models=None, depth=True,
                 object_mesh=False):
        split = check_split("ho3d", split, _SPLITS)
        super().__init__(root, split, {"version": version, "mano": mano, "ycb_models": ycb_models,
                                       "depth": bool(depth), "object_mesh": bool(object_mesh)})
        hint = "point --root at the unzipped HO3D_v2 / HO3D_v3 folder holding train/, evaluation/ and the .txt lists"
        require_dir(self.root, "HO3D root", hint)
        self.dir = require_dir(self.root / split, f"HO3D {split} split", hint)
        lst = require_file(self.root / f"{split}.txt", f"HO3D {split} list", hint)
        names = [ln.strip() for ln in lst.read_text().splitlines() if ln.strip()]
        if not names or any(len(n.split("/")) != 2 for n in names):
            raise DatasetFormatError(f"{lst} must list one 'SEQ/frame' per line (e.g. ABF10/0000)")
        seqs = sorted({n.split("/")[0] for n in names})
        seq_index = {q: i for i, q in enumerate(seqs)}
        self._items = [(q, fid, seq_index[q]) for q, fid in (n.split("/") for n in names)]
        found = self._detect_version()
        if version is not None and version != found:
            raise DatasetFormatError(f"HO3D version mismatch: version={version!r} was asked but {self.root} looks like "
                                     f"HO3D {found} (rgb images are {_EXT[found]}; v2 has .png, v3 .jpg)")
        self.version = found
        self.mano = None if mano is None else ManoBank(mano)
        self.ycb_models = None if ycb_models is None else Path(ycb_models)
        self._gt = None
        if split == "evaluation" and (self.root / "evaluation_xyz.json").is_file():
            self._gt = "evaluation"

    def _detect_version(self) -> str:
        q, fid, _ = self._items[0]
        rgb = require_dir(self.dir / q / "rgb", f"HO3D images of sequence {q}")
        for v, ext in _EXT.items():
            if (rgb / f"{fid}{ext}").is_file():
                return v
        raise FileNotFoundError(f"HO3D image {rgb / fid}.png (v2) or .jpg (v3) not found")

    def _eval_gt(self):
        if "gt" not in self._cache:
            xyz = load_json(self.root / "evaluation_xyz.json", "HO3D evaluation joints")
            vp = self.root / "evaluation_verts.json"
            verts = load_json(vp, "HO3D evaluation vertices") if vp.is_file() else None
            if len(xyz) != len(self._items) or (verts is not None and len(verts) != len(self._items)):
                raise DatasetFormatError(f"{self.root / 'evaluation_xyz.json'} holds {len(xyz)} entries but "
                                         f"evaluation.txt lists {len(self._items)} frames")
            self._cache["gt"] = (xyz, verts)
        return self._cache["gt"]

    def _load(self, item, index: int) -> HOISample:
        q, fid, si = item
        base = self.dir / q
        meta = load_pickle(base / "meta" / f"{fid}.pkl", "HO3D meta")
        if not isinstance(meta, dict) or "camMat" not in meta:
            raise DatasetFormatError(f"{base / 'meta' / (fid + '.pkl')} lacks 'camMat' (not an HO3D meta file)")
        F = OPENGL_TO_OPENCV
        K = f32(meta["camMat"])
        out = dict(rgb=read_rgb(base / "rgb" / f"{fid}{_EXT[self.version]}"), K=K, cam_R=np.eye(3, dtype=np.float32),
                   cam_t=np.zeros(3, dtype=np.float32), hand_side="right", sample_id=index, sequence_id=si,
                   frame_index=int(fid), source=self.source)
        if self.options["depth"]:
            dp = read_image_raw(base / "depth" / f"{fid}.png")
            if dp.ndim != 3:
                raise DatasetFormatError(f"{base / 'depth' / (fid + '.png')} must be a 3-channel HO3D depth PNG")
            out["depth"] = ((dp[..., 0].astype(np.float64) + 256.0 * dp[..., 1]) * HO3D_DEPTH_SCALE).astype(np.float32)
        j = meta.get("handJoints3D")
        if j is not None and np.asarray(j).shape == (21, 3):
            out["joints_3d"] = f32(to_hoikit(np.asarray(j, dtype=np.float64), "ho3d") @ F.T)
        elif self._gt is not None:
            xyz, verts = self._eval_gt()
            out["joints_3d"] = f32(to_hoikit(np.asarray(xyz[index], dtype=np.float64), "ho3d") @ F.T)
            if verts is not None:
                out["hand_vertices"] = f32(np.asarray(verts[index], dtype=np.float64) @ F.T)
        if "joints_3d" in out:
            out["joints_2d"] = f32(project_points(out["joints_3d"], K))
        pose, beta, trans = meta.get("handPose"), meta.get("handBeta"), meta.get("handTrans")
        if pose is not None and beta is not None and np.asarray(pose).size == 48:
            pose = np.asarray(pose, dtype=np.float64).reshape(48)
            beta = np.asarray(beta, dtype=np.float64).reshape(-1)[:10]
            out["hand_shape"] = f32(beta)
            if self.mano is not None and trans is not None:
                p_cv, t_cv = self.mano.change_frame(pose, np.asarray(trans, dtype=np.float64).reshape(3), beta, "right", F)
                out["hand_pose"], out["hand_trans"] = f32(p_cv), f32(t_cv)
                if "hand_vertices" not in out:
                    out["hand_vertices"] = f32(self.mano.forward(p_cv, beta, t_cv, "right")[0])
            else:
                # The global rotation changes frame without the model; the translation needs J0 (MANO).
                out["hand_pose"] = f32(rotate_global(pose, F))
        rot, tr = meta.get("objRot"), meta.get("objTrans")
        if rot is not None and tr is not None:
            R = F @ rodrigues(rot)
            t = F @ np.asarray(tr, dtype=np.float64).reshape(3)
            out["object_R"], out["object_t"] = f32(R), f32(t)
            rest = meta.get("objCorners3DRest")
            if rest is not None and np.asarray(rest).shape == (8, 3) and _is_axis_aligned(np.asarray(rest)):
                rest = np.asarray(rest, dtype=np.float64)
                out["object_corners"] = f32(box_corners(rest.min(0), rest.max(0)) @ R.T + t)
            name = meta.get("objName")
            if isinstance(name, (str, bytes)):
                name = name.decode() if isinstance(name, bytes) else name
                out["object_family"] = name
                if name[:3].isdigit():
                    out["object_id"] = int(name[:3])
                if self.ycb_models is not None:
                    mp = self.ycb_models / "models" / name / "textured_simple.obj"
                    out["object_mesh_path"] = str(mp)
                    if self.options["object_mesh"]:
                        v, fc = self._mesh(mp)
                        out["object_vertices"], out["object_faces"] = f32(v @ R.T + t), fc.copy()
        return HOISample(**out)

    def _mesh(self, path: Path):
        key = ("mesh", str(path))
        if key not in self._cache:
            import trimesh

            require_file(path, "YCB object model", "pass ycb_models=<folder holding models/<name>/textured_simple.obj>")
            m = trimesh.load(path, process=False, force="mesh")
            self._cache[key] = (np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64))
        return self._cache[key]


def open_ho3d(root, split: str = "evaluation", version: str | None = None, mano=None, ycb_models=None,
              depth: bool = True, object_mesh: bool = False) -> HO3DDataset:
    """Open an HO-3D split.

    Args:
        root: the unzipped ``HO3D_v2`` / ``HO3D_v3`` folder.
        split: ``"train"`` or ``"evaluation"`` (the challenge's evaluation split).
        version: ``"v2"`` or ``"v3"`` to check against the files (detected from the image type).
        mano: MANO model folder or file; needed for ``hand_trans`` in the OpenCV frame and for
            ``hand_vertices`` (``hand_pose`` and ``hand_shape`` are filled without it).
        ycb_models: folder holding ``models/<objName>/textured_simple.obj`` (the YCB-Video models);
            enables ``object_mesh_path`` (and ``object_vertices`` with ``object_mesh``).
        depth: read the depth maps.
        object_mesh: load the posed object mesh into every sample.

    Returns:
        an :class:`HO3DDataset` of single-view :class:`HOISample` (OpenCV camera frame, metres).
    """
    return HO3DDataset(root, split, version, mano, ycb_models, depth, object_mesh)


def ho3d_submission(joints, vertices, path) -> Path:
    """Write predictions in the HO3D CodaLab format (``pred.json`` of ``pred.py``).

    Args:
        joints: (N, 21, 3) predicted joints, metres, hoikit order, OpenCV camera frame, in the order
            of ``evaluation.txt`` (the order of ``open_ho3d(root, "evaluation")``).
        vertices: (N, 778, 3) predicted MANO vertices (same frame), or (N, V, 3) of another mesh.
        path: output file (zip it as ``pred.zip`` to upload).

    Returns:
        the path written. The file holds ``[xyz_list, verts_list]`` in HO3D's joint order and the
        OpenGL frame, as the evaluation server expects.
    """
    J = np.asarray(joints, dtype=np.float64)
    V = np.asarray(vertices, dtype=np.float64)
    if J.ndim != 3 or J.shape[1:] != (21, 3):
        raise ValueError(f"joints must be (N, 21, 3), got {J.shape}")
    if V.ndim != 3 or V.shape[0] != J.shape[0] or V.shape[2] != 3:
        raise ValueError(f"vertices must be (N, V, 3) with N={J.shape[0]}, got {V.shape}")
    F = OPENGL_TO_OPENCV  # its own inverse
    xyz = from_hoikit(J, "ho3d") @ F.T
    verts = V @ F.T
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps([xyz.tolist(), verts.tolist()]))
    return path
