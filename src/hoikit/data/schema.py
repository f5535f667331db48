"""The sample schema: one dataclass every hoikit data source returns.

A :class:`HOISample` is what the synthetic data engine writes, what the dataset adapters
(ObMan, DexYCB, HO3D, FreiHAND, ...) read, and what every pipeline consumes. Field names, dtypes,
shapes and units are fixed by :data:`FIELDS`; a source fills the fields it has and leaves the
others ``None`` (absent, never zero-filled).

Frames. 3D fields are in the sample's *world* frame; ``cam_R``, ``cam_t`` map world points into
each camera, ``x_cam = x @ cam_R.T + cam_t`` (OpenCV camera frame, metres). Single-view samples
have ``cam_R = I``, ``cam_t = 0``, so world = camera and the 3D fields are camera coordinates.

Views. Image-like fields and per-camera fields (``K``, ``cam_R``, ``cam_t``, ``joints_2d``,
``joint_visible``) are stored without a view axis for single-view samples and with a leading view
axis ``V`` for multi-view samples (``rgb (V, H, W, 3)``); :meth:`HOISample.num_views` tells which.

On-disk dtypes: images uint8 HWC, depth float32 metres (0 = no measurement), masks uint8 {0, 1},
geometry float32, indices int64.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["HOISample", "FieldSpec", "FIELDS", "SCHEMA_VERSION", "IMAGE_FIELDS", "VIEW_FIELDS", "field_names"]

#: Bumped when a field's meaning, dtype or shape changes; the store refuses other versions.
SCHEMA_VERSION = 1


@dataclass(frozen=True)
class FieldSpec:
    """How one field is stored.

    Attributes:
        dtype: numpy dtype on disk (``"str"`` for text, ``"int"`` for a Python int scalar).
        shape: shape with symbols: ``H``/``W`` image size, ``N`` any length; ``()`` a scalar.
        per_view: True if multi-view samples carry a leading view axis ``V``.
        doc: meaning and unit.
    """

    dtype: str
    shape: tuple
    per_view: bool
    doc: str


#: Every field of the schema, in a fixed order.
FIELDS: dict[str, FieldSpec] = {
    # images (per view)
    "rgb": FieldSpec("uint8", ("H", "W", 3), True, "the image (HOI image when an object is present), RGB"),
    "rgb_hand_only": FieldSpec("uint8", ("H", "W", 3), True, "same camera and hand with the object removed (the paired data of Baek et al., CVPR 2020)"),
    "depth": FieldSpec("float32", ("H", "W"), True, "depth map, z in the camera frame, metres, 0 = no measurement (sensor-noise model when enabled)"),
    "depth_clean": FieldSpec("float32", ("H", "W"), True, "noise-free rendered depth, metres, 0 = empty"),
    "depth_hand_only": FieldSpec("float32", ("H", "W"), True, "noise-free depth of the hand-only render, metres"),
    "mask_hand": FieldSpec("uint8", ("H", "W"), True, "visible hand pixels {0, 1}"),
    "mask_object": FieldSpec("uint8", ("H", "W"), True, "visible object pixels {0, 1}; the HOI mask is mask_hand | mask_object"),
    "mask_hand_full": FieldSpec("uint8", ("H", "W"), True, "hand pixels of the hand-only render (unoccluded silhouette) {0, 1}"),
    # cameras (per view)
    "K": FieldSpec("float32", (3, 3), True, "pinhole intrinsics, pixels, OpenCV (pixel centres at integers)"),
    "cam_R": FieldSpec("float32", (3, 3), True, "world-to-camera rotation: x_cam = x @ cam_R.T + cam_t"),
    "cam_t": FieldSpec("float32", (3,), True, "world-to-camera translation, metres"),
    # hand (2D per view, 3D in the world frame)
    "joints_2d": FieldSpec("float32", (21, 2), True, "hand joints projected, pixels, hoikit (FreiHAND) order"),
    "joint_visible": FieldSpec("bool", (21,), True, "joint not occluded: rendered depth at its pixel not closer than the joint by more than 30 mm"),
    "joints_valid": FieldSpec("bool", (21,), False, "joint is annotated (datasets labelling a subset, e.g. DO/ED fingertips; unlabelled joints hold 0); absent = all 21 labelled"),
    "joints_3d": FieldSpec("float32", (21, 3), False, "hand joints, metres, world frame, hoikit order"),
    "hand_vertices": FieldSpec("float32", ("N", 3), False, "hand mesh vertices, metres, world frame"),
    "hand_pose": FieldSpec("float32", (48,), False, "HandModel axis-angle pose (global + 15 joints), flat_hand_mean=True"),
    "hand_shape": FieldSpec("float32", (10,), False, "HandModel shape coefficients"),
    "hand_trans": FieldSpec("float32", (3,), False, "HandModel translation, metres, world frame"),
    "hand_side": FieldSpec("str", (), False, "'right' or 'left'"),
    # object (world frame)
    "object_id": FieldSpec("int", (), False, "object identity within its source (synthetic: object index; datasets: their id)"),
    "object_family": FieldSpec("str", (), False, "object family or dataset class name (box, mug, 003_cracker_box, ...)"),
    "object_R": FieldSpec("float32", (3, 3), False, "object-to-world rotation: x_world = x_obj @ object_R.T + object_t"),
    "object_t": FieldSpec("float32", (3,), False, "object-to-world translation, metres"),
    "object_corners": FieldSpec("float32", (8, 3), False, "object's 3D bounding box corners, world frame, metres (order of hoikit.data.synth.objects.box_corners)"),
    "object_vertices": FieldSpec("float32", ("N", 3), False, "object mesh vertices, world frame, metres (synthetic: resampled to 1,000 vertices)"),
    "object_faces": FieldSpec("int64", ("N", 3), False, "faces of object_vertices"),
    "object_mesh_path": FieldSpec("str", (), False, "path of the object's full-resolution mesh file (datasets), object frame"),
    # SDF samples (Sec. 4.3 of the Sensors 2026 RGB-D paper), in the normalised hand-root frame
    "sdf_points": FieldSpec("float32", ("N", 3), False, "SDF sample points in the normalised frame p_n = (x_world - sdf_offset) * sdf_scale"),
    "sdf_hand": FieldSpec("float32", ("N",), False, "signed distance to the hand surface at sdf_points, normalised units (negative inside)"),
    "sdf_object": FieldSpec("float32", ("N",), False, "signed distance to the object surface at sdf_points, normalised units (negative inside)"),
    "sdf_offset": FieldSpec("float32", (3,), False, "hand root (wrist joint) position used to centre the SDF frame, world frame, metres"),
    "sdf_scale": FieldSpec("float32", (), False, "scale from metres to the normalised SDF frame (the pair fits the unit cube [-1, 1]^3 after scaling)"),
    # bookkeeping
    "sample_id": FieldSpec("int", (), False, "index of the sample in its dataset"),
    "sequence_id": FieldSpec("int", (), False, "sequence the frame belongs to (sequence data)"),
    "frame_index": FieldSpec("int", (), False, "frame number within its sequence"),
    "source": FieldSpec("str", (), False, "where the sample comes from ('synth:paired', 'dexycb:s0:test', ...)"),
}

IMAGE_FIELDS = tuple(k for k, s in FIELDS.items() if s.shape[:2] == ("H", "W"))
VIEW_FIELDS = tuple(k for k, s in FIELDS.items() if s.per_view)


def field_names() -> tuple[str, ...]:
    """All field names in schema order."""
    return tuple(FIELDS)


def _check_field(name: str, value: Any, views: int | None) -> None:
    spec = FIELDS[name]
    if spec.dtype == "str":
        if not isinstance(value, str):
            raise ValueError(f"field {name!r} must be a str, got {type(value).__name__}")
        return
    if spec.dtype == "int":
        if not isinstance(value, (int, np.integer)) or isinstance(value, bool):
            raise ValueError(f"field {name!r} must be an int, got {type(value).__name__}")
        return
    if not isinstance(value, np.ndarray):
        raise ValueError(f"field {name!r} must be a numpy array, got {type(value).__name__}")
    if value.dtype != np.dtype(spec.dtype):
        raise ValueError(f"field {name!r} must have dtype {spec.dtype}, got {value.dtype}")
    shape = spec.shape
    if spec.per_view and views is not None:
        shape = (views,) + tuple(shape)
    if value.ndim != len(shape):
        raise ValueError(f"field {name!r} must have shape {shape}, got {value.shape}")
    for want, got in zip(shape, value.shape):
        if isinstance(want, int) and want != got:
            raise ValueError(f"field {name!r} must have shape {shape}, got {value.shape}")
    if value.dtype.kind == "f" and not np.isfinite(value).all():
        raise ValueError(f"field {name!r} contains NaN or inf")


@dataclass
class HOISample:
    """One hand-object sample; see :data:`FIELDS` for every field's dtype, shape and unit.

    Absent fields are ``None``. Build one from a dict with :meth:`from_dict`, turn it back with
    :meth:`to_dict` (present fields only). :meth:`validate` checks every present field.
    """

    rgb: np.ndarray | None = None
    rgb_hand_only: np.ndarray | None = None
    depth: np.ndarray | None = None
    depth_clean: np.ndarray | None = None
    depth_hand_only: np.ndarray | None = None
    mask_hand: np.ndarray | None = None
    mask_object: np.ndarray | None = None
    mask_hand_full: np.ndarray | None = None
    K: np.ndarray | None = None
    cam_R: np.ndarray | None = None
    cam_t: np.ndarray | None = None
    joints_2d: np.ndarray | None = None
    joint_visible: np.ndarray | None = None
    joints_valid: np.ndarray | None = None
    joints_3d: np.ndarray | None = None
    hand_vertices: np.ndarray | None = None
    hand_pose: np.ndarray | None = None
    hand_shape: np.ndarray | None = None
    hand_trans: np.ndarray | None = None
    hand_side: str | None = None
    object_id: int | None = None
    object_family: str | None = None
    object_R: np.ndarray | None = None
    object_t: np.ndarray | None = None
    object_corners: np.ndarray | None = None
    object_vertices: np.ndarray | None = None
    object_faces: np.ndarray | None = None
    object_mesh_path: str | None = None
    sdf_points: np.ndarray | None = None
    sdf_hand: np.ndarray | None = None
    sdf_object: np.ndarray | None = None
    sdf_offset: np.ndarray | None = None
    sdf_scale: np.ndarray | None = None
    sample_id: int | None = None
    sequence_id: int | None = None
    frame_index: int | None = None
    source: str | None = None

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> HOISample:
        unknown = sorted(set(d) - set(FIELDS))
        if unknown:
            raise ValueError(f"unknown sample fields {unknown}; the schema has {list(FIELDS)}")
        return cls(**d)

    def to_dict(self) -> dict[str, Any]:
        """Present fields only, schema order."""
        return {k: getattr(self, k) for k in FIELDS if getattr(self, k) is not None}

    def present(self) -> tuple[str, ...]:
        return tuple(self.to_dict())

    def num_views(self) -> int | None:
        """None for a single-view sample, else the size of the leading view axis."""
        for k in ("K", "rgb", "depth", "mask_hand", "joints_2d"):
            v = getattr(self, k)
            if v is not None:
                base = len(FIELDS[k].shape)
                return None if v.ndim == base else int(v.shape[0])
        return None

    def image_size(self) -> tuple[int, int] | None:
        """(H, W) of the image fields, None if there is none."""
        off = 0 if self.num_views() is None else 1
        for k in IMAGE_FIELDS:
            v = getattr(self, k)
            if v is not None:
                return int(v.shape[off]), int(v.shape[off + 1])
        return None

    def validate(self) -> HOISample:
        """Check dtype, shape and finiteness of every present field; consistent H, W and V.

        Raises:
            ValueError naming the field, the expected and the received dtype/shape.
        """
        views = self.num_views()
        hw = None
        for k, v in self.to_dict().items():
            _check_field(k, v, views)
            spec = FIELDS[k]
            if spec.shape[:2] == ("H", "W"):
                s = v.shape[1:3] if views is not None else v.shape[:2]
                if hw is None:
                    hw = s
                elif s != hw:
                    raise ValueError(f"field {k!r} is {s[0]}x{s[1]} but other images are {hw[0]}x{hw[1]}")
        if self.hand_side is not None and self.hand_side not in ("right", "left"):
            raise ValueError(f"hand_side must be 'right' or 'left', got {self.hand_side!r}")
        return self

    def replace(self, **changes) -> HOISample:
        return dataclasses.replace(self, **changes)
