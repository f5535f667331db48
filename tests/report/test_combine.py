"""hoikit.report.html.combine_reports: several reports (and their .parts.json bundles) as one
self-contained page with a table of contents; its errors; and, in headless Chromium, the page
drawing every 3D view (per-vertex colours included) without console errors."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
import torch
from PIL import Image as PILImage

from hoikit.hand import HandModel
from hoikit.report import (
    Image, Mesh3D, Row, Section, Table, Text, combine_reports, read_parts, render_report, write_report,
)

from .chromium import chromium_path, load_page
from .test_html import plotly_figures

GREEN, RED = (0.2, 0.75, 0.3), (0.9, 0.1, 0.1)


@pytest.fixture(scope="module")
def reports(tmp_path_factory):
    """Two reports with meshes (one hand coloured green / red by vertex, an object beside it), as
    the CLI commands write them: ``a/report.html`` and ``b/report.html``, bundles beside them."""
    root = tmp_path_factory.mktemp("reports")
    from hoikit.pipelines.da_pose.config import MEAN_ORIENTATION

    m = HandModel(flat_hand_mean=True)
    pose = torch.zeros(1, 48)
    pose[0, :3] = torch.tensor(MEAN_ORIENTATION)  # the back of the hand towards the camera
    v = (m(pose).vertices[0] + torch.tensor([0.0, 0.0, 0.45])).double().numpy()
    f = m.faces.numpy()
    colours = np.where((v[:, 1] < np.median(v[:, 1]))[:, None], GREEN, RED)
    box = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float) * 0.03 + v.mean(0) + [0.03, 0.0, -0.05]
    box_f = [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6], [0, 2, 6],
             [0, 6, 4], [1, 5, 7], [1, 7, 3]]
    rng = np.random.default_rng(0)
    img = lambda h, w: (rng.random((h, w, 3)) * 255).astype(np.uint8)  # noqa: E731
    a = write_report(root / "a" / "report.html", [
        Section("Example 0", [Row([Image(img(32, 32), "x"), Image(img(32, 32), "x'")]),
                              Mesh3D(v, f, "contact map", vertex_colors=colours, extra=[Mesh3D(box, box_f, color="#8fb3e6")])]),
        Section("Metrics", [Table([["MPJPE (mm)", 12.3]], ["metric", "value"])]),
    ], title="hoikit eval da-pose", subtitle="8 held-out samples")
    b = write_report(root / "b" / "report.html", [
        Section("Fit", [Text("fitted on 3 views"), Image(img(24, 72), "strip"), Mesh3D(v, f, "fitted hand")]),
        Section("Metrics of the fit", [Table([["PSNR", 20.0, 25.0]], ["metric", "before", "after"])]),
    ], title="hoikit fit sparse-view")
    return root, a, b


def _image_uris(html: str) -> list[str]:
    return re.findall(r'<img class="px" src="(data:image/png;base64,[^"]+)"', html)


def test_combined_page(reports, tmp_path):
    root, a, b = reports
    # the inputs as a folder and as a report.html
    out = combine_reports(tmp_path / "demo" / "report.html", [root / "a", b], subtitle="every pipeline")
    html = out.read_text()
    from plotly.offline import get_plotlyjs

    js = get_plotlyjs()
    assert html.count(js[:5000]) == 1 and html.count(js[-5000:]) == 1  # plotly.js inlined once only
    assert html.count("<script") == 1 + 2  # plotly.js, and one newPlot call per mesh view
    assert re.findall(r"<h2 class=\"part\">([^<]*)<", html) == ["hoikit eval da-pose", "hoikit fit sparse-view"]
    assert re.findall(r"<h3>([^<]*)</h3>", html) == ["Example 0", "Metrics", "Fit", "Metrics of the fit"]
    assert '<p class="sub">8 held-out samples</p>' in html and '<p class="sub">every pipeline</p>' in html
    assert "<title>hoikit demo</title>" in html and "<h1>hoikit demo</h1>" in html
    # every image of the inputs, in order
    assert _image_uris(html) == _image_uris(a.read_text()) + _image_uris(b.read_text())
    assert len(_image_uris(html)) == 3
    # the contents' links all land on ids of the page, parts and sections alike, and ids are unique
    ids = re.findall(r' id="([^"]+)"', html)
    assert len(ids) == len(set(ids))
    links = re.findall(r'<a href="#([^"]+)"', html)
    assert set(links) <= set(ids) and {"part-1", "part-1-1", "part-1-2", "part-2", "part-2-1", "part-2-2"} <= set(links)
    # both views, the colours of the first and its second mesh
    figs = plotly_figures(html)
    assert sorted(figs) == ["mesh3d-1", "mesh3d-2"]
    data = figs["mesh3d-1"][0]
    assert [t["type"] for t in data] == ["mesh3d", "mesh3d"] and data[1]["color"] == "#8fb3e6"
    assert set(data[0]["vertexcolor"]) == {"rgb(51,191,76)", "rgb(230,26,26)"}
    assert "vertexcolor" not in figs["mesh3d-2"][0][0]


def test_combined_bundle(reports, tmp_path):
    root, a, b = reports
    out = combine_reports(tmp_path / "all.html", [a, root / "b" / "report.parts.json"], title="T", subtitle="S")
    doc = json.loads((tmp_path / "all.parts.json").read_text())
    assert doc["parts"] == [{"title": "hoikit eval da-pose", "subtitle": "8 held-out samples"},
                            {"title": "hoikit fit sparse-view", "subtitle": ""}]
    assert [s["part"] for s in doc["sections"]] == [0, 0, 1, 1]
    title, sub, secs = read_parts(out)
    assert (title, sub) == ("T", "S")
    assert [s.title for s in secs] == ["hoikit eval da-pose: Example 0", "hoikit eval da-pose: Metrics",
                                       "hoikit fit sparse-view: Fit", "hoikit fit sparse-view: Metrics of the fit"]
    same = lambda x: render_report([Section("s", x.items)])  # noqa: E731 - the items themselves unchanged
    assert same(secs[2]) == same(read_parts(b)[2][0])
    # a combined page as an input keeps its parts: combining it again gives the same page
    again = combine_reports(tmp_path / "again.html", [tmp_path / "all.parts.json"], title="T", subtitle="S")
    assert again.read_text() == out.read_text()
    # the output may be one of the inputs (all are read first); parts then add up
    combine_reports(out, [out, a], title="T")
    assert re.findall(r"<h2 class=\"part\">([^<]*)<", out.read_text()) == ["hoikit eval da-pose", "hoikit fit sparse-view",
                                                                         "hoikit eval da-pose"]


def test_errors_are_named(reports, tmp_path):
    root, a, _ = reports
    with pytest.raises(ValueError, match="at least one input report"):
        combine_reports(tmp_path / "x.html", [])
    with pytest.raises(FileNotFoundError, match="no such report or folder: .*nowhere"):
        combine_reports(tmp_path / "x.html", [a, tmp_path / "nowhere"])
    with pytest.raises(FileNotFoundError, match=r"no report bundle .*gone\.parts\.json \(no .*gone\.html either\)"):
        read_parts(tmp_path / "gone.html")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match=r"empty/report\.parts\.json .*re-run the command that writes"):
        read_parts(tmp_path / "empty")
    write_report(tmp_path / "old" / "report.html", {"s": ["x"]}, parts=False)  # as an older hoikit wrote it
    with pytest.raises(FileNotFoundError, match=r"report\.html was written without it\); re-run the command"):
        combine_reports(tmp_path / "x.html", [tmp_path / "old"])
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(ValueError, match="expected a report .html, its .parts.json or a folder"):
        read_parts(tmp_path / "notes.txt")
    good = json.loads((root / "a" / "report.parts.json").read_text())
    bad = {"not json": "{\"format\": ", "not hoikit": json.dumps({"format": "other"}), "a list": "[1, 2]",
           "newer": json.dumps(dict(good, version=99)), "no items": json.dumps(dict(good, sections=[{"title": "t"}])),
           "file image": json.dumps(dict(good, sections=[{"title": "t", "text": "", "items": [
               {"type": "image", "data": "/etc/passwd", "caption": "", "width": None}]}])),
           "bad part": json.dumps(dict(good, parts=[{"title": "p", "subtitle": ""}],
                                       sections=[dict(good["sections"][0], part=-1)]))}
    msgs = {"not json": "is not a readable report bundle", "not hoikit": "format 'other', expected 'hoikit.report.parts'",
            "a list": "format 'list'", "newer": "bundle version 99, this hoikit reads 1..1",
            "no items": r"section 0: KeyError: 'items'", "file image": "not a PNG data URI",
            "bad part": "part index -1 of 1 parts"}
    for name, text in bad.items():
        p = tmp_path / f"{name.replace(' ', '_')}.parts.json"
        p.write_text(text)
        with pytest.raises(ValueError, match=msgs[name]) as e:
            combine_reports(tmp_path / "x.html", [a, p])
        assert str(p) in str(e.value) and "re-run the command that wrote" in str(e.value), str(e.value)
    assert not (tmp_path / "x.html").exists()  # nothing written on an error


@pytest.mark.skipif(chromium_path() is None, reason="headless Chromium not installed "
                    "(Debian: apt-get install -y chromium; `make test` installs it)")
def test_combined_page_draws_in_chromium(reports, tmp_path):
    root, a, b = reports
    out = combine_reports(tmp_path / "report.html", [a, b])
    r = load_page(out, size=(1200, 1800), clip_selector=".js-plotly-plot")
    PILImage.fromarray(r.screenshot).save(tmp_path / "screenshot.png")
    assert r.errors == [] and r.plots_ready and len(r.clips) == 2
    assert [u for u in r.requests if not u.startswith(("file:", "data:"))] == []  # offline
    # the part banner is drawn (its dark blue) and the first view shows both vertex colours
    assert (np.abs(r.screenshot.astype(int) - [0x24, 0x47, 0x6b]).sum(-1) < 12).mean() > 0.01
    c = r.clips[0].astype(int)
    green = (c[..., 1] > c[..., 0] + 40) & (c[..., 1] > c[..., 2] + 40)
    red = (c[..., 0] > c[..., 1] + 60) & (c[..., 0] > c[..., 2] + 60)
    blue = (c[..., 2] > c[..., 0] + 30) & (c[..., 2] > c[..., 1] + 15) & (c[..., 2] > 100)  # the box (shaded)
    assert green.mean() > 0.02 and red.mean() > 0.02 and blue.mean() > 0.01, (green.mean(), red.mean(), blue.mean())
    c = r.clips[1].astype(int)
    skin = (c[..., 0] > c[..., 1]) & (c[..., 1] > c[..., 2]) & (c[..., 0] - c[..., 2] > 30)
    green = (c[..., 1] > c[..., 0] + 40) & (c[..., 1] > c[..., 2] + 40)
    blue = (c[..., 2] > c[..., 0] + 30) & (c[..., 2] > c[..., 1] + 15) & (c[..., 2] > 100)
    assert skin.mean() > 0.05 and green.mean() < 1e-3 and blue.mean() < 5e-3  # the plain view: no colours, no box
