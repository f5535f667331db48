"""Batched numpy kinematics of a :class:`hoikit.hand.HandModel` for grasp synthesis (helper of :mod:`.grasp`).

The closing sweeps evaluate the hand for many candidate finger angles but only need the vertices of
the moving segments, so :class:`HandRig` re-implements the model's linear blend skinning (MANO,
Romero et al. 2017, Eq. 3; the same formula as :func:`hoikit.hand.lbs.lbs`) on vertex subsets, in
float64 numpy without autograd. Pose blend shapes (absent from the built-in model) are ignored here;
the accepted grasp is always re-evaluated with the full model.

Frames: the rig works in the hand frame (global rotation identity, no translation), where the model
places the wrist joint at ``J[0]``. A hand-frame point ``q`` is at ``(q - J0) @ R.T + J0 + trans``
in the object frame for the global rotation ``R`` and translation ``trans``.
"""

from __future__ import annotations

import numpy as np

from ...hand.joints import SKELETON_PARENTS
from ...hand.lbs import kinematic_levels

__all__ = ["HandRig", "FINGER_JOINTS", "rodrigues"]

#: Skeleton joints (MANO order, proximal first) of each finger.
FINGER_JOINTS: dict[str, tuple[int, int, int]] = {
    "thumb": (13, 14, 15), "index": (1, 2, 3), "middle": (4, 5, 6), "ring": (10, 11, 12), "little": (7, 8, 9),
}


def rodrigues(aa: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of axis-angle vectors (..., 3) (Rodrigues' formula)."""
    theta = np.linalg.norm(aa, axis=-1, keepdims=True)
    small = theta < 1e-12
    k = aa / np.where(small, 1.0, theta)
    x, y, z = k[..., 0], k[..., 1], k[..., 2]
    zero = np.zeros_like(x)
    K = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).reshape(aa.shape[:-1] + (3, 3))
    s = np.sin(theta)[..., None]
    c = np.cos(theta)[..., None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


class HandRig:
    """Numpy copy of a HandModel's skinning data with subset forward kinematics.

    Args:
        hand: a :class:`hoikit.hand.HandModel` (axis-angle, any side).
    """

    def __init__(self, hand) -> None:
        def to(t):
            return t.detach().cpu().double().numpy()

        self.side = hand.side
        self.v_template = to(hand.v_template)
        V = len(self.v_template)
        self.num_betas = int(hand.num_betas)
        self.shapedirs = to(hand.shapedirs).reshape(-1, V, 3)
        self.J_template = to(hand.J_template)
        self.J_shapedirs = to(hand.J_shapedirs).reshape(-1, 16, 3)
        self.weights = to(hand.weights)
        self.frames = to(hand.joint_frames)
        self.labels = hand.part_labels.cpu().numpy()
        self.tip_ids = hand.tip_vertex_ids.cpu().numpy()
        self.faces = hand.faces.cpu().numpy()
        # vertices of each segment and of each segment with everything distal to it
        self.segment_vertices = {j: np.flatnonzero(self.labels == j) for j in range(16)}
        self.finger_vertices = {f: np.flatnonzero(np.isin(self.labels, js)) for f, js in FINGER_JOINTS.items()}
        self._levels = kinematic_levels(SKELETON_PARENTS)

    def shaped(self, betas: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Rest vertices (V, 3) and joints (16, 3) for shape coefficients ``betas`` (num_betas,)."""
        if betas is None or self.num_betas == 0:
            return self.v_template.copy(), self.J_template.copy()
        b = np.asarray(betas, dtype=np.float64)[: self.num_betas]
        return (self.v_template + np.einsum("s,svd->vd", b, self.shapedirs[: len(b)]),
                self.J_template + np.einsum("s,sjd->jd", b, self.J_shapedirs[: len(b)]))

    def local_rotations(self, local: np.ndarray) -> np.ndarray:
        """(B, 15, 3, 3) local joint rotations of anatomical angles ``local`` (B, 15, 3), radians."""
        aa = np.einsum("jab,njb->nja", self.frames[1:], local)
        return rodrigues(aa)

    def forward(self, local: np.ndarray, J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World (hand-frame) joint rotations (B, 16, 3, 3) and positions (B, 16, 3)."""
        R = self.local_rotations(local)
        B = len(local)
        G_rot = np.empty((B, 16, 3, 3))
        G_pos = np.empty((B, 16, 3))
        G_rot[:, 0] = np.eye(3)
        G_pos[:, 0] = J[0]
        for js, ps in self._levels:  # one batched product per depth of the tree
            Rp = G_rot[:, ps]
            G_rot[:, js] = Rp @ R[:, [j - 1 for j in js]]
            G_pos[:, js] = (Rp @ (J[js] - J[ps])[None, :, :, None])[..., 0] + G_pos[:, ps]
        return G_rot, G_pos

    def skin(self, G_rot: np.ndarray, G_pos: np.ndarray, J: np.ndarray, v_rest: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """Posed hand-frame positions of the rest vertices ``v_rest[ids]``.

        Args:
            ids: (n,) vertex indices shared by the batch, or (B, n) indices per batch element.

        Returns:
            (B, n, 3).
        """
        B = len(G_rot)
        t = G_pos - (G_rot @ J[None, :, :, None])[..., 0]
        A = np.concatenate([G_rot, t[..., None]], -1).reshape(B, 16, 12)
        T = (self.weights[ids] @ A).reshape(B, ids.shape[-1], 3, 4)
        v = v_rest[ids]
        v1 = np.concatenate([v, np.ones(v.shape[:-1] + (1,))], -1)
        return (T * (v1[:, None, :] if ids.ndim == 1 else v1[:, :, None, :])).sum(-1)

    @staticmethod
    def transforms(G_rot: np.ndarray, G_pos: np.ndarray, J: np.ndarray) -> np.ndarray:
        """(B, 16, 12) skinning transforms ``[G_rot | G_pos - G_rot J]`` (3 x 4, row-major)."""
        t = G_pos - (G_rot @ J[None, :, :, None])[..., 0]
        return np.concatenate([G_rot, t[..., None]], -1).reshape(len(G_rot), 16, 12)

    def skin_shared(self, A: np.ndarray, v_rest: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """(B, n, 3) positions of the rest vertices ``v_rest[ids]`` under B skinning transforms ``A`` (B, 16, 12).

        One GEMM ``(n, 16) @ (16, B * 12)`` blends the transforms of every batch element.
        """
        B = len(A)
        T = (self.weights[ids] @ A.transpose(1, 0, 2).reshape(16, B * 12)).reshape(len(ids), B, 3, 4)
        v = v_rest[ids]
        out = T[..., 0] * v[:, None, None, 0] + T[..., 1] * v[:, None, None, 1] + T[..., 2] * v[:, None, None, 2] + T[..., 3]
        return out.transpose(1, 0, 2)

    def pose_vertices(self, local: np.ndarray, J: np.ndarray, v_rest: np.ndarray, ids: np.ndarray | None = None) -> np.ndarray:
        """Posed hand-frame vertices (B, n, 3) (all vertices when ``ids`` is None)."""
        G_rot, G_pos = self.forward(local, J)
        return self.skin(G_rot, G_pos, J, v_rest, np.arange(len(v_rest)) if ids is None else ids)
