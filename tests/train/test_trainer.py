"""The loop: phases, several optimisers, evaluation, logs, progress, autocast, clipping, checks."""

import io
import json
import math
import os

import numpy as np
import pytest
import torch

from hoikit.train import ProgressBar, Trainer, lr_factor, read_jsonl
from hoikit.train import trainer as trainer_mod
from hoikit.train.logs import format_duration

from .toy import ToyConfig, ToyPipeline, make_toy, toy_config


def _params(tr):
    return {f"{m}.{k}": p.detach().clone() for m, mod in tr.modules.items() for k, p in mod.named_parameters()}


def _changed(before, after):
    return {k for k in before if not torch.equal(before[k], after[k])}


def test_phases_switch_losses_and_optimizers_at_the_right_step(tmp_path):
    tr = Trainer(toy_config(tmp_path, steps=4, p_warmup=2), make_toy)
    heads_b = {"net.head_b.weight", "net.head_b.bias"}
    aux = {"aux.weight", "aux.bias"}
    p0 = _params(tr)
    tr.fit(stop_at=2)
    p2 = _params(tr)
    # Warm-up (steps 1, 2): only 'main' on loss 'a': head_b and the critic untouched, the rest moves.
    assert _changed(p0, p2) == set(p0) - heads_b - aux
    tr.fit(stop_at=3)
    p3 = _params(tr)
    assert _changed(p2, p3) == set(p0)  # step 3, phase 'full': everything trains
    tr.fit()
    assert tr.pipeline.calls == [(1, "main", "warmup"), (2, "main", "warmup"), (3, "main", "full"), (3, "aux", "full"),
                                 (4, "main", "full"), (4, "aux", "full")]
    recs = [r for r in read_jsonl(tmp_path / "log.jsonl") if r["kind"] == "train"]
    assert [(r["step"], r["phase"], sorted(r["losses"])) for r in recs] == [
        (1, "warmup", ["a"]), (2, "warmup", ["a"]), (3, "full", ["a", "b", "critic"]), (4, "full", ["a", "b", "critic"])]


def test_two_optimizers_step_on_their_own_losses_in_turn(tmp_path):
    """GAN-style: each optimiser gets its own forward; the second sees the first's update."""
    tr = Trainer(toy_config(tmp_path, steps=4, p_aux_every=2), make_toy)
    p0 = _params(tr)
    aux = {"aux.weight", "aux.bias"}
    tr.fit(stop_at=1)
    p1 = _params(tr)
    assert _changed(p0, p1) == set(p0) - aux  # aux steps every 2nd step only
    tr.fit(stop_at=2)
    p2 = _params(tr)
    assert _changed(p1, p2) == set(p0)
    assert tr.pipeline.calls == [(1, "main", "train"), (2, "main", "train"), (2, "aux", "train")]
    # Each optimiser only moved its own parameters: the critic's loss left the net alone.
    net = Trainer(toy_config(tmp_path / "solo", steps=2, p_aux=False), make_toy)
    net.fit()
    assert all(torch.equal(p2[k], v) for k, v in _params(net).items())
    # The critic's Adam state exists and counted one step; the net's two.
    assert float(tr.optimizers["aux"].state_dict()["state"][0]["step"]) == 1.0
    assert float(tr.optimizers["main"].state_dict()["state"][0]["step"]) == 2.0


