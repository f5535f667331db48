"""Linear blend skinning with shape and pose blend shapes (MANO: Romero et al., SIGGRAPH Asia 2017).

``T_P(beta, theta) = T + B_S(beta) + B_P(theta)`` with ``B_S = S beta`` (Eq. 2 of SMPL, Loper et al.
2015) and ``B_P = P (R(theta) - R(0))`` over the 15 non-root joints (Eq. 9 of SMPL); the joints are
regressed from the shaped template, ``J = R_J (T + B_S)``; each vertex is moved by the blend
``sum_j w_vj G_j(theta, J) G_j(0, J)^-1`` of its joints' world transforms (Eq. 3 of MANO).
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["kinematic_levels", "forward_kinematics_rot", "lbs"]

#: Batch elements skinned per block: the block's temporaries (a few MB) stay in cache and in the
#: allocator's heap; skinning B = 1024 in one block is 2x slower on two CPU threads.
_CHUNK = 128


def _skin(A: Tensor, v: Tensor, weights: Tensor) -> Tensor:
    """Blend the joint transforms and apply them: ``v'_v = sum_j w_vj (A_j [v_v; 1])``.

    Vertex-last layout: one GEMM ``(b*12, J) @ (J, V)`` blends the transforms, and the per-vertex
    3x4 product becomes elementwise work on contiguous rows of V vertices (1.4x faster forward and
    backward than a (b, V, 3, 4) layout with a batched per-vertex matmul).

    Args:
        A: (b, J, 3, 4) skinning transforms ``[G_rot | G_pos - G_rot J]``.
        v: (b, V, 3) vertices in the rest pose (shaped, pose-corrected).
        weights: (V, J).

    Returns:
        (b, V, 3) skinned vertices.
    """
    b, J = A.shape[:2]
    V = v.shape[1]
    # T[b, k, i, v] = sum_j w_vj A[b, j, i, k]: column blocks first, so T[:, :3] is contiguous.
    T = (A.permute(0, 3, 2, 1).reshape(b * 12, J) @ weights.T.contiguous()).view(b, 4, 3, V)
    vt = v.transpose(1, 2).contiguous()  # (b, 3, V)
    return ((T[:, :3] * vt[:, :, None]).sum(1) + T[:, 3]).transpose(1, 2).contiguous()


def kinematic_levels(parents: list[int] | tuple[int, ...]) -> list[tuple[list[int], list[int]]]:
    """Group joints by depth so each level is one batched matmul: ``[(joints, their parents), ...]``.

    Level 0 (the root) is excluded.
    """
    depth = []
    for j, p in enumerate(parents):
        if p >= j and p != -1:
            raise ValueError(f"parents must be topologically sorted (parent < child), joint {j} has parent {p}")
        depth.append(0 if p == -1 else depth[p] + 1)
    levels = []
    for d in range(1, max(depth) + 1):
        js = [j for j in range(len(parents)) if depth[j] == d]
        levels.append((js, [parents[j] for j in js]))
    return levels


def forward_kinematics_rot(rot: Tensor, joints: Tensor, levels) -> tuple[Tensor, Tensor]:
    """World rotations and positions of every joint frame.

    Args:
        rot: (B, J, 3, 3) local rotations (each in its parent's frame; the root's in the world).
        joints: (B, J, 3) rest-pose joint positions.
        levels: output of :func:`kinematic_levels`.

    Returns:
        ``(G_rot (B, J, 3, 3), G_pos (B, J, 3))``: the posed joint frames, world coordinates.
    """
    B, J = rot.shape[:2]
    G_rot_t = rot.new_empty(B, J, 3, 3)
    G_pos_t = joints.new_empty(B, J, 3)
    G_rot_t[:, 0] = rot[:, 0]
    G_pos_t[:, 0] = joints[:, 0]
    for js, ps in levels:
        Rp = G_rot_t[:, ps]
        bone = joints[:, js] - joints[:, ps]
        G_rot_t[:, js] = Rp @ rot[:, js]
        G_pos_t[:, js] = (Rp @ bone[..., None]).squeeze(-1) + G_pos_t[:, ps]
    return G_rot_t, G_pos_t


def lbs(
    rot: Tensor,
    shape: Tensor | None,
    v_template: Tensor,
    shapedirs: Tensor,
    J_template: Tensor,
    J_shapedirs: Tensor,
    weights: Tensor,
    levels,
    posedirs: Tensor | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """Skin the template.

    Args:
        rot: (B, J, 3, 3) joint rotations (local, MANO's layout).
        shape: (B, S) shape coefficients or None.
        v_template: (V, 3) rest template, metres.
        shapedirs: (S, V * 3) shape blend shapes, flattened (as ``(V, 3, S)`` permuted).
        J_template: (J, 3) joints regressed from the template, ``R_J T``.
        J_shapedirs: (S, J * 3) joint displacement per shape coefficient, ``R_J S``.
        weights: (V, J) skinning weights.
        levels: output of :func:`kinematic_levels`.
        posedirs: (9 (J - 1), V * 3) pose blend shapes or None.

    Returns:
        ``(vertices (B, V, 3), G_rot (B, J, 3, 3), G_pos (B, J, 3))``; ``G_pos`` are the posed joints.
    """
    B, J = rot.shape[:2]
    V = v_template.shape[0]
    if shape is not None and shape.shape[-1] > 0:
        S = shape.shape[-1]
        v_shaped = v_template + (shape @ shapedirs[:S]).view(B, V, 3)
        joints = J_template + (shape @ J_shapedirs[:S]).view(B, J, 3)
    else:
        v_shaped = v_template.expand(B, V, 3)
        joints = J_template.expand(B, J, 3)
    if posedirs is not None:
        eye = torch.eye(3, dtype=rot.dtype, device=rot.device)
        feat = (rot[:, 1:] - eye).reshape(B, -1)
        v_shaped = v_shaped + (feat @ posedirs).view(B, V, 3)
    G_rot, G_pos = forward_kinematics_rot(rot, joints, levels)
    # Skinning transforms A_j = [G_rot_j | G_pos_j - G_rot_j J_j] (3 x 4), blended per vertex.
    t = G_pos - (G_rot @ joints[..., None]).squeeze(-1)
    A = torch.cat([G_rot, t[..., None]], dim=-1)  # (B, J, 3, 4)
    verts = torch.cat([_skin(A[i:i + _CHUNK], v_shaped[i:i + _CHUNK], weights) for i in range(0, B, _CHUNK)])
    return verts, G_rot, G_pos
