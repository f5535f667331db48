"""Bone-relative embedding of sample points for the neural hand model (Qu et al., ICCV 2023, A.2, after A-NeRF).

For a world point ``x`` and a hand pose ``(theta, L)``, :func:`hoikit.hand.kinematics.forward_kinematics`
gives per joint ``j`` the transform ``B^-1_j`` (world -> canonical pose, in the frame of the bone
ending at ``j``) and the canonical joint ``T_j``. The point's coordinates relative to joint ``j``
are ``x_j = B^-1_j x - T_j`` (A-NeRF, Su et al. NeurIPS 2021, Sec. 3: the point in every bone's
local frame), its distance ``v_j = |x_j|`` and direction ``r_j = x_j / v_j``. Qu et al. encode both
(``lambda(v)`` with 10 frequencies, ``lambda(r)`` with 7) and multiplies them by the soft cutoff
``h_j = 1 - sigmoid(k (v_j - c_j))`` (k = 200, ``c`` = :data:`SPARSE_VIEW_CUTOFF`), so that a point
is described by the bones near it only; A-NeRF cuts off ``v`` alone, Qu et al. add the cutoff of
``r``, which keeps the fingers piece-wise rigid.

Because ``B^-1`` and ``T`` only depend on the pose relative to the hand, a rigid motion of the hand
together with the points leaves the embedding unchanged (tested).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from ...hand.kinematics import SPARSE_VIEW_CUTOFF, KinematicsOutput, forward_kinematics
from ...nn.encoding import encoding_dim, positional_encoding

__all__ = ["BoneEmbedding", "bone_embedding", "embedding_dim", "posed_kinematics", "soft_cutoff"]

N_JOINTS = 21


@dataclass
class BoneEmbedding:
    """Result of :func:`bone_embedding` for ``M`` points.

    Attributes:
        features: (M, 21 * (enc(v) + enc(r))) cut-off encodings, joint-major.
        local: (M, 21, 3) ``x_j`` relative to each canonical joint, metres.
        v: (M, 21) distances ``|x_j|``, metres.
        r: (M, 21, 3) unit directions.
        h: (M, 21) soft cutoff weights.
    """

    features: Tensor
    local: Tensor
    v: Tensor
    r: Tensor
    h: Tensor


def embedding_dim(n_freq_v: int = 10, n_freq_r: int = 7) -> int:
    """Width of :attr:`BoneEmbedding.features`: ``21 ((1 + 2 Lv) + 3 (1 + 2 Lr))`` (1,386 at 10/7)."""
    return N_JOINTS * (encoding_dim(1, n_freq_v) + encoding_dim(3, n_freq_r))


def soft_cutoff(v: Tensor, cutoff: Tensor, k: float = 200.0) -> Tensor:
    """``h = 1 - sigmoid(k (v - c))`` (Qu et al., A.2), ``v`` (..., 21) and ``cutoff`` (21,) metres."""
    return 1.0 - torch.sigmoid(k * (v - cutoff))


def posed_kinematics(theta: Tensor, L: Tensor, side: str = "right") -> KinematicsOutput:
    """:func:`forward_kinematics` of one hand, accepting ``theta (36,)`` / ``L (20,)`` or batch-1 shapes."""
    if theta.dim() == 1:
        theta = theta[None]
    if L.dim() == 1:
        L = L[None]
    if theta.shape[0] != 1 or L.shape[0] != 1:
        raise ValueError(f"expected one hand: theta (36,) and L (20,), got {tuple(theta.shape)} and {tuple(L.shape)}")
    return forward_kinematics(theta, L, side=side)


def bone_embedding(x: Tensor, theta: Tensor | None = None, L: Tensor | None = None, *, kin: KinematicsOutput | None = None,
                   k: float = 200.0, cutoff: Tensor | tuple[float, ...] = SPARSE_VIEW_CUTOFF, n_freq_v: int = 10,
                   n_freq_r: int = 7, side: str = "right") -> BoneEmbedding:
    """The bone-relative embedding ``e^s`` of Qu et al., A.2 (module docstring).

    Args:
        x: (M, 3) world points, metres.
        theta: (36,) pose parameters, L: (20,) bone lengths (or pass ``kin``, the result of
            :func:`posed_kinematics`, to reuse it over several calls).
        k: sharpness of the cutoff, 1/m (Qu et al.: 200).
        cutoff: (21,) cutoff distances per joint, metres.
        n_freq_v, n_freq_r: positional-encoding octaves of the distance and the direction.
        side: the hand's side for the kinematics.

    Returns:
        :class:`BoneEmbedding`.
    """
    if x.dim() != 2 or x.shape[-1] != 3:
        raise ValueError(f"x must have shape (M, 3), got {tuple(x.shape)}")
    if kin is None:
        if theta is None or L is None:
            raise ValueError("pass theta and L, or kin")
        kin = posed_kinematics(theta.to(x.dtype), L.to(x.dtype), side)
    Binv = kin.bone_transforms_inv[0].to(x.dtype)  # (21, 4, 4)
    T = kin.canonical_joints[0].to(x.dtype)  # (21, 3)
    local = torch.einsum("jab,mb->mja", Binv[:, :3, :3], x) + (Binv[:, :3, 3] - T)[None]
    v = local.norm(dim=-1)
    r = local / v.clamp_min(1e-9)[..., None]
    c = torch.as_tensor(cutoff, dtype=x.dtype, device=x.device)
    if c.shape != (N_JOINTS,):
        raise ValueError(f"cutoff must hold 21 distances, got shape {tuple(c.shape)}")
    h = soft_cutoff(v, c, k)
    ev = positional_encoding(v[..., None], n_freq_v)  # (M, 21, 1 + 2 Lv)
    er = positional_encoding(r, n_freq_r)  # (M, 21, 3 (1 + 2 Lr))
    feats = torch.cat([ev, er], -1) * h[..., None]
    return BoneEmbedding(features=feats.flatten(1), local=local, v=v, r=r, h=h)

