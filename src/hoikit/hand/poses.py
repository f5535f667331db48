"""Named hand poses (flat, spread, fist, pinch, point, ok), as anatomical angles.

Each pose is given as (flexion, abduction, twist) degrees per finger joint in the joint's
anatomical frame (see :mod:`hoikit.hand.limits`), so it means the same on any model (built-in,
MANO, left or right); :func:`named_pose` turns it into a model's (B, 48) axis-angle pose.
"""

from __future__ import annotations

import torch
from torch import Tensor

from .limits import local_to_pose

__all__ = ["NAMED_POSES", "named_pose"]


def _finger(mcp=(0, 0, 0), pip=(0, 0, 0), dip=(0, 0, 0)):
    return [mcp, pip, dip]


def _pose(index, middle, little, ring, thumb):
    return index + middle + little + ring + thumb  # MANO joint order


#: name -> 15 (flexion, abduction, twist) triples in degrees, MANO finger-joint order.
NAMED_POSES: dict[str, list[tuple[float, float, float]]] = {
    "flat": _pose(_finger(), _finger(), _finger(), _finger(), _finger()),
    "spread": _pose(
        _finger((0, 15, 0)), _finger((0, 3, 0)), _finger((0, -22, 0)), _finger((0, -10, 0)),
        _finger((-20, 0, 0), (0, 0, 0), (0, 0, 0)),
    ),
    "fist": _pose(
        _finger((75, 0, 0), (80, 0, 0), (50, 0, 0)), _finger((75, 0, 0), (80, 0, 0), (50, 0, 0)),
        _finger((75, -3, 0), (80, 0, 0), (50, 0, 0)), _finger((75, -1, 0), (80, 0, 0), (50, 0, 0)),
        _finger((40, 15, 10), (30, 0, 0), (40, 0, 0)),
    ),
    "pinch": _pose(
        _finger((58, 13, 10), (61, 5, 5), (30, 5, 5)), _finger((20, 0, 0), (25, 0, 0), (10, 0, 0)),
        _finger((25, -5, 0), (30, 0, 0), (15, 0, 0)), _finger((22, -2, 0), (28, 0, 0), (12, 0, 0)),
        _finger((0, 26, 7), (23, -10, -10), (30, -5, -5)),
    ),
    "point": _pose(
        _finger((0, 0, 0), (5, 0, 0), (5, 0, 0)), _finger((75, 0, 0), (80, 0, 0), (50, 0, 0)),
        _finger((75, -3, 0), (80, 0, 0), (50, 0, 0)), _finger((75, -1, 0), (80, 0, 0), (50, 0, 0)),
        _finger((40, 15, 10), (30, 0, 0), (40, 0, 0)),
    ),
    "relaxed": _pose(
        _finger((15, 3, 0), (25, 0, 0), (15, 0, 0)), _finger((18, 0, 0), (28, 0, 0), (15, 0, 0)),
        _finger((25, -6, 0), (32, 0, 0), (18, 0, 0)), _finger((22, -3, 0), (30, 0, 0), (16, 0, 0)),
        _finger((5, 10, 5), (10, 0, 0), (10, 0, 0)),
    ),
}


def named_pose(name: str, frames: Tensor, batch: int = 1, global_orient: Tensor | None = None) -> Tensor:
    """(batch, 48) axis-angle pose of a named pose for a model with the given anatomical frames.

    Args:
        name: one of :data:`NAMED_POSES`.
        frames: (16, 3, 3) the model's ``joint_frames``.
        batch: number of copies.
        global_orient: optional (batch, 3) global axis-angle.
    """
    if name not in NAMED_POSES:
        raise ValueError(f"unknown pose {name!r}; choose one of {sorted(NAMED_POSES)}")
    local = torch.deg2rad(torch.tensor(NAMED_POSES[name], dtype=torch.float64)).to(frames)
    local = local[None].expand(batch, 15, 3)
    return local_to_pose(local, frames, global_orient)
