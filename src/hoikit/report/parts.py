"""The machine-readable side of :mod:`hoikit.report.html`: a report's ``<stem>.parts.json`` bundle
(every section and item as JSON: images as PNG data URIs, meshes rounded to 10 micrometres),
:func:`read_parts` to rebuild the items from it, and :func:`combine_reports` to merge several
reports into one self-contained page (``hoikit report combine``).
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..data.checks import check_output_file
from .html import (
    _CSS, _CSS_COMBINED, _PNG_URI, PARTS_FORMAT, PARTS_VERSION, Image, Mesh3D, Row, Section, Table, Text, _bundle_of,
    _esc, _mesh_data, _Renderer, _write, png_data_uri,
)

__all__ = ["read_parts", "combine_reports"]


def _encoded(it: Any) -> Any:
    """The item with its images as PNG data URIs (encoded once for the page and the bundle)."""
    if isinstance(it, Image):
        return replace(it, data=png_data_uri(it.data)[0])
    return replace(it, items=[_encoded(x) for x in it.items]) if isinstance(it, Row) else it


def _cell_json(v: Any) -> Any:
    """A table cell as JSON that prints the same (non-finite floats as {"nonfinite": "nan"})."""
    if v is None or type(v) in (bool, int, str):
        return v
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return f if math.isfinite(f) else {"nonfinite": repr(f)}
    if isinstance(v, (np.integer, np.bool_)):
        return v.item()
    return str(v)  # the page prints str(v) too


def _item_json(it: Any) -> dict:
    if isinstance(it, Row):
        return {"type": "row", "items": [_item_json(x) for x in it.items]}
    if isinstance(it, Image):
        return {"type": "image", "data": png_data_uri(it.data)[0], "caption": str(it.caption),
                "width": None if it.width is None else int(it.width)}
    if isinstance(it, Table):
        return {"type": "table", "rows": [[_cell_json(c) for c in r] for r in it.rows], "caption": str(it.caption),
                "header": [str(h) for h in it.header] if it.header else None, "fmt": str(it.fmt)}
    if isinstance(it, (Text, str)):
        return {"type": "text", "text": str(it.text), "raw": bool(it.raw)} if isinstance(it, Text) else \
            {"type": "text", "text": it, "raw": False}
    if isinstance(it, Mesh3D):
        return {"type": "mesh3d", **_mesh_data(it)}
    raise ValueError(f"a report item is an Image, Table, Text, Mesh3D, Row or str, got {type(it).__name__}")


def _section_json(s: Section) -> dict:
    return {"title": str(s.title), "text": str(s.text), "items": [_item_json(x) for x in s.items]}


def _mesh_from(d: dict) -> Mesh3D:
    arr = lambda a, t, n: None if a is None else np.asarray(a, t).reshape(-1, n)  # noqa: E731 - [] stays (0, n)
    return Mesh3D(arr(d["vertices"], np.float64, 3), arr(d["faces"], np.int64, 3), d["caption"], d["color"],
                  arr(d["points"], np.float64, 3), None if d["edges"] is None else [tuple(e) for e in d["edges"]],
                  d["height"], d["camera_view"], d["opacity"], arr(d["vertex_colors"], np.uint8, 3),
                  [_mesh_from(x) for x in d["extra"]])


def _item_from(d: dict) -> Any:
    t = d["type"]
    if t == "row":
        return Row([_item_from(x) for x in d["items"]])
    if t == "image":
        if not (isinstance(d["data"], str) and d["data"].startswith(_PNG_URI)):
            raise ValueError("an image's data is not a PNG data URI")
        return Image(d["data"], d["caption"], d["width"])
    if t == "table":
        cell = lambda c: float(c["nonfinite"]) if isinstance(c, dict) else c  # noqa: E731
        return Table([[cell(c) for c in r] for r in d["rows"]], d["header"], d["caption"], d["fmt"])
    if t == "text":
        return Text(d["text"], d["raw"])
    if t == "mesh3d":
        return _mesh_from(d)
    raise ValueError(f"unknown item type {t!r}")


def _resolve(path: str | Path) -> tuple[Path, Path]:
    """``(bundle, page)`` of a report .html, its .parts.json or a folder holding report.html."""
    p = Path(path)
    if p.is_dir():
        b, page = p / "report.parts.json", p / "report.html"
    elif p.name.endswith(".parts.json"):
        b, page = p, p.with_name(p.name[: -len(".parts.json")] + ".html")
    elif p.suffix.lower() in (".html", ".htm"):
        b, page = _bundle_of(p), p
    elif not p.exists():
        raise FileNotFoundError(f"no such report or folder: {p}")
    else:
        raise ValueError(f"{p}: expected a report .html, its .parts.json or a folder holding report.html")
    if not b.is_file():
        why = f"{page} was written without it" if page.is_file() else f"no {page} either"
        raise FileNotFoundError(f"no report bundle {b} ({why}); re-run the command that writes {page} "
                                "(hoikit writes <stem>.parts.json beside every report it writes)")
    return b, page


def _load(path: str | Path) -> tuple[str, str, list[tuple[str, str, list[Section]]], bool]:
    """``(title, subtitle, [(part title, part subtitle, sections)], combined)`` of a bundle."""
    b, page = _resolve(path)
    fix = f"re-run the command that wrote {page} to rewrite it and its bundle"
    try:
        doc = json.loads(b.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{b} is not a readable report bundle ({e}); {fix}") from e
    got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
    if got != PARTS_FORMAT:
        raise ValueError(f"{b} is not a hoikit report bundle (format {got!r}, expected {PARTS_FORMAT!r}); {fix}")
    v = doc.get("version")
    if type(v) is not int or not 1 <= v <= PARTS_VERSION:
        raise ValueError(f"{b}: bundle version {v!r}, this hoikit reads 1..{PARTS_VERSION}; {fix} with this hoikit")
    where = "the header"
    try:
        title, sub, heads = str(doc["title"]), str(doc["subtitle"]), doc.get("parts")
        parts = [(title, sub, [])] if heads is None else [(str(h["title"]), str(h["subtitle"]), []) for h in heads]
        for i, s in enumerate(doc["sections"]):
            where = f"section {i}"
            k = 0 if heads is None else s["part"]
            if type(k) is not int or not 0 <= k < len(parts):
                raise ValueError(f"part index {k!r} of {len(parts)} parts")
            parts[k][2].append(Section(str(s["title"]), [_item_from(x) for x in s["items"]], str(s["text"])))
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as e:
        raise ValueError(f"{b}: corrupt report bundle ({where}: {type(e).__name__}: {e}); {fix}") from e
    return title, sub, parts, heads is not None


def read_parts(path: str | Path) -> tuple[str, str, list[Section]]:
    """The title, subtitle and sections of a report, rebuilt from its ``.parts.json`` bundle.

    ``render_report(sections, title, subtitle)`` of the result is byte for byte the page
    :func:`write_report` wrote (images come back as their PNG data URIs, meshes as the rounded
    arrays the page shows). Of a combined page (:func:`combine_reports`) the sections of all its
    parts, each titled ``"<part title>: <section title>"``.

    Args:
        path: a report ``.html`` (its bundle beside it), the ``.parts.json`` itself, or a folder
            holding ``report.html`` / ``report.parts.json``.

    Raises:
        FileNotFoundError: no such report, or a report without its bundle (the message names the fix).
        ValueError: a corrupt bundle, or one not in this format or version.
    """
    title, sub, parts, combined = _load(path)
    if not combined:
        return title, sub, parts[0][2]
    return title, sub, [Section(f"{pt}: {s.title}", s.items, s.text) for pt, _, secs in parts for s in secs]


def combine_reports(out_path: str | Path, inputs: Sequence[str | Path], title: str = "hoikit demo",
                    subtitle: str = "") -> Path:
    """Merge several reports into one self-contained page (and its own ``.parts.json``).

    Each input becomes one part: a banner with its title (and subtitle), then its sections one
    heading level down; a table of contents with in-page links (``#part-K``, ``#part-K-J``) opens
    the page, and plotly.js is inlined once however many parts hold meshes. A combined page given
    as an input contributes its parts as they are. All inputs are read before anything is
    written, so ``out_path`` may be one of them.

    Args:
        out_path: the combined ``.html`` (parent folders are made).
        inputs: report ``.html`` files, their ``.parts.json`` bundles or folders holding them.
        title: page title and heading.
        subtitle: a line under the heading.

    Returns:
        The combined HTML file's path.

    Raises:
        ValueError: no inputs, an input's bundle is corrupt, or an ``out_path`` that is a folder,
            lies under a file or cannot be written.
        FileNotFoundError: an input or its bundle is missing.
    """
    inputs = [inputs] if isinstance(inputs, (str, Path)) else list(inputs)
    if not inputs:
        raise ValueError("combine_reports needs at least one input report (a report.html, its .parts.json "
                         "or a folder holding them), got none")
    check_output_file(out_path, "--out")
    parts = [p for x in inputs for p in _load(x)[2]]
    r, toc, body = _Renderer(), [], []
    for k, (pt, ps, secs) in enumerate(parts, 1):
        links = " &middot; ".join(f'<a href="#part-{k}-{j}">{_esc(s.title)}</a>' for j, s in enumerate(secs, 1))
        toc.append(f'<li><a href="#part-{k}">{_esc(pt)}</a>'
                   + (f'<span class="toc-s"> &mdash; {links}</span>' if links else "") + "</li>")
        body.append(f'<div class="part" id="part-{k}"><h2 class="part">{_esc(pt)}<a href="#contents">&uarr; contents</a>'
                    "</h2>" + (f'<p class="sub">{_esc(ps)}</p>' if ps else ""))
        for j, s in enumerate(secs, 1):
            body += r.section(s, "h3", f' id="part-{k}-{j}"')
        body.append("</div>")
    nav = '<nav class="toc" id="contents"><ol>' + "".join(toc) + "</ol></nav>"
    text = r.page(title, subtitle, [nav] + body, _CSS + _CSS_COMBINED)
    doc = dict(format=PARTS_FORMAT, version=PARTS_VERSION, title=str(title), subtitle=str(subtitle),
               parts=[{"title": pt, "subtitle": ps} for pt, ps, _ in parts],
               sections=[dict(_section_json(s), part=k) for k, (_, _, secs) in enumerate(parts) for s in secs])
    return _write(out_path, text, doc)
