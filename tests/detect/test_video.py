"""Video files, frame folders and cameras (hoikit.detect.video): round trips through the two
codecs, natural order, frame selection, timestamps, the atomic writer and every input error."""

import gc
import glob
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import hoikit
from hoikit.detect import Frame, VideoError, VideoWriter, load_image, open_video, write_video
from hoikit.detect import _video_readers

H, W, N, FPS = 96, 128, 12, 25.0

#: Bounds of the lossy codecs on :func:`_scene`, measured with opencv 5.1: per-frame mean absolute
#: difference 2.2 (MJPG) and 3.2 (mp4v), square centre within 0.26 / 0.34 px.
MAD_BOUND = 6.0
CENTRE_BOUND_PX = 1.0


def _background() -> np.ndarray:
    """(H, W, 3) float64 smooth colour ramps plus a slow sinusoid, in [0, 255]."""
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    return np.stack([xx / W * 200 + 20, yy / H * 180 + 30, 128 + 60 * np.sin(xx / 17 + yy / 23)], -1)


def _scene(i: int):
    """Frame ``i``: a 16 px yellow square moving over :func:`_background`.

    Returns:
        (H, W, 3) uint8 RGB frame and the square's centre (row, col), pixels.
    """
    f = _background()
    y0, x0 = 20 + 3 * i, 10 + 7 * i
    f[y0:y0 + 16, x0:x0 + 16] = (250, 250, 20)
    return np.clip(f + 0.5, 0, 255).astype(np.uint8), (y0 + 7.5, x0 + 7.5)


def _centre(rgb: np.ndarray):
    """(row, col) centroid of the pixels far from the background."""
    ys, xs = np.nonzero(np.abs(rgb - np.clip(_background() + 0.5, 0, 255)).sum(-1) > 150)
    return ys.mean(), xs.mean()


@pytest.fixture(scope="module", params=[".avi", ".mp4"])
def clip(request, tmp_path_factory):
    path = tmp_path_factory.mktemp("clip") / f"scene{request.param}"
    assert write_video(path, (_scene(i)[0] for i in range(N)), FPS) == path
    return path


# ----------------------------------------------------------------------------- round trips
def test_round_trip_keeps_count_size_rate_pixels_and_order(clip):
    with open_video(clip) as v:
        assert (v.kind, v.name, v.backend) == ("file", str(clip), "opencv")
        assert v.fps == FPS and v.size == (H, W) and v.num_frames == N
        frames = list(v)
    assert [f.index for f in frames] == list(range(N))
    for f in frames:
        rgb, centre = _scene(f.index)
        assert isinstance(f, Frame) and f.rgb.shape == (H, W, 3) and f.rgb.dtype == np.uint8 and f.rgb.flags.c_contiguous
        assert np.abs(f.rgb.astype(np.int64) - rgb).mean() < MAD_BOUND
        assert np.abs(np.subtract(_centre(f.rgb), centre)).max() < CENTRE_BOUND_PX
        assert f.time_s == pytest.approx(f.index / FPS, abs=1e-3)
    assert all(b.time_s > a.time_s for a, b in zip(frames, frames[1:]))


def test_writer_stores_rgb_not_bgr(tmp_path):
    red = np.zeros((32, 48, 3), np.uint8)
    red[..., 0] = 255
    for suffix in (".avi", ".mp4"):
        (f,) = list(open_video(write_video(tmp_path / f"red{suffix}", [red], 10)))
        r, g, b = f.rgb.reshape(-1, 3).mean(0)
        assert r > 240 and g < 15 and b < 15, (suffix, r, g, b)


def test_file_selection_picks_the_right_frames(clip):
    v = open_video(clip, start=2, step=3, max_frames=3)
    frames = list(v)
    assert [f.index for f in frames] == [2, 5, 8]
    for f in frames:  # the pixels are those of the frame named
        assert np.abs(np.subtract(_centre(f.rgb), _scene(f.index)[1])).max() < CENTRE_BOUND_PX
    assert [f.index for f in v] == [2, 5, 8]  # a second pass starts again
    assert [f.index for f in open_video(clip, start=N - 1)] == [N - 1]
    with pytest.raises(VideoError, match=f"start={N} is past the end.*{N} frames"):
        open_video(clip, start=N)


