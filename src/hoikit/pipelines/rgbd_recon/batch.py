"""The pipeline's data: samples of ``hoikit data generate --preset rgbd`` as camera-frame tensors,
their batches, and the training-time augmentation.

One sample (:meth:`RGBDDataset.__getitem__`, all 3D in the camera frame, metres):

=================  ================  ====================================================================
key                shape             meaning
=================  ================  ====================================================================
rgb                (3, H, W)         image in [0, 1]
depth              (1, H, W)         depth, metres, 0 = no measurement (the sensor-noise depth)
K                  (3, 3)            intrinsics of the crop
joints_2d          (21, 2)           hand joints, pixels
joints_3d          (21, 3)           hand joints
joint_visible      (21,) bool        not occluded (rendered depth within 30 mm of the joint)
joint_obj_occluded (21,) bool        occluded by the object: not visible and the object's mask covers
                                     the joint's pixel (False for self-occlusion by the hand)
corners_3d         (8, 3)            object box corners in the view-canonical frame (:mod:`.canonical`)
hand_vertices      (778, 3)          hand mesh (HandModel topology)
object_vertices    (1000, 3)         object mesh shrink-wrapped onto the shared template, same frame
sdf_points         (N, 3)            SDF sample points
sdf_hand           (N,)              signed distance to the hand, metres (negative inside)
sdf_object         (N,)              signed distance to the object, metres
has_* flags        () bool           has_hand_mesh, has_object_mesh, has_sdf, has_visibility,
                                     has_object_occlusion (visibility and an object mask)
=================  ================  ====================================================================

The data engine stores SDF samples in a normalised frame ``p_n = (x_world - sdf_offset) * sdf_scale``
with distances in the same units; they are converted back to metres here. Object meshes of the
data engine do not share a topology, so each is shrink-wrapped onto the 1000-vertex template; the
wrap and the box are computed in a frame the network can see (:mod:`.canonical`: the store's
object-frame box is ambiguous for symmetric objects), once per sample and cached (~0.1 s each).
Samples without an object mesh keep the store's ``object_corners``.

Augmentation (:func:`augment`, Sec. 4.3 of the Sensors 2026 RGB-D paper): a random rotation of the
crop about the principal point (:func:`rotate_batch`), which is exactly a rotation of the camera
about its optical axis when pixels are square (``fx = fy``), so every 3D label rotates with ``R_z``
and depths are unchanged; and a colour jitter of the RGB image (:func:`color_jitter`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from torch import Tensor
from torch.nn import functional as F

from ...geometry.camera import crop_intrinsics
from .canonical import canonical_object_labels

__all__ = ["RGBDDataset", "RGBDBatch", "collate", "prepare_batch", "augment", "rotate_batch", "color_jitter", "FIELDS",
           "object_occluded_joints"]

#: Store fields the pipeline reads.
FIELDS = ("rgb", "depth", "K", "cam_R", "cam_t", "joints_2d", "joint_visible", "mask_object", "joints_3d", "hand_vertices",
          "object_R", "object_t", "object_corners", "object_vertices", "object_faces", "object_id",
          "sdf_points", "sdf_hand", "sdf_object", "sdf_offset", "sdf_scale")
_REQUIRED = ("rgb", "depth", "K", "joints_2d", "joints_3d", "object_corners")


def object_occluded_joints(joints_2d: np.ndarray, joint_visible: np.ndarray, mask_object: np.ndarray) -> np.ndarray:
    """Joints hidden by the object: not visible, and the object's visible mask covers the joint's
    pixel (the rounded projection, as the data engine's visibility test). The RGB-D paper
    (Sec. 3.1.1) gates RGB on "hand occlusion by the operating object"; the data's ``joint_visible``
    also counts the hand hiding its own joints (a curled finger, the palm seen from the back), which
    on hoikit's synthetic data is most of the occluded joints (median 8 occluded per frame, 1 by the
    object).

    Args:
        joints_2d: (21, 2) pixels; joint_visible: (21,) bool; mask_object: (H, W) visible object pixels.

    Returns:
        (21,) bool; joints outside the image are not counted as occluded by the object.
    """
    uv = np.asarray(joints_2d, np.float64)
    vis = np.asarray(joint_visible, bool)
    m = np.asarray(mask_object)
    if uv.shape != (21, 2) or vis.shape != (21,) or m.ndim != 2:
        raise ValueError(f"expected joints_2d (21, 2), joint_visible (21,), mask_object (H, W); got "
                         f"{uv.shape}, {vis.shape}, {m.shape}")
    H, W = m.shape
    px = np.round(uv).astype(np.int64)
    inside = (px[:, 0] >= 0) & (px[:, 0] < W) & (px[:, 1] >= 0) & (px[:, 1] < H)
    on_object = np.zeros(21, bool)
    on_object[inside] = m[px[inside, 1], px[inside, 0]] > 0
    return ~vis & on_object


class RGBDDataset(torch.utils.data.Dataset):
    """An ``hoikit.data`` store of RGB-D samples as camera-frame tensor dicts (see the module docstring).

    Args:
        root: dataset folder (``hoikit data generate --preset rgbd``).

    Raises:
        ValueError: a folder lacking a field the pipeline needs (with the command that makes one).
    """

    def __init__(self, root: str | Path):
        from ...data import HOIDataset, read_manifest

        m = read_manifest(root)
        have = m.get("fields")
        if have is not None:
            lacking = [f for f in _REQUIRED if f not in have]
            if lacking:
                raise ValueError(f"{root} lacks {lacking}; make RGB-D data with `hoikit data generate --preset rgbd "
                                 f"--out DIR --num N` (the RGB-D method needs depth, joints and "
                                 "object boxes)")
            fields = tuple(f for f in FIELDS if f in have)
        else:
            fields = FIELDS
        self.root = Path(root)
        self.fields = tuple(fields)
        self.ds = HOIDataset(root, fields=list(fields))
        self._labels: dict[int, tuple[Tensor, Tensor]] = {}

    def __len__(self) -> int:
        return len(self.ds)

    def __getitem__(self, i: int) -> dict[str, Tensor]:
        s = self.ds[i]
        if s.num_views() is not None:
            raise ValueError(f"{self.root} holds multi-view samples; the rgbd_recon pipeline takes single views")
        R = np.asarray(s.cam_R if s.cam_R is not None else np.eye(3), np.float64)
        t = np.asarray(s.cam_t if s.cam_t is not None else np.zeros(3), np.float64)

        def cam64(x: np.ndarray) -> np.ndarray:
            return np.asarray(x, np.float64) @ R.T + t

        def cam(x: np.ndarray) -> Tensor:
            return torch.from_numpy(cam64(x).astype(np.float32))

        out: dict[str, Tensor] = {
            "rgb": torch.from_numpy(np.ascontiguousarray(s.rgb)).permute(2, 0, 1).float() / 255.0,
            "depth": torch.from_numpy(np.asarray(s.depth, np.float32))[None],
            "K": torch.from_numpy(np.asarray(s.K, np.float32)),
            "joints_2d": torch.from_numpy(np.asarray(s.joints_2d, np.float32)),
            "joints_3d": cam(s.joints_3d),
            "corners_3d": cam(s.object_corners),
        }
        out["has_visibility"] = torch.tensor(s.joint_visible is not None)
        out["joint_visible"] = torch.from_numpy(np.asarray(s.joint_visible, bool)) if s.joint_visible is not None else torch.ones(21, dtype=torch.bool)
        has_occ = s.joint_visible is not None and s.mask_object is not None
        out["has_object_occlusion"] = torch.tensor(has_occ)
        out["joint_obj_occluded"] = (torch.from_numpy(object_occluded_joints(s.joints_2d, s.joint_visible, s.mask_object))
                                     if has_occ else torch.zeros(21, dtype=torch.bool))
        hv = s.hand_vertices
        out["has_hand_mesh"] = torch.tensor(hv is not None and len(hv) == 778)
        out["hand_vertices"] = cam(hv) if bool(out["has_hand_mesh"]) else torch.zeros(778, 3)
        ok = s.object_vertices is not None and s.object_faces is not None and s.object_R is not None and s.object_t is not None
        out["has_object_mesh"] = torch.tensor(ok)
        if ok:
            if i not in self._labels:
                corners, wrap = canonical_object_labels(cam64(s.object_vertices), s.object_faces,
                                                        cam64(np.reshape(s.object_t, (1, 3)))[0], cam64(s.joints_3d)[0])
                self._labels[i] = (torch.from_numpy(corners.astype(np.float32)), torch.from_numpy(wrap.astype(np.float32)))
            out["corners_3d"], out["object_vertices"] = (x.clone() for x in self._labels[i])
        else:
            out["object_vertices"] = torch.zeros(1000, 3)
        has_sdf = all(getattr(s, k) is not None for k in ("sdf_points", "sdf_hand", "sdf_object", "sdf_offset", "sdf_scale"))
        out["has_sdf"] = torch.tensor(has_sdf)
        if has_sdf:
            scale = float(s.sdf_scale)
            out["sdf_points"] = cam(np.asarray(s.sdf_points, np.float64) / scale + s.sdf_offset)
            out["sdf_hand"] = torch.from_numpy((np.asarray(s.sdf_hand, np.float64) / scale).astype(np.float32))
            out["sdf_object"] = torch.from_numpy((np.asarray(s.sdf_object, np.float64) / scale).astype(np.float32))
        return out


def collate(samples: Sequence[dict[str, Any]]) -> dict[str, Tensor]:
    """Stack samples of :class:`RGBDDataset`. SDF samples are cut to the smallest count in the batch;
    samples without SDF samples get zeros (their ``has_sdf`` is False).

    Raises:
        ValueError: no samples, or a key whose shapes differ across samples.
    """
    if not samples:
        raise ValueError("collate got no samples")
    n_sdf = [s["sdf_points"].shape[0] for s in samples if "sdf_points" in s]
    out: dict[str, Tensor] = {}
    keys = dict.fromkeys(k for s in samples for k in s)
    for k in keys:
        vals = [s.get(k) for s in samples]
        if k.startswith("sdf_"):
            if not n_sdf:
                continue
            n = min(n_sdf)
            shape = (n, 3) if k == "sdf_points" else (n,)
            vals = [v[:n] if v is not None else torch.zeros(shape) for v in vals]
        if any(v is None for v in vals):
            raise ValueError(f"samples disagree on key {k!r}: some lack it")
        if any(v.shape != vals[0].shape for v in vals):
            raise ValueError(f"samples disagree on the shape of {k!r}: {sorted({tuple(v.shape) for v in vals})}")
        out[k] = torch.stack(vals)
    return out


@dataclass
class RGBDBatch:
    """A validated batch at the model's size; see the module docstring for the fields (batched)."""

    rgb: Tensor
    depth: Tensor
    K: Tensor
    joints_2d: Tensor
    joints_3d: Tensor
    joint_visible: Tensor
    has_visibility: Tensor
    corners_3d: Tensor
    hand_vertices: Tensor
    has_hand_mesh: Tensor
    object_vertices: Tensor
    has_object_mesh: Tensor
    sdf_points: Tensor | None
    sdf_hand: Tensor | None
    sdf_object: Tensor | None
    has_sdf: Tensor
    joint_obj_occluded: Tensor | None = None
    has_object_occlusion: Tensor | None = None

    @property
    def size(self) -> int:
        return int(self.rgb.shape[0])

    @property
    def nodes_3d(self) -> Tensor:
        """(B, 29, 3) joints then corners."""
        return torch.cat([self.joints_3d, self.corners_3d], 1)


