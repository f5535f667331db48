"""The sparse_view offline stage through the shared trainer: every preset trains 2 steps."""

import dataclasses

import pytest
import torch

from hoikit.pipelines.sparse_view import (
    PRESETS, RayTable, SparseViewConfig, SparseViewPipeline, load_scene, load_views, make_pipeline, render_views,
)
from hoikit.render.volume import camera_rays, ray_aabb
from hoikit.train import Trainer, get_pipeline, load_checkpoint


@pytest.fixture(scope="module")
def hand_data(synth_dataset):
    return synth_dataset("multiview", content="hand")


@pytest.fixture(scope="module")
def object_data(synth_dataset):
    return synth_dataset("multiview", content="object", num_objects=1)


def run(tmp_path, preset, data, steps=None, stop_at=None, resume="", sub="a", **pipe):
    e = get_pipeline("sparse_view")
    base = e.preset(preset)
    cfg = dataclasses.replace(base, out_dir=str(tmp_path / sub), tensorboard=False, progress=False, steps=steps or 2,
                              eval_every=0, checkpoint_every=0, resume=resume,
                              batch_size=min(base.batch_size, 32 if preset == "paper" else 64),
                              pipeline=base.pipeline.replace(**{"train_data": str(data), "eval_views": (1,), "image_size": 0, **pipe}))
    tr = Trainer(cfg, e.factory, name="sparse_view")
    return tr, tr.fit(stop_at=stop_at)


def test_registry_and_presets():
    e = get_pipeline("sparse_view")
    assert list(e.presets) == ["cpu-tiny", "cpu", "paper"] == list(PRESETS)
    paper = e.preset("paper").pipeline
    assert (paper.width, paper.depth, paper.colour_width, paper.colour_depth) == (256, 8, 256, 4)
    assert (paper.n_freq_v, paper.n_freq_r, paper.n_samples, paper.n_importance, paper.up_steps) == (10, 7, 64, 64, 4)
    assert paper.vgg_start == 90_000 and e.preset("cpu").pipeline.image_size == 96
    with pytest.raises(ValueError, match="no training data"):
        make_pipeline(e.preset("cpu-tiny"))
    with pytest.raises(ValueError, match="content"):
        SparseViewConfig(content="both")


@pytest.mark.parametrize("preset", ["cpu-tiny", "cpu", "paper"])
def test_two_steps_of_every_preset_on_hands(tmp_path, hand_data, preset):
    # the bigger presets skip the (slow) held-out renders; cpu-tiny evaluates
    tr, res = run(tmp_path, preset, hand_data, **({} if preset == "cpu-tiny" else {"eval_views": ()}))
    assert res.finished and res.step == 2
    assert {"rgb", "mask", "eikonal", "pose_reg", "vgg", "psnr_batch", "inv_s"} <= set(res.losses)
    assert all(torch.isfinite(torch.tensor(v)) for v in res.losses.values())
    assert res.losses["rgb"] > 0 and res.losses["mask"] > 0 and res.losses["eikonal"] >= 0
    if preset == "cpu-tiny":
        assert res.metrics.keys() >= {"psnr", "ssim", "psnr_fg"} and 5 < res.metrics["psnr"] < 60
    else:
        assert res.metrics == {}
    p = tr.pipeline
    assert p.poses.theta.abs().sum() > 0  # A.6: the per-sample pose offsets moved
    assert p.poses.T.abs().sum() == 0  # object offsets of a hand run stay unused


