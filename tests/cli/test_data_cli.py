"""`hoikit data generate | show | stats` end to end on a tiny dataset."""

from __future__ import annotations

import json

import numpy as np
from PIL import Image

from hoikit.cli.main import main
from hoikit.data import HOIDataset

TINY = ["--set", "image_size=48", "--set", "sdf_inside=20", "--set", "sdf_outside=20", "--set", "sdf_uniform=10",
        "--set", "num_objects=3"]


def test_generate_slices_show_and_stats(tmp_path, capsys):
    out = tmp_path / "ds"
    for k in range(2):  # two slices of an array job fill the dataset
        assert main(["data", "generate", "--preset", "paired", "--num", "4", "--out", str(out), "--shard-size", "1",
                     "--shard", f"{k}/2", "--no-progress", *TINY]) == 0
    msg = capsys.readouterr().out
    assert "4/4 shards complete" in msg
    ds = HOIDataset(out)
    assert len(ds) == 4 and ds.manifest["config"]["image_size"] == 48 and ds.manifest["preset"] == "paired"
    # rerunning the finished command writes nothing and says the dataset is complete
    assert main(["data", "generate", "--preset", "paired", "--num", "4", "--out", str(out), "--shard-size", "1",
                 "--no-progress", *TINY]) == 0
    assert "made" not in capsys.readouterr().out

    png = tmp_path / "s.png"
    assert main(["data", "show", str(out), "--index", "2", "--out", str(png)]) == 0
    im = np.asarray(Image.open(png))
    assert im.shape[0] > 100 and im.std() > 10  # a drawn sheet, not a blank image

    assert main(["data", "stats", str(out)]) == 0
    text = capsys.readouterr().out
    assert "hand occlusion ratio" in text and "joint visibility" in text and "object families" in text
    st = json.loads((out / "stats.json").read_text())
    assert st["samples"] == 4 and len(st["joint_visible"]) == 21 and sum(st["families"].values()) == 4
    assert all(0 <= x <= 0.85 + 1e-6 for x in st["occlusion"])


def test_bad_arguments_are_named(tmp_path, capsys):
    assert main(["data", "generate", "--preset", "hoi", "--num", "2", "--out", str(tmp_path / "x"), "--shard", "3/2"]) == 2
    assert "--shard 3/2" in capsys.readouterr().err
    assert main(["data", "generate", "--preset", "hoi", "--num", "2", "--out", str(tmp_path / "x"),
                 "--set", "colour=red"]) == 2
    assert "unknown data config fields ['colour']" in capsys.readouterr().err
    assert main(["data", "show", str(tmp_path / "nope")]) == 2
    assert "does not exist" in capsys.readouterr().err