def _check(batch: dict, key: str, shape: tuple) -> Tensor:
    if key not in batch:
        raise ValueError(f"batch lacks {key!r}; it has {sorted(batch)}")
    t = batch[key]
    if not isinstance(t, Tensor) or tuple(t.shape) != shape:
        raise ValueError(f"batch[{key!r}] must have shape {shape}, got {tuple(t.shape) if isinstance(t, Tensor) else type(t).__name__}")
    return t


def prepare_batch(batch: dict[str, Tensor], image_size: int, sdf_points: int | None = None,
                  generator: torch.Generator | None = None) -> RGBDBatch:
    """Validate a collated batch, resize it to ``image_size`` (intrinsics scaled; depth by nearest
    neighbour) and optionally keep a random subset of ``sdf_points`` SDF samples per image.

    Raises:
        ValueError: a missing key or a wrong shape.
    """
    rgb = batch.get("rgb")
    if not isinstance(rgb, Tensor) or rgb.dim() != 4 or rgb.shape[1] != 3:
        raise ValueError(f"batch['rgb'] must be (B, 3, H, W), got {getattr(rgb, 'shape', type(rgb).__name__)}")
    B, _, H, W = rgb.shape
    depth = _check(batch, "depth", (B, 1, H, W))
    K = _check(batch, "K", (B, 3, 3)).float()
    j2 = _check(batch, "joints_2d", (B, 21, 2)).float()
    S = image_size
    if (H, W) != (S, S):
        box = torch.tensor([[0.0, 0.0, W, H]], dtype=K.dtype, device=K.device).expand(B, -1)
        K2 = crop_intrinsics(K, box, (S, S))
        j2 = torch.cat([j2, torch.ones_like(j2[..., :1])], -1) @ (K2 @ torch.linalg.inv(K)).transpose(1, 2)
        j2 = j2[..., :2]
        rgb = F.interpolate(rgb, size=(S, S), mode="bilinear", align_corners=False, antialias=True)
        depth = F.interpolate(depth, size=(S, S), mode="nearest")
        K = K2
    flag = lambda k: batch[k].bool().reshape(B) if k in batch else torch.zeros(B, dtype=torch.bool, device=rgb.device)  # noqa: E731
    pts = sd_h = sd_o = None
    if "sdf_points" in batch:
        pts, sd_h, sd_o = batch["sdf_points"].float(), batch["sdf_hand"].float(), batch["sdf_object"].float()
        if sdf_points is not None and sdf_points < pts.shape[1]:
            idx = torch.stack([torch.randperm(pts.shape[1], generator=generator)[:sdf_points] for _ in range(B)]).to(pts.device)
            pts = torch.gather(pts, 1, idx[..., None].expand(-1, -1, 3))
            sd_h, sd_o = torch.gather(sd_h, 1, idx), torch.gather(sd_o, 1, idx)
    dev = rgb.device
    return RGBDBatch(
        rgb=rgb.float(), depth=depth.float(), K=K, joints_2d=j2, joints_3d=_check(batch, "joints_3d", (B, 21, 3)).float(),
        joint_visible=batch.get("joint_visible", torch.ones(B, 21, dtype=torch.bool, device=dev)).bool(),
        has_visibility=flag("has_visibility"), corners_3d=_check(batch, "corners_3d", (B, 8, 3)).float(),
        hand_vertices=batch.get("hand_vertices", torch.zeros(B, 778, 3, device=dev)).float(), has_hand_mesh=flag("has_hand_mesh"),
        object_vertices=batch.get("object_vertices", torch.zeros(B, 1000, 3, device=dev)).float(),
        has_object_mesh=flag("has_object_mesh"),
        sdf_points=pts, sdf_hand=sd_h, sdf_object=sd_o, has_sdf=flag("has_sdf") if pts is not None else flag("__none__"),
        joint_obj_occluded=batch.get("joint_obj_occluded", torch.zeros(B, 21, dtype=torch.bool, device=dev)).bool(),
        has_object_occlusion=flag("has_object_occlusion"),
    )


