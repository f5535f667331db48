"""HandModel sequences to animation files: local joint rotations, BVH of the skeleton, glTF of the mesh.

The 16 kinematic joints are MANO's skeleton (``HandModel.skeleton_names``: the wrist, then index,
middle, little, ring and thumb with three joints each). Their local rotations are the matrices the
model's linear blend skinning applies (MANO, Romero et al. 2017, Eq. 3 with SMPL's kinematic
chain): the root's relative to the world, every other joint's relative to its parent, all rest
frames aligned with the model's axes. With rest joints ``J`` (shaped) and those rotations,
``G_j = G_parent @ [R_j | J_j - J_parent]`` gives the posed joints, which is exactly what a BVH
reader computes from the file :func:`write_hand_bvh` writes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from ..geometry.rotations import matrix_to_quaternion
from ..hand.model import HandModel
from .bvh import BVHMotion, bvh_from_rotations
from .gltf import write_gltf_sequence

__all__ = ["local_rotations", "local_quaternions", "hand_rest_skeleton", "hand_bvh_motion", "write_hand_bvh", "write_hand_gltf",
           "TIP_PARENTS"]

#: The skeleton joint each fingertip (thumb, index, middle, ring, little) hangs from: the BVH End Sites.
TIP_PARENTS: tuple[int, ...] = (15, 3, 6, 12, 9)


def _pose(model: HandModel, pose) -> Tensor:
    if not isinstance(model, HandModel):
        raise ValueError(f"model must be a hoikit.hand.HandModel, got {type(model).__name__}")
    if not isinstance(pose, Tensor):
        pose = torch.as_tensor(np.asarray(pose))
    return pose.to(model.v_template.dtype)


def local_rotations(model: HandModel, pose) -> Tensor:
    """The 16 joints' local rotations (root + 15) of a pose, as the model applies them.

    Args:
        model: the :class:`~hoikit.hand.HandModel` whose pose space ``pose`` is in (PCA and the
            mean pose are expanded as the model does).
        pose: (B, 48) axis-angle, (B, 3 + ncomps) with ``use_pca``, or (B, 16, 3, 3).

    Returns:
        (B, 16, 3, 3) rotation matrices in MANO's skeleton order; ``[:, 0]`` is the global
        (wrist) rotation, ``[:, j]`` joint j's rotation relative to its parent.
    """
    return model.pose_to_rotations(_pose(model, pose))


def local_quaternions(model: HandModel, pose) -> Tensor:
    """:func:`local_rotations` as unit quaternions ``(w, x, y, z)``, ``w >= 0``: (B, 16, 4)."""
    return matrix_to_quaternion(local_rotations(model, pose))


def _one_shape(model: HandModel, shape, T: int) -> Tensor | None:
    if shape is None or model.num_betas == 0:
        return None
    s = shape if isinstance(shape, Tensor) else torch.as_tensor(np.asarray(shape))
    s = s.to(model.v_template.dtype)
    if s.dim() == 1:
        s = s[None]
    if s.dim() != 2 or s.shape[1] != model.num_betas or s.shape[0] not in (1, T):
        raise ValueError(f"shape must be (num_betas,) = ({model.num_betas},), (1, {model.num_betas}) or (T, {model.num_betas}) "
                         f"with T = {T}, got {tuple(s.shape)}")
    if not torch.isfinite(s).all():
        raise ValueError("shape contains NaN or inf")
    if (s - s[:1]).abs().max() > 1e-9:
        raise ValueError("a BVH file has one skeleton, but shape differs between frames; pass one shape "
                         "(the track's fitted shape, or shape.mean(0))")
    return s[:1]


def hand_rest_skeleton(model: HandModel, shape=None) -> tuple[np.ndarray, np.ndarray]:
    """Rest joints and fingertips of the shaped model.

    Args:
        model: a HandModel.
        shape: (num_betas,) or (1, num_betas) shape coefficients, or None for the mean shape.

    Returns:
        ``(joints (16, 3), tips (5, 3))`` float64, metres, model frame: the joints the skinning
        rotates about and the rest fingertip vertices (thumb, index, middle, ring, little).
    """
    s = _one_shape(model, shape, 1)
    eye = torch.eye(3, dtype=model.v_template.dtype).expand(1, 16, 3, 3)
    with torch.no_grad():
        out = model(eye, s)
    joints = out.transforms[0, :, :3, 3].double().cpu().numpy()
    tips = out.vertices[0, model.tip_vertex_ids].double().cpu().numpy()
    return joints, tips


def hand_bvh_motion(model: HandModel, pose, shape=None, trans=None, fps: float = 30.0) -> BVHMotion:
    """The :class:`~hoikit.export.bvh.BVHMotion` of a HandModel sequence (see :func:`write_hand_bvh`)."""
    pose = _pose(model, pose)
    T = pose.shape[0]
    s = _one_shape(model, shape, T)
    if trans is not None:
        trans = trans if isinstance(trans, Tensor) else torch.as_tensor(np.asarray(trans))
        trans = trans.to(model.v_template.dtype)
    with torch.no_grad():
        out = model(pose, None if s is None else s.expand(T, -1), trans)
    rest, tips = hand_rest_skeleton(model, s)
    root = rest[0].copy()
    ends = {j: tips[i] - root for i, j in enumerate(TIP_PARENTS)}
    return bvh_from_rotations(
        rest - root, model.parents, out.rotations.double().cpu().numpy(), out.transforms[:, 0, :3, 3].double().cpu().numpy(),
        fps, model.skeleton_names, end_sites=ends,
    )


def write_hand_bvh(path: str | Path, model: HandModel, pose, shape=None, trans=None, fps: float = 30.0) -> BVHMotion:
    """Write a HandModel sequence as a BVH file: the 16 joints' local rotations on the model's rest
    skeleton, the fingertips as End Sites (atomic write).

    The rest skeleton is the shaped model's, wrist at the origin (root OFFSET zero); the root's
    position channels hold the posed wrist per frame (``trans`` included), so the file's forward
    kinematics gives ``HandModel(pose, shape, trans).transforms[..., :3, 3]``. The fingertips
    follow their distal joint rigidly (a BVH skeleton has no skinning), so they match the model's
    skinned fingertip vertices only approximately.

    Args:
        path: the ``.bvh`` file.
        model: a :class:`~hoikit.hand.HandModel` (its ``side`` is kept: a left model writes a
            left skeleton).
        pose: (T, pose_dim) or (T, 16, 3, 3), the model's pose per frame.
        shape: (num_betas,), (1, num_betas) or (T, num_betas) with equal rows, or None.
        trans: (T, 3) translation per frame, metres, or None.
        fps: frames per second (> 0).

    Returns:
        the :class:`~hoikit.export.bvh.BVHMotion` written (metres, degrees).
    """
    motion = hand_bvh_motion(model, pose, shape, trans, fps)
    motion.write(path)
    return motion


def write_hand_gltf(path: str | Path, model: HandModel, pose, shape=None, trans=None, fps: float = 30.0, **kw) -> Path:
    """Write a HandModel sequence's meshes as an animated glTF (morph targets; see
    :func:`~hoikit.export.gltf.write_gltf_sequence`, whose keywords ``kw`` passes on).

    Args:
        path: ``.glb`` or ``.gltf``.
        model: a :class:`~hoikit.hand.HandModel`.
        pose: (T, pose_dim) or (T, 16, 3, 3).
        shape: (num_betas,), (1, num_betas) or (T, num_betas) (shape may vary per frame here), or None.
        trans: (T, 3) metres, or None.
        fps: frames per second (> 0).
    """
    pose = _pose(model, pose)
    T = pose.shape[0]
    s = None
    if shape is not None:
        s = shape if isinstance(shape, Tensor) else torch.as_tensor(np.asarray(shape))
        s = s.to(model.v_template.dtype)
        s = s[None].expand(T, -1) if s.dim() == 1 else (s.expand(T, -1) if s.shape[0] == 1 else s)
    if trans is not None:
        trans = (trans if isinstance(trans, Tensor) else torch.as_tensor(np.asarray(trans))).to(model.v_template.dtype)
    with torch.no_grad():
        verts = model(pose, s, trans).vertices
    return write_gltf_sequence(path, verts.cpu().numpy(), model.faces.cpu().numpy(), fps, **kw)
