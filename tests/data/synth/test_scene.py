"""The synthetic data engine end to end: fields, geometry, renders, labels, SDF, determinism."""

from __future__ import annotations

import hashlib

import igl
import numpy as np
import pytest

from hoikit.data import FIELDS, HOIDataset
from hoikit.data.synth.generate import generate
from hoikit.data.synth.presets import PRESETS
from hoikit.data.synth.scene import preset_config, preset_fields
from hoikit.metrics.contact import penetration_depth_cm, signed_distance


def _views(s):
    nv = s.num_views()
    return [None] if nv is None else list(range(nv))


def _at(a, v):
    return a if v is None else a[v]


@pytest.mark.parametrize("preset", list(PRESETS))
def test_every_field_present_with_its_shape(synth_dataset, preset):
    ds = HOIDataset(synth_dataset(preset))
    cfg = preset_config(preset)
    want = set(preset_fields(cfg))
    assert set(ds.manifest["fields"]) == want
    for i in range(len(ds)):
        s = ds[i].validate()
        assert set(s.present()) == want, set(s.present()) ^ want
        H, W = s.image_size()
        assert (H, W) == (64, 64)
        nv = s.num_views()
        assert nv == (3 if cfg.num_views > 1 else None)
        for k in want:
            spec, v = FIELDS[k], getattr(s, k)
            if spec.dtype in ("str", "int"):
                continue
            assert v.dtype == np.dtype(spec.dtype), k
        if s.object_vertices is not None:
            assert s.object_vertices.shape == (1000, 3)
        if s.hand_vertices is not None:
            assert s.hand_vertices.shape == (778, 3)
        assert s.sample_id == i


@pytest.mark.parametrize("preset", ["hoi", "multiview", "sequence"])
def test_joints_project_onto_their_pixels(synth_dataset, preset):
    ds = HOIDataset(synth_dataset(preset))
    for i in range(len(ds)):
        s = ds[i]
        for v in _views(s):
            K, R, t = _at(s.K, v).astype(np.float64), _at(s.cam_R, v).astype(np.float64), _at(s.cam_t, v).astype(np.float64)
            jc = s.joints_3d.astype(np.float64) @ R.T + t
            uv = jc @ K.T
            uv = uv[:, :2] / uv[:, 2:]
            assert np.abs(uv - _at(s.joints_2d, v)).max() < 1e-3
            # joints lie inside the hand, so each projects onto the hand's full silhouette; a visible one
            # shows the hand or, within 30 mm in front of it, the object (the Sensors 2026 RGB-D paper's rule)
            vis = _at(s.joint_visible, v)
            px = np.round(uv[vis]).astype(int)
            fg = _at(s.mask_hand, v) | (_at(s.mask_object, v) if s.mask_object is not None else 0)
            near = [fg[max(0, y - 1):y + 2, max(0, x - 1):x + 2].any() for x, y in px]
            assert all(near)


def test_visibility_follows_the_30mm_rule(synth_dataset):
    ds = HOIDataset(synth_dataset("paired"))
    for i in range(len(ds)):
        s = ds[i]
        uv = np.round(s.joints_2d).astype(int)
        H, W = s.image_size()
        for j in range(21):
            x, y = uv[j]
            if not (0 <= x < W and 0 <= y < H):
                assert not s.joint_visible[j]
                continue
            z = s.depth_clean[y, x] if s.depth_clean is not None else s.depth[y, x]
            occluded = 0 < z < s.joints_3d[j, 2] - 0.030
            assert s.joint_visible[j] == (not occluded)


def test_hand_only_twin_equals_hoi_render_outside_the_object(synth_dataset):
    ds = HOIDataset(synth_dataset("paired"))
    for i in range(len(ds)):
        s = ds[i]
        keep = s.mask_object == 0
        assert np.array_equal(s.rgb[keep], s.rgb_hand_only[keep])  # Lambert shading: the object casts nothing
        assert np.array_equal(s.depth[keep], s.depth_hand_only[keep])
        assert np.array_equal(s.mask_hand, s.mask_hand_full & keep)
        assert (s.mask_hand & s.mask_object).sum() == 0
        assert s.mask_hand.sum() >= (1 - 0.85) * s.mask_hand_full.sum()  # views hiding the hand are redrawn
        # depth where each mask says: hand depth on hand pixels, empty outside both
        assert (s.depth[(s.mask_hand | s.mask_object) == 0] == 0).all()
        assert (s.depth[s.mask_hand == 1] > 0).all()


