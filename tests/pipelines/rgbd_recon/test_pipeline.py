import dataclasses
import json
import math

import numpy as np
import pytest
import torch

from hoikit.geometry.camera import project
from hoikit.metrics.contact import signed_distance
from hoikit.pipelines.rgbd_recon import (
    PRESETS, LOSS_WEIGHTS, RGBDDataset, RGBDReconConfig, RGBDReconPipeline, collate, make_pipeline, prepare_batch, rotate_batch,
)
from hoikit.train import Trainer, get_pipeline, load_checkpoint


@pytest.fixture(scope="module")
def rgbd_dir(synth_dataset):
    return synth_dataset("rgbd", num=4)


@pytest.fixture(scope="module")
def rgbd_ds(rgbd_dir):
    return RGBDDataset(rgbd_dir)


def test_registry_finds_presets():
    e = get_pipeline("rgbd_recon")
    assert e.name == "rgbd-recon" and list(e.presets) == ["cpu-tiny", "cpu", "paper"] == list(PRESETS)
    sizes = {k: e.preset(k).pipeline.image_size for k in e.presets}
    assert sizes == {"cpu-tiny": 64, "cpu": 128, "paper": 256}
    tiny = e.preset("cpu-tiny")
    assert tiny.steps == 2 and isinstance(make_pipeline(tiny), RGBDReconPipeline)
    p = make_pipeline(tiny)
    assert set(p.optimizers()) == {"net"} and [ph.losses for ph in p.phases()] == [tuple(LOSS_WEIGHTS)]
    cpu = make_pipeline(e.preset("cpu"))
    warm, train = cpu.phases()
    assert warm.steps == 1000 and set(LOSS_WEIGHTS) - set(warm.losses) == {"penetration", "contact", "mesh_penetration"}
    assert train.steps is None and train.losses == tuple(LOSS_WEIGHTS)
    with pytest.raises(ValueError, match="no training data"):
        p.train_dataset()


def test_dataset_is_camera_frame_and_metric(rgbd_ds):
    """Labels agree with each other: 2D joints are the projections of the 3D joints, SDF samples
    converted back to metres match the signed distance to the hand mesh, and the shrink-wrapped
    object lies on the object's surface."""
    from hoikit.data import HOIDataset
    from hoikit.hand import HandModel

    s = rgbd_ds[0]
    assert s["rgb"].shape == (3, 64, 64) and s["depth"].shape == (1, 64, 64) and s["object_vertices"].shape == (1000, 3)
    assert bool(s["has_sdf"]) and bool(s["has_object_mesh"]) and bool(s["has_hand_mesh"])
    torch.testing.assert_close(project(s["joints_3d"][None], s["K"][None])[0], s["joints_2d"], atol=1e-3, rtol=0)
    faces = HandModel().faces.numpy()
    sd = signed_distance(s["sdf_points"].double().numpy(), s["hand_vertices"].double().numpy(), faces)
    np.testing.assert_allclose(s["sdf_hand"].numpy(), sd, atol=2e-4)
    raw = HOIDataset(rgbd_ds.root)[0]
    d_obj = np.abs(signed_distance(s["object_vertices"].double().numpy(), raw.object_vertices.astype(np.float64), raw.object_faces))
    assert np.median(d_obj) < 1e-4 and np.mean(d_obj) < 2e-3  # on the surface (skins over openings excepted)
    in_obj = s["sdf_object"] < 0
    assert in_obj.any() and (s["sdf_hand"] < 0).any()


