"""``hoikit report combine``: merges the reports of several commands into one page; clear errors."""

from __future__ import annotations

import argparse
import re

import numpy as np
import pytest

from hoikit.cli import report as report_cli
from hoikit.cli.main import main
from hoikit.report import Image, Section, Table, read_parts, write_report


def _parser() -> argparse.ArgumentParser:
    """The top-level parser with ``report`` added the way main.py adds the other commands."""
    p = argparse.ArgumentParser(prog="hoikit")
    report_cli.add_parser(p.add_subparsers(dest="cmd", required=True))
    return p


def _run(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    return args.func(args)


@pytest.fixture
def two(tmp_path):
    img = (np.arange(16 * 16 * 3) % 256).astype(np.uint8).reshape(16, 16, 3)
    write_report(tmp_path / "a" / "report.html", [Section("A1", [Image(img, "a")])], title="first")
    write_report(tmp_path / "b" / "report.html", [Section("B1", [Table([["x", 1.0]])]), Section("B2", ["t"])], title="second")
    return tmp_path


def test_combine(two, capsys):
    out = two / "demo" / "report.html"
    assert _run(["report", "combine", "--out", str(out), str(two / "a"), str(two / "b" / "report.html"),
                 "--title", "my demo", "--subtitle", "all of it"]) == 0
    printed = capsys.readouterr().out
    assert f"combined 2 report(s), 3 sections, into {out}" in printed and "report.parts.json" in printed
    html = out.read_text()
    assert "<h1>my demo</h1>" in html and '<p class="sub">all of it</p>' in html
    assert re.findall(r"<h3>([^<]*)</h3>", html) == ["A1", "B1", "B2"]
    assert read_parts(out)[0] == "my demo" and (two / "demo" / "report.parts.json").is_file()
    # the default title
    _run(["report", "combine", "--out", str(two / "d.html"), str(two / "a")])
    assert "<title>hoikit demo</title>" in (two / "d.html").read_text()


def test_errors(two, capsys):
    with pytest.raises(ValueError, match="give at least one input report"):
        _run(["report", "combine", "--out", str(two / "x.html")])
    with pytest.raises(FileNotFoundError, match="no such report or folder: .*missing"):
        _run(["report", "combine", "--out", str(two / "x.html"), str(two / "a"), str(two / "missing")])
    with pytest.raises(SystemExit) as e:  # --out is required
        _run(["report", "combine", str(two / "a")])
    assert e.value.code == 2 and "--out" in capsys.readouterr().err
    assert not (two / "x.html").exists()


def test_through_the_console_entry_point(two, capsys):
    assert main(["report", "combine", "--out", str(two / "m.html"), str(two / "a"), str(two / "b")]) == 0
    assert main(["report", "combine", "--out", str(two / "m.html")]) == 2
    assert "hoikit: error: report combine: give at least one input report" in capsys.readouterr().err
