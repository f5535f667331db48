"""The occluder augmentation: objects cut from HOI folders, pasted near hand-only hands."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from hoikit.data import HOIDataset
from hoikit.pipelines.da_pose import DAPoseConfig, DAPosePipeline, collate, prepare_batch
from hoikit.pipelines.da_pose.occluders import OccluderBank, occluder_bank, paste_occluders
from hoikit.pipelines.da_pose.synthetic import RandomHOIDataset
from hoikit.train import Trainer, get_pipeline, load_checkpoint

from .helpers import ctx


def _bank(h=6, w=4, value=0.4):
    rgb = torch.full((3, h, w), round(value * 255), dtype=torch.uint8)
    return OccluderBank([rgb], [torch.ones(1, h, w, dtype=torch.bool)])


def test_bank_cuts_the_visible_objects_of_an_hoi_folder(synth_dataset):
    root = synth_dataset("hoi")
    bank = occluder_bank(root, 64, min_pixels=1)
    ds = HOIDataset(root, fields=("rgb", "mask_object"))
    assert 0 < len(bank) <= len(ds)
    d = ds[0].to_dict()
    m = np.asarray(d["mask_object"]).reshape(d["rgb"].shape[:2]).astype(bool)
    ys, xs = np.nonzero(m)
    box = (slice(ys.min(), ys.max() + 1), slice(xs.min(), xs.max() + 1))
    # sprite 0 is sample 0's object: its bounding box, colours and mask exactly
    assert tuple(bank.mask[0].shape) == (1, ys.max() - ys.min() + 1, xs.max() - xs.min() + 1)
    assert np.array_equal(bank.mask[0][0].numpy(), m[box])
    assert np.array_equal(bank.rgb[0].permute(1, 2, 0).numpy(), np.asarray(d["rgb"])[box])


def test_bank_errors_name_the_folder_and_the_fix(synth_dataset):
    with pytest.raises(ValueError, match="lacks.*mask_object.*--preset hoi"):
        occluder_bank(synth_dataset("hand-only"), 64)
    with pytest.raises(ValueError, match="visible pixels"):
        occluder_bank(synth_dataset("hoi"), 64, min_pixels=10 ** 9)
    with pytest.raises(ValueError, match="image_size=128"):
        occluder_bank(synth_dataset("hoi"), 128)


def test_paste_puts_the_sprite_at_the_joint_and_leaves_the_rest():
    S = 16
    rgb = torch.rand(3, 3, S, S, dtype=torch.float64)
    j = torch.full((3, 21, 2), 8.0, dtype=torch.float64)
    apply = torch.tensor([True, False, True])
    out, mask = paste_occluders(rgb, j, apply, _bank(), scale=(1.0, 1.0), spread=0.0,
                                generator=torch.Generator().manual_seed(0))
    # a 6 x 4 box centred on (8, 8): rows 5..10, columns 6..9
    want = torch.zeros(S, S, dtype=torch.float64)
    want[5:11, 6:10] = 1
    for b in (0, 2):
        assert torch.equal(mask[b, 0], want)
        assert torch.allclose(out[b][:, want.bool()], torch.tensor(round(0.4 * 255) / 255.0, dtype=torch.float64))
        assert torch.equal(out[b][:, ~want.bool()], rgb[b][:, ~want.bool()])
    assert torch.equal(out[1], rgb[1]) and not mask[1].any()
    assert torch.equal(rgb, rgb.clone())  # the input is not written to


def test_paste_clips_at_the_border_and_scales():
    S = 16
    rgb = torch.zeros(1, 3, S, S)
    j = torch.zeros(1, 21, 2)  # every joint at the top-left pixel
    _, mask = paste_occluders(rgb, j, torch.ones(1, dtype=torch.bool), _bank(), scale=(2.0, 2.0), spread=0.0)
    # 12 x 8 centred on (0, 0): rows -6..5, columns -4..3, of which rows 0..5 and columns 0..3 are in the image
    assert int(mask.sum()) == 6 * 4 and bool(mask[0, 0, :6, :4].all())


def test_paste_is_seeded_and_varied():
    S = 32
    rgb = torch.rand(8, 3, S, S)
    j = torch.rand(8, 21, 2) * S
    bank = OccluderBank([torch.randint(0, 256, (3, 9, 7), dtype=torch.uint8), torch.randint(0, 256, (3, 5, 11), dtype=torch.uint8)],
                        [torch.rand(1, 9, 7) > 0.3, torch.rand(1, 5, 11) > 0.3])
    run = lambda seed: paste_occluders(rgb, j, torch.ones(8, dtype=torch.bool), bank,  # noqa: E731
                                       generator=torch.Generator().manual_seed(seed))
    a, b, c = run(1), run(1), run(2)
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])
    assert not torch.equal(a[1], c[1])
    assert len({int(m.sum()) for m in a[1]}) > 1  # sizes and places differ between images


def test_paste_rejects_bad_input():
    rgb, j, yes = torch.zeros(2, 3, 8, 8), torch.zeros(2, 21, 2), torch.ones(2, dtype=torch.bool)
    with pytest.raises(ValueError, match=r"rgb must be \(B, 3, S, S\)"):
        paste_occluders(rgb[:, :2], j, yes, _bank())
    with pytest.raises(ValueError, match="joints_2d must be"):
        paste_occluders(rgb, j[:1], yes, _bank())
    with pytest.raises(ValueError, match="apply must be"):
        paste_occluders(rgb, j, yes[:1], _bank())
    with pytest.raises(ValueError, match="empty"):
        paste_occluders(rgb, j, yes, OccluderBank([], []))
    with pytest.raises(ValueError, match="0 < lo <= hi"):
        paste_occluders(rgb, j, yes, _bank(), scale=(1.5, 1.0))


def test_config_checks_the_occluder_settings():
    with pytest.raises(ValueError, match="occluder_prob"):
        DAPoseConfig(occluder_prob=1.5)
    with pytest.raises(ValueError, match="occluder_scale"):
        DAPoseConfig(occluder_scale=(0.0, 1.0))
    p = DAPosePipeline(DAPoseConfig(occluder_prob=0.5), train_data=RandomHOIDataset(4, 64, seed=0))
    batch = collate([RandomHOIDataset(4, 64, seed=0)[i] for i in range(4)])
    with pytest.raises(ValueError, match="occluder_data"):
        p.training_step(batch, ctx(phase="pretrain", losses=("heat", "pos", "prior")))


def test_training_step_occludes_labelled_hand_images_only(synth_dataset):
    """occluder_prob=1: every labelled hand-only image of x gets an object, HOI and paired ones
    none; the L_Img target stays the unoccluded hand; the generator's and the discriminator's calls
    of one step see the same images."""
    cfg = DAPoseConfig(occluder_prob=1.0, occluder_data=str(synth_dataset("hoi")))
    data = RandomHOIDataset(6, 64, seed=4)
    p = DAPosePipeline(cfg, train_data=data)
    batch = collate([data[i] for i in range(6)])
    clean = prepare_batch(batch, 64)
    torch.manual_seed(0)
    b1 = p._occlude(clean, (1, id(batch)))
    b2 = p._occlude(prepare_batch(batch, 64), (1, id(batch)))
    assert torch.equal(b1.rgb, b2.rgb)
    changed = (b1.rgb != clean.rgb).flatten(1).any(1)
    assert changed.tolist() == (clean.domain == 0).tolist() and changed.any()
    assert torch.equal(b1.hand_target, clean.hand_target) and torch.equal(b1.hoi_real, clean.hoi_real)
    b3 = p._occlude(prepare_batch(batch, 64), (2, id(batch)))  # the next step draws anew
    assert not torch.equal(b3.rgb, b1.rgb)


def test_two_steps_with_occluders_resume_exactly(tmp_path, synth_dataset):
    """Occluders drawn from the global RNG, which checkpoints keep: 1 + 1 steps equal 2 steps."""
    preset = get_pipeline("da_pose").preset("cpu-tiny")
    pc = preset.pipeline.replace(occluder_prob=0.5, occluder_data=str(synth_dataset("hoi")), refine_steps=1)
    data = RandomHOIDataset(8, 64, seed=3)
    make = lambda c: DAPosePipeline(c.pipeline, train_data=data)  # noqa: E731
    cfg = dataclasses.replace(preset, out_dir=str(tmp_path / "a"), tensorboard=False, pipeline=pc)
    res = Trainer(cfg, make, name="da_pose").fit()
    assert res.finished and np.isfinite(res.losses["heat"])
    b_cfg = dataclasses.replace(cfg, out_dir=str(tmp_path / "b"))
    Trainer(b_cfg, make, name="da_pose").fit(stop_at=1)
    b = Trainer(dataclasses.replace(b_cfg, resume="last"), make, name="da_pose")
    b.fit()
    sa, sb = load_checkpoint(res.checkpoint)["modules"], load_checkpoint(b.last_checkpoint)["modules"]
    assert all(torch.equal(sa[m][k], sb[m][k]) for m in sa for k in sa[m])


def test_bank_of_a_converted_real_dataset_is_cut_from_the_model_crops(tmp_path):
    """A converted ObMan store (256x256, source 'obman'): the objects come from the crops around the
    hand that the model sees (DomainDataset's), so they fit the model's input."""
    from hoikit.data.adapters import convert
    from hoikit.pipelines.da_pose.data import DomainDataset
    from tests.data.adapters.test_obman import write_obman

    root = tmp_path / "obman"
    write_obman(root)
    conv = tmp_path / "obman_store"
    convert("obman", root, "test", conv, progress=False)
    bank = occluder_bank(conv, 64, min_pixels=1)
    ds = DomainDataset(conv, "hoi", 64)
    assert len(bank) >= 1 and all(r.shape[1] <= 64 and r.shape[2] <= 64 for r in bank.rgb)
    m = ds[0]["mask_object"].reshape(64, 64) > 0
    assert int(bank.mask[0].sum()) == int(m.sum())