def test_object_occlusion_labels(rgbd_ds):
    """Occluded by the object = not visible and on an object pixel; self-occlusion and joints
    outside the image do not count. The dataset's labels are those of its raw samples."""
    from hoikit.data import HOIDataset
    from hoikit.pipelines.rgbd_recon import object_occluded_joints

    m = np.zeros((10, 10), np.uint8)
    m[:, 5:] = 1  # the object covers the right half
    uv = np.zeros((21, 2))
    uv[:, 1] = 4.0
    uv[0:4, 0] = (7.2, 7.2, 2.0, 2.0)  # on the object / on the object / elsewhere / elsewhere
    uv[4, 0] = 12.0  # outside the image
    uv[5, 0] = 4.6  # rounds to column 5: the object
    vis = np.ones(21, bool)
    vis[[1, 3, 4, 5]] = False
    got = object_occluded_joints(uv, vis, m)
    assert got.tolist() == [False, True, False, False, False, True] + [False] * 15
    with pytest.raises(ValueError, match="joints_2d"):
        object_occluded_joints(uv[:20], vis, m)
    raw = HOIDataset(rgbd_ds.root)
    n_obj = n_any = 0
    for i in range(len(rgbd_ds)):
        s, r = rgbd_ds[i], raw[i]
        assert bool(s["has_object_occlusion"])
        want = object_occluded_joints(r.joints_2d, r.joint_visible, r.mask_object)
        assert s["joint_obj_occluded"].numpy().tolist() == want.tolist()
        assert not (s["joint_obj_occluded"] & s["joint_visible"]).any()
        n_obj, n_any = n_obj + int(want.sum()), n_any + int((~r.joint_visible).sum())
    assert n_obj <= n_any and n_any > 0
    b = prepare_batch(collate([rgbd_ds[i] for i in range(2)]), 64)
    assert b.joint_obj_occluded.shape == (2, 21) and b.has_object_occlusion.all()
    assert rotate_batch(b, torch.tensor([0.3, -0.2])).joint_obj_occluded.equal(b.joint_obj_occluded)
    # data without object masks: a clear error for the object labels, fine for "any"
    no_masks = RGBDDataset(rgbd_ds.root)
    no_masks.fields = tuple(f for f in no_masks.fields if f != "mask_object")
    with pytest.raises(ValueError, match="mask_object.*occlusion_label=any"):
        RGBDReconPipeline(RGBDReconConfig(), train_data=no_masks).train_dataset()
    assert RGBDReconPipeline(RGBDReconConfig(occlusion_label="any"), train_data=no_masks).train_dataset() is no_masks


def test_collate_prepare_resize_and_errors(rgbd_ds):
    batch = collate([rgbd_ds[i] for i in range(3)])
    b = prepare_batch(batch, 128, sdf_points=25)
    assert b.rgb.shape == (3, 3, 128, 128) and b.depth.shape == (3, 1, 128, 128) and b.sdf_points.shape == (3, 25, 3)
    torch.testing.assert_close(project(b.joints_3d, b.K), b.joints_2d, atol=2e-3, rtol=0)  # K scaled with the image
    assert set(b.depth.unique().tolist()) <= set(batch["depth"].unique().tolist())  # nearest: no blended depths
    with pytest.raises(ValueError, match="no samples"):
        collate([])
    with pytest.raises(ValueError, match="rgb"):
        prepare_batch({"depth": batch["depth"]}, 64)
    with pytest.raises(ValueError, match=r"batch\['K'\] must have shape \(3, 3, 3\)"):
        prepare_batch({**batch, "K": batch["K"][:2]}, 64)


def test_rotation_augmentation_is_a_camera_roll(rgbd_ds):
    """A 90 degree rotation about a centred principal point is exactly rot90 of the image, and
    for any angle the labels stay consistent: projections of 3D joints are the rotated 2D joints,
    SDF values unchanged, depths unchanged."""
    b = prepare_batch(collate([rgbd_ds[i] for i in range(2)]), 64)
    c = b.K.clone()
    c[:, 0, 2] = c[:, 1, 2] = 31.5
    b.K = c
    r = rotate_batch(b, torch.full((2,), math.pi / 2))
    torch.testing.assert_close(r.rgb, torch.rot90(b.rgb, k=-1, dims=(2, 3)), atol=1e-5, rtol=0)
    torch.testing.assert_close(r.depth, torch.rot90(b.depth, k=-1, dims=(2, 3)))
    b2 = prepare_batch(collate([rgbd_ds[i] for i in range(2)]), 64)
    r2 = rotate_batch(b2, torch.tensor([0.3, -0.5]))
    torch.testing.assert_close(project(r2.joints_3d, r2.K), r2.joints_2d, atol=2e-3, rtol=0)
    torch.testing.assert_close(r2.joints_3d[..., 2], b2.joints_3d[..., 2])
    torch.testing.assert_close(r2.sdf_points.norm(dim=-1), b2.sdf_points.norm(dim=-1))
    assert set(r2.depth.unique().tolist()) <= set(b2.depth.unique().tolist())


def _train(preset: str, tmp_path, data, steps=2, **pipe):
    base = get_pipeline("rgbd-recon").preset(preset)
    cfg = dataclasses.replace(base, steps=steps, batch_size=2, device="cpu", out_dir=str(tmp_path), tensorboard=False,
                              progress=False, eval_every=0, checkpoint_every=0, log_every=1,
                              pipeline=base.pipeline.replace(**pipe))
    ev = torch.utils.data.Subset(data, [0, 1])
    return Trainer(cfg, lambda c: RGBDReconPipeline(c.pipeline, train_data=data, eval_data=ev), name="rgbd-recon")


