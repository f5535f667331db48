"""`hoikit data generate | show | stats` end to end on a tiny dataset."""

from __future__ import annotations

import json

import numpy as np
import pytest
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


def _start_generate(out, *extra):
    """``hoikit data generate`` of many small hand-only samples on 2 workers, in its own session."""
    import os
    import subprocess
    import sys

    from tests.jobs.helpers import default_sigint

    cmd = [sys.executable, "-m", "hoikit.cli.main", "data", "generate", "--preset", "hand-only", "--num", "400",
           "--out", str(out), "--workers", "2", "--shard-size", "2", "--no-progress", "--set", "image_size=32", *extra]
    return subprocess.Popen(cmd, env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=default_sigint)


def _wait_for(cond, timeout=120.0, what=""):
    import time

    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, f"timed out waiting for {what() if callable(what) else what}"
        time.sleep(0.02)


def _kill_session(p):
    import os
    import signal

    try:
        os.killpg(p.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def test_killed_generation_leaves_no_process_behind(tmp_path):
    """SIGKILL of `data generate --workers 2`: its workers and the resource tracker end too, and
    no shard is written after the kill."""
    import signal
    import time

    from tests.jobs.helpers import alive, children, cmdline

    out = tmp_path / "ds"
    p = _start_generate(out)
    try:
        workers = lambda: [c for c in children(p.pid) if "spawn_main" in cmdline(c)]  # noqa: E731
        _wait_for(lambda: len(workers()) == 2 and any((out / "shards").glob("*.zip")), what="2 working workers")
        kids = children(p.pid)
        assert any("resource_tracker" in cmdline(c) for c in kids)
        p.send_signal(signal.SIGKILL)
        p.wait()
        _wait_for(lambda: not any(alive(c) for c in kids), timeout=5, what=f"the children {kids} to end")
        written = sorted(out.glob("shards/*.zip"))
        time.sleep(0.5)
        assert sorted(out.glob("shards/*.zip")) == written  # nobody writes on
        assert len(written) < 200
    finally:
        _kill_session(p)


@pytest.mark.parametrize("how", ["SIGTERM to the job", "Ctrl-C to its process group"])
def test_a_stopped_generation_says_so_in_one_line_and_keeps_its_shards(tmp_path, how):
    """SIGTERM of the parent once a shard is written: exit 143, the finished shards kept. SIGINT to
    the whole process group (a Ctrl-C) as soon as the workers start: exit 130, still one line (no
    worker traceback). Either way no worker is left and no temporary file."""
    import os
    import signal

    from tests.jobs.helpers import alive, children, cmdline

    out = tmp_path / "ds"
    p = _start_generate(out)
    try:
        if how.startswith("SIGTERM"):
            _wait_for(lambda: any((out / "shards").glob("*.zip")), what="a first shard")
            kids = children(p.pid)
            p.send_signal(signal.SIGTERM)
            name, code = "SIGTERM", 143
        else:
            _wait_for(lambda: sum("spawn_main" in cmdline(c) for c in children(p.pid)) == 2, what="2 workers")
            kids = children(p.pid)
            os.killpg(p.pid, signal.SIGINT)
            name, code = "SIGINT", 130
        _, err = p.communicate(timeout=60)
        assert p.returncode == code, err
        left = lambda: [f"{c}: {cmdline(c)[:80]}" for c in kids if alive(c)]  # noqa: E731
        _wait_for(lambda: not left(), timeout=5, what=lambda: f"the children to end: {left()}")  # the resource tracker: at EOF
        done = len(list(out.glob("shards/*.zip")))
        if done:
            kept = f"{done} of 200 shards of {out} are written and kept; rerun the same command to finish"
            assert done < 200 and not list(out.glob("shards/.*"))  # no temporary file of an unfinished shard
            assert not (out / ".hoikit.lock").exists()
        else:  # stopped before its first shard: nothing is left
            kept = f"nothing was written to {out}"
            assert not out.exists()
        assert err.strip().splitlines() == [f"hoikit: generation stopped by {name}: {kept}"]
    finally:
        _kill_session(p)
