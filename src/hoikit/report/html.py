"""One self-contained, offline HTML report: embedded PNG images, tables, text and plotly 3D meshes.

    from hoikit.report.html import Image, Mesh3D, Row, Section, Table, write_report

    write_report("out/report.html", [
        Section("Example 0", [Row([Image(rgb, "input"), Image(render, "x'")]),
                              Mesh3D(vertices, faces, "mesh m'' (camera frame)", points=joints)]),
        Section("Metrics", [Table([["MPJPE (mm)", 12.3]], header=["metric", "value"])]),
    ])
    # and, from hoikit.report.parts:
    combine_reports("out/demo/report.html", ["out/demo/da_pose", "out/demo/sparse_view_fit/report.html"])

Everything the page needs is inside the one file: images are base64 PNG ``data:`` URIs and
plotly.js (``plotly.offline.get_plotlyjs()``) is inlined once, so the report opens without a
network and can be mailed or archived as is. A page without any :class:`Mesh3D` carries no script.
Meshes are shown in the OpenCV camera frame they are given in (x right, y down, z forward); the
initial 3D view looks down +z with y down, i.e. as the camera saw them.

Beside ``<stem>.html``, :func:`write_report` writes ``<stem>.parts.json``: the page's content in
JSON (format ``hoikit.report.parts``, version 1; images as their PNG data URIs, meshes rounded to
10 micrometres as on the page). :func:`hoikit.report.parts.read_parts` rebuilds the :class:`Section` list from it and
:func:`hoikit.report.parts.combine_reports` merges several reports into one page with a table of contents. An
:class:`Image` whose ``data`` is a ``"data:image/png;base64,..."`` string embeds that PNG as is
(no decode / re-encode), so a report rebuilt from its bundle renders byte for byte the same.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence, Union

import numpy as np

__all__ = ["Image", "Table", "Text", "Mesh3D", "Row", "Section", "write_report", "render_report", "png_data_uri",
           "PARTS_FORMAT", "PARTS_VERSION"]

PARTS_FORMAT = "hoikit.report.parts"  # the bundle's "format" key
PARTS_VERSION = 1  # the bundle's "version" key; read_parts reads this version and older
_PNG_URI = "data:image/png;base64,"


@dataclass
class Image:
    """An image shown inline.

    Attributes:
        data: (H, W, 3) / (H, W) uint8 array, float array in [0, 1] (HWC, or CHW with 1 or 3
            channels), a torch tensor of those forms, a PIL image, a path to an image file, or an
            already-encoded ``"data:image/png;base64,..."`` string (embedded as is).
        caption: text under the image.
        width: display width in CSS pixels (None: the image's own width; images narrower than
            160 px are zoomed by a whole factor, without smoothing).
    """

    data: Any
    caption: str = ""
    width: int | None = None


@dataclass
class Table:
    """A table of rows. Floats are printed with ``fmt``; None prints as an en dash.

    Attributes:
        rows: list of rows, each a sequence of cells (str, int, float, None).
        header: optional column names.
        caption: text above the table.
        fmt: format of float cells.
    """

    rows: Sequence[Sequence[Any]]
    header: Sequence[str] | None = None
    caption: str = ""
    fmt: str = "{:.4g}"


@dataclass
class Text:
    """A paragraph of plain text (escaped), or raw HTML with ``raw=True``."""

    text: str
    raw: bool = False


@dataclass
class Mesh3D:
    """An interactive plotly 3D view of a triangle mesh (and optional keypoints, more meshes).

    Attributes:
        vertices: (V, 3) float, metres (any frame; camera frame shown as the camera saw it).
        faces: (F, 3) int vertex indices.
        caption: text under the view.
        color: mesh colour (CSS).
        points: optional (N, 3) keypoints drawn as markers.
        edges: optional (E, 2) index pairs into ``points`` drawn as lines (e.g. a hand skeleton).
        height: view height in CSS pixels.
        camera_view: start looking down +z with y down (OpenCV camera frame); False: plotly's default.
        opacity: mesh opacity (below 1 shows the keypoints inside).
        vertex_colors: optional (V, 3) per-vertex colours, floats in [0, 1] or integers in
            0..255 (plotly ``vertexcolor``, e.g. a contact or penetration map); overrides ``color``.
        extra: more meshes drawn in the same 3D scene (e.g. the object beside the hand), each
            with its own vertices, faces, colour(s), opacity, points and edges; their caption,
            height and camera_view are not used (the view is this mesh's).
    """

    vertices: Any
    faces: Any
    caption: str = ""
    color: str = "#e7b8a0"
    points: Any = None
    edges: Sequence[tuple[int, int]] | None = None
    height: int = 420
    camera_view: bool = True
    opacity: float = 1.0
    vertex_colors: Any = None
    extra: Sequence["Mesh3D"] = ()


@dataclass
class Row:
    """Items laid out side by side (wrapping on narrow windows)."""

    items: Sequence[Any]


@dataclass
class Section:
    """A titled part of the report holding items (Image, Table, Text, Mesh3D, Row)."""

    title: str
    items: Sequence[Any] = field(default_factory=list)
    text: str = ""


Item = Union[Image, Table, Text, Mesh3D, Row]

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:24px;color:#222;background:#fafafa}
h1{font-size:24px;margin:0 0 4px} h2{font-size:18px;margin:28px 0 8px;border-bottom:1px solid #ccc;padding-bottom:4px}
.sub{color:#666;margin:0 0 12px} .row{display:flex;flex-wrap:wrap;gap:12px;align-items:flex-start;margin:8px 0}
figure{margin:0;display:inline-block;text-align:center} figcaption{font-size:12px;color:#444;margin-top:3px}
img.px{image-rendering:pixelated;border:1px solid #ddd;background:#000}
table{border-collapse:collapse;font-size:13px;margin:6px 0 12px} caption{text-align:left;font-weight:600;padding:4px 0}
th,td{border:1px solid #ccc;padding:3px 8px;text-align:right} th{background:#eee} td:first-child,th:first-child{text-align:left}
.mesh{border:1px solid #ddd;background:#fff} p{max-width:60em}
"""
# a combined page (combine_reports): parts as banners (h2.part), their sections one level down (h3)
_CSS_COMBINED = """
nav.toc{display:inline-block;background:#fff;border:1px solid #ddd;border-radius:6px;padding:8px 18px 8px 4px;font-size:14px}
nav.toc ol{margin:4px 0;padding-left:26px} nav.toc li{margin:3px 0} nav.toc a{color:#1d4f91;text-decoration:none}
nav.toc a:hover{text-decoration:underline} .toc-s{color:#777;font-size:12px} .toc-s a{color:#555}
h2.part{font-size:20px;margin:40px 0 6px;padding:10px 16px;border:0;border-radius:6px;background:#24476b;color:#fff}
h2.part a{float:right;font-size:12px;font-weight:400;color:#c9d8ea;text-decoration:none;margin-top:4px}
.part>.sub{margin:0 0 4px 16px} h3{font-size:17px;margin:24px 0 8px;border-bottom:1px solid #ccc;padding-bottom:4px}
"""


def _uri_png(uri: str) -> bytes:
    """The PNG bytes of a ``data:image/png;base64,`` URI (checked)."""
    try:
        raw = base64.b64decode(uri[len(_PNG_URI):], validate=True)
    except ValueError as e:
        raise ValueError(f"an Image data URI must hold base64 PNG data ({e})") from e
    if raw[:8] != b"\x89PNG\r\n\x1a\n" or raw[12:16] != b"IHDR":
        raise ValueError(f"an Image data URI must hold a PNG, got bytes starting {raw[:8]!r}")
    return raw


def _to_uint8(data: Any) -> np.ndarray:
    """(H, W, 3) or (H, W) uint8 of any form :class:`Image` accepts."""
    if isinstance(data, str) and data.startswith(_PNG_URI):
        data = io.BytesIO(_uri_png(data))
    if isinstance(data, (str, Path, io.BytesIO)):
        from PIL import Image as PILImage

        with PILImage.open(data) as im:
            return np.asarray(im.convert("RGB"))
    try:
        from PIL import Image as PILImage

        if isinstance(data, PILImage.Image):
            return np.asarray(data.convert("RGB"))
    except ImportError:  # pragma: no cover - Pillow comes with matplotlib
        pass
    if hasattr(data, "detach"):  # a torch tensor
        data = data.detach().cpu().numpy()
    a = np.asarray(data)
    if a.ndim == 4 and a.shape[0] == 1:
        a = a[0]
    if a.ndim == 3 and a.shape[0] in (1, 3) and a.shape[-1] not in (1, 3):
        a = np.moveaxis(a, 0, -1)
    if a.ndim == 3 and a.shape[-1] == 1:
        a = a[..., 0]
    if a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[-1] not in (3, 4)):
        raise ValueError(f"an Image needs (H, W), (H, W, 3) or (3, H, W) data, got shape {a.shape}")
    if a.ndim == 3 and a.shape[-1] == 4:
        a = a[..., :3]
    if a.dtype == np.bool_:
        a = a.astype(np.uint8) * 255
    elif a.dtype != np.uint8:
        if not np.issubdtype(a.dtype, np.number):
            raise ValueError(f"an Image needs numeric data, got dtype {a.dtype}")
        a = np.nan_to_num(a.astype(np.float64), nan=0.0)
        a = np.clip(a * 255.0 + 0.5, 0, 255).astype(np.uint8) if a.max(initial=0) <= 1.0 else np.clip(a, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(a)


def png_data_uri(data: Any) -> tuple[str, tuple[int, int]]:
    """``("data:image/png;base64,...", (H, W))`` of an image (any form :class:`Image` accepts;
    a PNG data URI is returned as is)."""
    if isinstance(data, str) and data.startswith(_PNG_URI):
        W, H = struct.unpack(">II", _uri_png(data)[16:24])
        return data, (H, W)
    from PIL import Image as PILImage

    a = _to_uint8(data)
    buf = io.BytesIO()
    PILImage.fromarray(a).save(buf, format="PNG", optimize=True)
    return _PNG_URI + base64.b64encode(buf.getvalue()).decode("ascii"), a.shape[:2]


def _esc(s: Any) -> str:
    return html.escape(str(s), quote=True)


def _cell(v: Any, fmt: str) -> str:
    if v is None:
        return "&ndash;"
    if isinstance(v, (float, np.floating)):
        return "&ndash;" if not math.isfinite(float(v)) else _esc(fmt.format(float(v)))
    return _esc(v)


def _image_html(item: Image) -> str:
    uri, (H, W) = png_data_uri(item.data)
    width = item.width or (W * math.ceil(160 / W) if W < 160 else W)  # small crops: whole-number zoom
    height = round(H * width / W)
    cap = f"<figcaption>{_esc(item.caption)}</figcaption>" if item.caption else ""
    return f'<figure><img class="px" src="{uri}" width="{width}" height="{height}" alt="{_esc(item.caption)}">{cap}</figure>'


def _table_html(item: Table) -> str:
    out = ["<table>"]
    if item.caption:
        out.append(f"<caption>{_esc(item.caption)}</caption>")
    if item.header:
        out.append("<tr>" + "".join(f"<th>{_esc(h)}</th>" for h in item.header) + "</tr>")
    for r in item.rows:
        out.append("<tr>" + "".join(f"<td>{_cell(v, item.fmt)}</td>" for v in r) + "</tr>")
    out.append("</table>")
    return "".join(out)


def _array(x: Any, name: str, cols: int, dtype) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    a = np.asarray(x, dtype=dtype)
    if a.ndim != 2 or a.shape[1] != cols:
        raise ValueError(f"Mesh3D {name} must be (N, {cols}), got shape {a.shape}")
    return a


def _mesh_data(m: Mesh3D) -> dict:
    """The checked content of a mesh as it is drawn: coordinates rounded to 1e-5 m (10 micrometres:
    plenty, and a smaller file), colours as uint8; ``extra`` meshes nested."""
    if not isinstance(m, Mesh3D):
        raise ValueError(f"Mesh3D.extra holds Mesh3D meshes, got {type(m).__name__}")
    v = _array(m.vertices, "vertices", 3, np.float64)
    f = _array(m.faces, "faces", 3, np.int64)
    if not np.isfinite(v).all():
        raise ValueError("Mesh3D vertices contain NaN or inf")
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError(f"Mesh3D faces index vertices 0..{len(v) - 1}, got indices {f.min()}..{f.max()}")
    d = dict(vertices=np.round(v, 5).tolist(), faces=f.tolist(), points=None, edges=None, vertex_colors=None)
    if m.points is not None:
        p = _array(m.points, "points", 3, np.float64)
        d["points"] = np.round(p, 5).tolist()
        none = m.edges is None or len(m.edges) == 0
        e = np.zeros((0, 2), np.int64) if none else _array(m.edges, "edges", 2, np.int64)
        if len(e) and (e.min() < 0 or e.max() >= len(p)):
            raise ValueError(f"Mesh3D edges index points 0..{len(p) - 1}, got indices {e.min()}..{e.max()}")
        d["edges"] = None if m.edges is None else e.tolist()
    if m.vertex_colors is not None:
        c = m.vertex_colors.detach().cpu().numpy() if hasattr(m.vertex_colors, "detach") else np.asarray(m.vertex_colors)
        if c.shape != (len(v), 3) or not np.issubdtype(c.dtype, np.number):
            raise ValueError(f"Mesh3D vertex_colors must be numeric (V, 3) = ({len(v)}, 3), got {c.dtype} {c.shape}")
        if np.issubdtype(c.dtype, np.integer):
            if c.size and (c.min() < 0 or c.max() > 255):
                raise ValueError(f"Mesh3D integer vertex_colors must lie in 0..255, got {c.min()}..{c.max()}")
        else:
            c = c.astype(np.float64)
            if c.size and (not np.isfinite(c).all() or c.min() < 0 or c.max() > 1):
                raise ValueError(f"Mesh3D float vertex_colors must lie in [0, 1] (or pass uint8), got {c.min()}..{c.max()}")
            c = np.round(c * 255.0)
        d["vertex_colors"] = c.astype(np.uint8).tolist()
    d.update(caption=str(m.caption), color=str(m.color), opacity=float(m.opacity), height=int(m.height),
             camera_view=bool(m.camera_view), extra=[_mesh_data(x) for x in (m.extra or ())])
    return d


def _mesh_traces(d: dict, name: str = "mesh") -> list:
    import plotly.graph_objects as go

    v, f = np.asarray(d["vertices"], np.float64).reshape(-1, 3), np.asarray(d["faces"], np.int64).reshape(-1, 3)
    colours = {} if d["vertex_colors"] is None else {"vertexcolor": [f"rgb({r},{g},{b})" for r, g, b in d["vertex_colors"]]}
    traces = [go.Mesh3d(x=v[:, 0].tolist(), y=v[:, 1].tolist(), z=v[:, 2].tolist(), i=f[:, 0].tolist(), j=f[:, 1].tolist(),
                        k=f[:, 2].tolist(), color=d["color"], opacity=d["opacity"], flatshading=False,
                        name=name, **colours,
                        # plotly zeroes the normals of faces smaller than its epsilons (1e-6): a hand in
                        # metres would be shaded flat black without these
                        lighting=dict(ambient=0.65, diffuse=0.6, specular=0.1, roughness=0.8,
                                      facenormalsepsilon=0.0, vertexnormalsepsilon=0.0),
                        lightposition=dict(x=0, y=-1e5, z=-1e5), hoverinfo="skip")]
    if d["points"] is not None:
        p = d["points"]
        if d["edges"]:
            xyz = [[c for a, b in d["edges"] for c in (p[a][i], p[b][i], None)] for i in range(3)]
            traces.append(go.Scatter3d(x=xyz[0], y=xyz[1], z=xyz[2], mode="lines", line=dict(color="#1f4e9a", width=4),
                                       name="bones", hoverinfo="skip"))
        traces.append(go.Scatter3d(x=[q[0] for q in p], y=[q[1] for q in p], z=[q[2] for q in p], mode="markers",
                                   marker=dict(size=3, color="#d62728"), name="joints",
                                   text=[str(i) for i in range(len(p))], hovertemplate="joint %{text}<extra></extra>"))
    for i, x in enumerate(d["extra"]):
        traces += _mesh_traces(x, f"{name} {i + 1}")
    return traces


def _mesh_figure(item: Mesh3D):
    import plotly.graph_objects as go

    scene: dict = dict(aspectmode="data", xaxis_title="x (m)", yaxis_title="y (m)", zaxis_title="z (m)")
    if item.camera_view:
        scene["camera"] = dict(up=dict(x=0, y=-1, z=0), eye=dict(x=0, y=0, z=-2.1), center=dict(x=0, y=0, z=0))
    fig = go.Figure(_mesh_traces(_mesh_data(item)))
    fig.update_layout(scene=scene, height=item.height, width=max(item.height, 420), margin=dict(l=0, r=0, t=0, b=0),
                      showlegend=False, paper_bgcolor="#ffffff")
    return fig


def _mesh_html(item: Mesh3D, div_id: str) -> str:
    import plotly.io as pio

    fig = _mesh_figure(item)
    body = pio.to_html(fig, full_html=False, include_plotlyjs=False, div_id=div_id,
                       config={"displaylogo": False, "responsive": False})
    cap = f"<figcaption>{_esc(item.caption)}</figcaption>" if item.caption else ""
    return f'<figure class="mesh">{body}{cap}</figure>'


class _Renderer:
    def __init__(self) -> None:
        self.meshes = 0

    def item(self, it: Any) -> str:
        if isinstance(it, Row):
            return '<div class="row">' + "".join(self.item(x) for x in it.items) + "</div>"
        if isinstance(it, Image):
            return _image_html(it)
        if isinstance(it, Table):
            return _table_html(it)
        if isinstance(it, Text):
            return it.text if it.raw else f"<p>{_esc(it.text)}</p>"
        if isinstance(it, Mesh3D):
            self.meshes += 1
            return _mesh_html(it, f"mesh3d-{self.meshes}")
        if isinstance(it, str):
            return f"<p>{_esc(it)}</p>"
        raise ValueError(f"a report item is an Image, Table, Text, Mesh3D, Row or str, got {type(it).__name__}")

    def section(self, s: Section, tag: str = "h2", attrs: str = "") -> list[str]:
        out = [f"<section{attrs}><{tag}>{_esc(s.title)}</{tag}>"]
        if s.text:
            out.append(f"<p>{_esc(s.text)}</p>")
        out.extend(self.item(it) for it in s.items)
        out.append("</section>")
        return out

    def page(self, title: str, subtitle: str, body: list[str], css: str = _CSS) -> str:
        head = ['<meta charset="utf-8"><meta name="viewport" content="width=device-width, initial-scale=1">',
                f"<title>{_esc(title)}</title><style>{css}</style>"]
        if self.meshes:
            from plotly.offline import get_plotlyjs

            head.append(f'<script type="text/javascript">{get_plotlyjs()}</script>')
        sub = f'<p class="sub">{_esc(subtitle)}</p>' if subtitle else ""
        return ("<!DOCTYPE html>\n<html lang=\"en\"><head>" + "".join(head) + "</head><body>"
                + f"<h1>{_esc(title)}</h1>{sub}" + "\n".join(body) + "</body></html>\n")


def _sections(sections: Iterable[Section] | Mapping[str, Sequence[Item]]) -> list[Section]:
    if isinstance(sections, Mapping):
        return [Section(str(k), list(v)) for k, v in sections.items()]
    out = list(sections)
    bad = [type(s).__name__ for s in out if not isinstance(s, Section)]
    if bad:
        raise ValueError(f"sections must be Section objects (or a {{title: items}} dict), got {bad[:3]}")
    return out


def render_report(sections: Iterable[Section] | Mapping[str, Sequence[Item]], title: str = "hoikit report",
                  subtitle: str = "") -> str:
    """The report as one HTML string (see :func:`write_report`)."""
    r = _Renderer()
    return r.page(title, subtitle, [h for s in _sections(sections) for h in r.section(s)])


def _bundle_of(page: Path) -> Path:
    return page.with_name(page.stem + ".parts.json")


def _write(path: str | Path, text: str, doc: dict | None) -> Path:
    """Write the page and (``doc`` not None) its bundle, each atomically; no bundle removes a stale one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    files = [(path, text)] + ([] if doc is None else [(_bundle_of(path), json.dumps(doc, separators=(",", ":"), allow_nan=False))])
    tmps = []
    for p, t in files:
        tmp = p.with_name(f".{p.name}.tmp")
        tmp.write_text(t, encoding="utf-8")
        tmps.append((tmp, p))
    for tmp, p in reversed(tmps):  # the bundle first: a page on disk never has an older bundle beside it
        tmp.replace(p)
    if doc is None:
        _bundle_of(path).unlink(missing_ok=True)
    return path


def write_report(path: str | Path, sections: Iterable[Section] | Mapping[str, Sequence[Item]],
                 title: str = "hoikit report", subtitle: str = "", parts: bool = True) -> Path:
    """Write one self-contained HTML file and its ``<stem>.parts.json`` bundle (each atomically).

    Args:
        path: output ``.html`` path (parent folders are made).
        sections: :class:`Section` list, or ``{title: [items]}``; items are :class:`Image`,
            :class:`Table`, :class:`Text`, :class:`Mesh3D`, :class:`Row` or plain strings.
        title: page title and heading.
        subtitle: a line under the heading.
        parts: also write the bundle (see :func:`read_parts`, :func:`combine_reports`); False
            writes none and removes a stale one, so a page and its bundle never disagree.

    Returns:
        The HTML file's path.

    Raises:
        ValueError: an unknown item type or malformed image / mesh data.
    """
    from .parts import _encoded, _section_json

    secs = [Section(s.title, [_encoded(x) for x in s.items], s.text) for s in _sections(sections)]  # PNGs once
    text = render_report(secs, title, subtitle)
    doc = dict(format=PARTS_FORMAT, version=PARTS_VERSION, title=str(title), subtitle=str(subtitle),
               sections=[_section_json(s) for s in secs]) if parts else None
    return _write(path, text, doc)
