"""Trivial controls for the hand of a reconstruction: what part of the error the palm's placement makes.

A control hand is one constant articulation, the training set's mean (:func:`mean_hand`: every
hand's mesh and joints brought onto the first one's palm by Kabsch 1976 on the six palm joints,
then averaged), posed rigidly onto the palm joints of some other estimate (:func:`pose_on_palm`):
the true joints, or a network's. Scored with :func:`~hoikit.pipelines.rgbd_recon.evaluate_reconstructions`:

* on the *true* palm it is what a network that gets the palm exactly right but knows nothing of
  the fingers would score;
* on the *network's* palm it shows how much the network's own fingers add: a network that scores
  no better than this has learnt the palm, not the articulation.

:func:`palm_rotation_error_deg` is the rotation between two hands' palms (wrist-aligned), the error
the first control cannot make.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np
import torch

from ...geometry.alignment import kabsch_umeyama
from .evaluate import Reconstruction
from .mam import PALM_JOINTS

__all__ = ["MeanHand", "mean_hand", "pose_on_palm", "palm_rotation_error_deg", "mean_articulation_control"]


@dataclass
class MeanHand:
    """A constant articulation: vertices (V, 3), joints (21, 3), faces (F, 3), in the frame of a
    reference palm with the wrist at the origin, metres; ``count`` hands averaged."""

    vertices: np.ndarray
    joints: np.ndarray
    faces: np.ndarray
    count: int


def _rigid(src: np.ndarray, dst: np.ndarray):
    """The rigid map (R (3, 3), t (3,)) that takes the points src (N, 3) onto dst (N, 3) (Kabsch)."""
    a = kabsch_umeyama(torch.as_tensor(src, dtype=torch.float64)[None], torch.as_tensor(dst, dtype=torch.float64)[None])
    return a.rotation[0].numpy(), a.translation[0].numpy()


def _check_joints(j, name: str) -> np.ndarray:
    j = np.asarray(j, dtype=np.float64)
    if j.shape != (21, 3) or not np.isfinite(j).all():
        raise ValueError(f"{name}: expected finite (21, 3) joints in hoikit's keypoint order, got {j.shape}")
    return j


def mean_hand(hands: Iterable[Reconstruction]) -> MeanHand:
    """The mean articulation of hands (e.g. :func:`~hoikit.pipelines.rgbd_recon.ground_truth_from_sample`
    of training frames): each brought onto the first hand's wrist-centred palm, then averaged.

    Raises:
        ValueError: no hands, or hands of different vertex counts.
    """
    ref, V, J, faces, n = None, None, None, None, 0
    for h in hands:
        j = _check_joints(h.joints, "hand joints")
        v = np.asarray(h.hand_vertices, dtype=np.float64)
        if ref is None:
            ref = j[list(PALM_JOINTS)] - j[0]
            V, J, faces = np.zeros_like(v), np.zeros_like(j), np.asarray(h.hand_faces)
        if v.shape != V.shape:
            raise ValueError(f"mean_hand: every hand needs the same topology, got {v.shape} after {V.shape}")
        R, t = _rigid(j[list(PALM_JOINTS)], ref)
        V += v @ R.T + t
        J += j @ R.T + t
        n += 1
    if n == 0:
        raise ValueError("mean_hand: no hands given")
    return MeanHand(V / n, J / n, faces, n)


def pose_on_palm(mean: MeanHand, joints) -> tuple[np.ndarray, np.ndarray]:
    """The mean hand moved rigidly onto the palm joints of ``joints`` (21, 3): ``(vertices, joints)``."""
    j = _check_joints(joints, "joints")
    R, t = _rigid(mean.joints[list(PALM_JOINTS)], j[list(PALM_JOINTS)])
    return mean.vertices @ R.T + t, mean.joints @ R.T + t


def palm_rotation_error_deg(joints, true_joints) -> float:
    """The angle, degrees, of the rotation between two hands' palms (the six palm joints, wrist-centred;
    Kabsch), 0 for the same palm orientation whatever the fingers do."""
    a, b = _check_joints(joints, "joints"), _check_joints(true_joints, "true_joints")
    p = list(PALM_JOINTS)
    R, _ = _rigid(a[p] - a[0], b[p] - b[0])
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def mean_articulation_control(mean: MeanHand, gts: Sequence[Reconstruction],
                              palms: Sequence | None = None) -> list[Reconstruction]:
    """Control reconstructions: the mean hand on each frame's palm, the frame's true object kept.

    Args:
        mean: :func:`mean_hand` of training hands.
        gts: the frames' ground truths.
        palms: (21, 3) joints per frame whose palm poses the mean hand (a network's joints);
            default the true joints.

    Returns:
        One :class:`~hoikit.pipelines.rgbd_recon.Reconstruction` per frame, for
        :func:`~hoikit.pipelines.rgbd_recon.evaluate_reconstructions` (the hand scores are the control's).
    """
    palms = [g.joints for g in gts] if palms is None else list(palms)
    if len(palms) != len(gts):
        raise ValueError(f"expected one palm per frame, got {len(palms)} for {len(gts)} frames")
    out = []
    for g, j in zip(gts, palms):
        v, jj = pose_on_palm(mean, j)
        out.append(Reconstruction(v, mean.faces, g.object_vertices, g.object_faces, jj, g.corners, g.object_center))
    return out
