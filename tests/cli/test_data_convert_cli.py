"""``hoikit data convert``: arguments, progress bar, resume, errors (on the RHD fixture)."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from hoikit.cli.data_convert import add_convert_parser
from hoikit.data.adapters import convert
from hoikit.data import HOIDataset

from tests.data.adapters.test_rhd import write_rhd


@pytest.fixture()
def rhd_root(tmp_path):
    root = tmp_path / "RHD_published_v2"
    write_rhd(root, ids=tuple(range(5)))
    return root


def _parser():
    p = argparse.ArgumentParser(prog="hoikit data")
    add_convert_parser(p.add_subparsers(dest="data_cmd", required=True))
    return p


def test_convert_writes_a_resumable_store(rhd_root, tmp_path, capsys):
    out = tmp_path / "store"
    argv = ["convert", "--from", "rhd", "--root", str(rhd_root), "--split", "evaluation", "--out", str(out),
            "--shard-size", "2", "--set", "depth=false"]
    args = _parser().parse_args(argv)
    assert args.func(args) == 0
    cap = capsys.readouterr()
    assert "3/3 shards complete" in cap.out and "samples" in cap.err  # the progress bar
    m = json.loads((out / "manifest.json").read_text())
    assert m["source"] == "rhd" and m["split"] == "evaluation" and m["config"] == {"depth": False}
    assert m["num_samples"] == 5 and m["root"] == str(rhd_root.resolve())
    ds = HOIDataset(out)
    assert len(ds) == 5 and ds[3].depth is None and ds[3].joints_3d.shape == (21, 3)
    # resume: a missing shard is rewritten, finished ones are kept as they are
    (out / "shards" / "00001.zip").unlink()
    before = {p.name: p.stat().st_mtime_ns for p in (out / "shards").iterdir()}
    args = _parser().parse_args(argv + ["--no-progress"])
    assert args.func(args) == 0
    after = {p.name: p.stat().st_mtime_ns for p in (out / "shards").iterdir()}
    assert sorted(after) == ["00000.zip", "00001.zip", "00002.zip"]
    assert all(after[k] == v for k, v in before.items())
    np.testing.assert_array_equal(HOIDataset(out)[2].joints_3d, ds[2].joints_3d)
    # other arguments into the same folder are refused
    with pytest.raises(ValueError, match="other parameters"):
        convert("rhd", rhd_root, "evaluation", out, shard_size=2, options={"depth": True}, progress=False)


def test_convert_options_and_errors(rhd_root, tmp_path):
    w = convert("rhd", rhd_root, None, tmp_path / "lim", shard_size=4, limit=2, progress=False)
    assert w.num_samples == 2 and w.manifest["split"] == "evaluation" and w.manifest["adapter_samples"] == 5
    with pytest.raises(ValueError, match="no option"):
        convert("rhd", rhd_root, "evaluation", tmp_path / "x", options={"colour": 1}, progress=False)
    with pytest.raises(ValueError, match="unknown dataset"):
        convert("interhand", rhd_root, "test", tmp_path / "x")
    with pytest.raises(FileNotFoundError, match="RHD_published_v2"):
        convert("rhd", tmp_path / "nowhere", "evaluation", tmp_path / "x", progress=False)
    with pytest.raises(SystemExit):
        _parser().parse_args(["convert", "--from", "nope", "--root", "r", "--out", "o"])


def test_through_the_hoikit_command(rhd_root, tmp_path, capsys):
    from hoikit.cli.main import main

    out = tmp_path / "via_main"
    assert main(["data", "convert", "--from", "rhd", "--root", str(rhd_root), "--out", str(out), "--no-progress"]) == 0
    assert len(HOIDataset(out)) == 5
    assert main(["data", "convert", "--from", "ho3d", "--root", str(tmp_path / "none"), "--out", str(tmp_path / "y")]) == 2
    assert "HO3D root" in capsys.readouterr().err
