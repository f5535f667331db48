"""hoikit.report.html: one self-contained file (embedded images, inlined plotly), the items it
renders, its errors; the .parts.json bundle beside it (a byte-identical round trip), per-vertex
colours and several meshes in one view; and, in headless Chromium, a page that draws (not blank,
the 3D mesh shown) without console errors or network requests."""

from __future__ import annotations

import base64
import io
import json
import re

import numpy as np
import pytest
import torch
from PIL import Image as PILImage

from hoikit.hand import HandModel
from hoikit.hand.joints import KEYPOINT_PARENTS
from hoikit.report import (
    PARTS_FORMAT, PARTS_VERSION, Image, Mesh3D, Row, Section, Table, Text, png_data_uri, read_parts, render_report,
    write_report,
)

from .chromium import chromium_path, load_page

needs_chromium = pytest.mark.skipif(chromium_path() is None, reason="headless Chromium not installed "
                                    "(Debian: apt-get install -y chromium; `make test` installs it)")

BONES = [(KEYPOINT_PARENTS[j], j) for j in range(1, 21)]


@pytest.fixture(scope="module")
def hand():
    """A posed built-in hand half a metre in front of the camera, back of the hand towards it."""
    from hoikit.pipelines.da_pose.config import MEAN_ORIENTATION

    m = HandModel(flat_hand_mean=True)
    pose = torch.zeros(1, 48)
    pose[0, :3] = torch.tensor(MEAN_ORIENTATION)
    out = m(pose)
    t = torch.tensor([0.0, 0.0, 0.5])
    return (out.vertices[0] + t).double().numpy(), m.faces.numpy(), (out.joints[0] + t).double().numpy()


def _decode(uri: str) -> np.ndarray:
    assert uri.startswith("data:image/png;base64,")
    return np.asarray(PILImage.open(io.BytesIO(base64.b64decode(uri.split(",", 1)[1]))))


def _report(hand, tmp_path, mesh=True):
    v, f, j = hand
    rng = np.random.default_rng(0)
    rgb = (rng.random((64, 64, 3)) * 255).astype(np.uint8)
    items = [Row([Image(rgb, "noise"), Image(torch.rand(3, 32, 48), "a CHW tensor"), Image(rgb[..., 0] > 128, "mask")]),
             Table([["MPJPE (mm)", 12.3456, None], ["AUC", float("nan"), 1]], ["metric", "a", "b"], "numbers <&>"),
             Text("plain <b>escaped</b> text")]
    if mesh:
        items.append(Mesh3D(v, f, "the hand", points=j, edges=BONES, opacity=0.8))
    return write_report(tmp_path / "r.html", [Section("Part one", items, "intro")], title="test report", subtitle="sub")


def test_one_self_contained_file(tmp_path, hand):
    path = _report(hand, tmp_path)
    html = path.read_text()
    assert html.startswith("<!DOCTYPE html>") and "<title>test report</title>" in html
    assert not list(tmp_path.glob(".*tmp*"))  # written atomically, no leftovers
    # nothing to fetch: no external script, stylesheet or image
    assert not re.search(r'<(script|link|img)[^>]*\s(src|href)="(https?:)?//', html)
    assert len(re.findall(r'<img class="px" src="data:image/png;base64,', html)) == 3
    from plotly.offline import get_plotlyjs

    assert get_plotlyjs()[:2000] in html and html.count("Plotly.newPlot") == 1  # plotly.js inlined once
    assert "plain &lt;b&gt;escaped&lt;/b&gt; text" in html and "numbers &lt;&amp;&gt;" in html
    assert "<td>12.35</td>" in html and html.count("<td>&ndash;</td>") == 2  # None and NaN


def test_no_script_without_a_mesh(tmp_path, hand):
    html = _report(hand, tmp_path, mesh=False).read_text()
    assert "<script" not in html and len(html) < 100_000


