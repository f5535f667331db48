import json
import subprocess
import sys

import matplotlib.image as mpimg
import numpy as np
import pytest
import trimesh

from hoikit.cli.main import main


def _help(argv, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv + ["--help"])
    assert e.value.code == 0
    return capsys.readouterr().out


def test_help_lists_the_command_tree(capsys):
    top = _help([], capsys)
    assert "hand" in top and "eval" in top
    assert all(c in _help(["hand"], capsys) for c in ("demo", "info", "template"))
    for sub in (["hand", "demo"], ["hand", "info"], ["hand", "template"], ["eval"], ["eval", "metrics"]):
        assert "usage" in _help(sub, capsys)
    # The console entry point itself runs (one subprocess).
    r = subprocess.run([sys.executable, "-m", "hoikit.cli.main", "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and "hoikit 0.1.0" in r.stdout


def test_hand_demo_writes_meshes_and_turntable(tmp_path, capsys):
    assert main(["hand", "demo", "--out", str(tmp_path)]) == 0
    obj = trimesh.load(tmp_path / "hand_fist.obj", process=False)
    ply = trimesh.load(tmp_path / "hand_fist.ply", process=False)
    assert len(obj.vertices) == 778 and obj.is_watertight
    assert np.allclose(obj.vertices, ply.vertices, atol=1e-6)
    img = mpimg.imread(tmp_path / "turntable.png")
    assert img.shape[0] > 500 and img.shape[1] > 1000
    skin = (np.abs(img[..., 0] - 0.93) < 0.25) & (img[..., 2] < img[..., 0] - 0.1)
    assert 0.05 < skin.mean() < 0.6  # hands drawn, not a blank canvas
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["watertight"] and s["vertices"] == 778
    assert s["renderer"] == "opengl"  # EGL starts on these machines
    assert 0.17 < s["hand_length_m"] < 0.20
    assert "wrote" in capsys.readouterr().out


def test_bad_model_path_is_a_clear_error(tmp_path, capsys):
    assert main(["hand", "info", "--model", str(tmp_path / "MANO_RIGHT.pkl")]) == 2
    assert "mano.is.tue.mpg.de" in capsys.readouterr().err