def test_jsonl_log_content_and_learning_rates(tmp_path):
    cfg = toy_config(tmp_path, steps=6, schedule="cosine", warmup_steps=2, min_lr_ratio=0.1, lr=1e-2, eval_every=3,
                     grad_clip=10.0)
    tr = Trainer(cfg, make_toy, name="toy")
    r = tr.fit()
    recs = read_jsonl(tmp_path / "log.jsonl")
    assert recs[0]["kind"] == "start" and recs[0]["total_steps"] == 6 and recs[0]["pipeline"] == "toy"
    train = [x for x in recs if x["kind"] == "train"]
    assert [x["step"] for x in train] == [1, 2, 3, 4, 5, 6]
    assert [x["epoch"] for x in train] == [0, 0, 0, 1, 1, 1]  # 24 samples, batch 8
    for x in train:
        assert set(x["losses"]) == {"a", "b", "critic"} and all(math.isfinite(v) for v in x["losses"].values())
        assert x["samples_per_s"] > 0 and x["step_s"] > 0 and set(x["grad_norm"]) == {"main", "aux"}
        assert x["lr"]["main"] == pytest.approx(1e-2 * lr_factor(x["step"] - 1, cfg, 6), rel=1e-12)
        assert x["lr"]["aux"] == pytest.approx(5e-3 * lr_factor(x["step"] - 1, cfg, 6), rel=1e-12)
    # warm-up 1/2, 2/2, then cosine from 1 down towards 0.1.
    cos = [0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * t)) for t in (0, 0.25, 0.5, 0.75)]
    assert [x["lr"]["main"] / 1e-2 for x in train] == pytest.approx([0.5, 1.0] + cos, rel=1e-12)
    evals = [x for x in recs if x["kind"] == "eval"]
    assert [x["step"] for x in evals] == [3, 6] and r.metrics == evals[-1]["metrics"]
    # The logged metric is the eval-set MSE of the final model, computed independently here.
    ds = ToyPipeline(ToyConfig()).eval_dataset()
    with torch.no_grad():
        net = tr.modules["net"].eval()
        mse = float(((net.head_a(net.trunk(ds.x)) - ds.ya) ** 2).mean())
    assert evals[-1]["metrics"]["mse_a"] == pytest.approx(mse, rel=1e-6) and evals[-1]["metrics"]["samples"] == 16
    assert (tmp_path / "config.json").is_file()


def test_evaluation_runs_without_grad_in_eval_mode_and_leaves_training_untouched(tmp_path):
    tr = Trainer(toy_config(tmp_path, steps=4, eval_every=1, p_dropout=0.3), make_toy)
    tr.fit()
    assert tr.pipeline.eval_flags == [(False, False)] * 4
    assert all(m.training for m in tr.modules.values())
    # Evaluating every step does not change training (the RNG states are restored around it).
    quiet = Trainer(toy_config(tmp_path / "b", steps=4, p_dropout=0.3), make_toy)
    quiet.fit()
    assert all(torch.equal(a, b) for a, b in zip(_params(tr).values(), _params(quiet).values()))


def test_per_sample_evaluation_scores_go_to_a_file_per_step(tmp_path):
    tr = Trainer(toy_config(tmp_path, steps=4, eval_every=2, p_per_sample_eval=True), make_toy)
    tr.fit()
    files = sorted(p.name for p in (tmp_path / "eval").iterdir())
    assert files == ["step_00000002.json", "step_00000004.json"] and tr.last_eval_samples == tmp_path / "eval" / files[-1]
    evals = [r for r in read_jsonl(tmp_path / "log.jsonl") if r["kind"] == "eval"]
    for r in evals:
        doc = json.loads((tmp_path / "eval" / f"step_{r['step']:08d}.json").read_text())
        assert doc["step"] == r["step"] and doc["samples"] == 16 and len(doc["per_sample"]["se_a"]) == 16
        assert np.mean(doc["per_sample"]["se_a"]) == pytest.approx(r["metrics"]["mse_a"], rel=1e-6)
        assert "per_sample" not in r["metrics"]  # the log keeps the summary numbers only
    with pytest.raises(ValueError, match="different lengths"):
        tr._write_eval_samples({"a": [1.0, 2.0], "b": [1.0]})


