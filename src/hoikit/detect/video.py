"""Frames in, frames out: video files, folders of images and cameras as ``(H, W, 3)`` uint8 RGB.

:func:`open_video` reads a video file (OpenCV's FFmpeg backend, imageio when OpenCV cannot open
it or reads no frame), a folder of images (natural order: ``frame2`` before ``frame10``) or a
camera; :class:`VideoWriter` writes ``.mp4`` (mp4v) or ``.avi`` (MJPG) atomically. Every bad input
is a :class:`VideoError` whose message names the input and the fix.

OpenCV's writer drops frames silently when their size or channel count differs from the writer's
and crops odd widths and heights to even ones; :class:`VideoWriter` checks all three itself, and
converts RGB to the BGR order OpenCV stores.
"""

from __future__ import annotations

import math
import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np

from .image import _kind

__all__ = ["VideoError", "Frame", "VideoSource", "open_video", "VideoWriter", "write_video",
           "IMAGE_SUFFIXES", "VIDEO_CODECS", "DEFAULT_FPS"]

#: Suffixes (lower case) of the images a frame folder is read from; other files are ignored.
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".webp", ".tif", ".tiff")

#: Output suffix -> OpenCV fourcc of :class:`VideoWriter`.
VIDEO_CODECS = {".mp4": "mp4v", ".avi": "MJPG"}

#: Frame rate of a folder of images, and of a camera or file that reports none.
DEFAULT_FPS = 30.0


class VideoError(ValueError):
    """A video, frame folder or camera that cannot be read or written; the message says why and how to fix it."""


@dataclass(frozen=True)
class Frame:
    """One frame of a :class:`VideoSource`.

    Attributes:
        index: 0-based frame number in the source (``start``, ``start + step``, ...).
        time_s: timestamp in seconds: the container's when it has one, else ``index / fps``; for a
            camera, seconds since its first frame (``time.monotonic``).
        rgb: (H, W, 3) uint8 RGB array, C-contiguous.
    """

    index: int
    time_s: float
    rgb: np.ndarray


class VideoSource:
    """Frames of a file, folder or camera, returned by :func:`open_video`.

    Iterate it for :class:`Frame` objects; use it as a context manager (or call :meth:`close`) to
    release the capture. Iterating a file or folder again starts a new pass at ``start``; a
    camera goes on with its live stream.

    Attributes:
        kind: ``"file"``, ``"folder"`` or ``"camera"``.
        name: the path, or ``"camera N"``.
        fps: frames per second: the container's (a file), the ``fps`` argument (a folder, default
            :data:`DEFAULT_FPS`), what the camera reports (:data:`DEFAULT_FPS` when it reports 0).
        size: (H, W) of the first frame, pixels.
        num_frames: frames in the source (not in the ``start / step / max_frames`` selection): a
            file's container count (approximate for some containers: the decoder may give a few
            fewer), a folder's exact count, None for a camera or an unknown count.
        backend: what decodes the frames: ``"opencv"``, ``"imageio"`` or ``"pillow"`` (a folder).
    """

    def __init__(self, kind, name, fps, num_frames, backend, opener, start, step, max_frames):
        self.kind, self.name, self.fps, self.num_frames, self.backend = kind, name, fps, num_frames, backend
        self._opener, self._start, self._step, self._max = opener, start, step, max_frames
        self._closed = False
        self._reader = opener()
        self._first = self._read_first()
        self.size = tuple(self._first.rgb.shape[:2])

    def _read_first(self) -> Frame:
        reader = self._reader
        for i in range(self._start):
            if not reader.skip(i):
                self.close()
                raise VideoError(f"start={self._start} is past the end of {self.name}: it has {i} frames; pass a smaller start")
        got = reader.read(self._start)
        if got is None:
            self.close()
            if self._start:
                raise VideoError(f"start={self._start} is past the end of {self.name}: it has {self._start} frames; "
                                 "pass a smaller start")
            raise VideoError(reader.no_frames_message())
        self._last = self._start
        return Frame(self._start, self._time(self._start, got[1], None), got[0])

    def _time(self, index: int, t: float | None, prev: float | None) -> float:
        if t is not None and math.isfinite(t) and t >= 0 and (prev is None or t > prev):
            return float(t)
        return index / self.fps

    def __iter__(self) -> Iterator[Frame]:
        if self._closed:
            raise VideoError(f"{self.name} is closed; open it again with open_video")
        if self._first is None and self.kind != "camera":  # a new pass over a file or folder
            self._reader.close()
            self._reader = self._opener()
            self._first = self._read_first()
        return self._frames()

    def _frames(self) -> Iterator[Frame]:
        reader, first = self._reader, self._first
        self._first = None
        n, prev = 0, None
        if first is not None:
            yield first
            n, prev = 1, first.time_s
        while self._max is None or n < self._max:
            for _ in range(self._step - 1):
                if not reader.skip(self._last + 1):
                    reader.check_end(self._last + 1)
                    return
                self._last += 1
            index = self._last + 1
            got = reader.read(index)
            if got is None:
                reader.check_end(index)
                return
            self._last = index
            rgb, t = got
            if rgb.shape[:2] != self.size:
                raise VideoError(f"{self.name}: frame {index} is {_hw(rgb.shape)} but the first frame is {_hw(self.size)}; "
                                 "the frame size must not change: re-encode at one size (ffmpeg -i IN -vf scale=W:H OUT)")
            frame = Frame(index, self._time(index, t, prev), rgb)
            prev = frame.time_s
            n += 1
            yield frame

    def close(self) -> None:
        """Release the capture (idempotent)."""
        if not self._closed:
            self._closed = True
            self._reader.close()

    def __enter__(self) -> VideoSource:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return (f"VideoSource(kind={self.kind!r}, name={self.name!r}, fps={self.fps:g}, size={self.size}, "
                f"num_frames={self.num_frames}, backend={self.backend!r})")


