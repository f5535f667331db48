"""Multi-view training data of the offline stage (Qu et al., ICCV 2023, A.1, A.6): views, poses and ray tables.

A sample of a ``multiview`` or ``sequence`` store carries per view ``rgb``, the instance masks,
``K`` and the world -> camera extrinsics ``cam_R, cam_t`` (``x_cam = x @ cam_R.T + cam_t``), and the
hand's 3D joints (-> ``theta, L`` by :func:`hoikit.hand.kinematics.joints_to_params`) or the
object's pose (``object_R, object_t``: object -> world) and vertices. :func:`load_views` reads the
chosen samples; :class:`RayTable` flattens the training views into rays that meet the field's
box (the others carry no signal: they render the background exactly).

Models can also be built from hand-object stores (``sequence`` / ``multiview`` with a hand and an
object). A hand model then trains on the object-free twin of every view (``rgb_hand_only`` and
``mask_hand_full`` of a ``--set paired=true`` store), or, without one, on the HOI views with the
object's pixels ignored; an object model trains on the HOI views with the hand's pixels ignored
(a pixel where the other instance is visible says nothing about whether this one lies behind it).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as Fn
from torch import Tensor

from ...data import HOIDataset
from ...geometry.camera import crop_intrinsics
from ...geometry.rotations import matrix_to_rotation_6d
from ...hand.kinematics import forward_kinematics, joints_to_params
from ...render.volume import camera_rays, ray_aabb

__all__ = ["ViewSet", "load_views", "RayTable", "cam_to_world"]


def cam_to_world(cam_R: Tensor, cam_t: Tensor) -> Tensor:
    """(V, 4, 4) camera -> world transforms from world -> camera ``cam_R (V, 3, 3)``, ``cam_t (V, 3)``."""
    V = cam_R.shape[0]
    out = torch.eye(4, dtype=cam_R.dtype).repeat(V, 1, 1)
    Rt = cam_R.transpose(1, 2)
    out[:, :3, :3] = Rt
    out[:, :3, 3] = -(Rt @ cam_t[..., None])[..., 0]
    return out


@dataclass
class ViewSet:
    """The views and pose estimates of ``S`` samples with ``V`` views of ``H x W`` pixels.

    Attributes:
        content: "hand" or "object".
        rgb: (S, V, 3, H, W) in [0, 1]; mask: (S, V, 1, H, W) the content's instance mask.
        K: (S, V, 3, 3); c2w: (S, V, 4, 4).
        theta: (S, 36) hand poses and L: (20,) the hand's fixed bone lengths (mean over samples),
            or None; joints: (S, 21, 3) the given joints.
        obj_rot6d: (S, 6), obj_T: (S, 3) object poses, or None; obj_bbox: (2, 3) the object's box in
            its frame; obj_radius: its bounding radius about the frame origin.
        train_views, eval_views: view indices.
        sample_ids: the store indices of the samples.
        ignore: (S, V, 1, H, W) pixels that carry no evidence about the content (the other
            instance of a hand-object view is visible there), or None; training skips their rays
            and evaluation leaves them out.
        source: which images were read: "content" (a single-hand / single-object store),
            "hand_only" (the object-free twin of a paired store) or "hoi" (HOI views, with ``ignore``).
    """

    content: str
    rgb: Tensor
    mask: Tensor
    K: Tensor
    c2w: Tensor
    theta: Tensor | None
    L: Tensor | None
    joints: Tensor | None
    obj_rot6d: Tensor | None
    obj_T: Tensor | None
    obj_bbox: Tensor | None
    obj_radius: float
    train_views: tuple[int, ...]
    eval_views: tuple[int, ...]
    sample_ids: tuple[int, ...]
    ignore: Tensor | None = None
    source: str = "content"


def load_views(root: str | Path, samples: tuple[int, ...] = (0,), eval_views: tuple[int, ...] = (), content: str = "auto",
               image_size: int = 0, hand_images: str = "auto") -> ViewSet:
    """Read multi-view samples of a hand or an object from a store.

    Args:
        root: the dataset folder.
        samples: store indices (``()``: all).
        eval_views: views held out of training.
        content: "hand", "object" or "auto" (the object when the store has no hand joints).
        image_size: resize to this side (0: keep).
        hand_images: for a hand model from a hand-object store: "hand_only" (the object-free twin,
            ``rgb_hand_only`` / ``mask_hand_full``), "hoi" (the HOI views, object pixels ignored) or
            "auto" (the twin when the store has it).

    Raises:
        ValueError: a single-view store, a sample out of range, a missing field, ``hand_only``
            asked of a store without the twin.
    """
    if hand_images not in ("auto", "hand_only", "hoi"):
        raise ValueError(f"hand_images must be 'auto', 'hand_only' or 'hoi', got {hand_images!r}")
    ds = HOIDataset(root)
    have = ds.manifest.get("fields") or []
    if content == "auto":
        content = "hand" if "joints_3d" in have else "object"
    mixed = "mask_hand" in have and "mask_object" in have  # a hand-object store
    twin = "rgb_hand_only" in have and "mask_hand_full" in have
    if content == "hand" and hand_images == "hand_only" and not twin:
        raise ValueError(f"{root} has no object-free twin (rgb_hand_only, mask_hand_full); generate it with "
                         f"--set paired=true or use hand_images='hoi'")
    source = "content"
    if mixed:
        source = "hand_only" if content == "hand" and twin and hand_images != "hoi" else "hoi"
    need = ["rgb", "K", "cam_R", "cam_t"] + (["joints_3d", "mask_hand"] if content == "hand" else
                                             ["object_R", "object_t", "object_vertices", "mask_object"])
    missing = [f for f in need if have and f not in have]
    if missing:
        raise ValueError(f"{root} lacks {missing} needed to train a {content} model; it has {have}")
    idx = tuple(range(len(ds))) if not samples else tuple(samples)
    if not idx or max(idx) >= len(ds) or min(idx) < 0:
        raise ValueError(f"samples {idx} out of range for {root} with {len(ds)} samples")
    recs = [ds[i] for i in idx]
    rgb0 = np.asarray(recs[0].rgb)
    if rgb0.ndim != 4:
        raise ValueError(f"{root} holds single-view samples (rgb {rgb0.shape}); train on a multiview or sequence store")
    V, H0, W0 = rgb0.shape[:3]
    bad = [v for v in eval_views if not 0 <= v < V]
    if bad or len(set(eval_views)) >= V:
        raise ValueError(f"eval_views {eval_views} must be distinct views in [0, {V}) leaving some to train on")
    rname = "rgb_hand_only" if source == "hand_only" else "rgb"
    rgb = torch.stack([torch.as_tensor(np.asarray(getattr(r, rname))) for r in recs]).permute(0, 1, 4, 2, 3).float() / 255.0
    mname = "mask_hand_full" if source == "hand_only" else "mask_hand" if content == "hand" else "mask_object"
    mask = torch.stack([torch.as_tensor(np.asarray(getattr(r, mname))) for r in recs]).float()[:, :, None]
    ignore = None
    if source == "hoi":
        other = "mask_object" if content == "hand" else "mask_hand"
        ignore = torch.stack([torch.as_tensor(np.asarray(getattr(r, other))) for r in recs]).float()[:, :, None]
    K = torch.stack([torch.as_tensor(np.asarray(r.K)) for r in recs]).float()
    c2w = torch.stack([cam_to_world(torch.as_tensor(np.asarray(r.cam_R)).float(), torch.as_tensor(np.asarray(r.cam_t)).float()) for r in recs])
    if image_size and (H0, W0) != (image_size, image_size):
        S = len(recs)
        rgb = Fn.interpolate(rgb.flatten(0, 1), size=(image_size, image_size), mode="area").view(S, V, 3, image_size, image_size)
        mask = (Fn.interpolate(mask.flatten(0, 1), size=(image_size, image_size), mode="area") > 0.5).float().view(S, V, 1, image_size, image_size)
        if ignore is not None:  # any covered part ignores the pixel
            ignore = (Fn.interpolate(ignore.flatten(0, 1), size=(image_size, image_size), mode="area") > 0).float().view(S, V, 1, image_size, image_size)
        box = torch.tensor([[0.0, 0.0, W0, H0]]).expand(S * V, 4)
        K = crop_intrinsics(K.flatten(0, 1), box, (image_size, image_size)).view(S, V, 3, 3)
    theta = L = joints = rot6d = T = bbox = None
    radius = 0.0
    if content == "hand":
        joints = torch.stack([torch.as_tensor(np.asarray(r.joints_3d)) for r in recs]).double()
        side = recs[0].hand_side or "right"
        th, Ls = joints_to_params(joints, side=side)
        L = Ls.mean(0)
        theta = th.float()
        L = L.float()
    else:
        ids = {r.object_id for r in recs}
        if len(ids) > 1:
            raise ValueError(f"samples {idx} show {len(ids)} different objects {sorted(ids)}; an object model learns one "
                             f"(generate with --set num_objects=1 or choose samples of one object_id)")
        Rs = torch.stack([torch.as_tensor(np.asarray(r.object_R)) for r in recs]).float()
        T = torch.stack([torch.as_tensor(np.asarray(r.object_t)) for r in recs]).float()
        rot6d = matrix_to_rotation_6d(Rs)
        vo = (torch.as_tensor(np.asarray(recs[0].object_vertices)).float() - T[0]) @ Rs[0]
        bbox = torch.stack([vo.min(0).values, vo.max(0).values])
        radius = float(vo.norm(dim=-1).max())
    return ViewSet(content, rgb, mask, K, c2w, theta, L, joints, rot6d, T, bbox, radius,
                   tuple(v for v in range(V) if v not in eval_views), tuple(eval_views), idx, ignore, source)


class RayTable(torch.utils.data.Dataset):
    """Training rays of a :class:`ViewSet`'s training views whose ray meets the field's box.

    Items are ray indices; :meth:`gather` turns a list of them into a batch dict with ``o, d
    (B, 3)``, ``rgb (B, 3)``, ``mask (B,)`` and ``sample (B,)`` (position in the ViewSet). Rays
    of the ViewSet's ``ignore`` pixels are left out.

    Args:
        views: the data.
        boxes: (S, 2, 3) world box of the field in each sample (from its pose estimate).
        view_ids: views to take (default: the training views).
    """

    def __init__(self, views: ViewSet, boxes: Tensor, view_ids: tuple[int, ...] | None = None):
        o_l, d_l, c_l, m_l, s_l = [], [], [], [], []
        H, W = views.rgb.shape[-2:]
        for s in range(views.rgb.shape[0]):
            for v in views.train_views if view_ids is None else view_ids:
                o, d = camera_rays(views.K[s, v], views.c2w[s, v], H, W)
                hit = ray_aabb(o, d, boxes[s])[2]
                if views.ignore is not None:
                    hit = hit & (views.ignore[s, v].reshape(-1) == 0)
                o_l.append(o[hit])
                d_l.append(d[hit])
                c_l.append(views.rgb[s, v].permute(1, 2, 0).reshape(-1, 3)[hit])
                m_l.append(views.mask[s, v].reshape(-1)[hit])
                s_l.append(torch.full((int(hit.sum()),), s, dtype=torch.long))
        self.o, self.d = torch.cat(o_l), torch.cat(d_l)
        self.rgb, self.mask, self.sample = torch.cat(c_l), torch.cat(m_l), torch.cat(s_l)
        if len(self.o) == 0:
            raise ValueError("no training ray meets the field's box; check the poses and cameras")

    def __len__(self) -> int:
        return len(self.o)

    def __getitem__(self, i: int) -> int:
        return int(i)

    def gather(self, idx: list[int]) -> dict[str, Tensor]:
        i = torch.as_tensor(idx, dtype=torch.long)
        return {"o": self.o[i], "d": self.d[i], "rgb": self.rgb[i], "mask": self.mask[i], "sample": self.sample[i]}


def hand_boxes(theta: Tensor, L: Tensor, margin: float) -> Tensor:
    """(S, 2, 3) joints' boxes of the posed hands grown by ``margin``."""
    J = forward_kinematics(theta, L[None].expand(theta.shape[0], 20)).joints
    return torch.stack([J.min(1).values - margin, J.max(1).values + margin], 1)
