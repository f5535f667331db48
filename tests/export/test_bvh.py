"""BVH files: analytic forward kinematics, round trips, byte-identical re-writes, bad input."""

import math
import os

import numpy as np
import pytest
import torch

from hoikit.export import (
    BVHFormatError, BVHMotion, bvh_forward_kinematics, bvh_from_rotations, check_tree, read_bvh, write_bvh,
)
from hoikit.geometry import axis_angle_to_matrix, euler_to_matrix


def rz(deg):
    return euler_to_matrix(torch.tensor([math.radians(deg), 0.0, 0.0], dtype=torch.float64), "ZXY").numpy()


CHAIN_TEXT = """HIERARCHY
ROOT base
{
\tOFFSET 0.000000 0.000000 0.000000
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT mid
\t{
\t\tOFFSET 1.000000 0.000000 0.000000
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0.000000 2.000000 0.000000
\t\t}
\t}
}
MOTION
Frames: 2
Frame Time: 0.50000000
0.000000 0.000000 0.000000 0.000000 0.000000 0.000000 0.000000 0.000000 0.000000
1.000000 2.000000 3.000000 90.000000 0.000000 0.000000 0.000000 90.000000 0.000000
"""


def test_chain_text_is_exact_and_fk_analytic(tmp_path):
    rest = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    R = np.stack([np.stack([np.eye(3), np.eye(3)]),
                  np.stack([rz(90), euler_to_matrix(torch.tensor([0.0, math.pi / 2, 0.0], dtype=torch.float64)).numpy()])])
    m = write_bvh(tmp_path / "c.bvh", rest, [-1, 0], R, [[0, 0, 0], [1, 2, 3]], fps=2, names=["base", "mid"],
                  end_sites={1: [1.0, 2.0, 0.0]})
    assert (tmp_path / "c.bvh").read_text() == CHAIN_TEXT
    fk = read_bvh(tmp_path / "c.bvh").forward_kinematics()
    assert fk.joints.shape == (2, 2, 3) and fk.end_sites.shape == (2, 1, 3)
    assert np.allclose(fk.joints[0], rest) and np.allclose(fk.end_sites[0, 0], [1, 2, 0])
    # Frame 1: root at (1, 2, 3) turned 90 deg about Z: the child at (1, 2, 3) + (0, 1, 0); the child
    # then turns 90 deg about X, so its End Site offset (0, 2, 0) -> Rz Rx (0, 2, 0) = Rz (0, 0, 2).
    assert np.allclose(fk.joints[1, 1], [1, 3, 3], atol=1e-12)
    assert np.allclose(fk.end_sites[1, 0], [1, 3, 5], atol=1e-12)
    assert m.fps == 2.0 and m.num_frames == 2


def test_other_channel_orders_and_joint_position_channels_are_read(tmp_path):
    text = CHAIN_TEXT.replace("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation")
    text = text.replace("0.000000 0.000000 0.000000 0.000000 0.000000 0.000000 0.000000 0.000000 0.000000\n",
                        "0 0 0 0 0 0 1 0 0 0 0 0\n")
    text = text.replace("1.000000 2.000000 3.000000 90.000000 0.000000 0.000000 0.000000 90.000000 0.000000\n",
                        "0 0 0 0 0 0 0 5 0 30 0 90\n")
    p = tmp_path / "o.bvh"
    p.write_text(text)
    m = read_bvh(p)
    assert m.channels[1] == ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
    ref = (axis_angle_to_matrix(torch.tensor([math.radians(30), 0, 0], dtype=torch.float64))
           @ axis_angle_to_matrix(torch.tensor([0, 0, math.pi / 2], dtype=torch.float64))).numpy()
    assert np.allclose(m.local_rotations()[1, 1], ref, atol=1e-15)
    fk = m.forward_kinematics()
    assert np.allclose(fk.joints[1, 1], [0, 5, 0])  # the position channels replace the OFFSET
    assert np.allclose(fk.end_sites[1, 0], [0, 5, 0] + ref @ [0, 2, 0])


def random_tree_motion(seed=0, T=5, J=7):
    rng = np.random.default_rng(seed)
    parents = [-1] + [int(rng.integers(0, j)) for j in range(1, J)]
    rest = rng.normal(0, 0.05, (J, 3))
    R = axis_angle_to_matrix(torch.as_tensor(rng.normal(0, 1.0, (T, J, 3)))).numpy()
    root = rng.normal(0, 0.2, (T, 3))
    return rest, parents, R, root


