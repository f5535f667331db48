"""da_pose on the data engine's folders: Table 2's three domains, and 2 training steps on them."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from hoikit.pipelines.da_pose import DAPosePipeline, collate, prepare_batch
from hoikit.pipelines.da_pose.data import DomainDataset, mixed_dataset, parse_data_spec
from hoikit.train import Trainer, get_pipeline


@pytest.fixture(scope="module")
def folders(synth_dataset):
    return {"hand": synth_dataset("hand-only"), "hoi": synth_dataset("hoi"), "paired": synth_dataset("paired")}


def test_domains_load_what_table_2_lists(folders):
    for dom, path in folders.items():
        ds = DomainDataset(path, None, 64)
        assert ds.domain == dom  # inferred from the folder's preset
        s = ds[0]
        assert {"rgb", "K", "mask_hand"} <= set(s) and s["has_pose"]
        assert ("mask_object" in s) == (dom != "hand") and ("rgb_hand_only" in s) == (dom == "paired")
    spec = ",".join(f"{k}={v}" for k, v in folders.items())
    assert [d for d, _ in parse_data_spec(spec)] == ["hand", "hoi", "paired"]
    mix = mixed_dataset(spec, 64)
    b = prepare_batch(collate([mix[i] for i in range(len(mix))]), 64)
    dom = b.domain.tolist()
    assert dom == [0] * 3 + [1] * 3 + [2] * 3
    # pose labels supervise the hand-only domain only; the others bring masks and the paired twin
    assert b.pose.tolist() == [True] * 3 + [False] * 6
    assert b.has_target.tolist() == [True] * 3 + [False] * 3 + [True] * 3
    assert b.has_hoi.tolist() == [False] * 3 + [True] * 6
    # the paired target is the hand-only twin on black: zero outside the full hand mask
    paired = b.hand_target[6:]
    full = torch.stack([torch.from_numpy(mix[i]["mask_hand_full"]) for i in range(6, 9)]).float()[:, None]
    assert (paired * (1 - full)).abs().max() == 0 and paired.abs().sum() > 0
    # the labels are consistent with the camera: joints_3d projects to joints_2d
    j = b.joints_3d[:3] @ b.K[:3].transpose(1, 2)
    assert torch.allclose(j[..., :2] / j[..., 2:], b.joints_2d[:3], atol=1e-3)


def test_wrong_size_and_missing_fields_are_named(folders, synth_dataset):
    with pytest.raises(ValueError, match="holds 64x64 images but the model takes 128x128"):
        DomainDataset(folders["hand"], "hand", 128)
    with pytest.raises(ValueError, match="lacks .*rgb_hand_only.*--preset paired"):
        DomainDataset(folders["hoi"], "paired", 64)
    with pytest.raises(ValueError, match="unknown domain"):
        parse_data_spec("hands=/x")


def test_two_steps_on_generated_data(tmp_path, folders):
    preset = get_pipeline("da_pose").preset("cpu-tiny")
    spec = ",".join(f"{k}={v}" for k, v in folders.items())
    pc = preset.pipeline.replace(train_data=spec, eval_data=f"hoi={folders['hoi']}", refine_steps=2)
    cfg = dataclasses.replace(preset, out_dir=str(tmp_path), tensorboard=False, pipeline=pc)
    res = Trainer(cfg, lambda c: DAPosePipeline(c.pipeline), name="da_pose").fit()
    assert res.finished and res.step == 2
    assert all(np.isfinite(v) for v in res.losses.values())
    assert res.metrics["labelled"] == 3 and 0 < res.metrics["mpjpe_mm"] < 1000
    per = json.loads((tmp_path / "eval" / "step_00000002.json").read_text())["per_sample"]
    for k in ("mpjpe_mm", "mpjpe_mm_norefine", "mpjpe_mm_init", "mpjpe_root_mm"):
        assert len(per[k]) == 3 and np.mean(per[k]) == pytest.approx(res.metrics[k], rel=1e-5), k


def test_training_on_a_converted_real_dataset(tmp_path, folders):
    """A converted RHD store (320x320, source 'rhd'): the hand domain is inferred, every sample is
    cropped around its joints to the model's size with its K, and 2 training steps run on it."""
    from hoikit.data.adapters import convert
    from hoikit.geometry.camera import project
    from tests.data.adapters.test_rhd import write_rhd

    root = tmp_path / "RHD_published_v2"
    write_rhd(root, ids=(0, 1, 2))
    conv = tmp_path / "rhd_store"
    convert("rhd", root, "evaluation", conv, options={"depth": False}, progress=False)
    ds = DomainDataset(conv, None, 64)
    assert ds.domain == "hand"
    s = ds[1]
    assert s["rgb"].shape == (64, 64, 3) and s["mask_hand"].shape == (64, 64) and "K_full" not in s
    uv = project(torch.from_numpy(s["joints_3d"][None]).double(), torch.from_numpy(s["K"][None]).double())[0]
    assert torch.allclose(uv, torch.from_numpy(s["joints_2d"]).double(), atol=1e-3)
    preset = get_pipeline("da_pose").preset("cpu-tiny")
    pc = preset.pipeline.replace(train_data=f"hand={conv},hoi={folders['hoi']}", refine_steps=2)
    cfg = dataclasses.replace(preset, out_dir=str(tmp_path / "run"), tensorboard=False, pipeline=pc)
    res = Trainer(cfg, lambda c: DAPosePipeline(c.pipeline), name="da_pose").fit()
    assert res.finished and res.step == 2 and all(np.isfinite(v) for v in res.losses.values())


