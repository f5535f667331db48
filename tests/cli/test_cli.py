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


def _metrics_json(path, per_sample, data="data/rgbd_eval"):
    path.mkdir(parents=True, exist_ok=True)
    doc = {"data": data, "samples": len(next(iter(per_sample.values()))), "metrics": {"gcn": {"per_sample": per_sample}}}
    (path / "metrics.json").write_text(json.dumps(doc))
    return path


def test_eval_compare_prints_paired_differences_and_writes_json(tmp_path, capsys):
    x = np.linspace(1.0, 3.0, 20)
    a = _metrics_json(tmp_path / "a", {"cd_hand_cm2": list(x), "fscore_hand_5mm": list(x / 10), "occ": [0.2] * 20})
    b = _metrics_json(tmp_path / "b", {"cd_hand_cm2": list(x + 0.5), "fscore_hand_5mm": list(x / 10 + 0.01 * np.sin(x * 7)),
                                       "occ": [0.2] * 20})
    assert main(["eval", "compare", str(a), str(b / "metrics.json"), "--json", str(tmp_path / "cmp.json")]) == 0
    out = capsys.readouterr().out
    assert "| gcn/cd_hand_cm2 | 2.000 | 2.500 | **-0.50** [-0.50, -0.50] | 20 |" in out
    assert "gcn/fscore_hand_5mm" in out and "Equal in A and B for every sample (left out): gcn/occ" in out
    rows = json.loads((tmp_path / "cmp.json").read_text())["rows"]
    assert rows[0]["score"] == "gcn/cd_hand_cm2" and rows[0]["diff"] == pytest.approx(-0.5) and rows[0]["significant"]
    assert main(["eval", "compare", str(a), str(b), "--key", "fscore"]) == 0
    assert "cd_hand" not in capsys.readouterr().out
    assert main(["eval", "compare", str(a), str(b), "--where", "gcn/occ>=0.2", "--key", "cd_hand"]) == 0
    assert "samples where gcn/occ>=0.2" in capsys.readouterr().out
    assert main(["eval", "compare", str(a), str(b), "--where", "gcn/occ>0.5"]) == 2
    assert "only 0 sample(s) satisfy" in capsys.readouterr().err


def test_eval_ablation_tabulates_variants_against_the_base(tmp_path, capsys):
    x = np.linspace(1.0, 3.0, 20)
    full = _metrics_json(tmp_path / "full", {"cd_hand_cm2": list(x), "eh_cm": list(x / 2)})
    nomam = _metrics_json(tmp_path / "nomam", {"cd_hand_cm2": list(x + 0.5), "eh_cm": list(x / 2 + np.sin(x * 7))})
    rgb = _metrics_json(tmp_path / "rgb", {"cd_hand_cm2": list(x + 4.0), "eh_cm": list(x / 2 + 1.0)})
    argv = ["eval", "ablation", f"full={full}", f"w/o MAM={nomam / 'metrics.json'}", str(rgb), "--key", "eh", "--key", "cd_hand",
            "--json", str(tmp_path / "ab.json"), "--plot", str(tmp_path / "ab.png")]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert mpimg.imread(tmp_path / "ab.png").shape[1] > 600 and f"wrote {tmp_path / 'ab.png'}" in out
    assert "| variant | gcn/eh_cm | gcn/cd_hand_cm2 |" in out and "| full (means) | 1.000 | 2.000 |" in out
    assert "| w/o MAM | " in out and "| rgb | **+1.00** [+1.00, +1.00] | **+4.00** [+4.00, +4.00] |" in out
    doc = json.loads((tmp_path / "ab.json").read_text())
    assert doc["scores"] == ["gcn/eh_cm", "gcn/cd_hand_cm2"] and doc["base"] == "full"
    assert doc["rows"][1]["cells"]["gcn/cd_hand_cm2"]["diff"] == pytest.approx(4.0)
    other = _metrics_json(tmp_path / "o", {"cd_hand_cm2": list(x), "eh_cm": list(x)}, data="data/elsewhere")
    assert main(["eval", "ablation", str(full), str(other)]) == 2
    assert "o and the base full were evaluated on different data" in capsys.readouterr().err
    assert main(["eval", "ablation", str(full), str(tmp_path / "missing")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_eval_compare_errors_are_clear(tmp_path, capsys):
    a = _metrics_json(tmp_path / "a", {"s": [1.0, 2.0]})
    other = _metrics_json(tmp_path / "o", {"s": [1.0, 3.0]}, data="data/elsewhere")
    assert main(["eval", "compare", str(a), str(tmp_path / "missing")]) == 2
    assert "no such file" in capsys.readouterr().err
    (tmp_path / "bad.json").write_text("{not json")
    assert main(["eval", "compare", str(a), str(tmp_path / "bad.json")]) == 2
    assert "not valid JSON" in capsys.readouterr().err
    assert main(["eval", "compare", str(a), str(other)]) == 2
    assert "different data" in capsys.readouterr().err
    assert main(["eval", "compare", str(a), str(other), "--ignore-data"]) == 0


@pytest.mark.parametrize("argv", [
    ["eval", "metrics", "--pred", "p.npz", "--gt", "g.npz", "--protocol", "freihand"], ["eval", "da-pose", "--data", "d"],
    ["eval", "rgbd-recon", "--data", "d"], ["predict", "hand", "--image", "x.jpg"],
    ["predict", "da-pose", "--image", "x.jpg"], ["predict", "rgbd-recon", "--rgb", "x.png", "--depth", "d.png"],
    ["fit", "sparse-view", "--data", "d"], ["render", "sparse-view", "--model", "m.pt", "--pose", "p.json"],
    ["hand", "demo"]], ids=lambda a: " ".join(a[:2]))
def test_a_folder_in_use_by_another_job_is_refused(tmp_path, capsys, argv):
    """Every command that writes an output folder holds its lock: a second job on it stops at once
    with one line naming the first, before reading its inputs or writing anything."""
    from tests.jobs.helpers import holding

    out = tmp_path / "out"
    with holding(out) as other:
        assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(f"hoikit: error: {out} is in use by another hoikit job: pid {other.pid} ")
    assert sorted(p.name for p in out.iterdir()) == [".hoikit.lock"]  # the killed holder's, nothing else