def test_object_model_trains_and_reloads(tmp_path, object_data):
    tr, res = run(tmp_path, "cpu-tiny", object_data)
    assert res.finished and tr.pipeline.content == "object" and res.metrics["psnr"] > 5
    assert tr.pipeline.poses.T.abs().sum() > 0 and tr.pipeline.poses.theta.abs().sum() == 0
    scene, cfg, extra = load_scene(res.checkpoint)
    assert extra["content"] == "object" and cfg.width == tr.pipeline.cfg.width
    p = tr.pipeline
    p.scene.eval()
    a = p.render_sample_view(0, 1)
    hp, op = p.pose_of(0)
    v = p.views
    b = render_views(scene, hp, op, v.K[0, 1], v.c2w[0, 1], *v.rgb.shape[-2:], n_samples=p.cfg.n_samples,
                     n_importance=p.cfg.n_importance, up_steps=p.cfg.up_steps, chunk=p.cfg.eval_chunk)
    torch.testing.assert_close(b.rgb, a.rgb)
    # a checkpoint written by a newer hoikit (a config field this version lacks) loads, with a warning
    import json

    ck = torch.load(res.checkpoint, weights_only=True)
    cfg_d = json.loads(ck["config"])
    cfg_d["pipeline"]["a_future_field"] = 1
    ck["config"] = json.dumps(cfg_d)
    torch.save(ck, tmp_path / "future.pt")
    with pytest.warns(UserWarning, match="a_future_field"):
        _, cfg2, _ = load_scene(tmp_path / "future.pt")
    assert cfg2 == cfg


def test_resume_is_exact(tmp_path, hand_data):
    _, full = run(tmp_path, "cpu-tiny", hand_data, sub="a")
    run(tmp_path, "cpu-tiny", hand_data, sub="b", stop_at=1)
    _, res = run(tmp_path, "cpu-tiny", hand_data, sub="b", resume="last")
    sa = load_checkpoint(full.checkpoint)["modules"]
    sb = load_checkpoint(res.checkpoint)["modules"]
    for m in sa:
        for k in sa[m]:
            assert torch.equal(sa[m][k], sb[m][k]), (m, k)


def test_density_baseline_and_vgg_warning(tmp_path, hand_data):
    with pytest.warns(UserWarning, match="VGG"):
        tr, res = run(tmp_path, "cpu-tiny", hand_data, density_hand=True, vgg_weight=0.1)
    assert res.finished and res.losses["eikonal"] == 0 and res.losses["vgg"] == 0
    assert type(tr.pipeline.scene.hand).__name__ == "DensityHandField"


def test_views_and_rays(hand_data):
    v = load_views(hand_data, samples=(0, 1), eval_views=(2,))
    assert v.content == "hand" and v.rgb.shape == (2, 3, 3, 64, 64) and v.train_views == (0, 1)
    assert v.theta.shape == (2, 36) and v.L.shape == (20,) and v.mask.max() == 1
    p = SparseViewPipeline(SparseViewConfig(eval_views=(2,), samples=(0, 1)), views=v)
    r = p.rays
    assert set(r.sample.tolist()) == {0, 1}
    # every masked pixel's ray is kept (the hand lies inside its box)
    assert r.mask.sum() == v.mask[:, :2].sum()
    with pytest.raises(ValueError, match="eval_views"):
        load_views(hand_data, eval_views=(0, 1, 2))
    with pytest.raises(ValueError, match="out of range"):
        load_views(hand_data, samples=(7,))


@pytest.fixture(scope="module")
def hoi_sequence(synth_dataset):
    """A hand-object sequence with the object-free twin of every view (3 views, 4 frames)."""
    return synth_dataset("sequence", num=4, paired=True)