# ----------------------------------------------------------------------------- folders
def _noise(seed: int, h: int = 40, w: int = 56) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


def test_folder_in_natural_order_gives_identical_bytes(tmp_path):
    for k in (10, 2, 1, 33):
        Image.fromarray(_noise(k)).save(tmp_path / f"frame{k}.png")
    (tmp_path / "notes.txt").write_text("not a frame\n")
    Image.fromarray(_noise(99)).save(tmp_path / ".hidden.png")
    with open_video(tmp_path) as v:
        assert (v.kind, v.backend, v.num_frames, v.size, v.fps) == ("folder", "pillow", 4, (40, 56), 30.0)
        frames = list(v)
    assert [f.index for f in frames] == [0, 1, 2, 3]
    for f, k in zip(frames, (1, 2, 10, 33)):
        assert np.array_equal(f.rgb, _noise(k)) and f.rgb.flags.c_contiguous
        assert f.time_s == f.index / 30.0
    v = open_video(str(tmp_path), fps=12.5)
    assert v.fps == 12.5 and [f.time_s for f in v] == [i / 12.5 for i in range(4)]


def test_folder_selection(tmp_path):
    for k in range(10):
        Image.fromarray(_noise(k)).save(tmp_path / f"{k:03d}.jpg")
    pick = lambda **kw: [f.index for f in open_video(tmp_path, **kw)]  # noqa: E731
    assert pick() == list(range(10))
    assert pick(start=2, step=3) == [2, 5, 8]
    assert pick(start=2, step=3, max_frames=2) == [2, 5]
    assert pick(step=4) == [0, 4, 8]
    assert pick(start=9) == [9]
    assert pick(max_frames=1) == [0]
    with pytest.raises(VideoError, match="start=10 is past the end"):
        open_video(tmp_path, start=10)


def test_folder_converts_grayscale_rgba_and_exif_like_load_image(tmp_path):
    rgb = _noise(5)
    Image.fromarray(rgb[..., 0]).save(tmp_path / "a1.png")
    Image.fromarray(np.dstack([rgb, np.full(rgb.shape[:2], 128, np.uint8)]), "RGBA").save(tmp_path / "a2.png")
    exif = Image.Exif()
    exif[0x0112] = 6  # shown rotated by 90 degrees: stored 40 x 56 appears 56 x 40
    Image.fromarray(_noise(6, 56, 40)).save(tmp_path / "a3.jpg", exif=exif)
    frames = list(open_video(tmp_path))
    for f, name in zip(frames, ("a1.png", "a2.png", "a3.jpg")):
        assert f.rgb.shape == (40, 56, 3) and np.array_equal(f.rgb, load_image(tmp_path / name).rgb)
    assert np.array_equal(frames[0].rgb[..., 2], rgb[..., 0])


# ----------------------------------------------------------------------------- errors
def test_bad_paths_and_files(tmp_path, clip):
    with pytest.raises(VideoError, match="no such video file or frame folder.*missing.mp4"):
        open_video(tmp_path / "missing.mp4")
    if os.path.exists("/dev/null"):
        with pytest.raises(VideoError, match="neither a file nor a folder"):
            open_video("/dev/null")
    (tmp_path / "notes.mp4").write_text("these are not frames\n")
    with pytest.raises(VideoError, match="notes.mp4 is not a video.*text file.*pass a video file"):
        open_video(tmp_path / "notes.mp4")
    (tmp_path / "empty.avi").write_bytes(b"")
    with pytest.raises(VideoError, match="empty.avi is not a video.*empty"):
        open_video(tmp_path / "empty.avi")
    data = clip.read_bytes()
    cut = tmp_path / f"cut{clip.suffix}"
    cut.write_bytes(data[: len(data) // 2])
    if clip.suffix == ".mp4":  # the index is written last: nothing opens
        with pytest.raises(VideoError, match="cut.mp4 is not a video.*truncated"):
            open_video(cut)
    else:  # the first half plays, then the missing frame is named
        v = open_video(cut)
        with pytest.raises(VideoError, match=r"cut.avi: frame \d+ does not decode.*12 frames.*truncated"):
            list(v)


@pytest.mark.parametrize("suffix", [".avi", ".mp4"])
def test_video_with_no_frames(tmp_path, suffix):
    import cv2

    path = tmp_path / f"none{suffix}"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*{".avi": "MJPG", ".mp4": "mp4v"}[suffix]), 30, (64, 48))
    w.release()
    with pytest.raises(VideoError, match=f"none{suffix}.*no frame"):
        open_video(path)