def open_video(source: str | Path | int, fps: float | None = None, max_frames: int | None = None,
               start: int = 0, step: int = 1) -> VideoSource:
    """Open a video file, a folder of images or a camera for reading frames.

    Args:
        source: a video file (any container OpenCV's FFmpeg backend opens; imageio when OpenCV
            cannot), a folder of images (suffixes :data:`IMAGE_SUFFIXES`, natural order, hidden
            and other files ignored; EXIF orientation applied; grayscale and RGBA converted to RGB
            as :func:`~hoikit.detect.load_image` does), or a camera index (an int, or a string of
            digits that is not an existing path).
        fps: frames per second of a folder (default :data:`DEFAULT_FPS`); the rate requested
            from a camera; for a file, used only when the container reports no rate.
        max_frames: yield at most this many frames (None: all).
        start: index of the first frame yielded.
        step: yield every ``step``-th frame from ``start``.

    Returns:
        A :class:`VideoSource`; its first frame is read here, so unreadable input fails now.

    Raises:
        VideoError: a missing path, a path that is neither a file nor a folder, a file that is not
            a readable video or has no frames, a folder with no images, a camera that does not
            open, or ``fps``, ``start``, ``step``, ``max_frames`` out of range. While iterating:
            a frame whose size differs from the first, or a frame that fails to decode before the
            end of a file.
    """
    fps = _check_fps(fps, allow_none=True)
    _check_int("start", start, 0)
    _check_int("step", step, 1)
    if max_frames is not None:
        _check_int("max_frames", max_frames, 1)
    sel = dict(start=start, step=step, max_frames=max_frames)
    if isinstance(source, str) and source.strip().isdigit() and not Path(source).exists():
        source = int(source.strip())
    if isinstance(source, (int, np.integer)) and not isinstance(source, bool):
        from ._video_readers import open_camera

        return open_camera(int(source), fps, sel)
    if not isinstance(source, (str, Path)):
        raise VideoError(f"source must be a path or a camera index, got {type(source).__name__}")
    path = Path(source)
    if not path.exists():
        raise VideoError(f"no such video file or frame folder: {path}; check the path (a camera index is an integer)")
    from ._video_readers import open_file, open_folder

    if path.is_dir():
        return open_folder(path, fps or DEFAULT_FPS, sel)
    if not path.is_file():
        raise VideoError(f"{path} is neither a file nor a folder (a device or pipe?); pass a video file, a frame folder "
                         "or a camera index")
    return open_file(path, fps, sel)


