"""RHD, the Rendered Hand Pose Dataset (Zimmermann & Brox, ICCV 2017): synthetic people, both hands.

Published format (``RHD_published_v2``; the dataset's README and ``view_samples.py``)::

    ROOT/{training,evaluation}/color/00000.png   320 x 320 RGB
    ROOT/{training,evaluation}/mask/00000.png    uint8 labels: 0 background, 1 person,
                                                 2-17 left hand, 18-33 right hand
    ROOT/{training,evaluation}/depth/00000.png   depth = (R * 256 + G) / (2**16 - 1) * 5 metres
    ROOT/{training,evaluation}/anno_{training,evaluation}.pickle
        {sample_id: {"xyz": (42, 3) metres, camera frame; "uv_vis": (42, 3) u, v, visible; "K": (3, 3)}}

The 42 keypoints are the left hand then the right hand, each wrist first and every finger tip to
MCP (hoikit's ``"rhd"`` order). Cameras are OpenCV. Splits: ``training`` (41,258) and
``evaluation`` (2,728). One hand per sample: ``hand="dominant"`` picks the hand with more mask
pixels, as Zimmermann & Brox's data reader does; ``"left"`` / ``"right"`` force one.
``joint_visible`` is RHD's visibility flag (the keypoint is not occluded in the render).
"""

from __future__ import annotations

import numpy as np

from ...hand.joints import split_two_hands
from ..schema import HOISample
from ._common import AdapterDataset, DatasetFormatError, check_split, f32, load_pickle, read_image_raw, read_rgb, require_dir, require_file

__all__ = ["open_rhd", "RHDDataset", "RHD_HAND_LABELS"]

_SPLITS = {"training": "training", "train": "training", "evaluation": "evaluation", "test": "evaluation"}
#: Mask label ranges (inclusive) of each hand.
RHD_HAND_LABELS = {"left": (2, 17), "right": (18, 33)}


class RHDDataset(AdapterDataset):
    """An RHD split as :class:`HOISample`; see the module docstring (use :func:`open_rhd`)."""

    name = "rhd"

    def __init__(self, root, split="evaluation", hand="dominant", depth=True):
        split = check_split("rhd", split, _SPLITS)
        if hand not in ("dominant", "left", "right"):
            raise ValueError(f"rhd: hand must be 'dominant', 'left' or 'right', got {hand!r}")
        super().__init__(root, split, {"hand": hand, "depth": bool(depth)})
        hint = "point --root at RHD_published_v2 (holding training/ and evaluation/)"
        require_dir(self.root, "RHD root", hint)
        self.dir = require_dir(self.root / split, f"RHD {split} split", hint)
        for sub in ("color", "mask", "depth"):
            require_dir(self.dir / sub, f"RHD {split} {sub} images", hint)
        anno = load_pickle(require_file(self.dir / f"anno_{split}.pickle", f"RHD {split} annotations", hint), "RHD annotation")
        if not isinstance(anno, dict) or not anno:
            raise DatasetFormatError(f"{self.dir / f'anno_{split}.pickle'} must hold a dict sample_id -> annotation")
        self.anno = {}
        for k, a in anno.items():
            try:
                xyz, uvv, K = (np.asarray(a[n], dtype=np.float64) for n in ("xyz", "uv_vis", "K"))
            except (KeyError, TypeError, ValueError) as e:
                raise DatasetFormatError(f"RHD annotation {k} lacks xyz / uv_vis / K ({e})") from e
            if xyz.shape != (42, 3) or uvv.shape != (42, 3) or K.shape != (3, 3):
                raise DatasetFormatError(f"RHD annotation {k}: expected xyz (42, 3), uv_vis (42, 3), K (3, 3), got "
                                         f"{xyz.shape}, {uvv.shape}, {K.shape}")
            self.anno[int(k)] = (xyz, uvv, K)
        self._items = sorted(self.anno)

    def _load(self, sid: int, index: int) -> HOISample:
        xyz, uvv, K = self.anno[sid]
        mask = read_image_raw(self.dir / "mask" / f"{sid:05d}.png")
        if mask.ndim == 3:
            mask = mask[..., 0]
        hand_px = {s: int(((mask >= lo) & (mask <= hi)).sum()) for s, (lo, hi) in RHD_HAND_LABELS.items()}
        side = self.options["hand"]
        if side == "dominant":
            side = "left" if hand_px["left"] > hand_px["right"] else "right"
        lo, hi = RHD_HAND_LABELS[side]
        j3 = split_two_hands(xyz, "rhd")[side]
        uv = split_two_hands(uvv, "rhd")[side]
        out = dict(rgb=read_rgb(self.dir / "color" / f"{sid:05d}.png"), K=f32(K), cam_R=np.eye(3, dtype=np.float32),
                   cam_t=np.zeros(3, dtype=np.float32), mask_hand=((mask >= lo) & (mask <= hi)).astype(np.uint8),
                   joints_3d=f32(j3), joints_2d=f32(uv[:, :2]), joint_visible=uv[:, 2] == 1, hand_side=side,
                   sample_id=int(sid), source=self.source)
        if self.options["depth"]:
            dp = read_image_raw(self.dir / "depth" / f"{sid:05d}.png")
            if dp.ndim != 3:
                raise DatasetFormatError(f"{self.dir / 'depth' / f'{sid:05d}.png'} must be an RGB-coded RHD depth PNG")
            out["depth"] = ((dp[..., 0].astype(np.float64) * 256.0 + dp[..., 1]) / (2**16 - 1) * 5.0).astype(np.float32)
        return HOISample(**out)


def open_rhd(root, split: str = "evaluation", hand: str = "dominant", depth: bool = True) -> RHDDataset:
    """Open an RHD split.

    Args:
        root: ``RHD_published_v2``.
        split: ``"training"`` or ``"evaluation"``.
        hand: ``"dominant"`` (more mask pixels), ``"left"`` or ``"right"``.
        depth: read the depth maps.

    Returns:
        an :class:`RHDDataset` of single-view :class:`HOISample` (camera frame, metres).
    """
    return RHDDataset(root, split, hand, depth)