def test_folder_errors(tmp_path, monkeypatch):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(VideoError, match="holds no images.*it is empty"):
        open_video(empty)
    other = tmp_path / "other"
    other.mkdir()
    (other / "a.txt").write_text("x")
    (other / "b.npy").write_bytes(b"x")
    with pytest.raises(VideoError, match="holds no images.*2 other files"):
        open_video(other)
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    for k in range(3):
        Image.fromarray(_noise(k)).save(mixed / f"f{k}.png")
    Image.fromarray(_noise(3, 32, 48)).save(mixed / "f3.png")
    with pytest.raises(VideoError, match="f3.png is 48x32 px but f0.png is 56x40 px"):
        open_video(mixed)
    # the check on every decoded frame (the one a file's frames get) names the frame
    monkeypatch.setattr(_video_readers, "_check_sizes", lambda folder, files: None)
    v = open_video(mixed)
    with pytest.raises(VideoError, match="frame 3 is 48x32 px but the first frame is 56x40 px"):
        list(v)
    (mixed / "f3.png").write_text("broken")
    with pytest.raises(VideoError, match=r"frame 3 \(f3.png\) cannot be read"):
        list(open_video(mixed))


def test_argument_errors(tmp_path):
    Image.fromarray(_noise(0)).save(tmp_path / "0.png")
    for kw, what in [(dict(fps=0), "fps"), (dict(fps=-5), "fps"), (dict(fps=math.nan), "fps"), (dict(fps=math.inf), "fps"),
                     (dict(start=-1), "start"), (dict(step=0), "step"), (dict(max_frames=0), "max_frames"),
                     (dict(step=1.5), "step")]:
        with pytest.raises(VideoError, match=what):
            open_video(tmp_path, **kw)
    with pytest.raises(VideoError, match="path or a camera index"):
        open_video(3.5)


# ----------------------------------------------------------------------------- writer
def test_writer_refuses_bad_frames_and_names(tmp_path):
    with pytest.raises(VideoError, match=r"suffix must be \.mp4.*\.mov"):
        VideoWriter(tmp_path / "out.mov", 30)
    with pytest.raises(VideoError, match="folder .* does not exist"):
        VideoWriter(tmp_path / "nope" / "out.mp4", 30)
    with pytest.raises(VideoError, match="fps"):
        VideoWriter(tmp_path / "out.mp4", math.nan)
    with pytest.raises(VideoError, match="even width and height"):
        VideoWriter(tmp_path / "out.mp4", 30, size=(49, 64))
    rgb = _scene(0)[0]
    w = VideoWriter(tmp_path / "out.avi", 30)
    w.write(rgb)
    with pytest.raises(VideoError, match=r"frame 1 .* is 64x48 px but the video is 128x96 px"):
        w.write(np.ascontiguousarray(rgb[:48, :64]))
    with pytest.raises(VideoError, match=r"\(H, W, 3\) RGB, got shape \(96, 128\)"):
        w.write(rgb[..., 0])
    with pytest.raises(VideoError, match="uint8, got float32"):
        w.write(rgb.astype(np.float32) / 255)
    w.write(rgb)
    assert w.close() == tmp_path / "out.avi" and w.close() == tmp_path / "out.avi"
    assert open_video(tmp_path / "out.avi").num_frames == 2  # the refused frames are not in it
    with pytest.raises(VideoError, match="even width and height"):
        write_video(tmp_path / "odd.mp4", [np.zeros((49, 65, 3), np.uint8)], 30)
    with pytest.raises(VideoError, match="no frames were written"):
        write_video(tmp_path / "none.mp4", [], 30)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.avi"]


