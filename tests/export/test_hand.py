"""HandModel sequences to BVH / glTF: the file's forward kinematics reproduces the model."""

import math

import numpy as np
import pytest
import torch

from hoikit.export import (
    TIP_PARENTS, hand_rest_skeleton, local_quaternions, local_rotations, read_bvh, read_gltf_sequence, write_hand_bvh,
    write_hand_gltf,
)
from hoikit.geometry import axis_angle_to_matrix, euler_to_matrix, quaternion_to_matrix
from hoikit.hand import HandModel

TIP_KEYPOINTS = (4, 8, 12, 16, 20)  # thumb, index, middle, ring, little tips in hoikit's order


@pytest.fixture(scope="module")
def hand():
    return HandModel(dtype=torch.float64)


def gimbal_poses(T=6, seed=0):
    """(T, 16, 3, 3) local rotations whose ZXY middle angle sits at or next to +-90 degrees."""
    g = torch.Generator().manual_seed(seed)
    ang = (torch.rand(T, 16, 3, generator=g, dtype=torch.float64) - 0.5) * 2 * math.pi
    near = torch.tensor([math.pi / 2, -math.pi / 2, math.pi / 2 - 1e-7, -math.pi / 2 + 1e-9, math.pi / 2 - 1e-3, 0.3], dtype=torch.float64)
    ang[:, :, 1] = near[torch.randint(0, 6, (T, 16), generator=g)]
    return euler_to_matrix(ang, "ZXY")


def fk_error(model, path, pose, shape, trans):
    m = read_bvh(path)
    fk = m.forward_kinematics()
    T = pose.shape[0]
    out = model(pose, None if shape is None else shape.reshape(1, -1).expand(T, -1), trans)
    assert m.names == model.skeleton_names
    joints = np.abs(fk.joints - out.transforms[..., :3, 3].numpy()).max()
    rots = np.abs(fk.rotations - out.transforms[..., :3, :3].numpy()).max()
    tips = fk.end_sites[:, [fk.end_site_joints.index(j) for j in TIP_PARENTS]]
    tip_err = np.linalg.norm(tips - out.joints[:, list(TIP_KEYPOINTS)].numpy(), axis=-1)
    return joints, rots, tip_err


@pytest.mark.parametrize("kind", ["random", "gimbal"])
def test_bvh_fk_reproduces_the_models_joints(hand, tmp_path, kind):
    g = torch.Generator().manual_seed(1)
    T = 6
    pose = torch.randn(T, 48, generator=g, dtype=torch.float64) * 0.6 if kind == "random" else gimbal_poses(T)
    shape = torch.randn(10, generator=g, dtype=torch.float64)
    trans = torch.randn(T, 3, generator=g, dtype=torch.float64) * 0.2
    write_hand_bvh(tmp_path / "h.bvh", hand, pose, shape, trans, fps=30)
    joints, rots, tips = fk_error(hand, tmp_path / "h.bvh", pose, shape, trans)
    assert joints < 1e-5, joints  # metres; measured ~1.5e-6 (6-decimal text)
    assert rots < 1e-5, rots
    # Fingertips hang rigidly from the distal joints; the model skins them (weights, pose blend shapes).
    assert tips.max() < 0.015, tips.max()


def test_bvh_of_a_left_pca_model(tmp_path):
    left = HandModel(side="left", use_pca=True, ncomps=12, flat_hand_mean=False, dtype=torch.float64)
    g = torch.Generator().manual_seed(2)
    pose = torch.randn(4, 15, generator=g, dtype=torch.float64)
    motion = write_hand_bvh(tmp_path / "l.bvh", left, pose, fps=25)
    joints, rots, _ = fk_error(left, tmp_path / "l.bvh", pose, None, None)
    assert joints < 1e-5 and rots < 1e-5
    assert motion.offsets[1, 2] > 0  # the left index MCP lies on +Z (the mirror of the right's -Z)
    assert motion.fps == pytest.approx(25.0, rel=1e-7)


