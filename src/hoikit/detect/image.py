"""Reading photos for the detector: Pillow in, ``(H, W, 3)`` uint8 RGB out, with clear errors."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["LoadedImage", "load_image", "as_rgb_array", "MIN_IMAGE_SIDE"]

#: Smallest image side the detector accepts, pixels (MediaPipe's palm detector looks at 192 x 192).
MIN_IMAGE_SIDE = 16


@dataclass
class LoadedImage:
    """An image read by :func:`load_image`.

    Attributes:
        rgb: (H, W, 3) uint8 RGB array.
        path: where it came from.
        note: what was converted on the way in (EXIF rotation, grayscale, alpha, 16 bits...),
            or None when the file was plain 8-bit RGB.
    """

    rgb: np.ndarray
    path: Path
    note: str | None = None


def load_image(path) -> LoadedImage:
    """Read a photo with Pillow as (H, W, 3) uint8 RGB.

    EXIF orientation is applied (phone photos come out upright). Grayscale, palette, CMYK and
    16-bit images are converted to 8-bit RGB and RGBA / LA images are composited over white; the
    conversion is stated in :attr:`LoadedImage.note`.

    Raises:
        FileNotFoundError: no such file.
        ValueError: the file is a folder, unreadable, not an image Pillow can decode, or smaller
            than :data:`MIN_IMAGE_SIDE` pixels.
    """
    from PIL import Image, ImageOps, UnidentifiedImageError

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such image: {path}")
    if path.is_dir():
        raise ValueError(f"{path} is a folder, not an image file")
    try:
        with Image.open(path) as im:
            im.load()
            notes = []
            if _has_rotation(im):
                notes.append("EXIF orientation applied")
            im = ImageOps.exif_transpose(im)
            mode = im.mode
    except UnidentifiedImageError as e:
        raise ValueError(f"{path} is not an image file Pillow can read ({_kind(path)})") from e
    except PermissionError as e:
        raise ValueError(f"cannot read {path}: permission denied") from e
    except (OSError, SyntaxError) as e:  # truncated or corrupt data
        raise ValueError(f"{path} is a damaged or truncated image ({e})") from e
    if mode in ("RGBA", "LA", "PA") or (mode == "P" and "transparency" in im.info):
        rgba = im.convert("RGBA")
        white = Image.new("RGBA", rgba.size, (255, 255, 255, 255))
        im = Image.alpha_composite(white, rgba).convert("RGB")
        notes.append(f"{mode} image with alpha: composited over white")
    elif mode in ("L", "1"):
        im = im.convert("RGB")
        notes.append("grayscale image: replicated to 3 channels (detection works less well without colour)")
    elif mode in ("I;16", "I;16B", "I;16L", "I"):
        a = np.asarray(im, dtype=np.float64)
        hi = max(float(a.max()), 1.0)
        g = np.clip(a / hi * 255.0 + 0.5, 0, 255).astype(np.uint8)
        im = Image.fromarray(np.repeat(g[..., None], 3, -1))
        notes.append(f"{mode} (16/32-bit grayscale) image: scaled to 8 bits and replicated to 3 channels")
    elif mode != "RGB":
        im = im.convert("RGB")
        notes.append(f"{mode} image converted to RGB")
    rgb = np.asarray(im, dtype=np.uint8).copy()
    if min(rgb.shape[:2]) < MIN_IMAGE_SIDE:
        raise ValueError(f"{path} is {rgb.shape[1]}x{rgb.shape[0]} pixels; hand detection needs at least {MIN_IMAGE_SIDE} px a side")
    return LoadedImage(rgb=rgb, path=path, note="; ".join(notes) or None)


def _has_rotation(im) -> bool:
    try:
        return int(im.getexif().get(0x0112, 1)) not in (0, 1)
    except Exception:  # noqa: BLE001 - malformed EXIF: nothing was rotated
        return False


def _kind(path: Path) -> str:
    head = b""
    try:
        with open(path, "rb") as fh:
            head = fh.read(512)
    except OSError:
        pass
    if not head:
        return "the file is empty"
    if b"\0" not in head:
        return "it looks like a text file"
    return f"unknown format, first bytes {head[:8]!r}"


def as_rgb_array(image, name: str = "image") -> np.ndarray:
    """An image given to the public API as (H, W, 3) uint8 RGB, contiguous.

    Accepts a numpy (H, W, 3) uint8 array, a float array / tensor in [0, 1] as (H, W, 3), (3, H, W)
    or (1, 3, H, W), a PIL image in RGB mode, or a path (read with :func:`load_image`).

    Raises:
        ValueError: grayscale (H, W) or 4-channel input, other shapes, or non-finite values;
            the message says how to convert.
    """
    import torch

    if isinstance(image, (str, Path)):
        return load_image(image).rgb
    try:
        from PIL import Image

        if isinstance(image, Image.Image):
            if image.mode != "RGB":
                raise ValueError(f"{name} is a PIL image in mode {image.mode!r}; pass image.convert('RGB') or use hoikit.detect.load_image")
            image = np.asarray(image)
    except ImportError:  # pragma: no cover - Pillow comes with matplotlib
        pass
    if isinstance(image, torch.Tensor):
        t = image.detach().cpu()
        if t.dim() == 4 and t.shape[0] == 1:
            t = t[0]
        if t.dim() == 3 and t.shape[0] in (1, 3, 4) and t.shape[-1] not in (3,):
            t = t.permute(1, 2, 0)
        image = t.numpy()
    a = np.asarray(image)
    if a.ndim == 2 or (a.ndim == 3 and a.shape[-1] == 1):
        raise ValueError(f"{name} is grayscale with shape {a.shape}; the detector needs (H, W, 3) RGB: "
                         "pass np.repeat(gray[..., None], 3, -1) or read the file with hoikit.detect.load_image")
    if a.ndim == 3 and a.shape[-1] == 4:
        raise ValueError(f"{name} has 4 channels (RGBA) with shape {a.shape}; pass the RGB channels (image[..., :3]) "
                         "or read the file with hoikit.detect.load_image, which composites alpha over white")
    if a.ndim != 3 or a.shape[-1] != 3:
        raise ValueError(f"{name} must be an (H, W, 3) RGB image, got shape {a.shape}")
    if min(a.shape[:2]) < MIN_IMAGE_SIDE:
        raise ValueError(f"{name} is {a.shape[1]}x{a.shape[0]} pixels; hand detection needs at least {MIN_IMAGE_SIDE} px a side")
    if a.dtype != np.uint8:
        if not np.issubdtype(a.dtype, np.floating):
            raise ValueError(f"{name} must be uint8 in [0, 255] or float in [0, 1], got dtype {a.dtype}")
        if not np.isfinite(a).all():
            raise ValueError(f"{name} contains NaN or inf")
        a = np.clip(a * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(a)