def test_writer_is_atomic(tmp_path):
    target = tmp_path / "clip.mp4"
    with pytest.raises(RuntimeError, match="stop"):
        with VideoWriter(target, 30) as w:
            w.write(_scene(0)[0])
            raise RuntimeError("stop")
    assert list(tmp_path.iterdir()) == []
    write_video(target, [_scene(i)[0] for i in range(3)], 30)
    before = target.read_bytes()

    def frames():
        yield _scene(0)[0]
        raise RuntimeError("stop")

    with pytest.raises(RuntimeError):
        write_video(target, frames(), 30)
    assert target.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["clip.mp4"]
    VideoWriter(tmp_path / "unused.avi", 30)  # nothing written: no file
    w = VideoWriter(tmp_path / "dropped.avi", 30)
    w.write(_scene(0)[0])
    del w  # never closed: its temporary file goes with it
    gc.collect()
    assert [p.name for p in tmp_path.iterdir()] == ["clip.mp4"]


def test_a_frame_that_fails_before_the_end_is_named():
    class Cap:  # frame 5 fails, frame 6 decodes
        def grab(self):
            return True

    reader = _video_readers._CvReader(Cap(), "clip.mp4", 10, camera=False)
    with pytest.raises(VideoError, match="clip.mp4: frame 5 does not decode but later frames do"):
        reader.check_end(5)

    class Done:
        def grab(self):
            return False

    _video_readers._CvReader(Done(), "clip.mp4", 10, camera=False).check_end(10)  # the end: no error
    _video_readers._CvReader(Done(), "clip.mp4", None, camera=False).check_end(3)  # count unknown: the end
    with pytest.raises(VideoError, match="frame 3 does not decode but the container holds 10 frames"):
        _video_readers._CvReader(Done(), "clip.mp4", 10, camera=False).check_end(3)


# ----------------------------------------------------------------------------- other backends
def test_imageio_reads_what_opencv_cannot(tmp_path, monkeypatch):
    import cv2

    colours = [(40 * i, 255 - 40 * i, 100) for i in range(4)]
    ims = [Image.fromarray(np.full((32, 40, 3), c, np.uint8)) for c in colours]
    ims[0].save(tmp_path / "anim.gif", save_all=True, append_images=ims[1:], duration=50, loop=0)

    class Closed:
        def __init__(self, *a):
            pass

        def isOpened(self):
            return False

        def release(self):
            pass

    monkeypatch.setattr(cv2, "VideoCapture", Closed)
    with open_video(tmp_path / "anim.gif") as v:
        assert (v.backend, v.fps, v.size, v.num_frames) == ("imageio", 20.0, (32, 40), 4)
        frames = list(v)
    assert [tuple(f.rgb[0, 0]) for f in frames] == colours  # the first frame included
    assert [f.time_s for f in frames] == [i / 20.0 for i in range(4)]


def test_a_missing_camera_is_a_video_error():
    """``open_video`` of the lowest camera index, as an int and as a string, in a child process (OpenCV
    may wait on a device); skipped where a camera exists."""
    if sys.platform.startswith("linux") and glob.glob("/dev/video*"):
        pytest.skip("this machine has a camera (/dev/video*)")
    code = textwrap.dedent("""
        from hoikit.detect.video import VideoError, open_video
        for source in (0, "0"):
            try:
                open_video(source).close()
                print("OPENED")
            except VideoError as e:
                print("ERROR:", e)
    """)
    src = str(Path(hoikit.__file__).resolve().parents[1])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([src, os.environ.get("PYTHONPATH", "")]))
    try:
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=env,
                             cwd=Path(__file__).parent).stdout
    except subprocess.TimeoutExpired:
        pytest.skip("opening camera 0 did not return within 60 s")
    if "OPENED" in out:
        pytest.skip("camera 0 exists here")
    lines = [ln for ln in out.splitlines() if ln.startswith("ERROR:")]
    assert len(lines) == 2, out
    for ln in lines:
        assert ln.startswith("ERROR: no camera 0: ") and "/dev/video" in ln, ln
