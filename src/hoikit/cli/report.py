"""``hoikit report ...``: work on the HTML reports other commands write.

    hoikit report combine --out out/demo/report.html out/demo/da_pose out/demo/sparse_view_fit \\
        --title "hoikit demo"

``combine`` merges reports into one self-contained page (:func:`hoikit.report.parts.combine_reports`):
each input is a ``report.html``, its ``report.parts.json`` bundle, or a folder holding them.
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["add_parser", "run_combine"]


def run_combine(args: argparse.Namespace) -> int:
    from ..report.parts import combine_reports, read_parts

    if not args.inputs:
        raise ValueError("report combine: give at least one input report (a report.html, its .parts.json or a "
                         "folder holding them), e.g. hoikit report combine --out all.html out/a out/b")
    out = combine_reports(args.out, args.inputs, title=args.title, subtitle=args.subtitle)
    _, _, sections = read_parts(out)
    size = out.stat().st_size / 1e6
    print(f"combined {len(args.inputs)} report(s), {len(sections)} sections, into {out} ({size:.1f} MB) "
          f"and {out.with_name(out.stem + '.parts.json').name}")
    return 0


def add_parser(sub) -> None:
    """Add ``report`` (with ``combine``) to the top-level ``hoikit`` subparsers ``sub``."""
    p = sub.add_parser("report", help="combine the HTML reports of several commands into one page",
                       description="Report commands.")
    rs = p.add_subparsers(dest="report_cmd", required=True, metavar="{combine}")
    c = rs.add_parser("combine", help="merge report.html files into one self-contained page",
                      description="Merge reports (each a report.html with its report.parts.json beside it, the "
                                  ".parts.json itself, or a folder holding them) into one self-contained page: a "
                                  "table of contents, then one part per input. Also writes <OUT stem>.parts.json.")
    c.add_argument("--out", type=Path, required=True, help="the combined .html (may be one of the inputs)")
    c.add_argument("inputs", nargs="*", type=Path, metavar="IN", help="report.html, .parts.json or folder")
    c.add_argument("--title", default="hoikit demo", help="page title (default: hoikit demo)")
    c.add_argument("--subtitle", default="", help="a line under the title")
    c.set_defaults(func=run_combine)
