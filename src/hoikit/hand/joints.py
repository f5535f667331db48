"""Hand joint names, kinematic tree and keypoint orders.

Two orders matter:

* the **skeleton order** of MANO (16 joints: wrist, then index, middle, little, ring, thumb with
  three joints each, proximal first), used by pose vectors ``(B, 48)`` and transforms
  ``(B, 16, 4, 4)`` for compatibility with MANO files and code;
* the **keypoint order** of hoikit (21 keypoints, FreiHAND/OpenPose order): wrist, then thumb
  (CMC, MCP, IP, tip), index (MCP, PIP, DIP, tip), middle, ring, little. Every ``joints (B, 21, 3)``
  tensor in hoikit uses it.
"""

from __future__ import annotations

__all__ = [
    "SKELETON_NAMES",
    "SKELETON_PARENTS",
    "KEYPOINT_NAMES",
    "KEYPOINT_PARENTS",
    "FINGERS",
    "SKELETON_TO_KEYPOINT",
    "FINGER_OF_SKELETON_JOINT",
    "KEYPOINT_ORDERS",
    "TWO_HAND_FIRST",
    "FINGERTIPS",
    "FINGER_KEYPOINTS",
    "to_hoikit",
    "from_hoikit",
    "split_two_hands",
    "join_two_hands",
]

#: MANO's 16 skeleton joints, in MANO's order.
SKELETON_NAMES: tuple[str, ...] = (
    "wrist",
    "index1", "index2", "index3",
    "middle1", "middle2", "middle3",
    "little1", "little2", "little3",
    "ring1", "ring2", "ring3",
    "thumb1", "thumb2", "thumb3",
)
#: Parent of each skeleton joint (-1 for the root), MANO's kintree.
SKELETON_PARENTS: tuple[int, ...] = (-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14)

#: Finger names in keypoint order.
FINGERS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "little")

#: hoikit's 21 keypoints (FreiHAND / OpenPose order).
KEYPOINT_NAMES: tuple[str, ...] = (
    "wrist",
    "thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip",
    "index_mcp", "index_pip", "index_dip", "index_tip",
    "middle_mcp", "middle_pip", "middle_dip", "middle_tip",
    "ring_mcp", "ring_pip", "ring_dip", "ring_tip",
    "little_mcp", "little_pip", "little_dip", "little_tip",
)
#: Parent of each keypoint in the 21-joint tree.
KEYPOINT_PARENTS: tuple[int, ...] = (-1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 0, 13, 14, 15, 0, 17, 18, 19)

#: ``keypoints = cat([skeleton_joints (16), tips (thumb, index, middle, ring, little)])[:, SKELETON_TO_KEYPOINT]``
SKELETON_TO_KEYPOINT: tuple[int, ...] = (0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20)

#: Finger (index into FINGERS) of each skeleton joint, -1 for the wrist.
FINGER_OF_SKELETON_JOINT: tuple[int, ...] = (-1, 1, 1, 1, 2, 2, 2, 4, 4, 4, 3, 3, 3, 0, 0, 0)

# ----------------------------------------------------------------------------- other orders
#: For each keypoint order: the hoikit keypoint index of the joint at each position of that order.
#: "mano" / "ho3d": MANO's 16 skeleton joints (wrist, index, middle, little, ring, thumb) then the
#: fingertips thumb, index, middle, ring, little (HO3D's handJoints3D). "rhd": per hand the wrist,
#: then each finger tip-first (thumb, index, middle, ring, little). "interhand": per hand each
#: finger tip-first, the wrist last. "dexycb", "freihand", "mediapipe", "openpose": hoikit's order.
KEYPOINT_ORDERS: dict[str, tuple[int, ...]] = {
    "hoikit": tuple(range(21)),
    "freihand": tuple(range(21)),
    "dexycb": tuple(range(21)),
    "mediapipe": tuple(range(21)),
    "openpose": tuple(range(21)),
    "mano": (0, 5, 6, 7, 9, 10, 11, 17, 18, 19, 13, 14, 15, 1, 2, 3, 4, 8, 12, 16, 20),
    "ho3d": (0, 5, 6, 7, 9, 10, 11, 17, 18, 19, 13, 14, 15, 1, 2, 3, 4, 8, 12, 16, 20),
    "rhd": (0, 4, 3, 2, 1, 8, 7, 6, 5, 12, 11, 10, 9, 16, 15, 14, 13, 20, 19, 18, 17),
    "interhand": (4, 3, 2, 1, 8, 7, 6, 5, 12, 11, 10, 9, 16, 15, 14, 13, 20, 19, 18, 17, 0),
}
#: Two-hand layouts (42 joints): which hand comes first.
TWO_HAND_FIRST: dict[str, str] = {"rhd": "left", "interhand": "right"}

#: Fingertip keypoints (thumb, index, middle, ring, little) in hoikit's order.
FINGERTIPS: tuple[int, ...] = (4, 8, 12, 16, 20)
#: Keypoints of each finger (root first) in hoikit's order.
FINGER_KEYPOINTS: dict[str, tuple[int, int, int, int]] = {f: tuple(range(1 + 4 * i, 5 + 4 * i)) for i, f in enumerate(FINGERS)}


def _order(name: str) -> tuple[int, ...]:
    if name not in KEYPOINT_ORDERS:
        raise ValueError(f"unknown keypoint order {name!r}; choose one of {sorted(KEYPOINT_ORDERS)}")
    return KEYPOINT_ORDERS[name]


def to_hoikit(x, order: str):
    """Reorder (..., 21, D) keypoints from ``order`` into hoikit's order (tensor or ndarray)."""
    idx = _order(order)
    if x.shape[-2] != 21:
        raise ValueError(f"expected (..., 21, D) keypoints in the {order!r} order, got shape {tuple(x.shape)}")
    inv = [0] * 21
    for pos, k in enumerate(idx):
        inv[k] = pos
    return x[..., inv, :]


def from_hoikit(x, order: str):
    """Reorder (..., 21, D) keypoints from hoikit's order into ``order``."""
    idx = _order(order)
    if x.shape[-2] != 21:
        raise ValueError(f"expected (..., 21, D) keypoints in hoikit's order, got shape {tuple(x.shape)}")
    return x[..., list(idx), :]


def split_two_hands(x, order: str) -> dict:
    """(..., 42, D) two-hand keypoints (RHD, InterHand2.6M) -> {"right": (..., 21, D), "left": ...}, hoikit order."""
    if order not in TWO_HAND_FIRST:
        raise ValueError(f"{order!r} has no two-hand layout; choose one of {sorted(TWO_HAND_FIRST)}")
    if x.shape[-2] != 42:
        raise ValueError(f"expected (..., 42, D) keypoints of two hands, got shape {tuple(x.shape)}")
    first, second = TWO_HAND_FIRST[order], ("left" if TWO_HAND_FIRST[order] == "right" else "right")
    return {first: to_hoikit(x[..., :21, :], order), second: to_hoikit(x[..., 21:, :], order)}


def join_two_hands(right, left, order: str):
    """Inverse of :func:`split_two_hands`: two (..., 21, D) hoikit-order hands -> (..., 42, D)."""
    import numpy as np
    import torch

    if order not in TWO_HAND_FIRST:
        raise ValueError(f"{order!r} has no two-hand layout; choose one of {sorted(TWO_HAND_FIRST)}")
    a, b = (right, left) if TWO_HAND_FIRST[order] == "right" else (left, right)
    a, b = from_hoikit(a, order), from_hoikit(b, order)
    return torch.cat([a, b], -2) if isinstance(a, torch.Tensor) else np.concatenate([a, b], -2)
