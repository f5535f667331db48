"""Fixtures of the detector tests: the real development photos (never copied into the repo) and
MediaPipe (the optional extra ``hoikit[mediapipe]``, which ``make test`` installs)."""

import os
from pathlib import Path

import pytest

_REPO = Path(__file__).resolve().parents[2]


def _find_real_images() -> Path:
    """HOIKIT_REAL_IMAGES, else shared/real_images beside the repository, inside it, or in the
    workspace (the first that exists; the first candidate otherwise, so skips name it)."""
    if os.environ.get("HOIKIT_REAL_IMAGES"):
        return Path(os.environ["HOIKIT_REAL_IMAGES"])
    cands = [_REPO.parent / "shared" / "real_images", _REPO / "shared" / "real_images", Path("/work/shared/real_images")]
    return next((c for c in cands if c.is_dir()), cands[0])


#: The real development photos (never copied into the repository).
REAL_IMAGES = _find_real_images()


def _mediapipe():
    from hoikit.detect import mediapipe_available

    if not mediapipe_available():
        pytest.skip("MediaPipe is not installed (pip install 'hoikit[mediapipe]'; `make test` installs it)")


@pytest.fixture(scope="session")
def mediapipe():
    _mediapipe()


@pytest.fixture(scope="session")
def real_images():
    """The folder of real development photos; skips when it is absent."""
    if not REAL_IMAGES.is_dir():
        pytest.skip(f"real images not found at {REAL_IMAGES}")
    return REAL_IMAGES


@pytest.fixture(scope="session")
def hand_crops():
    """[(id, (224, 224, 3) uint8 RGB, (3, 3) K)] of the 20 real hand crops."""
    import numpy as np

    from hoikit.detect import load_image

    d = REAL_IMAGES / "hand_crops"
    if not d.is_dir():
        pytest.skip(f"real hand crops not found at {d}")
    out = []
    for p in sorted(d.glob("*_img.jpg")):
        idn = p.name[: -len("_img.jpg")]
        out.append((idn, load_image(p).rgb, np.load(d / f"{idn}_K.npy")))
    assert out, f"no *_img.jpg in {d}"
    return out


@pytest.fixture(scope="session")
def hoi_photos():
    d = REAL_IMAGES / "hoi"
    if not d.is_dir():
        pytest.skip(f"real hand-object photos not found at {d}")
    return sorted(p for p in d.iterdir() if p.suffix.lower() in (".jpg", ".jpeg", ".png"))


@pytest.fixture(scope="session")
def crop_detections(mediapipe, hand_crops):
    """detect_hands on every crop, once per session."""
    from hoikit.detect import detect_hands

    return [detect_hands(rgb) for _, rgb, _ in hand_crops]