def test_grasp_contact_and_penetration_with_the_metrics(synth_dataset):
    ds = HOIDataset(synth_dataset("hoi"))
    for i in range(len(ds)):
        s = ds[i]
        obj = (s.object_vertices.astype(np.float64), s.object_faces)
        # the 1,000-vertex object is a decimation of the grasped surface: allow its error on top of 2 mm
        assert penetration_depth_cm(s.hand_vertices, obj) <= 0.2 + 0.15
        sd = signed_distance(s.hand_vertices.astype(np.float64), *obj)
        assert (np.abs(sd) < 0.004).sum() >= 10  # fingers and palm touch the object
        # the box corners (of the full-resolution object) hold the 1,000-vertex version up to its decimation error
        Ro = s.object_R.astype(np.float64)
        local = (s.object_vertices - s.object_t) @ Ro
        clo, chi = ((s.object_corners - s.object_t) @ Ro).min(0), ((s.object_corners - s.object_t) @ Ro).max(0)
        assert (local >= clo - 1.5e-3).all() and (local <= chi + 1.5e-3).all()


def test_sdf_signs_agree_with_the_meshes(synth_dataset):
    ds = HOIDataset(synth_dataset("paired"))
    s = ds[0]
    n = 2 * (40 + 40) + 40
    assert s.sdf_points.shape == (n, 3)
    P = s.sdf_points.astype(np.float64)
    to_n = lambda x: (x.astype(np.float64) - s.sdf_offset) * float(s.sdf_scale)  # noqa: E731
    hand_faces = __import__("hoikit.hand", fromlist=["HandModel"]).HandModel().faces.numpy()
    for sd, V, F in ((s.sdf_hand, to_n(s.hand_vertices), hand_faces), (s.sdf_object, to_n(s.object_vertices), s.object_faces)):
        far = np.abs(sd) > 0.01
        inside = igl.winding_number(V, F.astype(np.int64), P[far]) > 0.5
        # the object's SDF was taken on the full-resolution surface; the 1,000-vertex mesh differs slightly
        assert np.mean(inside == (sd[far] < 0)) > 0.97
    assert np.abs(P).max() <= 1.0 + 1e-5


def test_rgbd_depth_noise_keeps_the_clean_depth(synth_dataset):
    s = HOIDataset(synth_dataset("rgbd"))[0]
    valid = s.depth_clean > 0
    assert (s.depth[~valid] == 0).all()
    both = valid & (s.depth > 0)
    assert both.mean() > 0.5 * valid.mean()  # holes are a minority
    d = s.depth[both] - s.depth_clean[both]
    assert 0 < np.abs(d).mean() < 0.01


def test_sequence_is_smooth_and_the_rig_fixed(synth_dataset):
    ds = HOIDataset(synth_dataset("sequence"))
    frames = [ds[i] for i in range(4)]
    assert [f.frame_index for f in frames] == [0, 1, 2, 3] and {f.sequence_id for f in frames} == {0}
    assert ds[4].sequence_id == 1 and ds[4].frame_index == 0
    for f in frames[1:]:
        assert np.array_equal(f.cam_R, frames[0].cam_R) and np.array_equal(f.K, frames[0].K)
    # a 16-frame sequence: approach, hold, move; no jumps, object still until the move
    long = HOIDataset(synth_dataset("sequence", num=16, sequence_length=16, num_views=2, image_size=32))
    fr = [long[i] for i in range(16)]
    J = np.stack([f.joints_3d for f in fr]).astype(np.float64)
    step = np.linalg.norm(np.diff(J, axis=0), axis=2).max(1)
    assert step.max() < 0.04, step
    acc = np.linalg.norm(np.diff(J, 2, axis=0), axis=2).max(1)
    assert acc.max() < 0.03, acc
    for f in fr[:8]:
        assert np.array_equal(f.object_t, fr[0].object_t)
    assert np.linalg.norm(fr[-1].object_t - fr[0].object_t) > 0.02
    # once grasped, the hand moves with the object: hand vertices fixed in the object's frame
    local = [(f.hand_vertices - f.object_t) @ f.object_R for f in fr[9:]]
    assert max(np.abs(a - local[0]).max() for a in local) < 1e-4