def test_hand_bvh_structure_and_byte_identity(hand, tmp_path):
    pose = torch.randn(3, 48, dtype=torch.float64) * 0.3
    p = tmp_path / "h.bvh"
    m = write_hand_bvh(p, hand, pose)
    assert m.channels[0] == ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
    assert all(c == ("Zrotation", "Xrotation", "Yrotation") for c in m.channels[1:])
    assert sorted(m.end_sites) == sorted(TIP_PARENTS)
    assert np.array_equal(m.offsets[0], np.zeros(3))
    text = p.read_text()
    assert text.count("End Site") == 5 and text.count("JOINT") == 15 and "Frames: 3\nFrame Time: 0.03333333\n" in text
    read_bvh(p).write(tmp_path / "again.bvh")
    assert (tmp_path / "again.bvh").read_bytes() == p.read_bytes()
    write_hand_bvh(tmp_path / "twice.bvh", hand, pose)
    assert (tmp_path / "twice.bvh").read_bytes() == p.read_bytes()


def test_local_rotations_and_quaternions(hand):
    pose = torch.randn(5, 48, dtype=torch.float64)
    R = local_rotations(hand, pose)
    assert R.shape == (5, 16, 3, 3)
    assert torch.allclose(R, axis_angle_to_matrix(pose.view(5, 16, 3)), atol=1e-14)  # flat, no PCA: the pose itself
    q = local_quaternions(hand, pose)
    assert q.shape == (5, 16, 4) and (q[..., 0] >= 0).all()
    assert torch.allclose(quaternion_to_matrix(q), R, atol=1e-12)
    mean = HandModel(flat_hand_mean=False, dtype=torch.float64)
    assert torch.allclose(local_rotations(mean, torch.zeros(1, 48, dtype=torch.float64))[0, 1:],
                          axis_angle_to_matrix(mean.hands_mean.view(15, 3)), atol=1e-14)
    # numpy input works too
    assert torch.allclose(local_rotations(hand, pose.numpy()), R)


def test_rest_skeleton_is_the_shaped_models(hand):
    s = torch.randn(10, dtype=torch.float64)
    J, tips = hand_rest_skeleton(hand, s)
    out = hand(torch.zeros(1, 48, dtype=torch.float64), s[None])
    assert np.allclose(J, out.transforms[0, :, :3, 3].numpy()) and np.allclose(tips, out.joints[0, list(TIP_KEYPOINTS)].numpy())


def test_bad_hand_inputs(hand, tmp_path):
    pose = torch.zeros(4, 48, dtype=torch.float64)
    shape = torch.randn(4, 10, dtype=torch.float64)
    with pytest.raises(ValueError, match=r"one skeleton, but shape differs between frames; pass one shape"):
        write_hand_bvh(tmp_path / "x.bvh", hand, pose, shape)
    with pytest.raises(ValueError, match=r"shape must be \(num_betas,\) = \(10,\)"):
        write_hand_bvh(tmp_path / "x.bvh", hand, pose, torch.zeros(3))
    with pytest.raises(ValueError, match=r"pose must be \(B, 48\)"):
        write_hand_bvh(tmp_path / "x.bvh", hand, torch.zeros(4, 47, dtype=torch.float64))
    with pytest.raises(ValueError, match="fps must be a frame rate > 0"):
        write_hand_bvh(tmp_path / "x.bvh", hand, pose, fps=-1)
    with pytest.raises(ValueError, match="model must be a hoikit.hand.HandModel"):
        write_hand_bvh(tmp_path / "x.bvh", "mano", pose)
    assert not (tmp_path / "x.bvh").exists()


def test_hand_gltf_frames_are_the_models_vertices(hand, tmp_path):
    g = torch.Generator().manual_seed(4)
    pose = torch.randn(5, 48, generator=g, dtype=torch.float64) * 0.4
    shape = torch.randn(5, 10, generator=g, dtype=torch.float64)  # may vary per frame in a mesh sequence
    trans = torch.randn(5, 3, generator=g, dtype=torch.float64) * 0.1
    write_hand_gltf(tmp_path / "h.glb", hand, pose, shape, trans, fps=10)
    seq = read_gltf_sequence(tmp_path / "h.glb")
    ref = hand(pose, shape, trans).vertices.numpy().astype(np.float32)
    assert np.abs(seq.vertices - ref).max() <= 4 * np.finfo(np.float32).eps * np.abs(ref).max()
    assert np.array_equal(seq.faces, hand.faces.numpy())