class VideoWriter:
    """Write frames to an ``.mp4`` (codec mp4v) or ``.avi`` (MJPG) file, atomically.

    Frames go to a temporary file beside ``path``; :meth:`close` checks that it opens with every
    frame written and renames it to ``path``. Used as a context manager, an exception inside the
    ``with`` block deletes the temporary file and leaves no ``path``.

    Args:
        path: output file, suffix ``.mp4`` or ``.avi``; its folder must exist.
        fps: frames per second, finite and > 0.
        size: (H, W) of every frame, even numbers; None: the first frame's.

    Raises:
        VideoError: another suffix, a missing folder, a bad ``fps`` or ``size``.
    """

    def __init__(self, path, fps: float, size: tuple[int, int] | None = None):
        self.path = Path(path)
        suffix = self.path.suffix.lower()
        if suffix not in VIDEO_CODECS:
            raise VideoError(f"cannot write {self.path}: the suffix must be .mp4 (mp4v) or .avi (MJPG), "
                             f"got {self.path.suffix or 'none'!r}")
        if not self.path.parent.is_dir():
            raise VideoError(f"cannot write {self.path}: the folder {self.path.parent} does not exist; create it first (mkdir -p)")
        if self.path.is_dir():
            raise VideoError(f"cannot write {self.path}: it is a folder; pass a file name ending in .mp4 or .avi")
        self.fps = _check_fps(fps)
        self.size = None if size is None else _check_size(size, self.path)
        self.num_written = 0
        self._writer = None
        self._tmp = None  # created with the first frame
        self._done = False

    def write(self, rgb: np.ndarray) -> None:
        """Append one frame.

        Args:
            rgb: (H, W, 3) uint8 RGB array, the size of the first frame (or ``size``).

        Raises:
            VideoError: another shape, dtype or size, or a closed writer.
        """
        import cv2

        if self._done:
            raise VideoError(f"{self.path} is closed; open a new VideoWriter")
        a = np.asarray(rgb)
        if a.ndim != 3 or a.shape[-1] != 3:
            raise VideoError(f"frame {self.num_written} for {self.path} must be (H, W, 3) RGB, got shape {a.shape}; "
                             "repeat grayscale with np.repeat(g[..., None], 3, -1), drop alpha with rgba[..., :3]")
        if a.dtype != np.uint8:
            raise VideoError(f"frame {self.num_written} for {self.path} must be uint8, got {a.dtype}; "
                             "convert floats in [0, 1] with (x * 255 + 0.5).clip(0, 255).astype(np.uint8)")
        if self.size is None:
            self.size = _check_size(a.shape[:2], self.path)
        if a.shape[:2] != self.size:
            raise VideoError(f"frame {self.num_written} for {self.path} is {_hw(a.shape)} but the video is {_hw(self.size)}; "
                             "every frame must have the first frame's size (resize with cv2.resize)")
        if self._writer is None:
            h, w = self.size
            fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.stem}.", suffix=f".tmp{self.path.suffix}")
            os.close(fd)
            self._tmp = Path(tmp)
            self._writer = cv2.VideoWriter(str(self._tmp), cv2.VideoWriter_fourcc(*VIDEO_CODECS[self.path.suffix.lower()]),
                                           self.fps, (w, h))
            if not self._writer.isOpened():
                self._abort()
                raise VideoError(f"OpenCV cannot open a {VIDEO_CODECS[self.path.suffix.lower()]} writer for {self.path}; "
                                 "check that the folder is writable and that opencv-python has FFmpeg")
        self._writer.write(cv2.cvtColor(np.ascontiguousarray(a), cv2.COLOR_RGB2BGR))  # OpenCV stores BGR
        self.num_written += 1

    def close(self) -> Path:
        """Finish the file, check it and move it to ``path`` (idempotent).

        Returns:
            ``path``.

        Raises:
            VideoError: no frame was written, or the file does not read back with every frame
                (nothing is left at ``path`` then).
        """
        if self._done:
            return self.path
        if self._writer is None:
            self._abort()
            raise VideoError(f"no frames were written to {self.path}; write at least one frame before close()")
        self._writer.release()
        self._done = True
        n = _readable_frames(self._tmp)
        if n != self.num_written:
            self._tmp.unlink(missing_ok=True)
            raise VideoError(f"{self.path} did not read back: its container holds {n} of the {self.num_written} frames "
                             "written (the codec failed; try the other suffix, .avi or .mp4)")
        os.replace(self._tmp, self.path)
        return self.path

    def _abort(self) -> None:
        if self._writer is not None:
            self._writer.release()
        self._done = True
        if self._tmp is not None:
            self._tmp.unlink(missing_ok=True)

    def __del__(self):  # dropped without close(): leave no temporary file
        try:
            if not self._done:
                self._abort()
        except Exception:  # noqa: BLE001 - at interpreter exit the modules may be gone
            pass

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self._abort()
        else:
            self.close()