def test_same_seed_same_bytes_and_resume(tmp_path):
    kw = dict(image_size=48, sdf_inside=20, sdf_outside=20, sdf_uniform=10, num_objects=3)
    a = generate(tmp_path / "a", 4, preset="paired", seed=3, shard_size=2, progress=False, **kw)
    generate(tmp_path / "b", 4, preset="paired", seed=3, shard_size=2, progress=False, **kw)
    dig = lambda r: [hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted((r / "shards").iterdir())]  # noqa: E731
    assert dig(tmp_path / "a") == dig(tmp_path / "b")
    # a killed run: one shard lost; the rerun rewrites it byte for byte and skips the other
    (tmp_path / "a" / "shards" / "00001.zip").unlink()
    w = generate(tmp_path / "a", 4, preset="paired", seed=3, shard_size=2, progress=False, **kw)
    assert w.stats["samples"] == 2 and dig(tmp_path / "a") == dig(tmp_path / "b")
    c = generate(tmp_path / "c", 4, preset="paired", seed=4, shard_size=2, progress=False, **kw)
    assert dig(tmp_path / "c") != dig(tmp_path / "a")
    del a, c


def test_shards_follow_the_workers_and_a_resume_keeps_them(tmp_path):
    kw = dict(image_size=32, num_objects=3)
    w = generate(tmp_path / "a", 4, preset="hand-only", workers=2, progress=False, **kw)
    assert (w.num_shards, w.shard_size, w.stats["samples"]) == (2, 2, 4)  # a shard per worker, each kept when done
    again = generate(tmp_path / "a", 4, preset="hand-only", workers=1, progress=False, **kw)  # resumed on 1 worker
    assert again.shard_size == 2 and again.complete() and not again.stats.get("samples")
    assert generate(tmp_path / "b", 4, preset="hand-only", progress=False, **kw).num_shards == 1  # 1 worker: 1 shard


def test_a_generation_that_fails_on_its_first_sample_leaves_no_manifest(tmp_path):
    out = tmp_path / "ds"
    with pytest.raises(ValueError):
        generate(out, 2, preset="hand-only", image_size=32, hand_poses=("bogus",), progress=False)
    assert not out.exists()
    assert generate(out, 2, preset="hand-only", image_size=32, progress=False).complete()  # the corrected rerun


def test_bad_config_is_named(tmp_path):
    with pytest.raises(ValueError, match="unknown preset"):
        generate(tmp_path / "x", 2, preset="nope")
    with pytest.raises(ValueError, match="unknown object families"):
        generate(tmp_path / "x", 2, preset="hoi", families=("teapot",))
    with pytest.raises(ValueError, match="unknown data config fields \\['colour'\\]"):
        generate(tmp_path / "x", 2, preset="hoi", colour="red")


def _hidden_fraction(s) -> float:
    return 1.0 - float(np.asarray(s.mask_hand).sum()) / float(np.asarray(s.mask_hand_full).sum())


def test_min_occlusion_redraws_cameras_until_the_object_hides_enough(tmp_path):
    """``min_occlusion``: crop cameras are redrawn until the object hides at least that fraction of
    the hand's silhouette; a sample that never gets there keeps its last view and is counted."""
    kw = dict(image_size=48, num_objects=3, sdf=False, progress=False, families=("box", "cylinder"))
    plain = generate(tmp_path / "plain", 6, preset="paired", seed=5, **kw)
    heavy = generate(tmp_path / "heavy", 6, preset="paired", seed=5, min_occlusion=0.3, view_tries=24, **kw)
    occ = {k: [_hidden_fraction(s) for s in HOIDataset(tmp_path / k)] for k in ("plain", "heavy")}
    missed = sum(o < 0.3 for o in occ["heavy"])
    assert heavy.stats.get("occlusion_out_of_range", 0) == missed <= 1, occ
    assert np.mean(occ["heavy"]) > np.mean(occ["plain"]) + 0.15, occ
    assert heavy.stats["redrawn_views"] > plain.stats.get("redrawn_views", 0)
    with pytest.raises(ValueError, match="min_occlusion <= max_occlusion"):
        generate(tmp_path / "x", 2, preset="hoi", min_occlusion=0.9)
    with pytest.raises(ValueError, match="view_tries >= 1"):
        generate(tmp_path / "x", 2, preset="hoi", view_tries=0)


