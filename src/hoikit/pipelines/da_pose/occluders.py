"""Occluder augmentation of the labelled hand-only images (not in Baek et al.).

Objects are cut from the weakly labelled HOI images (the visible object pixels ``x * s_obj`` of a
``hoi`` or ``paired`` folder; the object mask is part of the weak labels the method already uses,
no HOI pose label is read) and pasted onto hand-only images near their hand, which keep every
joint label, hidden joints included. This is the synthetic-occlusion augmentation of Sárándi et
al. ("How robust is 3D human pose estimation to occlusion?", IROS 2018 workshop), who paste
segmented Pascal VOC objects onto human images, with the target domain's objects as the source,
in the manner of copy-paste augmentation (Ghiasi et al., CVPR 2021). The estimator then learns to
place joints it cannot see, the competence that held-out HOI images test; the hand-only target of
L_Img stays the unoccluded image, so for the GAN an occluded sample is a paired one with labels.

Shapes: images (B, 3, S, S) in [0, 1]; joints_2d (B, 21, 2) pixels; masks (B, 1, S, S).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import Tensor

__all__ = ["OccluderBank", "occluder_bank", "paste_occluders"]


@dataclass
class OccluderBank:
    """Object sprites: each the bounding box of one image's visible object pixels.

    Attributes:
        rgb: per sprite (3, h, w) uint8 colours.
        mask: per sprite (1, h, w) bool, the object's pixels in the box.
        source: the folder they were cut from.
    """

    rgb: list[Tensor]
    mask: list[Tensor]
    source: str = ""

    def __len__(self) -> int:
        return len(self.rgb)


def occluder_bank(root: str | Path, image_size: int, max_items: int = 4000, min_pixels: int = 64) -> OccluderBank:
    """Cut the visible objects out of an ``hoikit.data`` folder that has ``mask_object``.

    Args:
        root: a ``hoi`` or ``paired`` folder (``hoikit data generate --preset hoi``) or a
            converted HOI dataset with object masks (DexYCB, ObMan), read as the ``hoi`` domain
            of :class:`~hoikit.pipelines.da_pose.data.DomainDataset`: frames of other sizes are
            cropped around their hand as the model's inputs are, so the objects keep their size
            relative to the hand.
        image_size: the model's input size.
        max_items: how many evenly spaced samples to read.
        min_pixels: objects with fewer visible pixels are skipped.

    Returns:
        The bank (at most ``max_items`` sprites).

    Raises:
        ValueError: a folder without object masks (with the command that makes one), or one whose
            objects are all smaller than ``min_pixels``.
    """
    import numpy as np

    from .data import DomainDataset, evenly_spaced

    ds = DomainDataset(root, "hoi", image_size)
    n = len(ds)
    idx = evenly_spaced(n, max_items)
    rgbs, masks = [], []
    for i in idx:
        d = ds[i]
        rgb = torch.as_tensor(np.asarray(d["rgb"]))
        m = torch.as_tensor(np.asarray(d["mask_object"])).reshape(rgb.shape[:2]) > 0
        if int(m.sum()) < min_pixels:
            continue
        ys, xs = m.any(1).nonzero()[:, 0], m.any(0).nonzero()[:, 0]
        y0, y1, x0, x1 = int(ys[0]), int(ys[-1]) + 1, int(xs[0]), int(xs[-1]) + 1
        rgbs.append(rgb[y0:y1, x0:x1].permute(2, 0, 1).contiguous().to(torch.uint8))
        masks.append(m[None, y0:y1, x0:x1].clone())
    if not rgbs:
        raise ValueError(f"no object of {root} has {min_pixels} or more visible pixels ({n} samples read)")
    return OccluderBank(rgbs, masks, str(root))


def paste_occluders(rgb: Tensor, joints_2d: Tensor, apply: Tensor, bank: OccluderBank,
                    scale: tuple[float, float] = (0.7, 1.3), spread: float = 0.15,
                    generator: torch.Generator | None = None) -> tuple[Tensor, Tensor]:
    """Paste one random sprite of ``bank`` onto each image where ``apply`` holds.

    A sprite is scaled by ``U(scale)`` (bilinear colours, nearest mask), mirrored left-right with
    probability 1/2, its colour channels permuted at random, and centred on a random joint of the
    image's hand moved by ``N(0, (spread S)^2)`` per axis (then clamped into the image); the parts
    outside the image are dropped.

    Args:
        rgb: (B, 3, S, S) images in [0, 1].
        joints_2d: (B, 21, 2) pixel joints (the centres are drawn near them).
        apply: (B,) bool, the images to occlude.
        bank: the sprites.
        scale: range of the sprite's scale factor.
        spread: std of the centre's offset from the joint, as a fraction of S.
        generator: the random source (None: the global torch RNG).

    Returns:
        ``(images, masks)``: (B, 3, S, S) the occluded images (rows without ``apply`` unchanged)
        and (B, 1, S, S) the pasted pixels.

    Raises:
        ValueError: wrong shapes, an empty bank or a bad ``scale``.
    """
    if rgb.dim() != 4 or rgb.shape[1] != 3 or rgb.shape[2] != rgb.shape[3]:
        raise ValueError(f"rgb must be (B, 3, S, S), got {tuple(rgb.shape)}")
    B, _, S, _ = rgb.shape
    if tuple(joints_2d.shape[:1]) != (B,) or joints_2d.dim() != 3 or joints_2d.shape[-1] != 2:
        raise ValueError(f"joints_2d must be ({B}, J, 2), got {tuple(joints_2d.shape)}")
    apply = apply.reshape(-1).bool()
    if apply.shape != (B,):
        raise ValueError(f"apply must be ({B},), got {tuple(apply.shape)}")
    if not len(bank):
        raise ValueError("the occluder bank is empty")
    lo, hi = float(scale[0]), float(scale[1])
    if not 0 < lo <= hi:
        raise ValueError(f"scale must be (lo, hi) with 0 < lo <= hi, got {scale}")
    out, masks = rgb.clone(), rgb.new_zeros(B, 1, S, S)
    J = joints_2d.shape[1]
    for b in apply.nonzero()[:, 0].tolist():
        r = torch.rand(4, generator=generator)
        k = int(torch.randint(len(bank), (1,), generator=generator))
        j = int(torch.randint(J, (1,), generator=generator))
        perm = torch.randperm(3, generator=generator)
        off = torch.randn(2, generator=generator) * spread * S
        s = lo + (hi - lo) * float(r[0])
        src, m = bank.rgb[k].float() / 255.0, bank.mask[k].float()
        h = max(2, min(2 * S, round(src.shape[1] * s)))
        w = max(2, min(2 * S, round(src.shape[2] * s)))
        src = F.interpolate(src[None], size=(h, w), mode="bilinear", align_corners=False)[0].clamp(0, 1)
        m = F.interpolate(m[None], size=(h, w), mode="nearest")[0]
        if r[1] < 0.5:
            src, m = src.flip(-1), m.flip(-1)
        src = src[perm]
        c = (joints_2d[b, j].detach().float().cpu() + off).clamp(0, S - 1)
        y0, x0 = int(round(float(c[1]) - h / 2)), int(round(float(c[0]) - w / 2))
        ya, xa, yb, xb = max(0, y0), max(0, x0), min(S, y0 + h), min(S, x0 + w)
        if ya >= yb or xa >= xb:
            continue
        mm = m[:, ya - y0:yb - y0, xa - x0:xb - x0].to(rgb.device, rgb.dtype)
        ss = src[:, ya - y0:yb - y0, xa - x0:xb - x0].to(rgb.device, rgb.dtype)
        out[b, :, ya:yb, xa:xb] = out[b, :, ya:yb, xa:xb] * (1 - mm) + ss * mm
        masks[b, :, ya:yb, xa:xb] = torch.maximum(masks[b, :, ya:yb, xa:xb], mm)
    return out, masks
