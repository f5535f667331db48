"""save_figure: the format the suffix names, written atomically; other suffixes refused."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402

from hoikit.report import FIGURE_SUFFIXES, save_figure  # noqa: E402

MAGIC = {".png": b"\x89PNG", ".jpg": b"\xff\xd8\xff", ".jpeg": b"\xff\xd8\xff", ".pdf": b"%PDF", ".svg": b"<?xml"}


@pytest.mark.parametrize("suffix", FIGURE_SUFFIXES + (".JPG",))
def test_the_suffix_names_the_format(tmp_path, suffix):
    fig, ax = plt.subplots(figsize=(1, 1))
    ax.plot([0, 1], [0, 1])
    out = save_figure(fig, tmp_path / "sub" / f"f{suffix}")
    assert out.read_bytes().startswith(MAGIC[suffix.lower()])
    assert [p.name for p in (tmp_path / "sub").iterdir()] == [f"f{suffix}"]  # no temporary file left


@pytest.mark.parametrize("name", ["f.gif", "f"])
def test_other_suffixes_are_refused_before_writing(tmp_path, name):
    fig, _ = plt.subplots(figsize=(1, 1))
    with pytest.raises(ValueError, match=r"cannot write a (\.gif|suffix-less) figure; end the name in \.png"):
        save_figure(fig, tmp_path / "sub" / name)
    assert not (tmp_path / "sub").exists() and not plt.fignum_exists(fig.number)