def _cross_view_colour_gap(s, v0: int, v1: int) -> float:
    """Mean colour difference of the object's surface points seen from both views (by depth
    reprojection: view v0's object pixels, lifted to the world and projected into view v1)."""
    K0, K1 = np.asarray(s.K[v0], np.float64), np.asarray(s.K[v1], np.float64)
    R0, t0, R1, t1 = (np.asarray(x, np.float64) for x in (s.cam_R[v0], s.cam_t[v0], s.cam_R[v1], s.cam_t[v1]))
    d0, d1 = np.asarray(s.depth[v0], np.float64), np.asarray(s.depth[v1], np.float64)
    ys, xs = np.nonzero(np.asarray(s.mask_object[v0]) > 0)
    z = d0[ys, xs]
    pc = np.stack([(xs - K0[0, 2]) / K0[0, 0] * z, (ys - K0[1, 2]) / K0[1, 1] * z, z], 1)
    pw = (pc - t0) @ R0  # camera 0 -> world
    q = pw @ R1.T + t1
    u = np.round(q[:, 0] / q[:, 2] * K1[0, 0] + K1[0, 2]).astype(int)
    w = np.round(q[:, 1] / q[:, 2] * K1[1, 1] + K1[1, 2]).astype(int)
    H, W = d1.shape
    ok = (u >= 0) & (u < W) & (w >= 0) & (w < H)
    ok[ok] &= np.abs(d1[w[ok], u[ok]] - q[ok, 2]) < 0.002  # visible in view v1 too
    assert ok.sum() > 50
    c0 = np.asarray(s.rgb[v0], np.float64)[ys[ok], xs[ok]] / 255
    c1 = np.asarray(s.rgb[v1], np.float64)[w[ok], u[ok]] / 255
    return float(np.median(np.abs(c0 - c1).mean(1)))  # the median: texture edges do not reproject to the pixel


def test_world_lights_give_every_view_the_same_shading(tmp_path):
    """With ``world_lights`` a surface point has one colour from every camera of a rig; with the
    legacy camera-frame lights its shading turns with the camera."""
    gaps = {}
    for world in (False, True):
        out = tmp_path / str(world)
        generate(out, 1, preset="multiview", seed=2, progress=False, content="object", num_objects=1, num_views=8,
                 image_size=96, world_lights=world, families=("box",))
        s = HOIDataset(out)[0]
        gaps[world] = np.mean([_cross_view_colour_gap(s, 0, 1), _cross_view_colour_gap(s, 1, 2)])
    assert gaps[True] < 0.005 and gaps[False] > 0.02, gaps


def test_grasp_hand_poses_render_a_grasping_hand_without_its_object():
    """hand_poses=["grasp"]: a hand-only scene whose hand is the hand of a grasp synthesised on an
    object of the pool (the sample's mesh is that grasp's, moved rigidly by the crop camera; it
    touches the left-out object and does not enter it), and no object in the render."""
    import torch

    from hoikit.data.synth.scene import SynthSampleMaker

    cfg = preset_config("hand-only", image_size=64, hand_poses=["grasp"], families=["box", "cylinder"])
    assert "mask_object" not in preset_fields(cfg)
    maker = SynthSampleMaker(cfg, seed=3)
    for i in range(2):
        s = maker(i).validate()
        rng = np.random.default_rng([3, i])
        rng.integers(1)  # the kind
        g = maker._grasped(rng)
        with torch.no_grad():
            v = maker.hand(g.side)(torch.as_tensor(g.pose, dtype=torch.float32)[None],
                                   torch.as_tensor(g.shape, dtype=torch.float32)[None],
                                   torch.as_tensor(g.trans, dtype=torch.float32)[None]).vertices[0].double().numpy()
        # the sample's vertices are the grasp's under one rigid motion (Kabsch)
        a, b = v - v.mean(0), s.hand_vertices.astype(np.float64) - s.hand_vertices.mean(0)
        U, _, Vt = np.linalg.svd(a.T @ b)
        R = (U @ np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))]) @ Vt).T
        assert np.abs(a @ R.T - b).max() < 2e-4
        obj = (g.obj.vertices.astype(np.float64), np.asarray(g.obj.faces))
        sd = signed_distance(v, *obj)
        assert (np.abs(sd) < 0.004).sum() >= 10 and sd.min() > -0.004
        assert s.mask_hand.any()
