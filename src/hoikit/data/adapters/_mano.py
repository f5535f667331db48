"""MANO parameters of the datasets -> hoikit's ``hand_pose`` convention, meshes and frame changes.

hoikit's schema stores ``hand_pose`` as the 48-D axis-angle pose of :class:`hoikit.hand.HandModel`
with ``flat_hand_mean=True`` (global rotation + 15 finger joints, MANO's joint order, no mean pose
added). The datasets store MANO poses in other forms:

* DexYCB: ``pose_m[:, :48]`` = global axis-angle + 45 PCA coefficients, for manopth's
  ``ManoLayer(use_pca=True, ncomps=45, flat_hand_mean=False)`` (dex-ycb-toolkit); the finger pose
  is ``coeffs @ hands_components + hands_mean``.
* FreiHAND: 48-D axis-angle for the MANO model with ``flat_hand_mean=False`` (``HandModel(
  use_mean_pca=False, use_mean_pose=True)`` in the FreiHAND toolbox ``utils/model.py``): the finger
  pose is ``pose[3:] + hands_mean``.
* HO3D: 48-D axis-angle ``handPose`` used as MANO's full pose with ``flat_hand_mean=True``
  (``forwardKinematics`` in ``vis_HO3D.py``), in the OpenGL camera frame (y up, z backwards).

Converting needs ``hands_components`` / ``hands_mean`` and, for a change of camera frame, the
rest-pose root joint, so these paths need the official MANO pickle (``MANO_RIGHT.pkl`` /
``MANO_LEFT.pkl``, https://mano.is.tue.mpg.de); without it the adapters leave the MANO fields
absent.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

__all__ = ["ManoBank", "find_mano_file", "rotate_global"]


def rotate_global(pose: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(48,) pose whose global rotation ``R`` is replaced by ``F @ R`` (a rotation ``F`` of the frame)."""
    from ...geometry.rotations import axis_angle_to_matrix, matrix_to_axis_angle

    pose = np.asarray(pose, dtype=np.float64).reshape(-1).copy()
    R = axis_angle_to_matrix(torch.as_tensor(pose[:3])[None])[0].numpy()
    pose[:3] = matrix_to_axis_angle(torch.as_tensor(np.asarray(F, dtype=np.float64) @ R)[None])[0].numpy()
    return pose


def find_mano_file(mano: str | Path, side: str) -> Path:
    """The MANO pickle for ``side`` given a file or a folder.

    A folder may hold ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl`` directly or under ``models/`` (the
    layout of the official ``mano_v1_2.zip``). A file is used for the side its name says (a file
    named neither ..._LEFT nor ..._RIGHT is used for both).
    """
    p = Path(mano)
    name = f"MANO_{side.upper()}.pkl"
    if p.is_file():
        up = p.name.upper()
        other = "LEFT" if side == "right" else "RIGHT"
        if other in up and side.upper() not in up:
            sib = p.with_name(p.name.upper().replace(other, side.upper()))
            for cand in (p.with_name(name), sib):
                if cand.is_file():
                    return cand
            raise FileNotFoundError(f"{p} is the {other.lower()} MANO model; the {side} hand needs {p.with_name(name)}")
        return p
    for cand in (p / name, p / "models" / name, p / "mano" / "models" / name):
        if cand.is_file():
            return cand
    raise FileNotFoundError(f"MANO model for the {side} hand not found: expected {p / name} or {p / 'models' / name} "
                            "(the official file from https://mano.is.tue.mpg.de, 'Models & Code')")


class ManoBank:
    """Lazily loaded official MANO models (one per side) and the conversions the adapters need.

    All arrays are numpy float64; models run in float64 with ``flat_hand_mean=True`` and
    ``use_pca=False`` (hoikit's ``hand_pose`` convention).

    Args:
        mano: MANO pickle file or folder (see :func:`find_mano_file`).
    """

    def __init__(self, mano: str | Path):
        self.mano = Path(mano)
        self._models: dict = {}

    def __getstate__(self):
        return {"mano": self.mano, "_models": {}}

    def model(self, side: str):
        if side not in self._models:
            from ...hand.model import HandModel

            self._models[side] = HandModel(side=side, model=find_mano_file(self.mano, side), use_pca=False,
                                           flat_hand_mean=True, dtype=torch.float64)
        return self._models[side]

    def hands_mean(self, side: str) -> np.ndarray:
        return self.model(side).hands_mean.numpy().copy()

    def hands_components(self, side: str) -> np.ndarray:
        return self.model(side).hands_components.numpy().copy()

    # ------------------------------------------------------------------ pose conversions
    def pose_from_pca(self, pose: np.ndarray, side: str, flat_hand_mean: bool = False) -> np.ndarray:
        """(48,) flat-mean axis-angle from (3 + n,) global + PCA coefficients (``n <= 45``)."""
        pose = np.asarray(pose, dtype=np.float64).reshape(-1)
        n = pose.shape[0] - 3
        if not 1 <= n <= 45:
            raise ValueError(f"PCA pose must have 3 + n (1 <= n <= 45) values, got {pose.shape[0]}")
        fingers = pose[3:] @ self.hands_components(side)[:n]
        if not flat_hand_mean:
            fingers = fingers + self.hands_mean(side)
        return np.concatenate([pose[:3], fingers])

    def pose_add_mean(self, pose: np.ndarray, side: str) -> np.ndarray:
        """(48,) flat-mean axis-angle from a (48,) pose of a ``flat_hand_mean=False`` model."""
        pose = np.asarray(pose, dtype=np.float64).reshape(48)
        return np.concatenate([pose[:3], pose[3:] + self.hands_mean(side)])

    # ------------------------------------------------------------------ geometry
    def forward(self, pose: np.ndarray, betas: np.ndarray, trans: np.ndarray | None, side: str):
        """Posed ``(vertices (778, 3), joints (21, 3))`` of a flat-mean (48,) pose, metres."""
        m = self.model(side)
        p = torch.as_tensor(np.asarray(pose, dtype=np.float64).reshape(1, 48))
        b = torch.as_tensor(np.asarray(betas, dtype=np.float64).reshape(1, -1)[:, : m.num_betas])
        t = None if trans is None else torch.as_tensor(np.asarray(trans, dtype=np.float64).reshape(1, 3))
        with torch.no_grad():
            out = m(p, b, t)
        return out.vertices[0].numpy(), out.joints[0].numpy()

    def root_joint(self, betas: np.ndarray, side: str) -> np.ndarray:
        """(3,) rest-pose wrist (MANO joint 0) of shape ``betas``: the centre of the global rotation."""
        _, joints = self.forward(np.zeros(48), betas, None, side)
        return joints[0]

    def change_frame(self, pose: np.ndarray, trans: np.ndarray, betas: np.ndarray, side: str,
                     F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Re-express MANO parameters after the rigid change of frame ``x' = x @ F.T``.

        MANO rotates the hand about the rest root joint ``J0``: ``v = R (v0 - J0) + J0 + t``, so the
        new global rotation is ``F R`` and the new translation ``F (J0 + t) - J0``.

        Returns:
            ``(pose (48,), trans (3,))``.
        """
        pose = rotate_global(np.asarray(pose, dtype=np.float64).reshape(48), F)
        J0 = self.root_joint(betas, side)
        return pose, F @ (J0 + np.asarray(trans, dtype=np.float64)) - J0