def test_two_balanced_steps_on_generated_data(tmp_path, folders):
    """balanced_batches: a batch of 2 items is 2 hand-only and 2 HOI / paired samples; a missing
    weak domain is named."""
    from hoikit.pipelines.da_pose.data import BalancedDomains, balanced_dataset

    spec = ",".join(f"{k}={v}" for k, v in folders.items())
    ds = balanced_dataset(spec, 64)
    assert isinstance(ds, BalancedDomains) and len(ds) == 6  # lcm(3 hand, 6 hoi + paired)
    assert [s["domain"] for s in ds[5]] == [0, 2] and ds[5][0]["has_pose"]
    with pytest.raises(ValueError, match="need a hand-only folder and an HOI or paired folder"):
        balanced_dataset(f"hand={folders['hand']}", 64)
    preset = get_pipeline("da_pose").preset("cpu-tiny")
    pc = preset.pipeline.replace(train_data=spec, balanced_batches=True, refine_steps=2)
    cfg = dataclasses.replace(preset, batch_size=2, out_dir=str(tmp_path), tensorboard=False, pipeline=pc)
    res = Trainer(cfg, lambda c: DAPosePipeline(c.pipeline), name="da_pose").fit()
    assert res.finished and res.step == 2 and all(np.isfinite(v) for v in res.losses.values())


def test_fitted_camera_prior_puts_the_anchor_at_the_true_depth(folders):
    """With hand_extent_m = implied_hand_extent of a sample, p = 0 places that sample's anchor joint
    (middle MCP) exactly at its labelled depth; the fit over a folder is the median of those."""
    from hoikit.pipelines.da_pose import PRESETS, DAPoseNet, fit_hand_extent, implied_hand_extent
    from hoikit.pipelines.da_pose.model import ANCHOR_JOINT

    ds = DomainDataset(folders["hand"], "hand", 64)
    cfg = PRESETS["cpu-tiny"]["pipeline"].replace()
    per = []
    for i in range(len(ds)):
        s = ds[i]
        K = torch.as_tensor(s["K"], dtype=torch.float32).reshape(1, 3, 3)
        z = float(s["joints_3d"][ANCHOR_JOINT, 2])
        e = float(implied_hand_extent([z], [float(K[0, 0, 0])], 64, cfg.crop_fill)[0])
        net = DAPoseNet(cfg.replace(hand_extent_m=e))
        m = net.hme.decode(torch.zeros(1, net.hme.layout.dim), K, 64)
        assert float(m.joints[0, ANCHOR_JOINT, 2]) == pytest.approx(z, rel=1e-5)
        per.append(e)
    assert fit_hand_extent(ds, cfg.crop_fill, 64) == pytest.approx(float(np.median(per)), rel=1e-9)
    # log-normal depths around a known extent: the median recovers it, the mean would not
    g = torch.Generator().manual_seed(0)
    f = 100.0 + 200.0 * torch.rand(4001, generator=g, dtype=torch.float64)
    z = f * 0.17 / (0.75 * 128) * torch.exp(0.4 * torch.randn(4001, generator=g, dtype=torch.float64))
    ext = implied_hand_extent(z, f, 128, 0.75)
    assert float(ext.median()) == pytest.approx(0.17, rel=0.03) and float(ext.mean()) > 0.17 * 1.05
    with pytest.raises(ValueError, match="finite and > 0"):
        implied_hand_extent([0.4, -0.1], [200.0, 200.0], 128, 0.75)
    with pytest.raises(ValueError, match="hand= folder"):
        fit_hand_extent([{"K": np.eye(3), "has_pose": False}], 0.75, 64)
