"""The config dataclass, its field docs and overrides; the learning-rate schedule; the registry."""

import dataclasses
import math

import pytest

from hoikit.train import (TrainConfig, apply_overrides, config_to_dict, field_docs, get_pipeline, list_pipelines,
                          lr_factor, register_pipeline, resolve_config, unregister_pipeline)
from hoikit.train.config import flatten_config

from .toy import ToyConfig, make_toy


def test_every_field_has_a_docstring_and_cpu_defaults():
    docs = field_docs(TrainConfig)
    names = [f.name for f in dataclasses.fields(TrainConfig)]
    assert sorted(docs) == sorted(names) and all(len(d) > 10 for d in docs.values())
    assert docs["batch_size"] == "Global batch size in samples, split evenly over the DDP ranks."
    cfg = TrainConfig()
    assert cfg.device == "auto" and cfg.precision == "fp32" and cfg.steps == 100 and cfg.num_workers == 0
    assert sorted(field_docs(ToyConfig)) == sorted(f.name for f in dataclasses.fields(ToyConfig))


def test_overrides_parse_types_and_nested_fields():
    cfg = TrainConfig(pipeline=ToyConfig())
    new = apply_overrides(cfg, {"steps": "12", "lr": "3e-4", "progress": "false", "betas": "0.8,0.9",
                                "lr_milestones": "5, 9", "width": "32", "pipeline.aux": "no", "batch-size": 4})
    assert (new.steps, new.lr, new.progress, new.betas, new.lr_milestones) == (12, 3e-4, False, (0.8, 0.9), (5, 9))
    assert new.pipeline.width == 32 and new.pipeline.aux is False and new.batch_size == 4
    assert cfg.steps == 100 and cfg.pipeline.width == 16  # the input is untouched
    with pytest.raises(ValueError, match="unknown config field 'stpes'; did you mean steps"):
        apply_overrides(cfg, {"stpes": "3"})
    with pytest.raises(ValueError, match="cannot set steps='ten': expected int"):
        apply_overrides(cfg, {"steps": "ten"})
    with pytest.raises(ValueError, match="cannot set progress='maybe'"):
        apply_overrides(cfg, {"progress": "maybe"})
    with pytest.raises(ValueError, match="schedule must be one of constant, cosine, linear, step; got 'exp'"):
        apply_overrides(cfg, {"schedule": "exp"})
    with pytest.raises(ValueError, match="set steps or epochs"):
        TrainConfig(steps=0)


@pytest.mark.parametrize("betas", ["0.9", "0.9,1.5", "-0.1,0.9", "0.9,0.99,0.999"])
def test_betas_must_be_two_coefficients_in_0_1(betas):
    with pytest.raises(ValueError, match=r"betas must be two numbers in \[0, 1\)"):
        apply_overrides(TrainConfig(), {"betas": betas})


def test_device_names_are_checked_when_the_config_is_made():
    assert TrainConfig(device="cuda:3").device == "cuda:3"  # any machine may run it: not checked for presence
    with pytest.raises(ValueError, match="device 'bogus': not a device; fix: use auto, cpu, cuda"):
        TrainConfig(device="bogus")


def test_config_dict_round_trip_is_json_and_flat():
    flat = flatten_config(config_to_dict(TrainConfig(lr=0.5, pipeline=ToyConfig(width=3))))
    assert flat["lr"] == 0.5 and flat["pipeline.width"] == 3 and flat["betas"] == [0.9, 0.999]
    assert flat["pipeline._class"] == "tests.train.toy.ToyConfig"


WARM = [0.25, 0.5, 0.75, 1.0]  # 4 warm-up steps: (s + 1) / 4


@pytest.mark.parametrize("schedule,after", [
    ("constant", [1.0, 1.0, 1.0, 1.0, 1.0]),
    ("linear", [1.0, 0.8, 0.6, 0.4, 0.2]),
    ("cosine", [0.5 * (1 + math.cos(math.pi * t / 5)) for t in range(5)]),
    ("step", [1.0, 0.1, 0.1, 0.01, 0.01]),  # milestones 5 and 7
])
def test_lr_schedules(schedule, after):
    cfg = TrainConfig(steps=9, warmup_steps=4, schedule=schedule, lr_milestones=(5, 7))
    got = [lr_factor(s, cfg, 9) for s in range(9)]  # the factor of steps 1..9 (s = steps done)
    assert got == pytest.approx(WARM + after, abs=1e-12)


def test_registry_lists_resolves_and_rejects():
    entry = get_pipeline("toy")  # registered on import of tests.train.toy
    assert entry.name == "toy" and list(entry.presets) == ["tiny", "phased"]
    assert "toy" in [e.name for e in list_pipelines()]
    cfg = resolve_config("toy", "phased", {"steps": "3", "width": "5"})
    assert cfg.steps == 3 and cfg.pipeline.width == 5 and cfg.pipeline.warmup == 2
    assert get_pipeline("toy").preset("phased").pipeline.width == 16  # presets are copied, not shared
    with pytest.raises(ValueError, match="no pipeline named 'tyo'; did you mean 'toy'"):
        get_pipeline("tyo")
    with pytest.raises(ValueError, match="has no preset 'huge'; presets: tiny, phased"):
        resolve_config("toy", "huge")
    with pytest.raises(ValueError, match="already registered"):
        register_pipeline("toy", make_toy, {"x": TrainConfig()})
    register_pipeline("toy2", make_toy, {"d": {"steps": 2, "pipeline": ToyConfig()}})
    try:
        assert get_pipeline("toy2").preset("d").steps == 2
    finally:
        unregister_pipeline("toy2")
    assert "toy2" not in [e.name for e in list_pipelines()]
