"""Observed views for the online fitting of Qu et al. (ICCV 2023), read from ``multiview`` / ``sequence`` datasets.

A frame of a ``multiview`` or ``sequence`` dataset (:mod:`hoikit.data.synth`, docs/data.md) holds
per view ``rgb (V, H, W, 3)``, ``mask_hand``, ``mask_object``, ``K``, ``cam_R``, ``cam_t`` (world to
camera: ``x_cam = x @ cam_R.T + cam_t``) and, in the rig's world frame, ``joints_3d``,
``object_R`` / ``object_t`` (object to world) and ``object_vertices`` / ``object_faces``.

Following the novel-view protocol of Qu et al. (B.1, "3 views are used for fitting ... the
remaining 5 views are used for testing"), :func:`choose_fit_views` picks 3 views whose camera
centres are spread farthest apart and :func:`split_views` holds out the rest.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from ...data import HOIDataset, resolve_index
from ...render.volume import camera_rays

__all__ = [
    "ObservedViews", "FrameGroundTruth", "FrameData", "RayBatch", "load_frame", "load_sequence",
    "sequence_ids", "choose_fit_views", "split_views", "sample_rays",
]

_FIELDS = ("rgb", "mask_hand", "mask_object", "K", "cam_R", "cam_t")
_GT_FIELDS = ("joints_3d", "hand_vertices", "hand_side", "object_R", "object_t", "object_vertices", "object_faces",
              "object_family")


@dataclass
class ObservedViews:
    """Calibrated images of one frame (V views).

    Attributes:
        rgb: (V, 3, H, W) float in [0, 1].
        mask_hand: (V, 1, H, W) visible hand pixels {0, 1}.
        mask_object: (V, 1, H, W) visible object pixels {0, 1}.
        K: (V, 3, 3) intrinsics, pixels (pixel centres at integers).
        cam_R: (V, 3, 3), cam_t: (V, 3) world-to-camera extrinsics, ``x_cam = x @ cam_R.T + cam_t``.
        view_ids: the views' indices in the dataset sample.
    """

    rgb: Tensor
    mask_hand: Tensor
    mask_object: Tensor
    K: Tensor
    cam_R: Tensor
    cam_t: Tensor
    view_ids: tuple[int, ...]

    @property
    def num_views(self) -> int:
        return int(self.rgb.shape[0])

    @property
    def image_size(self) -> tuple[int, int]:
        return int(self.rgb.shape[2]), int(self.rgb.shape[3])

    @property
    def mask(self) -> Tensor:
        """(V, 1, H, W) foreground: hand or object."""
        return torch.maximum(self.mask_hand, self.mask_object)

    def cam_to_world(self) -> Tensor:
        """(V, 4, 4) camera-to-world transforms (the inverse of the extrinsics)."""
        V = self.num_views
        T = torch.zeros(V, 4, 4, dtype=self.K.dtype, device=self.K.device)
        Rt = self.cam_R.transpose(1, 2)
        T[:, :3, :3] = Rt
        T[:, :3, 3] = -(Rt @ self.cam_t[..., None])[..., 0]
        T[:, 3, 3] = 1.0
        return T

    def select(self, idx) -> ObservedViews:
        """The views at positions ``idx`` (a sequence of ints)."""
        idx = [int(i) for i in idx]
        bad = [i for i in idx if not 0 <= i < self.num_views]
        if bad:
            raise ValueError(f"view positions {bad} out of range for {self.num_views} views")
        return ObservedViews(self.rgb[idx], self.mask_hand[idx], self.mask_object[idx], self.K[idx],
                             self.cam_R[idx], self.cam_t[idx], tuple(self.view_ids[i] for i in idx))

    def rays(self, view: int) -> tuple[Tensor, Tensor]:
        """``(rays_o, rays_d)`` (H*W, 3) of view position ``view``, world frame, row-major pixels."""
        H, W = self.image_size
        return camera_rays(self.K[view], self.cam_to_world()[view], H, W)

    def to(self, dtype=None, device=None) -> ObservedViews:
        f = lambda t: t.to(dtype=dtype, device=device)  # noqa: E731
        return replace(self, rgb=f(self.rgb), mask_hand=f(self.mask_hand), mask_object=f(self.mask_object),
                       K=f(self.K), cam_R=f(self.cam_R), cam_t=f(self.cam_t))


@dataclass
class FrameGroundTruth:
    """Ground truth of a frame (world frame, metres) for evaluation and noisy initialisation.

    Attributes:
        joints: (21, 3). hand_vertices: (778, 3) or None. hand_side: "right" / "left".
        object_R: (3, 3), object_t: (3,) object-to-world.
        object_vertices: (N, 3) world frame. object_vertices_local: (N, 3) object frame.
        object_faces: (F, 3) int64. object_family: family name or None.
    """

    joints: Tensor
    hand_vertices: Tensor | None
    hand_side: str
    object_R: Tensor
    object_t: Tensor
    object_vertices: Tensor
    object_vertices_local: Tensor
    object_faces: Tensor
    object_family: str | None = None


@dataclass
class FrameData:
    """One frame: all its views, its ground truth and where it comes from."""

    views: ObservedViews
    gt: FrameGroundTruth | None
    index: int
    sequence_id: int | None = None
    frame_index: int | None = None


def _t(a, dtype) -> Tensor:
    return torch.as_tensor(np.asarray(a)).to(dtype)


def _open(data) -> HOIDataset:
    if isinstance(data, HOIDataset):
        return data
    p = Path(data)
    if not p.is_dir():
        raise FileNotFoundError(f"no dataset directory {p} (make one with `hoikit data generate --preset multiview ...`)")
    return HOIDataset(p)


def load_frame(data, index: int, dtype: torch.dtype = torch.float32) -> FrameData:
    """Read frame ``index`` of a multi-view dataset.

    Args:
        data: a dataset directory or an open :class:`hoikit.data.HOIDataset`.
        index: sample index (negative: from the end).
        dtype: floating dtype of the tensors.

    Raises:
        ValueError: an index out of range, or a sample that is single-view or lacks images, masks
            or cameras.
    """
    ds = _open(data)
    index = resolve_index(index, len(ds), "--index", str(ds.root))
    s = ds[index]
    if s.num_views() is None:
        raise ValueError(f"sample {index} of {ds.root} is single-view; fitting needs a multi-view sample "
                         "(presets 'multiview' or 'sequence')")
    lacking = [f for f in _FIELDS if getattr(s, f) is None]
    if lacking:
        raise ValueError(f"sample {index} of {ds.root} lacks {lacking}; fitting needs {list(_FIELDS)}")
    rgb = _t(s.rgb, dtype).permute(0, 3, 1, 2) / 255.0
    views = ObservedViews(rgb=rgb, mask_hand=_t(s.mask_hand, dtype)[:, None], mask_object=_t(s.mask_object, dtype)[:, None],
                          K=_t(s.K, dtype), cam_R=_t(s.cam_R, dtype), cam_t=_t(s.cam_t, dtype),
                          view_ids=tuple(range(rgb.shape[0])))
    gt = None
    if all(getattr(s, f) is not None for f in ("joints_3d", "object_R", "object_t", "object_vertices", "object_faces")):
        R, t = _t(s.object_R, dtype), _t(s.object_t, dtype)
        Vw = _t(s.object_vertices, dtype)
        gt = FrameGroundTruth(
            joints=_t(s.joints_3d, dtype), hand_vertices=None if s.hand_vertices is None else _t(s.hand_vertices, dtype),
            hand_side=s.hand_side or "right", object_R=R, object_t=t, object_vertices=Vw,
            object_vertices_local=(Vw - t) @ R, object_faces=torch.as_tensor(np.asarray(s.object_faces, np.int64)),
            object_family=s.object_family)
    return FrameData(views=views, gt=gt, index=int(index), sequence_id=s.sequence_id, frame_index=s.frame_index)


def sequence_ids(data) -> list[int]:
    """Sorted sequence ids of a ``sequence`` dataset."""
    return sorted({seq for seq, _, _ in _frame_table(_open(data))})


def _frame_table(ds: HOIDataset) -> list[tuple[int, int, int]]:
    """``(sequence_id, frame_index, sample index)`` of every sample."""
    if "sequence_id" not in (ds.manifest.get("fields") or ()):
        raise ValueError(f"{ds.root} holds no sequences (generate one with --preset sequence)")
    sub = HOIDataset(ds.root, fields=["sequence_id", "frame_index"])
    rows = []
    for i in range(len(sub)):
        s = sub[i]
        rows.append((int(s.sequence_id), int(s.frame_index), i))
    return rows


def load_sequence(data, sequence_id: int, dtype: torch.dtype = torch.float32) -> list[FrameData]:
    """All frames of one sequence, ordered by ``frame_index``.

    Raises:
        ValueError: the dataset has no sequences or no frame of ``sequence_id``.
    """
    ds = _open(data)
    idx = [(f, i) for seq, f, i in _frame_table(ds) if seq == int(sequence_id)]
    if not idx:
        raise ValueError(f"{ds.root} has no frames of sequence {sequence_id}")
    return [load_frame(ds, i, dtype) for _, i in sorted(idx)]


def choose_fit_views(cam_R: Tensor, cam_t: Tensor, n: int = 3) -> list[int]:
    """``n`` views whose camera centres are spread farthest apart (greedy farthest-point, from view 0).

    Args:
        cam_R: (V, 3, 3), cam_t: (V, 3) world-to-camera extrinsics.
        n: number of views (at most V).

    Returns:
        sorted view positions.
    """
    V = cam_R.shape[0]
    if not 1 <= n <= V:
        raise ValueError(f"n must be in [1, {V}] (the number of views), got {n}")
    c = -(cam_R.transpose(1, 2) @ cam_t[..., None])[..., 0].double()  # camera centres
    chosen = [0]
    d = (c - c[0]).norm(dim=-1)
    while len(chosen) < n:
        k = int(torch.argmax(d))
        chosen.append(k)
        d = torch.minimum(d, (c - c[k]).norm(dim=-1))
    return sorted(chosen)


def split_views(views: ObservedViews, n_fit: int = 3, fit_ids=None) -> tuple[ObservedViews, ObservedViews | None]:
    """Split the views into ``n_fit`` fitting views and the held-out rest (Qu et al., B.1).

    Args:
        views: all views of a frame.
        n_fit: number of fitting views (ignored when ``fit_ids`` is given).
        fit_ids: explicit view positions to fit on.

    Returns:
        ``(fit, heldout)``; ``heldout`` is None when no view is left.
    """
    ids = choose_fit_views(views.cam_R, views.cam_t, n_fit) if fit_ids is None else sorted(int(i) for i in fit_ids)
    rest = [i for i in range(views.num_views) if i not in ids]
    return views.select(ids), (views.select(rest) if rest else None)


@dataclass
class RayBatch:
    """Sampled rays of observed views.

    Attributes:
        rays_o, rays_d: (N, 3) world-frame origins and unit directions.
        rgb: (N, 3) observed colour. mask: (N,) foreground. mask_hand, mask_object: (N,).
        view: (N,) int64 view position. pixel: (N, 2) int64 (u, v).
    """

    rays_o: Tensor
    rays_d: Tensor
    rgb: Tensor
    mask: Tensor
    mask_hand: Tensor
    mask_object: Tensor
    view: Tensor
    pixel: Tensor


def _fg_box(mask: Tensor, margin: float) -> tuple[int, int, int, int] | None:
    ys, xs = torch.nonzero(mask > 0.5, as_tuple=True)
    if len(ys) == 0:
        return None
    H, W = mask.shape
    y0, y1, x0, x1 = int(ys.min()), int(ys.max()), int(xs.min()), int(xs.max())
    my, mx = int(round(margin * (y1 - y0 + 1))) + 1, int(round(margin * (x1 - x0 + 1))) + 1
    return max(0, y0 - my), min(H - 1, y1 + my), max(0, x0 - mx), min(W - 1, x1 + mx)


def sample_rays(views: ObservedViews, n: int, generator: torch.Generator | None = None, fg_fraction: float = 0.75,
                margin: float = 0.25) -> RayBatch:
    """Draw ``n`` rays spread evenly over the views.

    In each view a share ``fg_fraction`` of its rays falls uniformly in the foreground's bounding
    box grown by ``margin`` of its size (where the hand and object, observed or rendered from a
    noisy pose, can be), the rest uniformly over the image.

    Args:
        views: the fitting views.
        n: number of rays (at least one per view).
        generator: torch generator; same generator state, same rays.
        fg_fraction: share of rays inside the grown foreground box, in [0, 1].
        margin: growth of the box, fraction of its size.

    Returns:
        :class:`RayBatch`.
    """
    V = views.num_views
    if n < V:
        raise ValueError(f"n must be at least the number of views ({V}), got {n}")
    if not 0.0 <= fg_fraction <= 1.0:
        raise ValueError(f"fg_fraction must be in [0, 1], got {fg_fraction}")
    H, W = views.image_size
    per = [n // V + (1 if v < n % V else 0) for v in range(V)]
    fg = views.mask
    out = {k: [] for k in ("o", "d", "rgb", "m", "mh", "mo", "view", "pix")}
    for v in range(V):
        k = per[v]
        box = _fg_box(fg[v, 0], margin)
        kf = int(round(fg_fraction * k)) if box is not None else 0
        ys = torch.randint(0, H, (k - kf,), generator=generator)
        xs = torch.randint(0, W, (k - kf,), generator=generator)
        if kf:
            y0, y1, x0, x1 = box
            ys = torch.cat([ys, torch.randint(y0, y1 + 1, (kf,), generator=generator)])
            xs = torch.cat([xs, torch.randint(x0, x1 + 1, (kf,), generator=generator)])
        ys, xs = ys.to(views.K.device), xs.to(views.K.device)
        o, d = views.rays(v)
        flat = ys * W + xs
        out["o"].append(o[flat])
        out["d"].append(d[flat])
        out["rgb"].append(views.rgb[v, :, ys, xs].T)
        out["m"].append(fg[v, 0, ys, xs])
        out["mh"].append(views.mask_hand[v, 0, ys, xs])
        out["mo"].append(views.mask_object[v, 0, ys, xs])
        out["view"].append(torch.full((k,), v, dtype=torch.int64, device=ys.device))
        out["pix"].append(torch.stack([xs, ys], -1))
    c = {k: torch.cat(val, 0) for k, val in out.items()}
    return RayBatch(rays_o=c["o"], rays_d=c["d"], rgb=c["rgb"], mask=c["m"], mask_hand=c["mh"], mask_object=c["mo"],
                    view=c["view"], pixel=c["pix"])
