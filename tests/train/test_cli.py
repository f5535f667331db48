"""``hoikit train``: listing, the resolved config, overrides, a run, resume, errors."""

import argparse
import re
import json

import pytest

from hoikit.cli import train as train_cli
from hoikit.train import load_checkpoint, read_jsonl

from . import toy  # noqa: F401  (registers the toy pipeline)


def _run(argv):
    root = argparse.ArgumentParser(prog="hoikit")
    train_cli.add_parser(root.add_subparsers(dest="cmd", required=True))
    args = root.parse_args(["train", *argv])
    return args.func(args)


def test_list_shows_pipelines_and_presets(capsys):
    assert _run(["--list"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"^  toy +two-head regression MLP with a critic \(tests only\)$", out, re.M)
    assert re.search(r"^  da-pose +Seed 000", out, re.M)  # built-ins listed under their command-line names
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