def test_images_are_embedded_losslessly():
    a = (np.arange(64 * 48 * 3) % 251).astype(np.uint8).reshape(64, 48, 3)
    uri, size = png_data_uri(a)
    assert size == (64, 48) and np.array_equal(_decode(uri), a)
    f = torch.rand(3, 16, 8)
    assert _decode(png_data_uri(f)[0]).shape == (16, 8, 3)
    assert _decode(png_data_uri(np.ones((5, 7), bool))[0]).max() == 255
    assert _decode(png_data_uri(PILImage.fromarray(a))[0]).shape == (64, 48, 3)
    # small crops are zoomed by a whole factor
    html = render_report({"s": [Image(np.zeros((64, 64, 3), np.uint8))]})
    assert 'width="192" height="192"' in html


def test_bad_items_are_named(hand):
    v, f, _ = hand
    with pytest.raises(ValueError, match="report item"):
        render_report({"s": [object()]})
    with pytest.raises(ValueError, match="vertices must be"):
        render_report({"s": [Mesh3D(v[:, :2], f)]})
    with pytest.raises(ValueError, match="faces index vertices"):
        render_report({"s": [Mesh3D(v[:10], f)]})
    with pytest.raises(ValueError, match="NaN"):
        render_report({"s": [Mesh3D(np.full_like(v, np.nan), f)]})
    with pytest.raises(ValueError, match="an Image needs"):
        render_report({"s": [Image(np.zeros((4, 4, 5)))]})
    with pytest.raises(ValueError, match="Section objects"):
        render_report(["not a section"])


def plotly_figures(html: str) -> dict:
    """``{div id: (data, layout)}`` of every ``Plotly.newPlot`` call of a page (its JSON parsed)."""
    dec, out = json.JSONDecoder(), {}
    for m in re.finditer(r'Plotly\.newPlot\(\s*"([^"]+)",\s*', html):
        data, end = dec.raw_decode(html, m.end())
        layout, _ = dec.raw_decode(html, re.match(r",\s*", html[end:]).end() + end)
        out[m.group(1)] = (data, layout)
    return out


def _rich_sections(hand, tmp_path):
    """Every kind of item and cell, every Image input form, a mesh with colours and a second mesh."""
    v, f, j = hand
    rng = np.random.default_rng(1)
    rgb = (rng.random((20, 30, 3)) * 255).astype(np.uint8)
    PILImage.fromarray(rgb).save(tmp_path / "file.png")
    colours = np.clip(v - v.min(0), 0, None) / np.ptp(v, 0)  # floats in [0, 1]
    ball = Mesh3D(v[:50] * 0.5 + [0.05, 0, 0.5], f[:0], color="#8fb3e6", opacity=0.6,
                  vertex_colors=np.full((50, 3), 200, np.uint8))
    return [
        Section("Images", [Row([Image(rgb, "uint8"), Image(torch.rand(3, 9, 13), "CHW <tensor>", width=100),
                                Image(rgb[..., 1] > 99, "mask"), Image(PILImage.fromarray(rgb)),
                                Image(tmp_path / "file.png", "a file")]), "a plain str item"], "with intro"),
        Section("Cells", [Table([["a", 1.23456, None, float("nan"), float("inf"), -float("inf")],
                                 [np.float32(0.1), np.int64(7), True, np.bool_(False), torch.tensor(2.5), 10**20]],
                                ["k", 1, "b"], "cap <&>", fmt="{:.2f}"),
                          Table([[1]]), Text("<i>raw</i>", raw=True), Text("esc <i>")]),
        Section("Meshes", [Mesh3D(torch.tensor(v, dtype=torch.float32), f, "hand", points=j, edges=BONES,
                                  vertex_colors=colours, extra=[ball], height=300, opacity=0.9),
                           Mesh3D(v, f, camera_view=False, color="#123456", points=j)]),
    ]


