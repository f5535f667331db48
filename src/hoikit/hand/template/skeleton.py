"""The anatomical skeleton the built-in hand is generated from (average adult right hand, metres).

Template frame (right hand, rest pose = flat hand, like MANO's template): the wrist joint at the
origin, fingers along +X, the back of the hand towards +Y (the palm faces -Y), the little finger
towards +Z and the thumb towards -Z. The frame is right-handed.

Figures: segment lengths follow the averages reported for adult hands in anthropometric studies
(e.g. Buryanov & Kotiuk 2010, phalanx lengths; Alexander & Viktor 2010); hand length (wrist crease
to middle fingertip) comes out at 0.187 m, hand breadth at the knuckles at 0.083 m.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..joints import SKELETON_PARENTS
from ..limits import anatomical_frames
from ...geometry.transforms import unit

__all__ = ["Skeleton", "default_skeleton", "FINGER_CHAINS"]

#: Skeleton-joint indices (MANO order) of each finger's three joints, by finger name.
FINGER_CHAINS: dict[str, tuple[int, int, int]] = {
    "thumb": (13, 14, 15),
    "index": (1, 2, 3),
    "middle": (4, 5, 6),
    "ring": (10, 11, 12),
    "little": (7, 8, 9),
}


def _rot_y(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


@dataclass
class Skeleton:
    """Joint positions, segment radii and per-joint anatomical frames of the rest pose.

    Attributes:
        joints: (16, 3) skeleton joints, MANO order, metres.
        tips: (5, 3) fingertip end points (thumb, index, middle, ring, little), on the surface.
        radii: (16,) radius of the segment that starts at each joint (joint 0: unused).
        tip_radii: (5,) radius at each fingertip.
    """

    joints: np.ndarray
    tips: np.ndarray
    radii: np.ndarray
    tip_radii: np.ndarray
    palm_half_thickness: float = 0.0125
    wrist_half_width: float = 0.029
    wrist_half_thickness: float = 0.018
    extra: dict = field(default_factory=dict)

    def child_point(self, j: int) -> np.ndarray:
        """End point of the segment starting at skeleton joint ``j`` (its child or fingertip)."""
        children = [c for c, p in enumerate(SKELETON_PARENTS) if p == j]
        if children:
            return self.joints[children[0]]
        finger = {3: 1, 6: 2, 12: 3, 9: 4, 15: 0}[j]
        return self.tips[finger]

    def frames(self) -> np.ndarray:
        """Anatomical frames (16, 3, 3) of the rest pose (see ``hoikit.hand.limits.anatomical_frames``)."""
        return anatomical_frames(self.joints, self.tips, right=True)


def default_skeleton() -> Skeleton:
    """The average adult right hand used to build the built-in template."""
    J = np.zeros((16, 3))
    radii = np.zeros(16)
    tips = np.zeros((5, 3))
    tip_r = np.zeros(5)

    # name: (MCP position, spread angle about +Y in degrees (positive towards -Z... see below),
    #        phalanx lengths (proximal, middle, distal incl. the pad), radii at MCP, PIP, DIP, tip)
    fingers = {
        "index": ((0.0860, 0.0000, -0.0235), -9.0, (0.0395, 0.0235, 0.0205), (0.0094, 0.0084, 0.0074, 0.0065)),
        "middle": ((0.0900, 0.0000, -0.0030), -1.5, (0.0445, 0.0275, 0.0215), (0.0097, 0.0087, 0.0076, 0.0067)),
        "ring": ((0.0845, -0.0010, 0.0165), 6.0, (0.0415, 0.0265, 0.0210), (0.0091, 0.0082, 0.0072, 0.0063)),
        "little": ((0.0745, -0.0030, 0.0340), 14.0, (0.0320, 0.0195, 0.0185), (0.0080, 0.0071, 0.0063, 0.0056)),
    }
    tip_index = {"thumb": 0, "index": 1, "middle": 2, "ring": 3, "little": 4}
    for name, (mcp, spread, lengths, rs) in fingers.items():
        chain = FINGER_CHAINS[name]
        # Rotation about +Y by -spread moves +X towards +Z for positive spread.
        d = _rot_y(-spread) @ np.array([1.0, 0.0, 0.0])
        # A slight natural droop (towards the palm) of the distal segments.
        p = np.asarray(mcp, dtype=np.float64)
        dirs = [d, unit(d + np.array([0, -0.03, 0])), unit(d + np.array([0, -0.06, 0]))]
        for k, j in enumerate(chain):
            J[j] = p
            radii[j] = rs[k]
            p = p + dirs[k] * lengths[k]
        tips[tip_index[name]] = p
        tip_r[tip_index[name]] = rs[3]

    # Thumb: CMC near the wrist on the radial side, the metacarpal pointing forwards, radially
    # and towards the palm; the phalanges turn progressively towards +X.
    chain = FINGER_CHAINS["thumb"]
    p = np.array([0.0215, -0.0090, -0.0175])
    d0 = unit([0.70, -0.36, -0.62])
    d1 = unit([0.80, -0.30, -0.52])
    d2 = unit([0.86, -0.26, -0.44])
    lengths = (0.0440, 0.0320, 0.0270)
    rs = (0.0135, 0.0110, 0.0100, 0.0086)
    for k, (j, d) in enumerate(zip(chain, (d0, d1, d2))):
        J[j] = p
        radii[j] = rs[k]
        p = p + d * lengths[k]
    tips[0] = p
    tip_r[0] = rs[3]
    return Skeleton(joints=J, tips=tips, radii=radii, tip_radii=tip_r)