def reference_fk(rest, parents, R, root):
    """World joints by the kinematic chain, joints in their own order (not the file's)."""
    T, J = R.shape[:2]
    G = np.zeros((T, J, 3, 3))
    P = np.zeros((T, J, 3))
    done = set()
    while len(done) < J:
        for j in range(J):
            p = parents[j]
            if j in done or (p >= 0 and p not in done):
                continue
            if p < 0:
                G[:, j], P[:, j] = R[:, j], root
            else:
                G[:, j] = G[:, p] @ R[:, j]
                P[:, j] = np.einsum("tab,b->ta", G[:, p], rest[j] - rest[p]) + P[:, p]
            done.add(j)
    return P


def test_any_tree_is_written_depth_first_and_round_trips(tmp_path):
    rest, parents, R, root = random_tree_motion()
    # Not topologically sorted: move the root to the end.
    perm = [1, 2, 3, 4, 5, 6, 0]
    inv = np.argsort(perm)
    parents_p = [-1 if parents[perm[j]] < 0 else int(inv[parents[perm[j]]]) for j in range(7)]
    names = [f"j{k}" for k in perm]
    m = write_bvh(tmp_path / "t.bvh", rest[perm], parents_p, R[:, perm], root, fps=24, names=names)
    assert m.names[0] == "j0" and m.parents[0] == -1
    back = read_bvh(tmp_path / "t.bvh")
    fk = back.forward_kinematics().joints
    ref = reference_fk(rest, parents, R, root)
    for i, n in enumerate(back.names):
        assert np.abs(fk[:, i] - ref[:, int(n[1:])]).max() < 2e-6
    assert np.allclose(back.rest_joints()[back.names.index("j3")] - back.rest_joints()[0], rest[3] - rest[0], atol=1e-6)


def test_write_read_write_is_byte_identical_and_deterministic(tmp_path):
    rest, parents, R, root = random_tree_motion(seed=3, T=40)
    a = tmp_path / "a.bvh"
    write_bvh(a, rest, parents, R, root, fps=30, names=[f"n{j}" for j in range(7)], end_sites={6: [0.1, 0.0, 0.0]})
    m = read_bvh(a)
    m.write(tmp_path / "b.bvh")
    assert (tmp_path / "b.bvh").read_bytes() == a.read_bytes()
    write_bvh(tmp_path / "c.bvh", rest, parents, R, root, fps=30, names=[f"n{j}" for j in range(7)], end_sites={6: [0.1, 0.0, 0.0]})
    assert (tmp_path / "c.bvh").read_bytes() == a.read_bytes()
    # Re-encoding the read rotations (matrices -> angles again) reproduces the motion.
    m2 = bvh_from_rotations(m.rest_joints(), m.parents, m.local_rotations(), m.local_translations()[:, 0], m.fps, m.names,
                            {j: m.rest_joints()[j] + o for j, o in m.end_sites.items()})
    assert np.abs(bvh_forward_kinematics(m2).joints - m.forward_kinematics().joints).max() < 1e-9
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())  # no temporary files left


def test_atomic_write_keeps_the_old_file_on_failure(tmp_path, monkeypatch):
    rest, parents, R, root = random_tree_motion()
    p = tmp_path / "keep.bvh"
    write_bvh(p, rest, parents, R, root, 30, [f"n{j}" for j in range(7)])
    before = p.read_bytes()

    def boom(fd):
        raise OSError("disk full")

    monkeypatch.setattr(os, "fsync", boom)
    with pytest.raises(OSError, match="disk full"):
        write_bvh(p, rest, parents, R * 1.0, root + 1.0, 30, [f"n{j}" for j in range(7)])
    assert p.read_bytes() == before
    assert [q.name for q in tmp_path.iterdir()] == ["keep.bvh"]


def test_check_tree():
    assert check_tree([-1, 0, 0, 2]) == (-1, 0, 0, 2)
    with pytest.raises(ValueError, match=r"exactly one root .*found 2"):
        check_tree([-1, -1, 0])
    with pytest.raises(ValueError, match=r"found 0"):
        check_tree([1, 0])
    with pytest.raises(ValueError, match=r"joint 2 has parent 5"):
        check_tree([-1, 0, 5])
    with pytest.raises(ValueError, match=r"joint 1 has parent 1"):
        check_tree([-1, 1])
    with pytest.raises(ValueError, match=r"cycle"):
        check_tree([-1, 2, 3, 1])


