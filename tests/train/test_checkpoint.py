"""Checkpoints: exact resume, non-finite stop, corrupt files, config mismatches, atomic writes."""

import json
import os

import pytest
import torch

from hoikit.train import CheckpointError, NonFiniteLossError, Trainer, find_latest, load_checkpoint, read_jsonl
from hoikit.train import checkpoint as ckpt_mod

from .toy import make_toy, toy_config

# Everything random or stateful at once: dropout (torch RNG), input noise (numpy), loss jitter
# (python), Adam moments, a cosine schedule with warm-up, clipping, two optimisers and two phases.
RICH = dict(steps=5, schedule="cosine", warmup_steps=2, grad_clip=0.5, p_dropout=0.2, p_noise=0.1, p_jitter=0.05,
            p_warmup=2, p_aux_every=2)


class Foreign:
    """Some pickled object (a whole model saved with torch.save, say)."""


def _state(tr):
    return {f"{m}.{k}": v.clone() for m, mod in tr.modules.items() for k, v in mod.state_dict().items()}


def _opt_state(tr):
    out = {}
    for name, opt in tr.optimizers.items():
        for i, st in opt.state_dict()["state"].items():
            for k, v in st.items():
                out[f"{name}.{i}.{k}"] = v.clone() if torch.is_tensor(v) else v
    return out


@pytest.mark.parametrize("pause", [2, 3])  # mid-epoch (24 samples / 8 = 3 batches an epoch) and at its end
def test_resume_is_bit_identical_to_a_straight_run(tmp_path, pause):
    straight = Trainer(toy_config(tmp_path / "a", **RICH), make_toy)
    straight.fit()
    first = Trainer(toy_config(tmp_path / "b", **RICH), make_toy)
    r = first.fit(stop_at=pause)
    assert r.step == pause and not r.finished and r.checkpoint.name == f"step_{pause:08d}.pt"
    resumed = Trainer(toy_config(tmp_path / "b", resume="last", **RICH), make_toy)
    assert resumed.step == pause and resumed.resumed_from == r.checkpoint
    r2 = resumed.fit()
    assert r2.step == 5 and r2.finished
    a, b = _state(straight), _state(resumed)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    oa, ob = _opt_state(straight), _opt_state(resumed)
    assert oa.keys() == ob.keys() and all(torch.equal(torch.as_tensor(oa[k]), torch.as_tensor(ob[k])) for k in oa)
    # The resumed log reads as one run: the same per-step losses as the straight run.
    la = [x["losses"] for x in read_jsonl(tmp_path / "a" / "log.jsonl") if x["kind"] == "train"]
    lb = [x["losses"] for x in read_jsonl(tmp_path / "b" / "log.jsonl") if x["kind"] == "train"]
    assert la == lb and len(la) == 5
    # The randomness really mattered: without the restored RNG the run differs.
    other = Trainer(toy_config(tmp_path / "c", seed=1, **RICH), make_toy)
    other.fit()
    assert not torch.equal(_state(other)["net.head_a.weight"], a["net.head_a.weight"])


def test_checkpoint_holds_everything(tmp_path):
    tr = Trainer(toy_config(tmp_path, **RICH), make_toy)
    tr.fit(stop_at=2)
    ck = load_checkpoint(find_latest(tmp_path))
    assert ck["step"] == 2 and ck["epoch"] == 0 and ck["position"] == 2
    assert set(ck["modules"]) == {"net", "aux"} and set(ck["optimizers"]) == {"main", "aux"}
    assert set(ck["schedulers"]) == {"main", "aux"} and ck["scaler"] is None
    assert set(ck["rng"][0]) == {"python", "numpy", "torch", "cuda"} and ck["world_size"] == 1
    cfg = json.loads(ck["config"])
    assert cfg["schedule"] == "cosine" and cfg["pipeline"]["dropout"] == 0.2
    # Loadable by plain torch with weights_only (no pickled code).
    plain = torch.load(find_latest(tmp_path), weights_only=True)
    assert torch.equal(plain["modules"]["net"]["head_a.weight"], tr.modules["net"].head_a.weight.detach())


