import dataclasses

import numpy as np
import pytest
import torch

from hoikit.pipelines.da_pose import (
    CPU_JOINT_STEPS, CPU_OCCLUDE_STEPS, CPU_STEPS, PRESETS, REFINEMENTS, DAPoseConfig, DAPosePipeline, RandomHOIDataset, collate, make_pipeline, prepare_batch, resolve_dataset,
)
from hoikit.train import Trainer, get_pipeline, load_checkpoint

from .helpers import JOINT_LOSSES, ctx


def test_registry_finds_presets():
    e = get_pipeline("da_pose")
    assert list(e.presets) == ["cpu-tiny", "cpu", "cpu-occlude", "cpu-joint", "paper"] == list(PRESETS)
    sizes = {k: e.preset(k).pipeline.image_size for k in e.presets}
    assert sizes == {"cpu-tiny": 64, "cpu": 128, "cpu-occlude": 128, "cpu-joint": 128, "paper": 256}
    # cpu-occlude continues a cpu run and cpu-joint a cpu-occlude run: the same network; the
    # warm-up phase lasts through cpu-occlude, the joint phase follows right after it
    cpu, occ, joint = e.preset("cpu"), e.preset("cpu-occlude"), e.preset("cpu-joint")
    assert cpu.steps == cpu.pipeline.pretrain_steps == CPU_STEPS and cpu.pipeline.occluder_prob == 0
    assert occ.pipeline == cpu.pipeline.replace(pretrain_steps=CPU_OCCLUDE_STEPS, occluder_prob=0.5, w_pos3d_aligned=0.05,
                                                **REFINEMENTS["lm-fingers"])
    assert occ.steps == occ.pipeline.pretrain_steps == joint.pipeline.pretrain_steps == CPU_OCCLUDE_STEPS > CPU_STEPS
    assert joint.pipeline == occ.pipeline.replace(balanced_batches=True)
    assert joint.steps == CPU_JOINT_STEPS > occ.steps
    tiny = e.preset("cpu-tiny")
    assert tiny.steps == 2 and isinstance(make_pipeline(tiny), DAPosePipeline)
    p = make_pipeline(tiny)
    assert [ph.name for ph in p.phases()] == ["pretrain", "joint"] and set(p.optimizers()) == {"generator", "discriminator"}


@pytest.mark.parametrize("preset", ["cpu-tiny", "cpu", "cpu-occlude", "cpu-joint", "paper"])
def test_two_step_training_of_every_preset(preset, tmp_path, synth_dataset):
    """Every preset's network and losses through the shared trainer at its own image size: a warm-up
    step, then a joint step (the warm-up shortened to 1 step; batch 2; the occluders, where a preset
    pastes them, cut from a generated HOI folder)."""
    base = get_pipeline("da_pose").preset(preset)
    S = base.pipeline.image_size
    data = RandomHOIDataset(4, S, seed=5)
    occ = dict(occluder_data=str(synth_dataset("hoi", image_size=S))) if base.pipeline.occluder_prob > 0 else {}
    cfg = dataclasses.replace(base, steps=2, batch_size=2, device="cpu", out_dir=str(tmp_path), tensorboard=False,
                              progress=False, eval_every=0, checkpoint_every=0, log_every=1, warmup_steps=0,
                              pipeline=base.pipeline.replace(pretrain_steps=1, refine_steps=1, balanced_batches=False, **occ))
    res = Trainer(cfg, lambda c: DAPosePipeline(c.pipeline, train_data=data, eval_data=data), name="da_pose").fit()
    assert res.finished and res.step == 2
    assert {"heat", "pos", "img_adv", "img_l1", "d"} <= set(res.losses)
    assert all(np.isfinite(v) for v in res.losses.values())