def test_log_every_averages_and_epochs_set_the_length(tmp_path):
    r = Trainer(toy_config(tmp_path, steps=0, epochs=2, log_every=3), make_toy).fit()
    assert r.step == 6 and r.epoch == 2
    every = Trainer(toy_config(tmp_path / "each", steps=0, epochs=2), make_toy)
    every.fit()
    each = [x for x in read_jsonl(tmp_path / "each" / "log.jsonl") if x["kind"] == "train"]
    grouped = [x for x in read_jsonl(tmp_path / "log.jsonl") if x["kind"] == "train"]
    assert [x["step"] for x in grouped] == [3, 6]
    for g, part in zip(grouped, (each[:3], each[3:])):
        assert g["losses"]["a"] == pytest.approx(sum(x["losses"]["a"] for x in part) / 3, rel=1e-9)


def test_progress_bar_shows_running_losses_and_eta():
    out = io.StringIO()
    bar = ProgressBar(total=10, stream=out, smoothing=0.5)
    for s in range(1, 11):
        bar.update(s, {"a": float(s)}, step_s=0.5, samples_per_s=16.0, phase="warmup")
    lines = out.getvalue().splitlines()
    assert len(lines) == 10  # not a terminal: one line per tenth of the run
    assert lines[3] == "train [########------------] 4/10 warmup a=3.125 | 16 samples/s | ETA 3s"
    assert lines[-1].startswith("train [####################] 10/10") and lines[-1].endswith("ETA 0s")
    assert format_duration(3725) == "1h02m" and format_duration(187) == "3m07s"


def test_progress_bar_in_a_run_goes_to_stderr(tmp_path, capsys):
    Trainer(toy_config(tmp_path, steps=3, progress=True), make_toy).fit()
    err = capsys.readouterr().err
    assert "3/3" in err and "a=" in err and "critic=" in err and "ETA" in err


def test_bf16_autocast_on_cpu(tmp_path):
    tr = Trainer(toy_config(tmp_path, steps=2, precision="bf16"), make_toy)
    r = tr.fit()
    assert tr.pipeline.last_dtype == torch.bfloat16 and all(math.isfinite(v) for v in r.losses.values())
    assert all(p.dtype == torch.float32 for p in tr.modules["net"].parameters())
    fp = Trainer(toy_config(tmp_path / "fp32", steps=2), make_toy)
    fp.fit()
    assert fp.pipeline.last_dtype == torch.float32
    with pytest.raises(ValueError, match="fp16 needs a CUDA device"):
        Trainer(toy_config(tmp_path / "fp16", precision="fp16"), make_toy)


def test_gradient_clipping_bounds_the_update(tmp_path):
    cfg = toy_config(tmp_path, steps=1, optimizer="sgd", momentum=0.0, lr=1.0, grad_clip=1e-3, p_aux=False)
    tr = Trainer(cfg, make_toy)
    before = torch.cat([p.detach().reshape(-1).clone() for p in tr.modules["net"].parameters()])
    tr.fit()
    after = torch.cat([p.detach().reshape(-1) for p in tr.modules["net"].parameters()])
    rec = [x for x in read_jsonl(tmp_path / "log.jsonl") if x["kind"] == "train"][0]
    assert rec["grad_norm"]["main"] > 1e-3  # it did clip
    assert float((after - before).norm()) == pytest.approx(1e-3, rel=1e-4)  # lr * clip norm


def test_tensorboard_is_optional_and_used_when_present(tmp_path, monkeypatch):
    Trainer(toy_config(tmp_path / "none", steps=1), make_toy).fit()
    assert not (tmp_path / "none" / "tb").exists()  # tensorboard not installed: no events, no error
    scalars = []

    class FakeWriter:
        def add_scalar(self, tag, value, step):
            scalars.append((tag, step))

        def flush(self):
            pass

        def close(self):
            pass

    monkeypatch.setattr(trainer_mod, "tensorboard_writer", lambda d: FakeWriter())
    Trainer(toy_config(tmp_path / "tb", steps=2), make_toy).fit()
    assert ("losses/a", 1) in scalars and ("lr/main", 2) in scalars and ("eval/mse_a", 2) in scalars
    assert ("throughput/samples_per_s", 2) in scalars