def test_bundle_round_trip_is_byte_identical(tmp_path, hand):
    secs = _rich_sections(hand, tmp_path)
    page = write_report(tmp_path / "out" / "report.html", secs, title="round <trip>", subtitle="sub")
    bundle = tmp_path / "out" / "report.parts.json"
    assert bundle.is_file() and not list(bundle.parent.glob(".*tmp*"))
    title, subtitle, back = read_parts(page)
    assert (title, subtitle) == ("round <trip>", "sub") and [s.title for s in back] == ["Images", "Cells", "Meshes"]
    html = page.read_text()
    assert render_report(back, title, subtitle) == html  # the same bytes as the original page
    # images come back as the page's own data URIs; tables keep their cells' printed values
    uris = re.findall(r'<img class="px" src="(data:image/png;base64,[^"]+)"', html)
    assert [it.data for it in back[0].items[0].items] == uris and len(uris) == 5
    assert back[1].items[0].rows[0][3] != back[1].items[0].rows[0][3]  # NaN stays NaN
    assert back[1].items[0].rows[1][5] == 10**20 and back[1].items[0].rows[1][4] == "tensor(2.5000)"
    doc = json.loads(bundle.read_text())
    assert doc["format"] == PARTS_FORMAT and doc["version"] == PARTS_VERSION == 1 and doc["title"] == title
    mesh = doc["sections"][2]["items"][0]
    assert mesh["type"] == "mesh3d" and np.array_equal(mesh["vertices"], np.round(hand[0].astype(np.float32).astype(np.float64), 5))
    assert len(mesh["extra"]) == 1 and mesh["extra"][0]["vertex_colors"][0] == [200, 200, 200]
    assert doc["sections"][0]["items"][1] == {"type": "text", "text": "a plain str item", "raw": False}
    # rewriting what was read gives the same bundle; the {title: items} form writes one too
    write_report(tmp_path / "again.html", back, title, subtitle)
    assert (tmp_path / "again.parts.json").read_text() == bundle.read_text()
    write_report(tmp_path / "d.html", {"only": [Text("x")]})
    assert read_parts(tmp_path / "d.parts.json")[2][0].items[0] == Text("x")


def test_no_bundle_on_request(tmp_path):
    write_report(tmp_path / "r.html", {"s": ["x"]})
    assert (tmp_path / "r.parts.json").is_file()
    write_report(tmp_path / "r.html", {"s": ["y"]}, parts=False)  # a stale bundle would contradict the page
    assert (tmp_path / "r.html").is_file() and not (tmp_path / "r.parts.json").exists()
    with pytest.raises(FileNotFoundError, match=r"r\.parts\.json .*re-run the command"):
        read_parts(tmp_path / "r.html")


def test_png_data_uris_are_embedded_as_they_are():
    a = (np.arange(7 * 11 * 3) % 256).astype(np.uint8).reshape(7, 11, 3)
    uri, size = png_data_uri(a)
    assert png_data_uri(uri) == (uri, (7, 11)) and size == (7, 11)
    assert render_report({"s": [Image(uri, "c")]}) == render_report({"s": [Image(a, "c")]})
    assert f'src="{uri}" width="165" height="105"' in render_report({"s": [Image(uri)]})  # zoomed 15x as an array
    with pytest.raises(ValueError, match="base64 PNG"):
        png_data_uri("data:image/png;base64,@@@@")
    with pytest.raises(ValueError, match="must hold a PNG"):
        png_data_uri("data:image/png;base64," + base64.b64encode(b"GIF89a" + bytes(30)).decode())