def test_bad_arrays_are_named(tmp_path):
    rest, parents, R, root = random_tree_motion()
    names = [f"n{j}" for j in range(7)]
    p = tmp_path / "x.bvh"
    with pytest.raises(ValueError, match="fps must be a frame rate > 0, got 0"):
        write_bvh(p, rest, parents, R, root, 0, names)
    with pytest.raises(ValueError, match=r"local_rotations must have shape \(T, 7, 3, 3\), got \(5, 7, 3\)"):
        write_bvh(p, rest, parents, R[..., 0], root, 30, names)
    with pytest.raises(ValueError, match=r"root_positions must have shape \(5, 3\)"):
        write_bvh(p, rest, parents, R, root[:2], 30, names)
    bad = R.copy()
    bad[0, 0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="local_rotations contains NaN"):
        write_bvh(p, rest, parents, bad, root, 30, names)
    with pytest.raises(ValueError, match="must be rotation matrices"):
        write_bvh(p, rest, parents, R * 2, root, 30, names)
    with pytest.raises(ValueError, match="not a tree"):
        write_bvh(p, rest, [-1, 0, 1, 2, 3, 4, -1], R, root, 30, names)
    with pytest.raises(ValueError, match="without spaces"):
        write_bvh(p, rest, parents, R, root, 30, ["a b"] + names[1:])
    with pytest.raises(ValueError, match=r"unique, repeated: \['n1'\]"):
        write_bvh(p, rest, parents, R, root, 30, ["n1"] + names[1:])
    with pytest.raises(ValueError, match="folder .* does not exist"):
        write_bvh(tmp_path / "no" / "x.bvh", rest, parents, R, root, 30, names)
    assert not p.exists()


@pytest.mark.parametrize("edit, match", [
    (lambda t: t.replace("HIERARCHY", "HIERARCH"), r"line 1: expected 'HIERARCHY', got 'HIERARCH'"),
    (lambda t: t.replace("OFFSET 1.000000 0.000000 0.000000", "OFFSET 1.0 zero 0.0"), r"line 8: expected a number \(OFFSET y\), got 'zero'"),
    (lambda t: t.replace("CHANNELS 3 Zrotation", "CHANNELS 3 Wrotation"), r"line 9: unknown channel 'Wrotation'"),
    (lambda t: t.replace("\t\tEnd Site", "\t\tEnd Sight"), r"line 10: expected 'Site', got 'Sight'"),
    (lambda t: t.replace("Frames: 2", "Frames: two"), r"line 17: expected the number of frames"),
    (lambda t: t.replace("Frame Time: 0.50000000", "Frame Time: 0"), r"line 18: Frame Time must be a number of seconds > 0"),
    (lambda t: t.replace(" 90.000000 0.000000\n", " 90.000000\n"), r"line 20: frame 1 has 8 values, the hierarchy has 9 channels"),
    (lambda t: t.replace("2.000000 3.000000 90", "2.000000 x 90"), r"line 20: frame 1: 'x' is not a number"),
    (lambda t: t.replace("2.000000 3.000000 90", "2.000000 nan 90"), r"line 20: frame 1 holds NaN"),
    (lambda t: t.rsplit("\n", 2)[0] + "\n", r"ends after 1 of the 2 frames"),
    (lambda t: t + "0 0 0 0 0 0 0 0 0\n", r"line 21: more frame lines than 'Frames: 2'"),
    (lambda t: t.split("MOTION")[0], r"no MOTION section"),
    (lambda t: t.split("\tJOINT")[0], r"the hierarchy ends early"),
    (lambda t: t.replace("MOTION", "ROOT other\n{\n}\nMOTION"), r"line 16: a second ROOT .* is not supported"),
])
def test_corrupt_files_name_the_line(tmp_path, edit, match):
    p = tmp_path / "bad.bvh"
    p.write_text(edit(CHAIN_TEXT))
    with pytest.raises(BVHFormatError, match=match):
        read_bvh(p)


def test_unreadable_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="BVH file not found"):
        read_bvh(tmp_path / "none.bvh")
    p = tmp_path / "bin.bvh"
    p.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe")
    with pytest.raises(BVHFormatError, match="not a text file"):
        read_bvh(p)
    p.write_text("")
    with pytest.raises(BVHFormatError, match="hierarchy ends early"):
        read_bvh(p)


def test_motion_dataclass_checks():
    with pytest.raises(ValueError, match="depth-first"):
        BVHMotion(names=("a", "b", "c", "d"), parents=(-1, 0, 0, 1), offsets=np.zeros((4, 3)), channels=((),) * 4,
                  end_sites={}, frame_time=0.1, motion=np.zeros((1, 0)))
    with pytest.raises(ValueError, match="frame_time must be > 0"):
        BVHMotion(names=("a",), parents=(-1,), offsets=np.zeros((1, 3)), channels=((),), end_sites={}, frame_time=0.0,
                  motion=np.zeros((1, 0)))