@pytest.mark.parametrize("loss,value", [("a", float("nan")), ("critic", float("inf"))])
def test_non_finite_loss_stops_with_step_name_and_last_good_checkpoint(tmp_path, loss, value):
    cfg = toy_config(tmp_path, steps=6, checkpoint_every=2, p_nan_at=5, p_nan_loss=loss, p_nan_value=value)
    tr = Trainer(cfg, make_toy)
    with pytest.raises(NonFiniteLossError) as e:
        tr.fit()
    err = e.value
    good = tmp_path / "checkpoints" / "step_00000004.pt"
    assert err.step == 5 and err.loss == loss and err.checkpoint == good
    assert str(value) in str(err) and "step 5" in str(err) and str(good) in str(err)
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == ["step_00000002.pt", "step_00000004.pt"]
    ck = load_checkpoint(good)
    assert ck["step"] == 4
    assert all(torch.isfinite(v).all() for sd in ck["modules"].values() for v in sd.values())
    recs = read_jsonl(tmp_path / "log.jsonl")
    assert [r["step"] for r in recs if r["kind"] == "train"] == [1, 2, 3, 4]
    assert recs[-1] == {"kind": "error", "step": 5, "loss": loss, "value": str(value), "checkpoint": str(good)}
    # The good checkpoint resumes (with the poison removed from the config, it trains on).
    fixed = toy_config(tmp_path, steps=6, checkpoint_every=2, resume=str(good), p_nan_at=0, p_nan_loss=loss,
                       p_nan_value=value)
    with pytest.raises(CheckpointError, match="nan_at"):  # nan_at is part of the config: refused
        Trainer(fixed, make_toy)


def test_non_finite_before_any_checkpoint_says_so(tmp_path):
    with pytest.raises(NonFiniteLossError, match="no checkpoint was written") as e:
        Trainer(toy_config(tmp_path, p_nan_at=1), make_toy).fit()
    assert e.value.step == 1 and e.value.checkpoint is None and not (tmp_path / "checkpoints").exists()