def test_two_step_training_and_exact_resume(tmp_path, tiny_data):
    """cpu-tiny through the shared trainer: a warm-up step then a joint step (both optimisers);
    1 + 1 steps with a resume equal 2 straight steps bit for bit."""
    preset = get_pipeline("da_pose").preset("cpu-tiny")
    cfg = dataclasses.replace(preset, out_dir=str(tmp_path / "a"), tensorboard=False,
                              pipeline=preset.pipeline.replace(refine_steps=2))
    a = Trainer(cfg, lambda c: DAPosePipeline(c.pipeline, train_data=tiny_data, eval_data=tiny_data), name="da_pose")
    res = a.fit()
    assert res.finished and res.step == 2
    assert {"heat", "pos", "prior", "img_adv", "img_l1", "d", "d1_fake"} <= set(res.losses)
    assert all(np.isfinite(v) for v in res.losses.values())
    assert {"mpjpe_mm", "mpjpe_mm_norefine", "mpjpe_mm_init", "auc_20_50", "err2d_px"} <= set(res.metrics)
    assert res.metrics["labelled"] == 8  # evaluation uses every sample's labels, HOI included

    b_cfg = dataclasses.replace(cfg, out_dir=str(tmp_path / "b"))
    make = lambda c: DAPosePipeline(c.pipeline, train_data=tiny_data)  # noqa: E731
    Trainer(b_cfg, make, name="da_pose").fit(stop_at=1)
    b = Trainer(dataclasses.replace(b_cfg, resume="last"), make, name="da_pose")
    b.fit()
    sa = load_checkpoint(res.checkpoint)["modules"]
    sb = load_checkpoint(b.last_checkpoint)["modules"]
    for m in sa:
        for k in sa[m]:
            assert torch.equal(sa[m][k], sb[m][k]), (m, k)


def test_silhouette_loss_is_optimised_in_the_joint_phase_only(tiny_batch):
    """With w_silhouette the joint phase's generator step returns ``sil`` (and its two terms as
    diagnostics); the warm-up does not; with the default weight 0 no ``sil`` at all."""
    pl = DAPosePipeline(DAPoseConfig(w_silhouette=2.0))
    joint = pl.training_step(tiny_batch, ctx(losses=JOINT_LOSSES + ("sil",)))
    assert joint["sil"] > 0 and {"sil_iou_loss", "sil_outside"} <= set(joint)
    assert joint["sil"].item() == pytest.approx(2.0 * (joint["sil_iou_loss"] + joint["sil_outside"]).item(), rel=1e-6)
    warm = pl.training_step(tiny_batch, ctx(phase="pretrain", losses=("heat", "pos")))
    assert "sil" not in warm
    assert "sil" not in DAPosePipeline(DAPoseConfig()).training_step(tiny_batch, ctx())


def test_twin_term_runs_under_bf16_autocast(tiny_batch):
    """The twin labels come out of g_FPE in bfloat16 under autocast (the trainer's --precision bf16):
    they are stored in the batch's float32 and give the same term as float32 up to bf16 rounding."""
    torch.manual_seed(0)
    pl = DAPosePipeline(DAPoseConfig(w_twin=1.0))
    losses = JOINT_LOSSES + ("twin",)
    ref = pl.training_step(tiny_batch, ctx(losses=losses))["twin"].item()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = pl.training_step(tiny_batch, ctx(losses=losses))["twin"]
    assert torch.isfinite(out) and out.item() == pytest.approx(ref, rel=0.1)


def test_twin_term_labels_x_with_the_model_on_its_twin(tiny_batch):
    """With w_twin the joint phase returns ``twin``: exactly the model's own disagreement between a
    paired sample's HOI image and its twin. A twin equal to its HOI image costs nothing; a real twin
    costs something and trains g_FPE; the warm-up and the default weight 0 have no such term."""
    torch.manual_seed(0)
    pl = DAPosePipeline(DAPoseConfig(w_twin=2.0))
    losses = JOINT_LOSSES + ("twin",)
    paired = tiny_batch["domain"] == 2
    same = dict(tiny_batch, rgb_hand_only=torch.where(paired[:, None, None, None], tiny_batch["rgb"], tiny_batch["rgb_hand_only"]))
    assert pl.training_step(same, ctx(losses=losses))["twin"].item() == pytest.approx(0.0, abs=1e-8)
    out = pl.training_step(tiny_batch, ctx(losses=losses))
    assert out["twin"] > 0
    pl.net.zero_grad()
    out["twin"].backward()
    g = [p.grad for p in pl.net.fpe.parameters() if p.grad is not None]
    assert g and any(torch.count_nonzero(x) > 0 for x in g)
    assert "twin" not in pl.training_step(tiny_batch, ctx(phase="pretrain", losses=("heat", "pos")))
    assert "twin" not in DAPosePipeline(DAPoseConfig()).training_step(tiny_batch, ctx())
    with pytest.raises(ValueError, match="w_twin"):
        DAPoseConfig(w_twin=-1.0)


