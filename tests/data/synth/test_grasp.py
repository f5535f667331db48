"""Grasp synthesis: contact and penetration measured independently on the full hand mesh, limits,
determinism, every grasp type, left hands, hand-only poses and the acceptance rate."""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np
import pytest
import torch
import trimesh

from hoikit.data.synth.grasp import (
    GRASP_TYPES, HAND_POSE_KINDS, Grasp, GraspConfig, GraspStats, grasp_hand_vertices, mirror_grasp,
    random_hand_pose, synthesize_grasp,
)
from hoikit.hand import HandModel, pose_to_local
from hoikit.hand.joints import FINGER_OF_SKELETON_JOINT, FINGERS

TOL = GraspConfig().penetration_tol
CONTACT = GraspConfig().contact_tol


@dataclass(eq=False)
class Prim:
    """A tiny stand-in with SynthObject's attributes, made from a trimesh primitive."""

    vertices: np.ndarray
    faces: np.ndarray
    family: str
    object_id: int = 0

    def sdf(self, points: np.ndarray) -> np.ndarray:
        return igl.signed_distance(np.asarray(points, np.float64), self.vertices, self.faces,
                                   igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)[0]

    def extent(self) -> float:
        return float((self.vertices.max(0) - self.vertices.min(0)).max())


def prim(kind: str) -> Prim:
    m = {
        "cylinder": lambda: trimesh.creation.cylinder(radius=0.03, height=0.12, sections=48),
        "sphere": lambda: trimesh.creation.icosphere(subdivisions=3, radius=0.03),
        "small_sphere": lambda: trimesh.creation.icosphere(subdivisions=3, radius=0.022),
        "box": lambda: trimesh.creation.box((0.05, 0.07, 0.12)),
        "card": lambda: trimesh.creation.box((0.07, 0.05, 0.008)),
        "capsule": lambda: trimesh.creation.capsule(height=0.08, radius=0.022),
    }[kind]()
    return Prim(np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64), kind)


@pytest.fixture(scope="module")
def right():
    return HandModel()


@pytest.fixture(scope="module")
def left():
    return HandModel(side="left")


def hand_vertices(g: Grasp, hand: HandModel) -> np.ndarray:
    with torch.no_grad():
        out = hand(torch.as_tensor(g.pose)[None], torch.as_tensor(g.shape)[None], torch.as_tensor(g.trans)[None])
    return out.vertices[0].double().numpy()


def independent_check(g: Grasp, hand: HandModel, obj) -> dict:
    """Contact and penetration from libigl's winding-number signed distance on all 778 hand vertices,
    and the depth of the object's surface inside the (watertight) hand mesh."""
    hv = hand_vertices(g, hand)
    sd = igl.signed_distance(hv, obj.vertices, obj.faces, igl.SIGNED_DISTANCE_TYPE_WINDING_NUMBER)[0]
    labels = hand.part_labels.numpy()
    finger_of = np.array([FINGER_OF_SKELETON_JOINT[j] for j in labels])
    touching = [f for k, f in enumerate(FINGERS) if sd[finger_of == k].min() <= CONTACT + 1e-6]
    mesh = trimesh.Trimesh(obj.vertices, obj.faces, process=False)
    pts = np.concatenate([obj.vertices, trimesh.sample.sample_surface(mesh, 4000, seed=0)[0]])
    sd_obj = igl.signed_distance(pts, hv, hand.faces.numpy(), igl.SIGNED_DISTANCE_TYPE_WINDING_NUMBER)[0]
    return {"penetration": max(0.0, -sd.min()), "touching": touching, "object_in_hand": max(0.0, -sd_obj.min())}


def assert_valid(g: Grasp, hand: HandModel, obj) -> None:
    assert g.pose.shape == (48,) and g.pose.dtype == np.float32
    assert g.shape.shape == (10,) and g.shape.dtype == np.float32
    assert g.trans.shape == (3,) and g.trans.dtype == np.float32
    assert g.side == hand.side and g.grasp_type in GRASP_TYPES
    chk = independent_check(g, hand, obj)
    assert chk["penetration"] <= TOL + 1e-6, chk
    # sharp object edges may poke between hand vertices a little; a thin part crossed by a finger
    # (stepped over by a sweep) would be a finger radius (~8 mm) deep
    assert chk["object_in_hand"] <= 2 * TOL, chk
    assert len(chk["touching"]) >= 2 and "thumb" in chk["touching"], chk
    assert set(g.contact_fingers) == set(chk["touching"])
    assert abs(g.penetration_mm - 1e3 * chk["penetration"]) < 0.05
    pen = hand.limit_penalty(torch.as_tensor(g.pose)[None].to(hand.v_template.dtype))
    assert float(pen) < 1e-8


@pytest.mark.parametrize("kind", ["cylinder", "sphere", "box", "capsule"])
def test_grasps_on_primitives_are_valid(right, kind):
    obj = prim(kind)
    got = 0
    for seed in range(3):
        g = synthesize_grasp(obj, seed, hand=right)
        if g is not None:
            assert_valid(g, right, obj)
            got += 1
    assert got >= 2


@pytest.mark.parametrize("gtype, kind", [("power", "cylinder"), ("pinch", "small_sphere"), ("tripod", "sphere"),
                                         ("lateral", "card")])
def test_each_grasp_type_on_a_suitable_object(right, gtype, kind):
    obj = prim(kind)
    stats = GraspStats()
    grasps = [synthesize_grasp(obj, s, hand=right, grasp_type=gtype, stats=stats) for s in range(3)]
    ok = [g for g in grasps if g is not None]
    assert len(ok) >= 2, stats.summary()
    for g in ok:
        assert g.grasp_type == gtype
        assert_valid(g, right, obj)
    for f in GRASP_TYPES[gtype].required:
        assert all(f in g.contact_fingers for g in ok)