def test_corrupt_and_foreign_checkpoints_get_clear_errors(tmp_path):
    Trainer(toy_config(tmp_path / "run"), make_toy).fit()
    good = find_latest(tmp_path / "run")
    data = good.read_bytes()
    cases = {"truncated.pt": data[: len(data) // 2], "garbage.pt": os.urandom(4096), "empty.pt": b""}
    for name, blob in cases.items():
        (tmp_path / name).write_bytes(blob)
        with pytest.raises(CheckpointError, match="corrupt or truncated") as e:
            load_checkpoint(tmp_path / name)
        assert name in str(e.value)
    # A flipped bit inside the tensor data: torch's reader does not notice, the digest does.
    weight = load_checkpoint(good)["modules"]["net"]["trunk.0.weight"].numpy().tobytes()
    at = data.find(weight)
    assert at > 0
    flipped = bytearray(data)
    flipped[at + 17] ^= 0x10
    (tmp_path / "flipped.pt").write_bytes(bytes(flipped))
    with pytest.raises(CheckpointError, match="flipped.pt is corrupt"):
        load_checkpoint(tmp_path / "flipped.pt")
    torch.save({"weights": torch.zeros(2)}, tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="not a hoikit training checkpoint"):
        load_checkpoint(tmp_path / "foreign.pt")
    torch.save({"model": Foreign()}, tmp_path / "pickled.pt")
    with pytest.raises(CheckpointError, match="pickles objects other than tensors"):
        load_checkpoint(tmp_path / "pickled.pt")
    torch.save({"format": ckpt_mod.FORMAT, "step": 1}, tmp_path / "partial.pt")
    with pytest.raises(CheckpointError, match="lacks epoch, position, config"):
        load_checkpoint(tmp_path / "partial.pt")
    with pytest.raises(FileNotFoundError, match="no checkpoint at"):
        load_checkpoint(tmp_path / "missing.pt")
    # Through the trainer: resume from the truncated file.
    with pytest.raises(CheckpointError, match="truncated.pt is corrupt"):
        Trainer(toy_config(tmp_path / "run", resume=str(tmp_path / "truncated.pt")), make_toy)


def test_config_mismatch_names_each_field(tmp_path):
    Trainer(toy_config(tmp_path, steps=2), make_toy).fit()
    with pytest.raises(CheckpointError) as e:
        Trainer(toy_config(tmp_path, steps=4, lr=0.01, resume="last", p_width=8), make_toy)
    msg = str(e.value)
    assert "another config" in msg and "lr: 0.001 (checkpoint) != 0.01 (now)" in msg
    assert "pipeline.width: 16 (checkpoint) != 8 (now)" in msg and "steps" not in msg
    # Length, intervals and output settings may change: this resumes and extends the run.
    r = Trainer(toy_config(tmp_path, steps=4, resume="last", eval_every=1, log_every=2), make_toy).fit()
    assert r.step == 4
    # A pipeline without the critic has other modules: named too.
    with pytest.raises(CheckpointError, match="aux"):
        Trainer(toy_config(tmp_path, steps=6, resume="last", p_aux=False), make_toy)
    with pytest.raises(FileNotFoundError, match="holds no checkpoint"):
        Trainer(toy_config(tmp_path / "empty", resume="last"), make_toy)


def test_resume_accepts_a_field_the_checkpoint_predates_at_its_default(tmp_path):
    """A config field added after a checkpoint was written: resuming with the field at its
    default works (the old run behaved as the default does); any other value is a mismatch."""
    tr = Trainer(toy_config(tmp_path, steps=2), make_toy)
    tr.fit()
    path = find_latest(tmp_path)
    ck = load_checkpoint(path)
    cfg = json.loads(ck["config"])
    del cfg["pipeline"]["jitter"], cfg["grad_clip"]  # "written before these fields existed"
    ck["config"] = json.dumps(cfg)
    ckpt_mod.save_checkpoint(ck, path)
    r = Trainer(toy_config(tmp_path, steps=3, resume="last"), make_toy).fit()
    assert r.step == 3
    now = json.loads(load_checkpoint(find_latest(tmp_path))["config"])  # step 3: every field present
    assert "jitter" in now["pipeline"] and ckpt_mod.config_mismatches(cfg, now) == []
    with pytest.raises(CheckpointError) as e:
        Trainer(toy_config(tmp_path, steps=4, resume=str(path), p_jitter=0.1), make_toy)
    assert "pipeline.jitter: absent (checkpoint) != 0.1 (now)" in str(e.value)
    assert "grad_clip" not in str(e.value)


def test_checkpoint_write_is_atomic(tmp_path, monkeypatch):
    tr = Trainer(toy_config(tmp_path, steps=4), make_toy)
    tr.fit(stop_at=1)
    path = tr.save_checkpoint(tmp_path / "ck.pt")
    before = path.read_bytes()
    real = torch.save

    def dying_save(obj, f):
        real(obj, f)
        f.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(ckpt_mod.torch, "save", dying_save)
    with pytest.raises(OSError, match="disk full"):
        tr.save_checkpoint(tmp_path / "ck.pt")
    assert path.read_bytes() == before  # the old file is intact
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []  # no temp left
    assert load_checkpoint(path)["step"] == 1


def test_keep_checkpoints_prunes_old_ones(tmp_path):
    Trainer(toy_config(tmp_path, steps=6, checkpoint_every=1, keep_checkpoints=2), make_toy).fit()
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == ["step_00000005.pt", "step_00000006.pt"]


def test_resume_drops_log_records_past_the_checkpoint(tmp_path):
    cfg = toy_config(tmp_path, steps=6, checkpoint_every=2, p_nan_at=4)
    with pytest.raises(NonFiniteLossError):
        Trainer(cfg, make_toy).fit()  # log has steps 1..3 and an error at 4; checkpoint at 2
    # Same config (the poison is deterministic), resumed: the log is rewritten after step 2.
    tr = Trainer(toy_config(tmp_path, steps=3, checkpoint_every=2, resume="last", p_nan_at=4), make_toy)
    tr.fit()
    recs = read_jsonl(tmp_path / "log.jsonl")
    assert [(r["kind"], r["step"]) for r in recs if r["kind"] != "eval"] == [
        ("start", 0), ("train", 1), ("train", 2), ("start", 2), ("train", 3)]


def test_branch_continues_a_checkpoint_under_changed_settings(tmp_path):
    kw = dict(steps=5, schedule="cosine", warmup_steps=2, p_dropout=0.2, p_jitter=0.05, p_warmup=2)
    straight = Trainer(toy_config(tmp_path / "a", **kw), make_toy)
    straight.fit()
    r = Trainer(toy_config(tmp_path / "base", **kw), make_toy).fit(stop_at=2)
    ckpt = str(r.checkpoint)
    # A plain resume under another setting is refused, naming the field.
    with pytest.raises(CheckpointError, match=r"pipeline.jitter: 0.05 \(checkpoint\) != 0.2 \(now\)"):
        Trainer(toy_config(tmp_path / "x", resume=ckpt, **{**kw, "p_jitter": 0.2}), make_toy)
    with pytest.raises(CheckpointError, match="another out_dir"):
        Trainer(toy_config(tmp_path / "base", resume=ckpt, branch=True, **kw), make_toy)
    with pytest.raises(ValueError, match="branch=true needs resume"):
        toy_config(tmp_path / "y", branch=True, **kw)
    # Branching without a change is a resume: bit-identical to the straight run.
    same = Trainer(toy_config(tmp_path / "same", resume=ckpt, branch=True, **kw), make_toy)
    same.fit()
    a, s = _state(straight), _state(same)
    assert all(torch.equal(a[k], s[k]) for k in a)
    # With a change it starts from the same step and state, logs what changed, and diverges.
    br = Trainer(toy_config(tmp_path / "br", resume=ckpt, branch=True, **{**kw, "p_jitter": 0.2}), make_toy)
    assert br.step == 2 and br.branched == ["pipeline.jitter: 0.05 (checkpoint) != 0.2 (now)"]
    br.fit(stop_at=4)
    log = read_jsonl(tmp_path / "br" / "log.jsonl")
    assert [x for x in log if x["kind"] == "branch"] == [
        {"kind": "branch", "step": 2, "from": ckpt, "changes": ["pipeline.jitter: 0.05 (checkpoint) != 0.2 (now)"]}]
    assert [x["step"] for x in log if x["kind"] == "train"] == [3, 4]
    # The branch resumes in its own out_dir like any run (its checkpoints carry the new settings),
    # exactly as a branch that ran straight through.
    Trainer(toy_config(tmp_path / "br", resume="last", **{**kw, "p_jitter": 0.2}), make_toy).fit()
    whole = Trainer(toy_config(tmp_path / "br2", resume=ckpt, branch=True, **{**kw, "p_jitter": 0.2}), make_toy)
    whole.fit()
    b, w = _state(Trainer(toy_config(tmp_path / "br", resume="last", **{**kw, "p_jitter": 0.2}), make_toy)), _state(whole)
    assert all(torch.equal(b[k], w[k]) for k in b) and not all(torch.equal(a[k], w[k]) for k in a)


def test_branch_takes_the_new_learning_rate_and_keeps_the_moments(tmp_path):
    """A branch under another lr / schedule trains at the new rates (a checkpoint's optimiser state
    carries its own learning rates, which must not win), with the checkpoint's Adam moments."""
    kw = dict(steps=6, schedule="cosine", lr=1e-3, weight_decay=0.0)
    r = Trainer(toy_config(tmp_path / "base", **kw), make_toy).fit(stop_at=3)
    ckpt = load_checkpoint(r.checkpoint)
    br = Trainer(toy_config(tmp_path / "br", resume=str(r.checkpoint), branch=True,
                            **{**kw, "lr": 2e-4, "schedule": "constant", "weight_decay": 0.01}), make_toy)
    assert "lr: 0.001 (checkpoint) != 0.0002 (now)" in br.branched
    for k, o in br.optimizers.items():
        assert all(g["weight_decay"] == 0.01 for g in o.param_groups)
        saved = ckpt["optimizers"][k]["state"]
        assert saved and all(torch.equal(o.state_dict()["state"][i]["exp_avg"], v["exp_avg"]) for i, v in saved.items())
    br.fit(stop_at=4)
    lrs = [x["lr"] for x in read_jsonl(tmp_path / "br" / "log.jsonl") if x["kind"] == "train"]
    assert lrs and lrs[0]["main"] == pytest.approx(2e-4), lrs  # "aux" runs at the toy pipeline's own rate