def test_vertex_colours_and_extra_meshes_reach_plotly(hand):
    v, f, j = hand
    c = np.zeros((len(v), 3))
    c[:, 1] = np.linspace(0, 1, len(v))
    obj = Mesh3D(v + [0.1, 0, 0], f, color="#8fb3e6", opacity=0.5,
                 vertex_colors=torch.full((len(v), 3), 7, dtype=torch.uint8), points=j[:2], edges=[(0, 1)])
    html = render_report({"s": [Mesh3D(v, f, points=j, edges=BONES, vertex_colors=c, extra=[obj])]})
    ((data, layout),) = plotly_figures(html).values()
    assert [t["type"] for t in data] == ["mesh3d", "scatter3d", "scatter3d", "mesh3d", "scatter3d", "scatter3d"]
    hand_t, obj_t = data[0], data[3]
    assert hand_t["vertexcolor"][0] == "rgb(0,0,0)" and hand_t["vertexcolor"][-1] == "rgb(0,255,0)"
    assert hand_t["vertexcolor"][len(v) // 2] == f"rgb(0,{round(255 * (len(v) // 2) / (len(v) - 1))},0)"
    assert len(hand_t["vertexcolor"]) == len(v) and obj_t["vertexcolor"] == ["rgb(7,7,7)"] * len(v)
    assert obj_t["color"] == "#8fb3e6" and obj_t["opacity"] == 0.5
    assert np.allclose(obj_t["x"], np.round(v[:, 0] + 0.1, 5), atol=0, rtol=0)  # rounded to 10 micrometres
    assert data[1]["x"][:2] == [round(j[0, 0], 5), round(j[1, 0], 5)]  # bones use the rounded points too
    assert layout["height"] == 420 and layout["scene"]["camera"]["up"] == {"x": 0, "y": -1, "z": 0}
    assert "vertexcolor" not in plotly_figures(render_report({"s": [Mesh3D(v, f)]}))["mesh3d-1"][0][0]


def test_bad_colours_and_meshes_are_named(hand):
    v, f, j = hand
    cases = [(dict(vertex_colors=np.zeros((len(v) - 1, 3))), r"vertex_colors must be numeric \(V, 3\) = \(778, 3\)"),
             (dict(vertex_colors=np.full((len(v), 3), 1.5)), r"float vertex_colors must lie in \[0, 1\]"),
             (dict(vertex_colors=np.full((len(v), 3), np.nan)), r"float vertex_colors must lie in \[0, 1\]"),
             (dict(vertex_colors=np.full((len(v), 3), 256)), "integer vertex_colors must lie in 0..255"),
             (dict(vertex_colors=np.full((len(v), 3), "red")), "must be numeric"),
             (dict(extra=["not a mesh"]), "Mesh3D.extra holds Mesh3D meshes, got str"),
             (dict(extra=[Mesh3D(v[:3], f)]), "faces index vertices 0..2"),
             (dict(points=j, edges=[(0, 21)]), "edges index points 0..20"),
             (dict(points=j, edges=[(0, 1, 2)]), r"edges must be \(N, 2\)")]
    for kw, msg in cases:
        with pytest.raises(ValueError, match=msg):
            render_report({"s": [Mesh3D(v, f, **kw)]})
        with pytest.raises(ValueError, match=msg):  # the bundle checks the same way
            write_report("/nonexistent/never.html", {"s": [Mesh3D(v, f, **kw)]})


@needs_chromium
def test_the_check_catches_errors_and_blank_pages(tmp_path):
    # negative controls: the browser check is able to fail
    (tmp_path / "bad.html").write_text('<html><body><p>x</p><script>console.error("boom"); undefinedCall();</script>'
                                       '<img src="http://127.0.0.1:9/a.png"></body></html>')
    r = load_page(tmp_path / "bad.html", settle_s=0.2)
    assert any("boom" in e for e in r.errors) and any("undefinedCall" in e for e in r.errors)
    assert any(u.startswith("http://127.0.0.1") for u in r.requests)  # loopback only: nothing leaves the machine
    (tmp_path / "blank.html").write_text("<html><body style='background:#fff'></body></html>")
    r = load_page(tmp_path / "blank.html", settle_s=0.1)
    assert not r.errors and r.screenshot.shape == (900, 1200, 3) and r.screenshot.std() < 1.0


@needs_chromium
def test_report_renders_in_headless_chromium(tmp_path, hand):
    path = _report(hand, tmp_path)
    r = load_page(path, size=(1200, 900), clip_selector=".js-plotly-plot")
    assert r.errors == [], r.errors
    assert [u for u in r.requests if not u.startswith(("file:", "data:"))] == []  # offline
    assert r.plots_ready
    shot = r.screenshot
    assert shot.shape == (900, 1200, 3) and shot.std() > 20  # not blank
    PILImage.fromarray(shot).save(tmp_path / "screenshot.png")
    # the WebGL view drew the hand: skin-coloured pixels (R > G > B), not only plotly's blue-grey scene
    (clip,) = r.clips
    c = clip.astype(int)
    skin = (c[..., 0] > c[..., 1]) & (c[..., 1] > c[..., 2]) & (c[..., 0] - c[..., 2] > 30)
    assert skin.mean() > 0.05, skin.mean()
