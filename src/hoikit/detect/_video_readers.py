"""The frame readers behind :func:`hoikit.detect.video.open_video`: OpenCV (files, cameras),
imageio (files OpenCV cannot open) and Pillow (folders of images).

A reader has ``read(index) -> ((H, W, 3) uint8 RGB, time_s or None) | None`` (None: no more
frames), ``skip(index) -> bool``, ``check_end(index)`` (raises when a failed read is not the end
of the stream), ``no_frames_message()`` and ``close()``.
"""

from __future__ import annotations

import math
import time
import warnings
from pathlib import Path

import numpy as np

from .image import load_image
from .video import DEFAULT_FPS, IMAGE_SUFFIXES, VideoError, VideoSource, _describe, _hw, _natural_key


def _to_rgb(a: np.ndarray, bgr: bool, name: str) -> np.ndarray:
    """A decoded frame ((H, W), (H, W, 1|3|4), uint8 or uint16) as (H, W, 3) uint8 RGB, contiguous."""
    if a.ndim == 2:
        a = a[..., None]
    if a.dtype == np.uint16:
        a = (a >> 8).astype(np.uint8)
    if a.dtype != np.uint8 or a.ndim != 3 or a.shape[-1] not in (1, 3, 4):
        raise VideoError(f"{name}: decoded frames are {a.dtype} {a.shape}, not 8-bit colour; re-encode the video "
                         "(ffmpeg -i IN -pix_fmt yuv420p OUT.mp4)")
    if a.shape[-1] == 1:
        return np.ascontiguousarray(np.repeat(a, 3, -1))
    if bgr and a.shape[-1] == 3:
        import cv2

        return cv2.cvtColor(np.ascontiguousarray(a), cv2.COLOR_BGR2RGB)
    if bgr:
        a = a[..., [2, 1, 0, 3][: a.shape[-1]]]
    if a.shape[-1] == 4:  # over white, as load_image does
        alpha = a[..., 3:].astype(np.float32) / 255.0
        a = np.clip(a[..., :3] * alpha + 255.0 * (1.0 - alpha) + 0.5, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(a)


# ----------------------------------------------------------------------------- OpenCV
class _CvReader:
    def __init__(self, cap, name: str, num_frames: int | None, camera: bool):
        self.cap, self.name, self.num_frames, self.camera = cap, name, num_frames, camera
        self._t0 = None

    def read(self, index: int):
        import cv2

        ok, bgr = self.cap.read()
        if not ok or bgr is None:
            return None
        if self.camera:
            now = time.monotonic()
            self._t0 = now if self._t0 is None else self._t0
            t = now - self._t0
        else:
            t = self.cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
        return _to_rgb(bgr, True, self.name), t

    def skip(self, index: int) -> bool:
        return bool(self.cap.grab())

    def check_end(self, index: int) -> None:
        if self.camera:
            return
        for _ in range(2):
            if self.cap.grab():
                raise VideoError(f"{self.name}: frame {index} does not decode but later frames do: the file is damaged; "
                                 "re-encode it (ffmpeg -i IN -c:v libx264 OUT.mp4) or read the frames before it with max_frames")
        n = self.num_frames
        if n is not None and n - index > max(1, n // 100):
            raise VideoError(f"{self.name}: frame {index} does not decode but the container holds {n} frames: the file is "
                             "truncated or damaged; copy or export it again")

    def no_frames_message(self) -> str:
        if self.camera:
            return (f"{self.name} opened but gave no frame; check that no other program uses it and that it is "
                    "a video capture device (ls /dev/video*)")
        return f"{self.name} has no frames; export the video again"

    def close(self) -> None:
        self.cap.release()


def open_file(path: Path, fps: float | None, sel: dict) -> VideoSource:
    """A video file: OpenCV's FFmpeg backend, else imageio."""
    import cv2

    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    opened, count = cap.isOpened(), 0
    if opened:
        rate, count = cap.get(cv2.CAP_PROP_FPS), int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        if cap.grab():
            cap.release()
            rate = rate if math.isfinite(rate) and rate > 0 else (fps or DEFAULT_FPS)
            num = count if count > 0 else None

            def opener():
                c = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
                if not c.isOpened():
                    raise VideoError(f"{path} no longer opens; check that it was not moved or overwritten")
                return _CvReader(c, str(path), num, camera=False)

            return VideoSource("file", str(path), float(rate), num, "opencv", opener, **sel)
    cap.release()
    try:
        return _open_imageio(path, fps, sel)
    except _ImageioFailed as e:
        why = e.args[0]
    if opened and count == 0:
        raise VideoError(f"{path} has no frames: OpenCV opens it but its container holds 0 frames; export the video again")
    what = _describe(path)
    if "text file" in what or "empty" in what:
        fix = "pass a video file (.mp4, .avi, .mov, .mkv, ...)"
    elif "truncated" in what:
        fix = "copy or export it again"
    elif "no frame" in what:
        fix = f"export it again with at least one frame, or convert it (ffmpeg -i {path} out.mp4)"
    else:
        fix = f"convert it (ffmpeg -i {path} out.mp4) or install imageio[ffmpeg] for more formats"
    raise VideoError(f"{path} is not a video OpenCV (FFmpeg) or imageio can read: {what} (imageio: {why}); {fix}")


class _ImageioFailed(Exception):
    pass


class _ImageioReader:
    def __init__(self, path: Path):
        import imageio.v2 as iio

        self.name = str(path)
        with warnings.catch_warnings():  # plugins tried on the way may warn of their own deprecation
            warnings.simplefilter("ignore", DeprecationWarning)
            self.r = iio.get_reader(path)
        self._next = 0

    def read(self, index: int):
        try:  # get_data(k), not get_next_data(): the latter skips the first frame of a GIF
            a = self.r.get_data(self._next)
        except (IndexError, StopIteration, EOFError):
            return None
        except Exception as e:  # noqa: BLE001 - a plugin's decode error: name the frame
            raise VideoError(f"{self.name}: frame {index} does not decode ({e}); re-encode it "
                             "(ffmpeg -i IN -c:v libx264 OUT.mp4)") from e
        self._next += 1
        return _to_rgb(np.asarray(a), False, self.name), None

    def skip(self, index: int) -> bool:
        return self.read(index) is not None

    def check_end(self, index: int) -> None:
        pass

    def no_frames_message(self) -> str:
        return f"{self.name} has no frames; export the video again"

    def close(self) -> None:
        self.r.close()


def _open_imageio(path: Path, fps: float | None, sel: dict) -> VideoSource:
    try:
        r = _ImageioReader(path)
    except Exception as e:  # noqa: BLE001 - any plugin's refusal means "cannot read it"
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise _ImageioFailed("no installed plugin reads it" if "Could not find a backend" in msg else msg) from e
    try:
        meta = r.r.get_meta_data()
        n = r.r.get_length()
    except Exception:  # noqa: BLE001 - metadata is optional
        meta, n = {}, None
    finally:
        r.close()
    rate = meta.get("fps")
    if not rate and meta.get("duration"):  # GIF: ms per frame
        rate = 1000.0 / float(meta["duration"])
    rate = float(rate) if rate and math.isfinite(float(rate)) and float(rate) > 0 else (fps or DEFAULT_FPS)
    num = int(n) if n is not None and math.isfinite(n) and n > 0 else None
    return VideoSource("file", str(path), rate, num, "imageio", lambda: _ImageioReader(path), **sel)


# ----------------------------------------------------------------------------- cameras
def open_camera(index: int, fps: float | None, sel: dict) -> VideoSource:
    """Camera ``index`` through ``cv2.VideoCapture(index)``; ``fps`` is requested from it."""
    import cv2

    name = f"camera {index}"
    cap = cv2.VideoCapture(index)
    if not cap.isOpened():
        cap.release()
        raise VideoError(f"no camera {index}: OpenCV cannot open it; list the cameras with ls /dev/video* (Linux) and "
                         "pass one of their numbers, or close the program that holds it")
    if fps:
        cap.set(cv2.CAP_PROP_FPS, fps)
    rate = cap.get(cv2.CAP_PROP_FPS)
    rate = float(rate) if math.isfinite(rate) and rate > 0 else DEFAULT_FPS
    reader = _CvReader(cap, name, None, camera=True)
    return VideoSource("camera", name, rate, None, "opencv", lambda: reader, **sel)


# ----------------------------------------------------------------------------- folders
class _FolderReader:
    def __init__(self, folder: Path, files: list[Path]):
        self.folder, self.files = folder, files

    def read(self, index: int):
        if index >= len(self.files):
            return None
        p = self.files[index]
        try:
            return load_image(p).rgb, None
        except (OSError, ValueError) as e:
            raise VideoError(f"{self.folder}: frame {index} ({p.name}) cannot be read: {e}; replace or remove it") from e

    def skip(self, index: int) -> bool:
        return index < len(self.files)

    def check_end(self, index: int) -> None:
        pass

    def no_frames_message(self) -> str:
        return f"{self.folder} holds no images"

    def close(self) -> None:
        pass


def open_folder(folder: Path, fps: float, sel: dict) -> VideoSource:
    """The images of ``folder`` (suffixes :data:`IMAGE_SUFFIXES`, hidden files ignored), natural order."""
    entries = list(folder.iterdir())
    files = [p for p in entries if p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith(".") and p.is_file()]
    if not files:
        others = sorted(p.name for p in entries)
        shown = ", ".join(others[:3]) + (", ..." if len(others) > 3 else "")
        held = f"it holds {len(others)} other files ({shown})" if others else "it is empty"
        raise VideoError(f"{folder} holds no images ({' '.join(IMAGE_SUFFIXES)}): {held}; "
                         "pass a folder of frames or a video file")
    files.sort(key=lambda p: _natural_key(p.name))
    _check_sizes(folder, files)
    return VideoSource("folder", str(folder), fps, len(files), "pillow", lambda: _FolderReader(folder, files), **sel)


def _check_sizes(folder: Path, files: list[Path]) -> None:
    """All images one size, from their headers (EXIF rotation included); no pixel is decoded."""
    from PIL import Image, UnidentifiedImageError

    first = None
    for p in files:
        try:
            with Image.open(p) as im:
                w, h = im.size
                try:
                    if int(im.getexif().get(0x0112, 1)) in (5, 6, 7, 8):  # rotated by 90 degrees
                        w, h = h, w
                except Exception:  # noqa: BLE001 - malformed EXIF: load_image does not rotate either
                    pass
        except (UnidentifiedImageError, OSError) as e:
            raise VideoError(f"{folder}: {p.name} is not an image Pillow can read ({e}); replace or remove it") from e
        if first is None:
            first = (p, (h, w))
        elif (h, w) != first[1]:
            raise VideoError(f"{folder}: {p.name} is {_hw((h, w))} but {first[0].name} is {_hw(first[1])}; "
                             f"all frames must have one size: resize {p.name} or remove it")
