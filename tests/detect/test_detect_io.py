"""Image reading, input checks, the attempt schedule and the view <-> image mapping (a fake
MediaPipe stands in, so none of this needs MediaPipe)."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch
from PIL import Image

from hoikit.detect import Attempt, detect_hands, detection_attempts, load_image
from hoikit.detect import mediapipe_hands as mph
from hoikit.detect.image import as_rgb_array


# ----------------------------------------------------------------------------- reading images
def test_load_image_converts_and_says_so(tmp_path):
    rgb = (np.arange(40 * 50 * 3) % 251).astype(np.uint8).reshape(40, 50, 3)
    Image.fromarray(rgb).save(tmp_path / "rgb.png")
    im = load_image(tmp_path / "rgb.png")
    assert im.rgb.shape == (40, 50, 3) and im.rgb.dtype == np.uint8 and im.note is None
    assert np.array_equal(im.rgb, rgb)

    Image.fromarray(rgb[..., 0]).save(tmp_path / "gray.png")
    im = load_image(tmp_path / "gray.png")
    assert im.rgb.shape == (40, 50, 3) and "grayscale" in im.note
    assert np.array_equal(im.rgb[..., 1], rgb[..., 0])

    rgba = np.dstack([rgb, np.full((40, 50), 0, np.uint8)])
    Image.fromarray(rgba, "RGBA").save(tmp_path / "rgba.png")
    im = load_image(tmp_path / "rgba.png")
    assert "alpha" in im.note and (im.rgb == 255).all()  # fully transparent over white

    Image.fromarray((rgb[..., 0].astype(np.uint16) * 200)).save(tmp_path / "deep.png")
    im = load_image(tmp_path / "deep.png")
    assert im.rgb.shape == (40, 50, 3) and im.rgb.max() == 255 and "bit" in im.note

    exif = Image.Exif()
    exif[0x0112] = 6  # rotate 90 degrees clockwise on display
    Image.fromarray(rgb).save(tmp_path / "rot.jpg", exif=exif)
    im = load_image(tmp_path / "rot.jpg")
    assert im.rgb.shape == (50, 40, 3) and "EXIF" in im.note


def test_load_image_errors_are_clear(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such image"):
        load_image(tmp_path / "missing.jpg")
    with pytest.raises(ValueError, match="is a folder"):
        load_image(tmp_path)
    (tmp_path / "notes.jpg").write_text("these are not pixels\n")
    with pytest.raises(ValueError, match="not an image file.*text file"):
        load_image(tmp_path / "notes.jpg")
    (tmp_path / "empty.png").write_bytes(b"")
    with pytest.raises(ValueError, match="empty"):
        load_image(tmp_path / "empty.png")
    Image.fromarray(np.zeros((64, 64, 3), np.uint8)).save(tmp_path / "ok.jpg")
    data = (tmp_path / "ok.jpg").read_bytes()
    (tmp_path / "cut.jpg").write_bytes(data[: len(data) // 3])
    with pytest.raises(ValueError, match="damaged or truncated"):
        load_image(tmp_path / "cut.jpg")
    Image.fromarray(np.zeros((8, 8, 3), np.uint8)).save(tmp_path / "tiny.png")
    with pytest.raises(ValueError, match="at least"):
        load_image(tmp_path / "tiny.png")


def test_api_images_must_be_rgb():
    rgb = np.zeros((32, 48, 3), np.uint8)
    assert as_rgb_array(rgb).shape == (32, 48, 3)
    t = torch.rand(3, 32, 48)
    assert np.array_equal(as_rgb_array(t), np.clip(t.permute(1, 2, 0).numpy() * 255 + 0.5, 0, 255).astype(np.uint8))
    assert as_rgb_array(Image.fromarray(rgb)).shape == (32, 48, 3)
    with pytest.raises(ValueError, match="grayscale"):
        detect_hands(np.zeros((32, 48), np.uint8))
    with pytest.raises(ValueError, match="RGBA"):
        detect_hands(np.zeros((32, 48, 4), np.uint8))
    with pytest.raises(ValueError, match="mode 'L'"):
        detect_hands(Image.fromarray(np.zeros((32, 48), np.uint8)))
    with pytest.raises(ValueError, match="dtype"):
        as_rgb_array(np.zeros((32, 48, 3), np.int32))
    with pytest.raises(ValueError, match="NaN"):
        as_rgb_array(np.full((32, 48, 3), np.nan))
    with pytest.raises(ValueError, match="at least"):
        as_rgb_array(np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(ValueError, match="max_hands"):
        detect_hands(rgb, max_hands=0)
    with pytest.raises(ValueError, match="bbox"):
        detect_hands(rgb, bbox=(1, 2, 3))
    with pytest.raises(ValueError, match=r"bbox \(x, y, w, h\) = \(100, 100, 10, 10\) lies outside"):  # plain numbers
        detect_hands(rgb, bbox=np.array([100.0, 100.0, 10.0, 10.0]))


# ----------------------------------------------------------------------------- attempts
def test_attempt_schedule():
    plain = detection_attempts((224, 224))
    assert [a.name for a in plain] == ["full", "pad0.25", "flip", "pad0.25+flip", "pad0.5@0.3"]
    assert plain[0].box == (0.0, 0.0, 224.0, 224.0) and plain[2].flip
    assert plain[1].box == (-56.0, -56.0, 336.0, 336.0)
    big = detection_attempts((1080, 1920))
    assert big[-1].name == "tiles2x2" and big[-1].tiles == 2
    boxed = detection_attempts((480, 640), bbox=(100, 50, 80, 120))
    assert boxed[0].name == "bbox1.5" and boxed[0].box == (50.0, 20.0, 180.0, 180.0)  # square, centred, 1.5x
    assert [a.name for a in boxed[:6]] == ["bbox1.5", "bbox2.2", "bbox1.15", "bbox1.5+flip", "bbox2.2+flip", "bbox3.0@0.3"]
    assert [a.name for a in boxed[6:]] == [a.name for a in detection_attempts((480, 640))]


class FakeMediaPipe:
    """Finds the white blob in whatever view it is shown and reports all 21 landmarks at its centre,
    normalised by the view's edges as MediaPipe does, labelled "Left" (MediaPipe's label for a right
    hand in an unmirrored photo); world landmarks x = 0.01 * index."""

    def __init__(self, when=lambda view: True):
        self.when, self.views = when, []

    def process(self, inputs):
        v = inputs["image"]
        self.views.append(v.shape)
        m = v[..., 0] > 200
        if not m.any() or not self.when(v):
            return SimpleNamespace(multi_hand_landmarks=None, multi_hand_world_landmarks=None, multi_handedness=None, palm_detections=None)
        ys, xs = np.nonzero(m)
        x, y = (xs.mean() + 0.5) / v.shape[1], (ys.mean() + 0.5) / v.shape[0]
        lm = SimpleNamespace(landmark=[SimpleNamespace(x=x, y=y, z=0.0) for _ in range(21)])
        wl = SimpleNamespace(landmark=[SimpleNamespace(x=0.01 * i, y=0.0, z=0.0) for i in range(21)])
        hd = SimpleNamespace(classification=[SimpleNamespace(label="Left", score=0.9)])
        box = SimpleNamespace(xmin=x - 0.05, ymin=y - 0.05, width=0.1, height=0.1)
        pd = SimpleNamespace(score=[0.8], location_data=SimpleNamespace(relative_bounding_box=box))
        return SimpleNamespace(multi_hand_landmarks=[lm], multi_hand_world_landmarks=[wl], multi_handedness=[hd], palm_detections=[pd])


def blob_image(H=400, W=600, at=(350.0, 120.0)):
    rgb = np.full((H, W, 3), 40, np.uint8)
    u, v = at
    rgb[int(v) - 2:int(v) + 3, int(u) - 2:int(u) + 3] = 255  # 5 x 5, centred on pixel (u, v)
    return rgb


@pytest.mark.parametrize("bbox", [None, (330, 90, 50, 60), (300.4, 60.7, 101.3, 77.9)])
def test_every_attempt_maps_the_view_back_to_image_pixels(bbox):
    rgb = blob_image()
    fake = FakeMediaPipe()
    for att in detection_attempts(rgb.shape[:2], bbox):
        boxes = [att.box] if att.tiles == 1 else [(0, 0, 360.0, 240.0), (240.0, 0, 360.0, 240.0)]
        for box in boxes:
            (d,) = mph._run(rgb, box, att.flip, fake, att.name)
            tol = 1e-3 if min(_view_size(box)) >= 256 else 0.6  # small views are upsampled (interpolated)
            assert torch.allclose(d.keypoints_2d, torch.tensor([350.0, 120.0]).expand(21, 2), atol=tol), (att.name, d.keypoints_2d[0])
            # MediaPipe's "Left" is a right hand in an unmirrored view, and a left one in a mirrored view.
            assert d.side == ("left" if att.flip else "right")
            assert d.world_landmarks[1, 0] == pytest.approx(-0.01 if att.flip else 0.01)  # mirrored views negate x
            assert d.world_landmarks[0].abs().max() == 0  # root-relative
            assert d.score == pytest.approx(0.8) and d.attempt == att.name


def _view_size(box):
    _, _, w, h = mph._int_box(box)
    return h, w


def test_detect_hands_reports_the_attempt_that_worked(monkeypatch):
    rgb = blob_image()
    flipped_only = FakeMediaPipe(when=lambda v: np.nonzero(v[..., 0] > 200)[1].mean() < v.shape[1] / 2)  # blob left: mirrored
    monkeypatch.setattr(mph, "_engine", lambda *a: flipped_only)
    dets = detect_hands(rgb)
    assert len(dets) == 1 and dets[0].attempt == "flip" and dets[0].side == "left"
    assert dets.attempts == ["full", "pad0.25", "flip"]
    assert torch.allclose(dets[0].keypoints_2d[0], torch.tensor([350.0, 120.0]), atol=1e-3)

    monkeypatch.setattr(mph, "_engine", lambda *a: FakeMediaPipe(when=lambda v: False))
    none = detect_hands(rgb, bbox=(330, 90, 50, 60))
    assert none == [] and none.attempts == [a.name for a in detection_attempts(rgb.shape[:2], (330, 90, 50, 60))]


def test_duplicate_hands_are_dropped():
    kp = torch.rand(21, 2) * 100
    a = mph.HandDetection(kp, torch.zeros(21, 3), "right", 0.9, 0.9, "full", (200, 200))
    b = mph.HandDetection(kp + 1.0, torch.zeros(21, 3), "right", 0.5, 0.9, "full", (200, 200))
    inner = mph.HandDetection(30 + 0.3 * kp, torch.zeros(21, 3), "right", 0.8, 0.9, "full", (200, 200))
    other = mph.HandDetection(kp + 150.0, torch.zeros(21, 3), "left", 0.7, 0.9, "full", (400, 400))
    kept = mph._dedupe([b, inner, a, other])
    assert kept == [a, other]


def test_missing_mediapipe_says_how_to_install(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_mediapipe(name, *args, **kwargs):
        if name == "mediapipe" or name.startswith("mediapipe."):
            raise ImportError("No module named 'mediapipe'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_mediapipe)
    with pytest.raises(mph.MediaPipeUnavailable, match=r"pip install 'hoikit\[mediapipe\]'"):
        mph.require_mediapipe()
    assert not mph.mediapipe_available()
    assert isinstance(Attempt("x", (0, 0, 1, 1)), Attempt)