def test_models_from_a_hand_object_store(tmp_path, hoi_sequence, synth_dataset):
    import numpy as np

    from hoikit.data import HOIDataset

    rec = HOIDataset(hoi_sequence)[1]
    # the hand: the object-free twin when the store has one
    v = load_views(hoi_sequence, samples=(1,), eval_views=(2,), content="hand")
    assert v.source == "hand_only" and v.ignore is None
    assert torch.equal(v.rgb[0], torch.as_tensor(np.asarray(rec.rgb_hand_only)).permute(0, 3, 1, 2).float() / 255)
    assert torch.equal(v.mask[0, :, 0], torch.as_tensor(np.asarray(rec.mask_hand_full)).float())
    # the HOI views instead: the object's pixels carry no evidence about the hand and are ignored
    h = load_views(hoi_sequence, samples=(1,), eval_views=(2,), content="hand", hand_images="hoi")
    assert h.source == "hoi" and torch.equal(h.mask[0, :, 0], torch.as_tensor(np.asarray(rec.mask_hand)).float())
    assert torch.equal(h.ignore[0, :, 0], torch.as_tensor(np.asarray(rec.mask_object)).float()) and h.ignore.sum() > 0
    # the object: the hand's pixels are ignored, and no training ray starts on one
    o = load_views(hoi_sequence, samples=(0, 1, 2), eval_views=(2,), content="object")
    assert o.source == "hoi" and o.obj_T.shape == (3, 3)
    po = SparseViewPipeline(SparseViewConfig(content="object", samples=(0, 1, 2), eval_views=(2,)), views=o)
    H, W = o.rgb.shape[-2:]
    plain = RayTable(dataclasses.replace(o, ignore=None), po._boxes())
    dropped = sum(int((o.ignore[s, vw, 0].reshape(-1) > 0)[ray_aabb(*camera_rays(o.K[s, vw], o.c2w[s, vw], H, W), po._boxes()[s])[2]].sum())
                  for s in range(3) for vw in o.train_views)
    assert dropped > 0 and len(po.rays) == len(plain) - dropped
    assert po.rays.mask.sum() == o.mask[:, list(o.train_views)].sum()  # every visible object pixel still trains
    # a 2-step training of each model on the store
    for content in ("hand", "object"):
        _, res = run(tmp_path, "cpu-tiny", hoi_sequence, sub=content, content=content, samples=(0, 1), eval_views=(2,))
        assert res.finished and 5 < res.metrics["psnr"] < 60
    with pytest.raises(ValueError, match="object-free twin"):
        load_views(synth_dataset("sequence", num=4), content="hand", hand_images="hand_only")
    with pytest.raises(ValueError, match="hand_images"):
        load_views(hoi_sequence, hand_images="twin")


def test_shipped_models_load_and_match_their_training_silhouettes(synth_dataset):
    """The shipped cpu hand model draws its training hand's silhouette (IoU > 0.8 on a held-out view)."""

    from hoikit.pipelines.sparse_view import read_pose
    from hoikit.data import HOIDataset
    from hoikit.pipelines.sparse_view import HOIScene, cam_to_world, load_scene, render_views
    from hoikit.pipelines.sparse_view.pipeline import SHIPPED

    assert set(SHIPPED) == {"hand", "object", "seq0-hand", "seq0-object"}
    hand, cfg, extra = load_scene("shipped:hand")
    _, _, extra_o = load_scene("shipped:object")
    assert extra["content"] == "hand" and extra_o["content"] == "object" and cfg.image_size == 96
    with pytest.raises(ValueError, match="no shipped sparse_view model"):
        load_scene("shipped:mug")
    # its training data: `hoikit data generate --preset multiview --num 2 --seed 0 --set image_size=96 --set content=hand`
    # (the hand is sample 0; views 1 and 5 were held out of training)
    root = synth_dataset("multiview", num=1, image_size=96, content="hand", num_views=8)
    s = HOIDataset(root)[0]
    hp, _, _ = read_pose(str(root), 0)
    v = 5
    c2w = cam_to_world(torch.as_tensor(s.cam_R[v:v + 1]).double(), torch.as_tensor(s.cam_t[v:v + 1]).double()).float()
    with torch.no_grad():
        r = render_views(HOIScene(hand.hand, None), hp, None, torch.as_tensor(s.K[v:v + 1]).float(), c2w, 96, 96)
    m = r.mask[0, 0].numpy() > 0.5
    g = s.mask_hand[v] > 0
    assert (m & g).sum() / (m | g).sum() > 0.8