def _rot_z(theta: Tensor) -> Tensor:
    c, s = torch.cos(theta), torch.sin(theta)
    z, o = torch.zeros_like(c), torch.ones_like(c)
    return torch.stack([torch.stack([c, -s, z], -1), torch.stack([s, c, z], -1), torch.stack([z, z, o], -1)], -2)


def rotate_batch(b: RGBDBatch, theta: Tensor) -> RGBDBatch:
    """Rotate every crop by ``theta (B,)`` radians about its principal point, labels with it.

    Pixel ``p`` goes to ``c + R2(theta) (p - c)`` with ``c = (cx, cy)``; with ``fx = fy`` this is the
    image of the scene rotated by ``R_z(theta)`` about the optical axis, so 3D labels become
    ``x @ R_z.T`` and depth values are unchanged (pixels rotated in from outside the crop are empty:
    colour 0, depth 0). K is unchanged.

    Raises:
        ValueError: non-square pixels.
    """
    B, _, S, _ = b.rgb.shape
    dev, dt = b.rgb.device, b.rgb.dtype
    if not torch.allclose(b.K[:, 0, 0], b.K[:, 1, 1], rtol=1e-4):
        raise ValueError("rotation augmentation needs square pixels (fx = fy)")
    out = RGBDBatch(**vars(b))
    Rz = _rot_z(theta.to(dev, dt))
    c = b.K[:, :2, 2]
    # output pixel q samples the input at c + R2(-theta) (q - c)
    ys, xs = torch.meshgrid(torch.arange(S, device=dev, dtype=dt), torch.arange(S, device=dev, dtype=dt), indexing="ij")
    q = torch.stack([xs, ys], -1).reshape(1, -1, 2) - c[:, None]
    src = q @ Rz[:, :2, :2] + c[:, None]  # row vector q @ R2 = R2^T q = R2(-theta) q
    grid = ((src + 0.5) / S * 2 - 1).view(B, S, S, 2)
    out.rgb = F.grid_sample(b.rgb, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    out.depth = F.grid_sample(b.depth, grid, mode="nearest", padding_mode="zeros", align_corners=False)
    out.joints_2d = (b.joints_2d - c[:, None]) @ Rz[:, :2, :2].transpose(1, 2) + c[:, None]
    rot = lambda x: None if x is None else x @ Rz.transpose(1, 2)  # noqa: E731
    out.joints_3d, out.corners_3d = rot(b.joints_3d), rot(b.corners_3d)
    out.hand_vertices, out.object_vertices, out.sdf_points = rot(b.hand_vertices), rot(b.object_vertices), rot(b.sdf_points)
    return out


def color_jitter(rgb: Tensor, strength: float, generator: torch.Generator | None = None) -> Tensor:
    """Brightness ``* U(1 +- s)``, contrast about the image mean ``* U(1 +- s)`` and saturation about
    the grey value ``* U(1 +- s)`` per image, clamped to [0, 1]. (B, 3, H, W) -> same."""
    B = rgb.shape[0]
    u = lambda: (1 + (torch.rand(B, 1, 1, 1, generator=generator) * 2 - 1) * strength).to(rgb.device, rgb.dtype)  # noqa: E731
    x = rgb * u()
    mean = x.mean((1, 2, 3), keepdim=True)
    x = (x - mean) * u() + mean
    grey = x.mean(1, keepdim=True)
    return ((x - grey) * u() + grey).clamp(0, 1)


def augment(b: RGBDBatch, rotate_deg: float, jitter: float, generator: torch.Generator | None = None) -> RGBDBatch:
    """The RGB-D paper's training augmentation (Sec. 4.3): :func:`rotate_batch` by
    ``U(-rotate_deg, rotate_deg)`` and :func:`color_jitter` of strength ``jitter`` (either 0:
    skipped). Returns a new batch."""
    out = RGBDBatch(**vars(b))
    if rotate_deg > 0:
        theta = (torch.rand(b.size, generator=generator) * 2 - 1) * math.radians(rotate_deg)
        out = rotate_batch(out, theta)
    if jitter > 0:
        out.rgb = color_jitter(out.rgb, jitter, generator)
    return out
