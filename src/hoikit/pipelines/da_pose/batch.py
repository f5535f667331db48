"""The pipeline's batch: collation of samples, validation, and what each domain supervises.

A batch is a dict of tensors (the data engine's schema):

=================  ======================  =====================================================
key                shape                   meaning
=================  ======================  =====================================================
rgb                (B, 3, S, S) float      input image x in [0, 1] (HOI image when an object is in it)
rgb_hand_only      (B, 3, S, S) float      paired hand-only twin x_* (paired samples)
mask_hand          (B, 1, S, S) {0, 1}     visible hand pixels s_Hand
mask_object        (B, 1, S, S) {0, 1}     visible object pixels (s_HOI = mask_hand | mask_object)
mask_hand_full     (B, 1, S, S) {0, 1}     optional: silhouette of the hand in x_* (masks the paired target)
joints_2d          (B, 21, 2) px           2D joints, hoikit order
joints_3d          (B, 21, 3) m            3D joints, camera frame
K                  (B, 3, 3)               intrinsics of the crop
domain             (B,) long               0 hand-only (D_Hand), 1 HOI (D_HOI), 2 paired (D_Paired)
has_pose           (B,) bool               the joints are labels (default: all True)
has_joints_3d      (B,) bool               optional: joints_3d is a label (default: has_pose)
=================  ======================  =====================================================

Supervision per domain (Baek et al., CVPR 2020, Table 2, Sec. 3.4):

* L_Heat and L_Pos: samples with ``has_pose`` of domain hand (any domain with
  ``use_hoi_pose_labels``, the "+ HOI 3D annot." configuration).
* L1 of L_Img, and the "real hand-only" images of L_d: hand-only samples (target x * s_Hand) and
  paired samples (target x_*, times ``mask_hand_full`` when given); none for HOI samples.
* The "HOI" images of d2: x * s_HOI of HOI and paired samples.
* The optional silhouette term (``w_silhouette``): the full hand mask of hand-only samples
  (s_Hand) and paired ones (``mask_hand_full``); for HOI samples only s_HOI, the region the hand
  must stay inside.
* The optional twin term (``w_twin``, not in the paper): paired samples, whose unmasked twin x_*
  the model itself labels.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
import torch
from torch import Tensor

__all__ = ["HAND", "HOI", "PAIRED", "DABatch", "prepare_batch", "collate", "to_sample"]

HAND, HOI, PAIRED = 0, 1, 2
_DOMAIN_NAMES = {"hand": HAND, "hand_only": HAND, "hoi": HOI, "paired": PAIRED}
_IMAGES = ("rgb", "rgb_hand_only")
_MASKS = ("mask_hand", "mask_object", "mask_hand_full")


@dataclass
class DABatch:
    """A validated batch with the per-domain supervision resolved.

    Attributes:
        rgb: (B, 3, S, S) input x.
        K: (B, 3, 3).
        domain: (B,) long.
        joints_2d: (B, 21, 2) pixels (zeros where not a label).
        joints_3d: (B, 21, 3) metres (zeros where not a label).
        pose: (B,) bool, samples supervising L_Heat and the 2D part of L_Pos.
        pose3d: (B,) bool, samples supervising the 3D part of L_Pos.
        hand_target: (B, 3, S, S) the masked hand-only target (zeros where none).
        has_target: (B,) bool, samples with a hand-only target (hand-only and paired).
        hoi_real: (B, 3, S, S) x * s_HOI (zeros where none).
        has_hoi: (B,) bool, samples with an HOI image for d2 (HOI and paired).
        mask_hoi: (B, 1, S, S) s_HOI, hand or object pixels (zeros where none; where ``has_hoi``).
        hand_silhouette: (B, 1, S, S) the hand's full, unoccluded mask (zeros where none).
        has_silhouette: (B,) bool, samples with one: hand-only (s_Hand) and paired with ``mask_hand_full``.
        twin: (B, 3, S, S) the unmasked hand-only twin x_* (zeros where none).
        has_twin: (B,) bool, paired samples with a twin.
    """

    rgb: Tensor
    K: Tensor
    domain: Tensor
    joints_2d: Tensor
    joints_3d: Tensor
    pose: Tensor
    pose3d: Tensor
    hand_target: Tensor
    has_target: Tensor
    hoi_real: Tensor
    has_hoi: Tensor
    mask_hoi: Tensor
    hand_silhouette: Tensor
    has_silhouette: Tensor
    twin: Tensor
    has_twin: Tensor

    @property
    def size(self) -> int:
        return int(self.rgb.shape[0])

    def select(self, keep: Tensor) -> "DABatch":
        """The samples where ``keep (B,)`` bool is True, every field indexed alike."""
        return DABatch(**{f.name: getattr(self, f.name)[keep] for f in dataclasses.fields(self)})


def _shape_check(name: str, t: Tensor, shape: tuple) -> None:
    if tuple(t.shape) != shape:
        raise ValueError(f"batch[{name!r}] must have shape {shape}, got {tuple(t.shape)}")


def prepare_batch(batch: Mapping[str, Any], image_size: int, use_hoi_pose_labels: bool = False) -> DABatch:
    """Validate a batch dict (see the module docstring) and resolve what each sample supervises.

    Raises:
        ValueError: a missing ``rgb``, ``K`` or ``domain``, a wrong shape, an unknown domain code, or
            a non-finite label on a labelled sample.
    """
    if not isinstance(batch, Mapping):
        raise ValueError(f"a da_pose batch is a dict of tensors, got {type(batch).__name__}")
    for k in ("rgb", "K", "domain"):
        if k not in batch:
            raise ValueError(f"batch lacks {k!r}; it has {sorted(batch)}")
    rgb = batch["rgb"]
    if not isinstance(rgb, Tensor) or rgb.dim() != 4:
        raise ValueError(f"batch['rgb'] must be a (B, 3, {image_size}, {image_size}) tensor, got "
                         f"{tuple(rgb.shape) if isinstance(rgb, Tensor) else type(rgb).__name__}")
    B, S = rgb.shape[0], image_size
    _shape_check("rgb", rgb, (B, 3, S, S))
    dev, dt = rgb.device, rgb.dtype
    K = batch["K"].to(dt)
    _shape_check("K", K, (B, 3, 3))
    domain = batch["domain"].to(device=dev, dtype=torch.long).reshape(-1)
    _shape_check("domain", domain, (B,))
    if ((domain < 0) | (domain > 2)).any():
        raise ValueError(f"batch['domain'] codes must be 0 (hand), 1 (hoi) or 2 (paired), got {sorted(set(domain.tolist()))}")
    false = torch.zeros(B, dtype=torch.bool, device=dev)

    def flag(name: str, default: Tensor) -> Tensor:
        if name not in batch:
            return default
        v = batch[name].to(device=dev).reshape(-1).bool()
        _shape_check(name, v, (B,))
        return v

    def joints(name: str, D: int, labelled: Tensor) -> tuple[Tensor, Tensor]:
        if name not in batch:
            return torch.zeros(B, 21, D, dtype=dt, device=dev), false
        j = batch[name].to(dt)
        _shape_check(name, j, (B, 21, D))
        finite = torch.isfinite(j).all(-1).all(-1)
        if (labelled & ~finite).any():
            bad = (labelled & ~finite).nonzero()[:, 0].tolist()
            raise ValueError(f"batch[{name!r}] has NaN or inf on labelled samples {bad}; set their has_pose to False")
        return torch.where(labelled[:, None, None], j, torch.zeros_like(j)), labelled

    has_pose = flag("has_pose", torch.ones(B, dtype=torch.bool, device=dev))
    usable = has_pose & ((domain == HAND) | use_hoi_pose_labels)
    j2d, pose = joints("joints_2d", 2, usable)
    j3d, pose3d = joints("joints_3d", 3, usable & flag("has_joints_3d", has_pose))

    def image(name: str, C: int) -> Tensor | None:
        if name not in batch:
            return None
        t = batch[name].to(dt)
        _shape_check(name, t, (B, C, S, S))
        return t

    m_hand, m_obj, m_full = image("mask_hand", 1), image("mask_object", 1), image("mask_hand_full", 1)
    x_star = image("rgb_hand_only", 3)
    zeros = torch.zeros_like(rgb)
    target, has_target = zeros, false
    twin, has_twin = zeros, false
    if m_hand is not None:
        is_hand = domain == HAND
        target = torch.where(is_hand[:, None, None, None], rgb * m_hand, target)
        has_target = has_target | is_hand
    if x_star is not None:
        is_paired = domain == PAIRED
        star = x_star * m_full if m_full is not None else x_star
        target = torch.where(is_paired[:, None, None, None], star, target)
        has_target = has_target | is_paired
        twin, has_twin = torch.where(is_paired[:, None, None, None], x_star, zeros), is_paired
    zeros1 = zeros[:, :1]
    hoi_real, has_hoi, mask_hoi = zeros, false, zeros1
    if m_hand is not None and m_obj is not None:
        has_hoi = domain != HAND
        mask_hoi = torch.where(has_hoi[:, None, None, None], (m_hand + m_obj).clamp(max=1), zeros1)
        hoi_real = rgb * mask_hoi
    sil, has_sil = zeros1, false
    if m_hand is not None:
        is_hand = domain == HAND
        sil, has_sil = torch.where(is_hand[:, None, None, None], m_hand, sil), is_hand
    if m_full is not None:
        is_paired = domain == PAIRED
        sil, has_sil = torch.where(is_paired[:, None, None, None], m_full, sil), has_sil | is_paired
    return DABatch(rgb=rgb, K=K, domain=domain, joints_2d=j2d, joints_3d=j3d, pose=pose, pose3d=pose3d,
                   hand_target=target, has_target=has_target, hoi_real=hoi_real, has_hoi=has_hoi,
                   mask_hoi=mask_hoi, hand_silhouette=sil, has_silhouette=has_sil, twin=twin, has_twin=has_twin)


def _tensor(v: Any, key: str) -> Any:
    if isinstance(v, Tensor):
        t = v
    elif isinstance(v, np.ndarray):
        t = torch.from_numpy(np.ascontiguousarray(v))
    elif isinstance(v, (bool, int, float, np.bool_, np.integer, np.floating)):
        t = torch.tensor(v)
    else:
        return v
    if key in _IMAGES + _MASKS:
        if t.dim() == 2:  # (H, W) mask
            t = t[None]
        elif t.dim() == 3 and t.shape[-1] in (1, 3) and t.shape[0] not in (1, 3):  # HWC
            t = t.permute(2, 0, 1)
        t = t.float() / 255.0 if (t.dtype == torch.uint8 and key in _IMAGES) else t.float()
    elif t.is_floating_point():
        t = t.float()
    return t


def to_sample(sample: Any) -> dict[str, Any]:
    """One sample (a dict, or an object with ``to_dict()`` such as ``hoikit.data.HOISample``) in the
    batch schema: numpy to tensors, uint8 HWC images to float CHW in [0, 1], masks to (1, H, W)
    float, a domain name ("hand", "hoi", "paired") to its code. Without a ``domain`` key it is
    inferred: a hand-only twin means paired, object pixels mean HOI, else hand-only. Without
    ``has_pose`` it is True when joints are present."""
    d = sample.to_dict() if hasattr(sample, "to_dict") and not isinstance(sample, Mapping) else dict(sample)
    out = {k: _tensor(v, k) for k, v in d.items()}
    dom = out.get("domain")
    if isinstance(dom, str):
        if dom not in _DOMAIN_NAMES:
            raise ValueError(f"unknown domain {dom!r}; expected one of {sorted(_DOMAIN_NAMES)} or a code 0-2")
        dom = _DOMAIN_NAMES[dom]
    if dom is None:
        mo = out.get("mask_object")
        dom = PAIRED if "rgb_hand_only" in out else HOI if isinstance(mo, Tensor) and bool(mo.any()) else HAND
    out["domain"] = torch.as_tensor(dom, dtype=torch.long).reshape(())
    if "has_pose" not in out:
        out["has_pose"] = torch.tensor("joints_2d" in out or "joints_3d" in out)
    return out


def collate(samples: Sequence[Any]) -> dict[str, Tensor]:
    """Stack samples (see :func:`to_sample`) into a batch dict. Tensor keys that only some samples
    have are zero-filled for the others (their ``has_pose`` / domain say what is usable; a missing
    ``joints_3d`` also clears that sample's ``has_joints_3d``); non-tensor entries are dropped.
    An item that is a list or tuple of samples (a :class:`~hoikit.pipelines.da_pose.data.BalancedDomains`
    pair) contributes each of them, in order.

    Raises:
        ValueError: no samples, or one key with different shapes across samples.
    """
    if not samples:
        raise ValueError("collate got no samples")
    ss = [to_sample(s) for item in samples for s in (item if isinstance(item, (list, tuple)) else (item,))]
    keys = [k for k in dict.fromkeys(k for s in ss for k in s)
            if all(isinstance(s[k], Tensor) for s in ss if k in s)]
    out: dict[str, Tensor] = {}
    for k in keys:
        vals = [s.get(k) for s in ss]
        ref = next(v for v in vals if isinstance(v, Tensor))
        if any(isinstance(v, Tensor) and v.shape != ref.shape for v in vals):
            raise ValueError(f"samples disagree on the shape of {k!r}: {sorted({tuple(v.shape) for v in vals if isinstance(v, Tensor)})}")
        out[k] = torch.stack([v if isinstance(v, Tensor) else torch.zeros_like(ref) for v in vals])
    if "joints_3d" in out and any("joints_3d" not in s for s in ss):
        have = torch.tensor(["joints_3d" in s for s in ss])
        out["has_joints_3d"] = out.get("has_joints_3d", out["has_pose"]).bool() & have
    return out