@pytest.mark.parametrize("preset", ["cpu-tiny", "cpu", "paper"])
def test_two_step_training_of_every_preset(preset, tmp_path, rgbd_ds):
    res = _train(preset, tmp_path, rgbd_ds, sdf_points=64).fit()
    assert res.finished and res.step == 2
    assert set(LOSS_WEIGHTS) <= set(res.losses) and {"joint_err_cm", "corner_err_cm"} <= set(res.losses)
    assert all(np.isfinite(v) for v in res.losses.values())
    m = res.metrics
    assert m["samples"] == 2 and {"hand_joint_err_cm", "object_center_err_cm", "hand_vertex_err_cm", "occlusion_acc",
                                  "sdf_l1_cm"} <= set(m)
    assert all(np.isfinite(v) for v in m.values())
    # Each evaluation frame's errors are written beside the log, and average to the logged numbers.
    doc = json.loads((tmp_path / "eval" / "step_00000002.json").read_text())
    assert doc["samples"] == 2
    for k in ("hand_joint_err_cm", "hand_joint_err_rr_cm", "corner_err_cm", "object_center_err_cm", "joints2d_err_px",
              "hand_vertex_err_cm", "object_vertex_err_cm", "sdf_l1_cm"):
        assert np.mean(doc["per_sample"][k]) == pytest.approx(m[k], rel=1e-6), k


@pytest.mark.parametrize("variant", [dict(input_mode="rgb"), dict(input_mode="depth"), dict(input_mode="rgbd"),
                                     dict(use_pom=False, use_mam=False, use_scm=False), dict(interaction_warmup_steps=1),
                                     dict(occlusion_mask="pixel"), dict(occlusion_label="any", occlusion_mask_grad=True)])
def test_ablation_variants_train(variant, tmp_path, rgbd_ds):
    res = _train("cpu-tiny", tmp_path, rgbd_ds, **variant).fit()
    assert res.step == 2 and all(np.isfinite(v) for v in res.losses.values())
    assert ("occlusion" in res.losses) == (variant.get("input_mode", "rgbd_aff") == "rgbd_aff")
    assert ("sdf" in res.losses) == variant.get("use_scm", True)


def test_bf16_autocast_training(tmp_path, rgbd_ds):
    """--precision bf16 trains (the hand placement's Kabsch solves in float32 under autocast) and its
    first-step losses are those of float32 to bf16's precision."""
    res = {}
    for prec in ("fp32", "bf16"):
        t = _train("cpu-tiny", tmp_path / prec, rgbd_ds, steps=1, rotate_deg=0.0, color_jitter=0.0)
        t.cfg = dataclasses.replace(t.cfg, precision=prec)
        res[prec] = Trainer(t.cfg, lambda c: RGBDReconPipeline(c.pipeline, train_data=rgbd_ds), name="rgbd-recon").fit()
    assert res["bf16"].finished and all(np.isfinite(v) for v in res["bf16"].losses.values())
    for k in ("pose2d", "vertex", "sdf"):
        assert res["bf16"].losses[k] == pytest.approx(res["fp32"].losses[k], rel=0.05), k


def test_training_decreases_loss_determinism_and_exact_resume(tmp_path, rgbd_ds):
    """Same seed, same losses bit for bit; 2 + 2 steps with a resume equal 4 straight steps; on a
    fixed batch the loss falls."""
    a = _train("cpu-tiny", tmp_path / "a", rgbd_ds, steps=4, rotate_deg=0.0, color_jitter=0.0)
    ra = a.fit()
    b = _train("cpu-tiny", tmp_path / "b", rgbd_ds, steps=4, rotate_deg=0.0, color_jitter=0.0)
    rb = b.fit()
    assert ra.losses == rb.losses
    c_cfg = dataclasses.replace(b.cfg, out_dir=str(tmp_path / "c"), checkpoint_every=2)
    make = lambda c: RGBDReconPipeline(c.pipeline, train_data=rgbd_ds)  # noqa: E731
    Trainer(c_cfg, make, name="rgbd-recon").fit(stop_at=2)
    c = Trainer(dataclasses.replace(c_cfg, resume="last"), make, name="rgbd-recon")
    c.fit()
    sa, sc = load_checkpoint(ra.checkpoint)["modules"]["net"], load_checkpoint(c.last_checkpoint)["modules"]["net"]
    assert all(torch.equal(sa[k], sc[k]) for k in sa)

    p = RGBDReconPipeline(get_pipeline("rgbd-recon").preset("cpu-tiny").pipeline.replace(rotate_deg=0.0, color_jitter=0.0))
    batch = collate([rgbd_ds[i] for i in range(2)])
    opt = torch.optim.Adam(p.net.parameters(), 1e-3)
    totals = []
    for _ in range(6):
        torch.manual_seed(0)
        losses = p.training_step(batch, None)
        total = sum(losses.values())
        opt.zero_grad()
        total.backward()
        opt.step()
        totals.append(float(total.detach()))
    assert totals[-1] < 0.8 * totals[0], totals