def write_video(path, frames: Iterable[np.ndarray], fps: float) -> Path:
    """Write ``frames`` ((H, W, 3) uint8 RGB arrays, one size) to ``path`` with :class:`VideoWriter`.

    Returns:
        ``path``. On any error nothing is left at ``path``.
    """
    with VideoWriter(path, fps) as w:
        for rgb in frames:
            w.write(rgb)
    return w.path


# ----------------------------------------------------------------------------- helpers
def _check_fps(fps, allow_none: bool = False) -> float | None:
    if fps is None and allow_none:
        return None
    if isinstance(fps, bool) or not isinstance(fps, (int, float, np.integer, np.floating)):
        raise VideoError(f"fps must be a number > 0, got {fps!r}")
    if not math.isfinite(float(fps)) or fps <= 0:
        raise VideoError(f"fps must be finite and > 0, got {fps}; pass the frame rate, e.g. fps=30")
    return float(fps)


def _check_int(name: str, value, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise VideoError(f"{name} must be an integer >= {low}, got {value!r}")


def _check_size(size, path) -> tuple[int, int]:
    try:
        h, w = (int(s) for s in size)
    except (TypeError, ValueError):
        raise VideoError(f"size for {path} must be (H, W), got {size!r}") from None
    if h < 2 or w < 2:
        raise VideoError(f"size for {path} must be at least 2x2 pixels, got (H, W) = ({h}, {w})")
    if h % 2 or w % 2:
        raise VideoError(f"{path}: frames of (H, W) = ({h}, {w}) cannot be written: mp4v and MJPG need an even width and "
                         f"height (OpenCV would crop them); crop with rgb[:{h - h % 2}, :{w - w % 2}]")
    return h, w


def _hw(shape) -> str:
    """``(H, W, ...)`` as ``"WxH px"``, the way image sizes are usually written."""
    return f"{shape[1]}x{shape[0]} px"


def _readable_frames(path: Path) -> int:
    """The container's frame count of ``path`` when OpenCV opens it and decodes its first frame, else 0.

    Exact for the files :class:`VideoWriter` writes (mp4v in MP4, MJPG in AVI).
    """
    import cv2

    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    try:
        if not cap.isOpened() or not cap.grab():
            return 0
        return int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    finally:
        cap.release()


def _natural_key(name: str):
    return [(0, int(t), t) if t.isdigit() else (1, 0, t.lower()) for t in re.split(r"(\d+)", name) if t]


def _describe(path: Path) -> str:
    """What a file that does not decode as a video looks like."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(16)
    except OSError as e:
        return f"cannot read it: {e.strerror}"
    if head[4:8] == b"ftyp":
        if "moov" in _mp4_boxes(path):
            return "an MP4/MOV whose index holds no frame OpenCV decodes (no frames, or an unsupported codec)"
        return "an MP4/MOV whose index (moov atom) is missing: the file is truncated or its writer was not closed"
    if head[:4] == b"RIFF":
        return "a RIFF/AVI file that does not decode: truncated or damaged"
    return _kind(path)


def _mp4_boxes(path: Path) -> list[str]:
    """Names of the top-level boxes of an MP4/MOV file, up to the first one cut short."""
    names, size = [], path.stat().st_size
    with open(path, "rb") as fh:
        pos = 0
        while pos + 8 <= size:
            fh.seek(pos)
            hdr = fh.read(16)
            n = int.from_bytes(hdr[:4], "big")
            if n == 1 and len(hdr) == 16:
                n = int.from_bytes(hdr[8:16], "big")
            elif n == 0:
                n = size - pos
            if n < 8 or pos + n > size:
                break
            names.append(hdr[4:8].decode("latin-1"))
            pos += n
    return names
