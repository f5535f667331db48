"""hoikit.report.html: one self-contained file (embedded images, inlined plotly), the items it
renders, its errors; and, in headless Chromium, a page that draws (not blank, the 3D mesh shown)
without console errors or network requests."""

from __future__ import annotations

import base64
import io
import re

import numpy as np
import pytest
import torch
from PIL import Image as PILImage

from hoikit.hand import HandModel
from hoikit.hand.joints import KEYPOINT_PARENTS
from hoikit.report import Image, Mesh3D, Row, Section, Table, Text, png_data_uri, render_report, write_report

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
