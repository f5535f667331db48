"""Fixtures the command tests share with the library tests they mirror."""

from tests.detect.conftest import hand_crops, mediapipe, real_images  # noqa: F401