@pytest.fixture(scope="module")
def seq0(tmp_path_factory):
    """The shipped seq0 models' data: ``hoikit data generate --preset sequence --num 16 --seed 0
    --set paired=true --set image_size=192`` (their training frames are the even ones)."""
    from hoikit.data.synth.generate import generate

    out = tmp_path_factory.mktemp("seq0")
    generate(out, 16, preset="sequence", seed=0, progress=False, paired=True, image_size=192)
    return out


def test_shipped_sequence_models_fit_an_unseen_frame(seq0):
    """The online stage of Qu et al. (ICCV 2023) with the shipped neural models: on frame 3 (not trained on) they draw
    the hand where it is, and fitting them from a noisy start recovers the object pose."""
    from hoikit.data import HOIDataset
    from hoikit.hand.kinematics import joints_to_params
    from hoikit.pipelines.sparse_view import (
        FitConfig, HandPose, HOIScene, fit_frame, load_frame, noisy_init, pose_errors, split_views,
    )
    from hoikit.pipelines.sparse_view.fit_init import bone_lengths

    hand, _, eh = load_scene("shipped:seq0-hand")
    obj, _, eo = load_scene("shipped:seq0-object")
    assert eh["content"] == "hand" and eo["content"] == "object"
    scene = HOIScene(hand=hand.hand, obj=obj.obj)
    frame = load_frame(seq0, 3)
    fitv, held = split_views(frame.views, 3)
    gt = frame.gt
    # the hand at its true pose, seen from a held-out view: the silhouette of the object-free twin
    theta, _ = joints_to_params(gt.joints[None].double())
    hp = HandPose(theta[0].float(), bone_lengths(gt.joints).float())
    # (at half resolution to keep the test short: K scaled about pixel centres, the mask 2x2-pooled)
    v = held.view_ids[0]
    K = held.K[:1].clone()
    K[:, :2, :2] /= 2
    K[:, :2, 2] = (K[:, :2, 2] + 0.5) / 2 - 0.5
    H, W = (s // 2 for s in held.image_size)
    with torch.no_grad():
        r = render_views(HOIScene(hand.hand, None), hp, None, K, held.cam_to_world()[:1], H, W)
    m = r.mask[0, 0] > 0.5
    g = torch.nn.functional.avg_pool2d(torch.as_tensor(HOIDataset(seq0)[3].mask_hand_full[v] > 0).float()[None], 2)[0] > 0.5
    assert (m & g).sum() / (m | g).sum() > 0.7
    # fitting from 8 mm joint noise, 10 degrees and 10 mm of object error
    h0, o0 = noisy_init(gt, 8.0, 10.0, 10.0, seed=0)
    res = fit_frame(scene, fitv, h0, o0, FitConfig(iterations=15, rays_per_step=256))
    before, after = pose_errors(h0.joints(), o0, gt), pose_errors(res.joints, res.object_pose, gt)
    assert before["object_vertex_mm"] > 12 and after["object_vertex_mm"] < 0.6 * before["object_vertex_mm"]
    assert after["hand_mpjpe_mm"] < before["hand_mpjpe_mm"]


def test_load_scene_names_a_file_that_is_no_checkpoint(tmp_path):
    (tmp_path / "notes.pt").write_text("hello")
    with pytest.raises(ValueError, match=r"notes\.pt is not a readable checkpoint \(5 bytes; KeyError"):
        load_scene(tmp_path / "notes.pt")
    torch.save({"modules": {}}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match=r"not a checkpoint of the sparse_view pipeline"):
        load_scene(tmp_path / "other.pt")
    torch.save({"modules": {"scene": {}}, "config": "{"}, tmp_path / "noconfig.pt")
    with pytest.raises(ValueError, match="holds no readable config"):
        load_scene(tmp_path / "noconfig.pt")
