"""ObMan (Hasson et al., CVPR 2019): synthetic hands grasping ShapeNet objects, rendered with Blender.

Published format (``obman.zip`` from the ObMan page; readers ``obman/obman.py`` of
hassony2/obman and ``handobjectdatasets/obman.py`` of hassony2/obman_train; writer
``blender_grasps.py`` + ``obman_render/{coordutils,depthutils}.py`` of hassony2/obman_render)::

    ROOT/{train,val,test}/rgb/00000000.jpg       256 x 256 RGB (hand + object)
                         /rgb_hand/00000000.jpg  the same render with the object hidden
                         /depth/00000000.png     3 x uint8 (OpenCV BGR order): B = scene, G = hand only,
                                                 R = object only; 0 = background, 1..255 linear in depth
                         /segm/00000000.png      3 x uint8 (BGR): B = scene, G = hand only, R = object only;
                                                 values 22/24 right hand, 21/23 left hand, 100 object
                         /meta/00000000.pkl      dict (below)

``meta/*.pkl`` keys used: ``coords_3d (21, 3)`` and ``verts_3d (778, 3)`` (metres, Blender camera
frame: x right, y up, z backwards), ``coords_2d (21, 2)`` (pixels), ``side``, ``affine_transform
(4, 4)`` (ShapeNet model -> Blender camera, includes the uniform object scale ``obj_scale``),
``class_id`` / ``sample_id`` (ShapeNet synset and model), ``depth_min`` / ``depth_max`` and the
``hand_`` / ``obj_`` variants. Joints are in hoikit's order already (root, then thumb .. little,
base to tip: ``coordutils.get_hand_body_info``). The camera is fixed:
``K = [[480, 0, 128], [0, 480, 128], [0, 0, 1]]`` and the Blender -> OpenCV change is
``diag(1, -1, -1)`` (``cam_extr`` of the readers).

Depth decoding follows the official reader: ``d = (v - 1) / 254 * (depth_min - depth_max) +
depth_max``. (``depthutils.convert_depth`` returns ``(depth, max, min)`` and the writer unpacks it
as ``(depth, depth_min, depth_max)``, so the meta's ``depth_min`` holds the far value: a pixel of
value 1 is the nearest point.) Depth is quantised to 254 levels per image.

Splits. ``train`` / ``val`` / ``test`` as released. The Sensors 2026 RGB-D paper (Sec. 4.1) and
AlignSDF / gSDF train and test on ObMan filtered of meshes with too many double-sided triangles
(Grasping Field's filter): 87,190 training and 6,285 test samples. ``filtered=True`` (the default
for train / test) reads that list from ``ROOT/splits/train_87k.json`` / ``ROOT/splits/test_6k.json``
(gSDF's files: a JSON list of 8-digit sample names; also looked up in ``ROOT/../splits``) or from
``split_file``.

Not in the schema, so left out: ``hand_pose`` (ObMan stores only the grasp-frame MANO pose and the
PCA finger pose, not the camera-frame global rotation), the object-only depth and mask channels,
the object scale (``object_R`` is the rotation part of ``affine_transform``; the ShapeNet mesh at
``object_mesh_path`` must be scaled by the meta's ``obj_scale`` before ``object_R``, ``object_t``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..schema import HOISample
from ._common import (
    OPENGL_TO_OPENCV, AdapterDataset, DatasetFormatError, box_corners, check_split, f32, load_json, load_pickle,
    read_image_raw, read_rgb, require_dir, require_file,
)

__all__ = ["open_obman", "ObManDataset", "OBMAN_K", "SHAPENET_CATEGORIES", "FILTERED_SPLIT_FILES"]

#: The fixed ObMan camera (pixels, 256 x 256 images).
OBMAN_K = np.array([[480.0, 0.0, 128.0], [0.0, 480.0, 128.0], [0.0, 0.0, 1.0]])
#: ShapeNet synsets of ObMan's 8 object categories.
SHAPENET_CATEGORIES = {
    "02876657": "bottle", "02880940": "bowl", "02946921": "can", "03593526": "jar", "03624134": "knife",
    "02992529": "cellphone", "02942699": "camera", "04074963": "remote_control",
}
#: gSDF's names of the filtered split lists (the RGB-D paper's Sec. 4.1).
FILTERED_SPLIT_FILES = {"train": "train_87k.json", "test": "test_6k.json"}
_SPLITS = {"train": "train", "val": "val", "test": "test", "training": "train", "evaluation": "test"}
_HAND_SEGM = {"right": (22, 24), "left": (21, 23)}
_OBJECT_SEGM = 100


def _polar_rotation(A: np.ndarray) -> np.ndarray:
    """The rotation factor of a linear map (``scipy.linalg.polar``'s unitary part, via SVD)."""
    U, _, Vt = np.linalg.svd(A)
    R = U @ Vt
    if np.linalg.det(R) < 0:
        U[:, -1] *= -1
        R = U @ Vt
    return R


def _decode_depth(v: np.ndarray, near_far: tuple[float, float]) -> np.ndarray:
    """ObMan's 8-bit depth -> metres (0 where ``v == 0``); ``near_far = (meta max, meta min)``."""
    meta_max, meta_min = near_far
    d = (v.astype(np.float64) - 1.0) / 254.0 * (meta_min - meta_max) + meta_max
    return np.where(v == 0, 0.0, d).astype(np.float32)


class ObManDataset(AdapterDataset):
    """ObMan split as :class:`HOISample`; see the module docstring (use :func:`open_obman`)."""

    name = "obman"

    def __init__(self, root, split="test", filtered=None, split_file=None, shapenet_root=None, object_mesh=False,
                 hand_only=True):
        split = check_split("obman", split, _SPLITS)
        if filtered is None:
            filtered = split in FILTERED_SPLIT_FILES or split_file is not None
        super().__init__(root, split, {"filtered": bool(filtered), "split_file": split_file,
                                       "shapenet_root": shapenet_root, "object_mesh": bool(object_mesh),
                                       "hand_only": bool(hand_only)})
        hint = "point --root at the unzipped obman folder that holds train/, val/ and test/"
        require_dir(self.root, "ObMan root", hint)
        self.dir = require_dir(self.root / split, f"ObMan {split} split", hint)
        meta_dir = require_dir(self.dir / "meta", f"ObMan {split} annotations")
        for sub in ("rgb", "depth", "segm"):
            require_dir(self.dir / sub, f"ObMan {split} {sub} images")
        names = self._filtered_names(split, split_file) if filtered else None
        have = sorted(p.stem for p in meta_dir.glob("*.pkl"))
        if not have:
            raise DatasetFormatError(f"{meta_dir} holds no meta/*.pkl annotation files")
        if names is not None:
            missing = sorted(set(names) - set(have))
            if missing:
                raise DatasetFormatError(f"the filtered split list names {len(missing)} samples that {meta_dir} lacks "
                                         f"(first: {missing[0]}.pkl); the list does not belong to this ObMan copy")
            self._items = sorted(names)
        else:
            self._items = have
        self.shapenet_root = None if shapenet_root is None else Path(shapenet_root)

    def _filtered_names(self, split: str, split_file) -> list[str]:
        if split_file is not None:
            path = require_file(Path(split_file), "ObMan filtered split list")
        else:
            if split not in FILTERED_SPLIT_FILES:
                raise ValueError(f"ObMan has no filtered {split!r} split (the Sensors 2026 RGB-D paper filters train "
                                 "and test); pass filtered=False or a split_file")
            fname = FILTERED_SPLIT_FILES[split]
            cands = [self.root / "splits" / fname, self.root.parent / "splits" / fname]
            path = next((c for c in cands if c.is_file()), None)
            if path is None:
                raise FileNotFoundError(
                    f"ObMan filtered {split} split (Sensors 2026 RGB-D paper, Sec. 4.1, "
                    f"{87190 if split == 'train' else 6285} samples): "
                    f"expected {cands[0]} (or {cands[1]}), gSDF's list datasets/obman/splits/{fname}; "
                    "pass split_file=PATH, or filtered=False for the full split")
        names = load_json(path, "ObMan split list")
        if not isinstance(names, list) or not all(isinstance(n, (str, int)) for n in names):
            raise DatasetFormatError(f"{path} must be a JSON list of sample names like \"00000012\"")
        return [f"{int(n):08d}" for n in names]

    # ------------------------------------------------------------------ objects
    def _mesh_path(self, meta: dict) -> Path | None:
        if self.shapenet_root is None:
            return None
        return self.shapenet_root / str(meta["class_id"]) / str(meta["sample_id"]) / "models" / "model_normalized.obj"

    def _mesh(self, path: Path):
        key = ("mesh", str(path))
        if key not in self._cache:
            import trimesh

            require_file(path, "ShapeNet model of the ObMan object", "pass shapenet_root=<ShapeNetCore.v2 folder>")
            m = trimesh.load(path, process=False, force="mesh")
            self._cache[key] = (np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64))
        return self._cache[key]

    def _load(self, name: str, index: int) -> HOISample:
        d = self.dir
        meta = load_pickle(d / "meta" / f"{name}.pkl", "ObMan meta")
        for k in ("coords_3d", "coords_2d", "verts_3d", "side", "affine_transform", "depth_min", "depth_max"):
            if k not in meta:
                raise DatasetFormatError(f"{d / 'meta' / (name + '.pkl')} lacks the key {k!r} of ObMan's meta files")
        F = OPENGL_TO_OPENCV
        side = str(meta["side"])
        s = dict(
            rgb=read_rgb(d / "rgb" / f"{name}.jpg"), K=f32(OBMAN_K), cam_R=np.eye(3, dtype=np.float32),
            cam_t=np.zeros(3, dtype=np.float32),
            joints_3d=f32(np.asarray(meta["coords_3d"], dtype=np.float64) @ F.T),
            joints_2d=f32(meta["coords_2d"]),
            hand_vertices=f32(np.asarray(meta["verts_3d"], dtype=np.float64) @ F.T),
            hand_side=side, sample_id=int(name), source=self.source,
        )
        depth = read_image_raw(d / "depth" / f"{name}.png")
        segm = read_image_raw(d / "segm" / f"{name}.png")
        if depth.ndim != 3 or segm.ndim != 3:
            raise DatasetFormatError(f"ObMan depth/segm PNGs of {name} must have 3 channels (scene, hand, object)")
        # PIL reads RGB: index 2 is OpenCV's channel 0 (scene), 1 the hand-only render, 0 the object-only one.
        s["depth"] = _decode_depth(depth[..., 2], (meta["depth_max"], meta["depth_min"]))
        scene = segm[..., 2]
        s["mask_hand"] = np.isin(scene, _HAND_SEGM[side]).astype(np.uint8)
        s["mask_object"] = (scene == _OBJECT_SEGM).astype(np.uint8)
        if self.options["hand_only"]:
            s["mask_hand_full"] = np.isin(segm[..., 1], _HAND_SEGM[side]).astype(np.uint8)
            if "hand_depth_min" in meta:
                s["depth_hand_only"] = _decode_depth(depth[..., 1], (meta["hand_depth_max"], meta["hand_depth_min"]))
            hand_rgb = d / "rgb_hand" / f"{name}.jpg"
            if hand_rgb.is_file():
                s["rgb_hand_only"] = read_rgb(hand_rgb)
        # object: affine_transform maps ShapeNet model coordinates (scaled) into the Blender camera.
        A = np.asarray(meta["affine_transform"], dtype=np.float64)
        s["object_R"] = f32(F @ _polar_rotation(A[:3, :3]))
        s["object_t"] = f32(F @ A[:3, 3])
        cls = str(meta.get("class_id", ""))
        if cls.isdigit():
            s["object_id"] = int(cls)
            s["object_family"] = SHAPENET_CATEGORIES.get(cls, cls)
        path = self._mesh_path(meta)
        if path is not None:
            s["object_mesh_path"] = str(path)
            v, f = self._mesh(path)
            to_cam = lambda x: (x @ A[:3, :3].T + A[:3, 3]) @ F.T  # noqa: E731
            s["object_corners"] = f32(to_cam(box_corners(v.min(0), v.max(0))))
            if self.options["object_mesh"]:
                s["object_vertices"], s["object_faces"] = f32(to_cam(v)), f.astype(np.int64)
        return HOISample(**s)


