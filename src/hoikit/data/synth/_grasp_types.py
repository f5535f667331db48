"""Grasp taxonomy used by :mod:`.grasp`: pre-shapes, closing targets and approach of each grasp type.

Angles are (flexion, abduction, twist) in degrees in each joint's anatomical frame
(:mod:`hoikit.hand.limits`), so a type means the same grasp on the right and the left hand and on
any model. The types follow the grasp taxonomy of Feix et al. (IEEE THMS 2016): power wrap
("large/medium wrap"), precision pinch ("prismatic 2 finger"), tripod and lateral ("lateral pinch",
the key grip). A closing finger moves from its pre-shape towards its closing target along a straight
line in angle space (all its joints together; a joint stops when the segment it drives, or one
beyond it, touches the object, GraspIt's auto-grasp rule, Miller & Allen 2004); the other fingers
keep the pre-shape.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["GraspType", "GRASP_TYPES", "FINGER_ORDER"]

#: Fingers in hoikit's keypoint order.
FINGER_ORDER: tuple[str, ...] = ("thumb", "index", "middle", "ring", "little")

Angles = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]


@dataclass(frozen=True)
class GraspType:
    """One grasp type.

    Attributes:
        name: the type's name.
        preshape: finger -> 3 (flexion, abduction, twist) triples (proximal first), degrees: the
            open hand the approach starts from.
        close: finger -> closing target (same layout) of every closing finger.
        approach: "palm" (the palm centre approaches the surface until the first touch), "tips"
            (the fingertip pinch point is put at ``offset`` below the surface) or "lateral" (the
            radial side of the index middle phalanx approaches the surface).
        offset: (low, high) range of the signed offset along the surface normal of the reference
            point (positive: outside), metres; for a "tips" approach the depth of the pinch point
            below the surface as a fraction of the object's thickness there.
        width: (preferred, scale) metres: approaches whose object width along the closing
            direction is near ``preferred`` are favoured.
        required: fingers that must be in contact for the grasp to be accepted.
        tips: fingers whose tips define the pinch point of a "tips" approach.
        reach: the object's width is measured over the part of it within this depth below the
            surface point, metres (how far the closing fingers reach around it).
    """

    name: str
    preshape: dict[str, Angles]
    close: dict[str, Angles]
    approach: str
    offset: tuple[float, float]
    width: tuple[float, float]
    required: tuple[str, ...] = ("thumb",)
    tips: tuple[str, ...] = field(default=())
    reach: float = 0.06

    @property
    def closing(self) -> tuple[str, ...]:
        """Closing fingers, in hoikit's finger order."""
        return tuple(f for f in FINGER_ORDER if f in self.close)


_RELAXED = {
    "index": ((15, 3, 0), (25, 0, 0), (15, 0, 0)),
    "middle": ((18, 0, 0), (28, 0, 0), (15, 0, 0)),
    "ring": ((22, -3, 0), (30, 0, 0), (16, 0, 0)),
    "little": ((25, -6, 0), (32, 0, 0), (18, 0, 0)),
    "thumb": ((5, 10, 5), (10, 0, 0), (10, 0, 0)),
}
_CURLED = {
    "middle": ((55, 0, 0), (75, 0, 0), (45, 0, 0)),
    "ring": ((60, -2, 0), (78, 0, 0), (45, 0, 0)),
    "little": ((65, -6, 0), (80, 0, 0), (45, 0, 0)),
}


def _fingers(mcp_abd: float = 0.0, start: float = 0.0, close=(88, 100, 72)) -> tuple[dict, dict]:
    pre, end = {}, {}
    for f, abd in (("index", 6 + mcp_abd), ("middle", 0.0), ("ring", -4 - mcp_abd / 2), ("little", -10 - mcp_abd)):
        pre[f] = ((start, abd, 0), (start + 5, 0, 0), (start / 2 + 5, 0, 0))
        end[f] = ((close[0], abd, 0), (close[1], 0, 0), (close[2], 0, 0))
    return pre, end


_pw_pre, _pw_end = _fingers(mcp_abd=2.0, start=5.0)
_pw_pre["thumb"] = ((-10, 45, -10), (0, 0, 0), (0, 0, 0))
_pw_end["thumb"] = ((40, 35, 25), (50, 0, 0), (75, 0, 0))

_TUCKED = {
    "middle": ((75, 0, 0), (85, 0, 0), (50, 0, 0)),
    "ring": ((75, -2, 0), (85, 0, 0), (50, 0, 0)),
    "little": ((75, -6, 0), (85, 0, 0), (50, 0, 0)),
}

_pinch_pre = dict(_RELAXED)
_pinch_pre.update(_TUCKED)
_pinch_pre["index"] = ((20, 10, 0), (20, 0, 0), (10, 0, 0))
_pinch_pre["thumb"] = ((-10, 25, 0), (10, 0, 0), (20, 0, 0))
_pinch_end = {"index": ((60, 13, 10), (65, 5, 5), (35, 5, 5)), "thumb": ((-10, 15, 0), (30, 0, 0), (70, 0, 0))}

_tri_pre = dict(_RELAXED)
_tri_pre.update({f: _TUCKED[f] for f in ("ring", "little")})
_tri_pre["index"] = ((15, 10, 0), (15, 0, 0), (8, 0, 0))
_tri_pre["middle"] = ((15, 0, 0), (15, 0, 0), (8, 0, 0))
_tri_pre["thumb"] = ((-10, 30, 0), (10, 0, 0), (10, 0, 0))
_tri_end = {
    "index": ((55, 10, 5), (60, 3, 3), (30, 3, 3)),
    "middle": ((55, -2, 0), (65, 0, 0), (30, 0, 0)),
    "thumb": ((10, 5, 0), (30, 0, 0), (50, 0, 0)),
}

_lat_pre = dict(_CURLED)
_lat_pre["index"] = ((55, 10, 0), (70, 0, 0), (40, 0, 0))
_lat_pre["thumb"] = ((-20, 10, 0), (0, 0, 0), (0, 0, 0))
_lat_end = {"thumb": ((30, -20, 15), (45, 0, 0), (60, 0, 0))}

#: The built-in grasp types by name.
GRASP_TYPES: dict[str, GraspType] = {
    "power": GraspType("power", _pw_pre, _pw_end, "palm", (0.0, 0.0), (0.05, 0.04), ("thumb",)),
    "pinch": GraspType("pinch", _pinch_pre, _pinch_end, "tips", (0.3, 0.55), (0.03, 0.03), ("thumb", "index"),
                       tips=("thumb", "index"), reach=0.025),
    "tripod": GraspType("tripod", _tri_pre, _tri_end, "tips", (0.3, 0.55), (0.035, 0.03), ("thumb",),
                        tips=("thumb", "index", "middle"), reach=0.03),
    "lateral": GraspType("lateral", _lat_pre, _lat_end, "lateral", (0.0, 0.0), (0.02, 0.03), ("thumb", "index")),
}