def test_bad_pipelines_and_configs_raise_clear_errors(tmp_path):
    class Bad(ToyPipeline):
        def training_step(self, batch, ctx):
            return {"a": torch.ones(3)}

    with pytest.raises(ValueError, match="loss 'a' of training_step must be a scalar tensor, got \\(3,\\)"):
        Trainer(toy_config(tmp_path), lambda c: Bad(c.pipeline)).fit()
    class FromConfig(ToyPipeline):  # a class taking the TrainConfig is a factory too
        def __init__(self, cfg):
            super().__init__(cfg.pipeline)

    assert Trainer(toy_config(tmp_path / "cls", steps=1), FromConfig).fit().step == 1
    with pytest.raises(ValueError, match="object is not a pipeline: it lacks modules"):
        Trainer(toy_config(tmp_path), lambda c: object())
    with pytest.raises(ValueError, match="fewer than one global batch"):
        Trainer(toy_config(tmp_path, batch_size=32), make_toy)
    with pytest.raises(ValueError, match="precision must be one of fp32, bf16, fp16; got 'fp8'"):
        toy_config(tmp_path, precision="fp8")


def test_a_fresh_run_into_a_folder_holding_a_run_is_refused_unless_overwrite(tmp_path):
    from hoikit.train import find_latest

    Trainer(toy_config(tmp_path, steps=4, checkpoint_every=2), make_toy).fit()
    before = sorted(p.name for p in (tmp_path / "checkpoints").iterdir())
    with pytest.raises(ValueError, match=r"holds a training run \(2 checkpoints up to step 4\); continue it with "
                                         r"--resume last, start afresh with --overwrite"):
        Trainer(toy_config(tmp_path, steps=3), make_toy)
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == before  # untouched
    assert Trainer(toy_config(tmp_path, steps=6, resume="last"), make_toy).fit().step == 6  # a resume is fine
    # --overwrite: the old run's checkpoints, log and evaluations go first; one run in the folder
    r = Trainer(toy_config(tmp_path, steps=3, overwrite=True), make_toy).fit()
    assert r.step == 3 and find_latest(tmp_path).name == "step_00000003.pt"
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == ["step_00000003.pt"]
    recs = read_jsonl(tmp_path / "log.jsonl")
    assert [x["kind"] for x in recs].count("start") == 1
    assert [x["step"] for x in recs if x["kind"] == "train"] == [1, 2, 3]
    with pytest.raises(ValueError, match="overwrite=true starts afresh .* cannot resume"):
        toy_config(tmp_path, overwrite=True, resume="last")


def test_a_run_that_failed_before_its_first_step_is_no_run(tmp_path):
    class Bad(ToyPipeline):
        def training_step(self, batch, ctx):
            raise ValueError("bad batch")

    with pytest.raises(ValueError, match="bad batch"):
        Trainer(toy_config(tmp_path), lambda c: Bad(c.pipeline)).fit()
    assert (tmp_path / "log.jsonl").exists() and not (tmp_path / "checkpoints").exists()
    Trainer(toy_config(tmp_path, steps=2), make_toy).fit()  # not refused; its log replaces the failed one's
    assert [x["kind"] for x in read_jsonl(tmp_path / "log.jsonl")].count("start") == 1


def test_the_run_folder_is_locked_while_a_trainer_works_on_it(tmp_path):
    from hoikit.jobs import FolderLockedError
    from tests.jobs.helpers import holding

    with holding(tmp_path / "run") as other:
        with pytest.raises(FolderLockedError, match=f"in use by another hoikit job: pid {other.pid} "):
            Trainer(toy_config(tmp_path / "run"), make_toy)
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == [".hoikit.lock"]  # nothing written
    tr = Trainer(toy_config(tmp_path / "run", steps=4), make_toy)
    lock = tmp_path / "run" / ".hoikit.lock"
    assert json.loads(lock.read_text())["pid"] == os.getpid()  # held from construction
    tr.fit(stop_at=2)
    assert not lock.exists()  # free during a pause
    tr.fit()
    assert not lock.exists()  # and after the run
