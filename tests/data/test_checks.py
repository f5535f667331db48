"""Output-path and sample-index checks (hoikit.data.checks): what they accept, what they name, and
that they create nothing."""

import os
from pathlib import Path

import numpy as np
import pytest

from hoikit.data.checks import check_output_dir, check_output_file, resolve_index
from tests.fs import can_write


@pytest.fixture
def unwritable(tmp_path):
    """A folder no file can be made in: permission bits where they bind, else a kernel file system."""
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o500)
    yield d if not can_write(d) else (Path("/sys") if Path("/sys").is_dir() and not can_write(Path("/sys")) else None)
    d.chmod(0o700)


def _tree(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def test_output_dir(tmp_path, unwritable):
    assert check_output_dir(tmp_path / "a" / "b") == tmp_path / "a" / "b"  # made later, by the writer
    assert check_output_dir(tmp_path) == tmp_path
    assert _tree(tmp_path) == ["ro"]  # nothing made, not even the probe
    f = tmp_path / "f.txt"
    f.write_text("x")
    with pytest.raises(ValueError, match=r"--out .*f\.txt: is an existing file, not a folder; fix: "):
        check_output_dir(f)
    with pytest.raises(ValueError, match=r"--out-dir .*f\.txt/run: .*f\.txt is a file, so no folder can be made"):
        check_output_dir(f / "run", "--out-dir")
    if unwritable is None:
        pytest.skip("no unwritable folder on this machine")
    with pytest.raises(ValueError, match="cannot write in .*; fix: choose a folder you can write to"):
        check_output_dir(unwritable / "new")
    with pytest.raises(ValueError, match="cannot write in"):
        check_output_dir(unwritable)
    assert not (unwritable / "new").exists() and not os.listdir(tmp_path / "ro")


def test_output_file(tmp_path, unwritable):
    assert check_output_file(tmp_path / "x" / "s.png", suffixes=(".png", ".jpg")) == tmp_path / "x" / "s.png"
    assert check_output_file(tmp_path / "S.JPG", suffixes=(".png", ".jpg")).name == "S.JPG"  # case-blind
    assert _tree(tmp_path) == ["ro"]
    with pytest.raises(ValueError, match=r"--out .*: is a folder; fix: give a file path, e.g. .*out\.png"):
        check_output_file(tmp_path, suffixes=(".png",))
    with pytest.raises(ValueError, match=r"--plot .*x\.gif: cannot write a \.gif file; fix: end the name in \.png, \.svg"):
        check_output_file(tmp_path / "x.gif", "--plot", (".png", ".svg"))
    with pytest.raises(ValueError, match="suffix-less"):
        check_output_file(tmp_path / "x", suffixes=(".png",))
    (tmp_path / "f").write_text("")
    with pytest.raises(ValueError, match="is a file, so no folder can be made"):
        check_output_file(tmp_path / "f" / "x.json", "--json")
    if unwritable is not None:
        with pytest.raises(ValueError, match="cannot write in"):
            check_output_file(unwritable / "x.png")


def test_resolve_index():
    assert [resolve_index(i, 3) for i in (0, 2, -1, -3)] == [0, 2, 2, 0]
    assert resolve_index(np.int64(1), 3) == 1
    with pytest.raises(ValueError, match=r"--index 3: out of range, the dataset has 3 sample\(s\); fix: use 0\.\.2 "
                                         r"\(or -3\.\.-1, counted from the end\)"):
        resolve_index(3, 3)
    with pytest.raises(ValueError, match="--index -4: out of range"):
        resolve_index(-4, 3)
    with pytest.raises(ValueError, match="holds no samples"):
        resolve_index(0, 0)
    with pytest.raises(ValueError, match="not an integer"):
        resolve_index(1.0, 3)
    with pytest.raises(ValueError, match="not an integer"):
        resolve_index(True, 3)