def open_obman(root, split: str = "test", filtered: bool | None = None, split_file=None, shapenet_root=None,
               object_mesh: bool = False, hand_only: bool = True) -> ObManDataset:
    """Open an ObMan split.

    Args:
        root: the unzipped ``obman`` folder (holding ``train/``, ``val/``, ``test/``).
        split: ``"train"``, ``"val"`` or ``"test"``.
        filtered: use the RGB-D paper's filtered list (87,190 train / 6,285 test samples); default True for
            train and test. The list is read from ``ROOT/splits/{train_87k,test_6k}.json`` or
            ``split_file``.
        split_file: a JSON list of sample names to use instead.
        shapenet_root: ``ShapeNetCore.v2`` folder; enables ``object_mesh_path`` and
            ``object_corners`` (and ``object_vertices`` / ``object_faces`` with ``object_mesh``).
        object_mesh: load the transformed ShapeNet mesh into every sample.
        hand_only: also read the hand-only render (``rgb_hand_only``, ``depth_hand_only``,
            ``mask_hand_full``).

    Returns:
        an :class:`ObManDataset` (a ``torch.utils.data.Dataset`` of :class:`HOISample`, single view,
        camera frame, metres).
    """
    return ObManDataset(root, split, filtered, split_file, shapenet_root, object_mesh, hand_only)
