"""``hoikit eval metrics``: the table, metrics.json and the PCK figure; unreadable inputs."""

from __future__ import annotations

import json

import matplotlib.image as mpimg
import numpy as np
import pytest
import torch

from hoikit.cli.main import main
from hoikit.hand import HandModel


@pytest.fixture(scope="module")
def hands():
    hand = HandModel(dtype=torch.float64)
    g = torch.Generator().manual_seed(0)
    pose = 0.3 * torch.randn(4, 48, generator=g, dtype=torch.float64)
    out = hand(pose, trans=torch.tensor([[0.0, 0.0, 0.5]], dtype=torch.float64).expand(4, 3))
    return hand, out.joints.numpy(), out.vertices.numpy(), hand.faces.numpy()


def test_cli_eval_writes_table_json_and_pck_png(hands, tmp_path, capsys):
    _, J, V, _ = hands
    rng = np.random.default_rng(0)
    np.savez(tmp_path / "pred.npz", joints=J + rng.normal(0, 0.01, J.shape), vertices=V)
    np.savez(tmp_path / "gt.npz", joints=J, vertices=V)
    assert main(["eval", "metrics", "--pred", str(tmp_path / "pred.npz"), "--gt", str(tmp_path / "gt.npz"),
                 "--protocol", "freihand", "--out", str(tmp_path / "ev")]) == 0
    text = capsys.readouterr().out
    assert "pa_mpjpe_mm" in text
    res = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    assert 5.0 < res["metrics"]["pa_mpjpe_mm"] < 20.0  # 1 cm Gaussian noise per axis, after alignment
    img = mpimg.imread(tmp_path / "ev" / "pck.png")
    assert img.shape[0] > 300 and img[..., :3].std() > 0.05
    assert main(["eval", "metrics", "--pred", str(tmp_path / "nope.npz"), "--gt", str(tmp_path / "gt.npz"),
                 "--protocol", "freihand"]) == 2
    (tmp_path / "bad.npz").write_bytes(b"garbage")
    assert main(["eval", "metrics", "--pred", str(tmp_path / "bad.npz"), "--gt", str(tmp_path / "gt.npz"),
                 "--protocol", "freihand"]) == 2
    assert "not a readable" in capsys.readouterr().err
