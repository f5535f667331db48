"""The ablation forest plot: one panel per score, dark bars where the interval excludes 0."""

import matplotlib.image as mpimg
import numpy as np
import pytest

from hoikit.metrics import AblationTable, ablation_table
from hoikit.report import ablation_figure


def _doc(per_sample):
    return {"data": "d", "metrics": {"gcn": {"per_sample": per_sample}}}


def test_ablation_figure_draws_a_panel_per_score(tmp_path):
    rng = np.random.default_rng(0)
    x = rng.normal(5, 1, 40)
    base = _doc({"cd": list(x), "eh": list(x / 2), "fo": list(x / 10)})
    big = _doc({"cd": list(x + 3.0), "eh": list(x / 2 + 1.0), "fo": list(x / 10 - 0.2)})  # every difference significant
    noise = _doc({"cd": list(x + rng.normal(0, 1, 40)), "eh": list(x / 2 + rng.normal(0, 1, 40))})  # none; no fo
    t = ablation_table(base, [("big", big), ("noise", noise)], base_name="full")
    png = ablation_figure(t, tmp_path / "ab.png", columns=2)
    img = mpimg.imread(png)[..., :3]
    assert png.exists() and not (tmp_path / "ab.tmp.png").exists()
    assert img.shape[1] == pytest.approx(2 * 3.1 * 110, abs=2)  # two panels a row, two rows for three scores
    assert img.shape[0] == pytest.approx(2 * (0.9 + 0.32 * 2) * 110, abs=2)
    dark = (np.abs(img - np.array([0x1F, 0x3B, 0x73]) / 255).max(-1) < 0.05).sum()
    grey = (np.abs(img - 0.6).max(-1) < 0.02).sum()
    assert dark > 100 and grey > 100  # the significant bars and the others are both drawn
    with pytest.raises(ValueError, match="no score or no variant"):
        ablation_figure(AblationTable("full", [], {}, []), tmp_path / "empty.png")