def test_left_hand(left):
    obj = prim("cylinder")
    g = synthesize_grasp(obj, 3, hand=left, grasp_type="power")
    assert g is not None and g.side == "left"
    assert_valid(g, left, obj)


def test_mirrored_grasp_is_the_left_hands_grasp_with_the_same_angles(right, left):
    """Same anatomical angles, same grasp: a right grasp mirrored (z -> -z) is a valid left grasp
    of the mirrored object, with identical anatomical finger angles."""
    obj = prim("box")
    g = synthesize_grasp(obj, 4, hand=right, grasp_type="power")
    m = mirror_grasp(g)
    assert m.side == "left" and np.array_equal(m.shape, g.shape)
    M = np.array([1.0, 1.0, -1.0])
    assert np.allclose(hand_vertices(m, left), hand_vertices(g, right) * M, atol=1e-6)
    mirrored = Prim(obj.vertices * M, obj.faces[:, ::-1].copy(), "box")
    assert_valid(m, left, mirrored)
    a = pose_to_local(torch.as_tensor(g.pose)[None].double(), right.joint_frames.double())
    b = pose_to_local(torch.as_tensor(m.pose)[None].double(), left.joint_frames.double())
    assert torch.allclose(a, b, atol=1e-6)
    assert np.array_equal(mirror_grasp(m).pose, g.pose)


def test_determinism(right):
    obj = prim("box")
    a = synthesize_grasp(obj, 11, hand=right)
    b = synthesize_grasp(obj, 11, hand=right)
    c = synthesize_grasp(obj, np.random.default_rng(11), hand=right)
    assert a is not None
    for x in (b, c):
        assert np.array_equal(a.pose, x.pose) and np.array_equal(a.shape, x.shape) and np.array_equal(a.trans, x.trans)
        assert (a.grasp_type, a.attempts, a.contact_fingers) == (x.grasp_type, x.attempts, x.contact_fingers)
    d = synthesize_grasp(obj, 12, hand=right)
    assert d is None or not np.array_equal(a.pose, d.pose)


def test_grasp_hand_vertices_matches_model(right):
    obj = prim("sphere")
    g = synthesize_grasp(obj, 2, hand=right)
    assert np.allclose(grasp_hand_vertices(g, right), hand_vertices(g, right), atol=1e-7)


def test_acceptance_rate_and_stats(right):
    """Acceptance over mixed types and shapes stays above a floor (measured 67 %; floor 30 %)."""
    stats = GraspStats()
    for kind in ("cylinder", "sphere", "box", "capsule", "card"):
        obj = prim(kind)
        for s in range(4):
            synthesize_grasp(obj, 100 + s, hand=right, stats=stats)
    assert stats.calls == 20 and stats.grasps >= 18
    assert stats.acceptance_rate >= 0.3, stats.summary()
    assert sum(stats.type_attempts.values()) == stats.attempts
    assert stats.grasps + sum(stats.rejections.values()) == stats.attempts
    assert stats.mean_ms > 0 and stats.p90_ms >= 0 and "acceptance" in stats.summary()


def test_exhausted_attempts_return_none(right):
    """A sphere far larger than the hand gives no lateral grip within 2 attempts."""
    m = trimesh.creation.icosphere(3, 0.2)
    big = Prim(np.asarray(m.vertices), np.asarray(m.faces), "sphere")
    stats = GraspStats()
    assert synthesize_grasp(big, 0, hand=right, config=GraspConfig(max_attempts=2), grasp_type="lateral", stats=stats) is None
    assert stats.calls == 1 and stats.attempts == 2 and stats.grasps == 0


@pytest.mark.parametrize("kind", HAND_POSE_KINDS)
def test_hand_only_poses(right, left, kind):
    for hand in (right, left):
        poses = np.stack([random_hand_pose(s, hand, kind) for s in range(20)])
        assert poses.shape == (20, 48) and poses.dtype == np.float32
        assert np.all(poses[:, :3] == 0)
        pen = hand.limit_penalty(torch.as_tensor(poses))
        assert float(pen.max()) < 1e-8
        assert np.array_equal(poses[3], random_hand_pose(3, hand, kind))
        assert poses.std(0).max() > 0.01  # they vary


def test_bad_inputs(right):
    obj = prim("sphere")
    with pytest.raises(ValueError, match="grasp_type"):
        synthesize_grasp(obj, 0, hand=right, grasp_type="hook")
    with pytest.raises(ValueError, match="seed"):
        synthesize_grasp(obj, "zero", hand=right)
    with pytest.raises(ValueError, match="sdf"):
        synthesize_grasp(object(), 0, hand=right)
    with pytest.raises(ValueError, match="contact_target"):
        synthesize_grasp(obj, 0, hand=right, config=GraspConfig(contact_target=0.01))
    with pytest.raises(ValueError, match="grasp_types"):
        synthesize_grasp(obj, 0, hand=right, config=GraspConfig(grasp_types=("fist",)))
    with pytest.raises(ValueError, match="flat_hand_mean"):
        synthesize_grasp(obj, 0, hand=HandModel(flat_hand_mean=False))
    with pytest.raises(ValueError, match="kind"):
        random_hand_pose(0, right, "dance")


def test_grasps_of_the_data_engines_objects(right):
    """The data engine's own objects (src/hoikit/data/synth/objects.py)."""
    from hoikit.data.synth.objects import make_object

    for fam, seed in (("bottle", 1), ("mug", 2), ("torus", 3)):
        obj = make_object(fam, seed)
        g = synthesize_grasp(obj, seed, hand=right)
        assert g is not None, fam
        assert_valid(g, right, obj)