def test_resolve_dataset_and_collate_conversions(tiny_data):
    cfg = DAPoseConfig()
    ds = resolve_dataset("random:3", cfg)
    assert len(ds) == 3 and resolve_dataset("", cfg) is None and resolve_dataset(tiny_data, cfg) is tiny_data
    with pytest.raises(ValueError, match="random:N"):
        resolve_dataset("random:x", cfg)
    # numpy HWC uint8 images, (H, W) masks, a domain name, a missing rgb_hand_only and joints_3d
    s0 = {"rgb": (np.random.rand(64, 64, 3) * 255).astype(np.uint8), "mask_hand": np.ones((64, 64), np.uint8),
          "mask_object": np.zeros((64, 64), np.uint8), "K": tiny_data[0]["K"].numpy(),
          "joints_2d": tiny_data[0]["joints_2d"].numpy(), "domain": "hand", "source": "test"}
    s1 = dict(tiny_data[2])
    b = collate([s0, s1])
    assert b["rgb"].shape == (2, 3, 64, 64) and b["rgb"].dtype == torch.float32 and b["rgb"].max() <= 1
    assert b["mask_hand"].shape == (2, 1, 64, 64) and b["domain"].tolist() == [0, 2]
    assert b["has_joints_3d"].tolist() == [False, True] and "source" not in b
    assert b["rgb_hand_only"][0].abs().sum() == 0
    pb = prepare_batch(b, 64)
    assert pb.pose.tolist() == [True, False] and pb.pose3d.tolist() == [False, False]


def test_balanced_domains_pair_every_labelled_sample_with_a_weak_one():
    from hoikit.pipelines.da_pose.data import BalancedDomains

    lab, weak = list(range(4)), list(range(100, 106))
    ds = BalancedDomains(lab, weak)
    assert len(ds) == 12  # lcm(4, 6): each labelled sample 3 times, each weak one twice
    items = [ds[i] for i in range(len(ds))]
    assert sorted(a for a, _ in items) == sorted(lab * 3) and sorted(w for _, w in items) == sorted(weak * 2)
    assert len({tuple(p) for p in items}) == 12  # no pair repeats
    assert ds[-1] == ds[11]
    with pytest.raises(IndexError):
        ds[12]
    odd = BalancedDomains(list(range(11)), list(range(100, 113)))  # lcm 143 > 8 * 13: the longer set's length
    assert len(odd) == 13 and odd[12] == [1, 112]
    with pytest.raises(ValueError, match="balanced batches need labelled and weak"):
        BalancedDomains([], weak)
    # collate flattens the pairs: a batch of 2 items is 4 samples, labelled then weak per item
    cfg = DAPoseConfig()
    bd = resolve_dataset("random:4", cfg, balanced=True)
    assert isinstance(bd, BalancedDomains) and len(bd) == 4
    b = prepare_batch(collate([bd[0], bd[1]]), 64)
    assert b.domain.tolist()[0::2] == [0, 0] and all(d in (1, 2) for d in b.domain.tolist()[1::2])
    assert b.pose.tolist() == [True, False, True, False]


def test_warm_up_step_drops_unlabelled_samples_without_changing_the_losses(tiny_batch):
    """In the warm-up only labelled samples carry L_Heat / L_Pos: the step on a mixed batch equals,
    to float rounding, the step on its labelled samples alone (group norm is per sample)."""
    from types import SimpleNamespace

    torch.manual_seed(0)
    p = DAPosePipeline(DAPoseConfig())
    ctx = SimpleNamespace(step=1, epoch=0, phase="pretrain", optimizer="generator", losses=("heat", "pos"))
    seen, forward = [], p.net.forward
    p.net.forward = lambda rgb, *a, **k: seen.append(rgb.shape[0]) or forward(rgb, *a, **k)
    mixed = p.training_step(tiny_batch, ctx)
    keep = tiny_batch["domain"] == 0
    assert seen == [int(keep.sum())] == [2]  # the 4 HOI / paired samples never ran
    only = p.training_step({k: v[keep] for k, v in tiny_batch.items()}, ctx)
    for k in ("heat", "pos", "mpjpe_mm"):
        assert torch.allclose(mixed[k], only[k], rtol=1e-5, atol=1e-6), k
    assert mixed["heat"] > 0 and mixed["pos"] > 0
