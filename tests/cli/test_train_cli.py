"""``hoikit train``: listing, the resolved config, overrides, a run, resume, errors."""

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from hoikit.cli import train as train_cli
from hoikit.train import load_checkpoint, read_jsonl

from tests.jobs.helpers import default_sigint
from tests.train import toy  # noqa: F401  (registers the toy pipeline)


def _run(argv):
    root = argparse.ArgumentParser(prog="hoikit")
    train_cli.add_parser(root.add_subparsers(dest="cmd", required=True))
    args = root.parse_args(["train", *argv])
    return args.func(args)


def test_list_shows_pipelines_and_presets(capsys):
    assert _run(["--list"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"^  toy +two-head regression MLP with a critic \(tests only\)$", out, re.M)
    assert re.search(r"^  da-pose +Baek et al. \(CVPR 2020\): weakly-supervised", out, re.M)  # built-ins listed under their command-line names
    assert "--preset tiny: 6 steps, batch 8, lr 0.001, fp32" in out and "--preset phased" in out


def test_dry_run_prints_the_resolved_config_with_overrides(tmp_path, capsys):
    assert _run(["toy", "--preset", "phased", "--steps", "9", "--batch-size", "4", "--lr", "0.02", "--no-progress",
                 "--betas", "0.5,0.6", "--set", "width=7", "--set", "pipeline.dropout=0.1", "--out-dir", str(tmp_path),
                 "--dry-run"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "hoikit train toy --preset phased: resolved config"
    table = {k.strip(): json.loads(v) for k, _, v in (line.partition(" = ") for line in out[1:])}
    assert table["steps"] == 9 and table["batch_size"] == 4 and table["lr"] == 0.02 and table["progress"] is False
    assert table["betas"] == [0.5, 0.6] and table["pipeline.width"] == 7 and table["pipeline.dropout"] == 0.1
    assert table["pipeline.warmup"] == 2 and table["optimizer"] == "adamw"  # from the preset / defaults
    assert not (tmp_path / "log.jsonl").exists()  # nothing trained


def test_train_then_resume_from_the_command_line(tmp_path, capsys):
    base = ["toy", "--preset", "tiny", "--out-dir", str(tmp_path), "--checkpoint-every", "2"]
    assert _run(base + ["--steps", "2"]) == 0
    out = capsys.readouterr().out
    assert "done: 2 steps" in out and "metrics: mse_a=" in out and "step_00000002.pt" in out
    assert _run(base + ["--steps", "4", "--resume", "last"]) == 0
    assert "done: 4 steps" in capsys.readouterr().out
    assert load_checkpoint(tmp_path / "checkpoints" / "step_00000004.pt")["step"] == 4
    recs = read_jsonl(tmp_path / "log.jsonl")
    assert [r["step"] for r in recs if r["kind"] == "train"] == [1, 2, 3, 4]


def test_errors_are_clear(tmp_path, capsys):
    with pytest.raises(ValueError, match="has no preset 'big'"):
        _run(["toy", "--preset", "big"])
    with pytest.raises(ValueError, match="--set expects KEY=VALUE"):
        _run(["toy", "--set", "width"])
    with pytest.raises(ValueError, match="name a pipeline"):
        _run([])
    # main(): errors become one line and exit code 2; a NaN stop exits 3 with its message.
    assert train_cli.main(["--import", "tests.train.toy", "nope"]) == 2
    assert "hoikit: error: no pipeline named 'nope'" in capsys.readouterr().err
    assert train_cli.main(["toy", "--out-dir", str(tmp_path), "--set", "nan_at=2"]) == 3
    err = capsys.readouterr().err
    assert "training stopped: loss 'a' is nan at step 2" in err and "no checkpoint was written" in err


ROOT = Path(__file__).resolve().parents[2]
SLOW_TOY = ["toy", "--preset", "tiny", "--steps", "30", "--set", "step_sleep=0.03", "--no-progress"]


@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["SIGINT", "SIGTERM"])
def test_a_signal_stops_training_with_a_checkpoint_and_the_resume_is_exact(tmp_path, sig, code):
    """SIGINT / SIGTERM mid-run (checkpoint_every 0): one line, exit 130 / 143, a checkpoint of the
    step it stopped at; resuming from it ends bit-identical to a straight run."""
    run = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    p = subprocess.Popen([sys.executable, "-m", "hoikit.cli.main", "train", "--import", "tests.train.toy", *SLOW_TOY,
                          "--out-dir", str(run)], cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, preexec_fn=default_sigint)
    try:
        deadline = time.monotonic() + 120
        while not (run / "config.json").exists():  # written just before the first step
            assert p.poll() is None and time.monotonic() < deadline, p.stderr.read() if p.poll() is not None else ""
            time.sleep(0.01)
        time.sleep(0.3)
        p.send_signal(sig)
        _, err = p.communicate(timeout=60)
    finally:
        p.kill()
    ckpts = sorted((run / "checkpoints").glob("step_*.pt"))
    assert len(ckpts) == 1, err
    step = load_checkpoint(ckpts[0])["step"]
    assert 1 <= step < 30
    assert p.returncode == code
    assert err.splitlines() == [f"hoikit: training stopped by {sig.name} at step {step} of 30; checkpoint {ckpts[0]}; "
                                "continue with --resume last"]
    recs = read_jsonl(run / "log.jsonl")
    assert recs[-1] == {"kind": "stop", "step": step, "signal": sig.name, "checkpoint": str(ckpts[0])}
    assert [r["step"] for r in recs if r["kind"] == "train"] == list(range(1, step + 1))
    assert not (run / ".hoikit.lock").exists()

    assert _run([*SLOW_TOY, "--out-dir", str(run), "--resume", "last"]) == 0
    assert _run([*SLOW_TOY, "--out-dir", str(tmp_path / "straight")]) == 0
    a = load_checkpoint(run / "checkpoints" / "step_00000030.pt")
    b = load_checkpoint(tmp_path / "straight" / "checkpoints" / "step_00000030.pt")
    for kind in ("modules", "optimizers"):
        fa, fb = _flat(a[kind]), _flat(b[kind])
        assert fa.keys() == fb.keys() and all(torch.equal(fa[k], fb[k]) for k in fa), kind


def _flat(d, prefix=""):
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        elif torch.is_tensor(v) or isinstance(v, (int, float)):
            out[f"{prefix}{k}"] = torch.as_tensor(v)
    return out
