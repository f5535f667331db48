"""Real photos in: MediaPipe hand keypoints, HandModel fitting, a 3D hand mesh in camera space.

``detect_hands`` (:mod:`.mediapipe_hands`) finds hands and their 21 keypoints with MediaPipe
Hands (the optional extra ``hoikit[mediapipe]``); ``reconstruct_hand`` (:mod:`.reconstruct`)
fits the HandModel to them through the camera; ``draw_overlay`` (:mod:`.overlay`) draws the result
over the photo; ``OneEuroFilter`` (:mod:`.smoothing`) smooths live keypoints causally (the 1€
filter of Casiez et al. 2012); ``open_video`` / ``VideoWriter`` (:mod:`.video`) read frames from a
video file, a folder of images or a camera and write ``.mp4`` / ``.avi``; ``HandTracker``
(:mod:`.tracking`) gives a video's hands stable identities and sides; ``reconstruct_video``
(:mod:`.video_fit`) detects, tracks, fits and smooths them; ``predict_video`` (:mod:`.video_run`)
writes its tracks, overlay video and BVH / glTF exports. ``hoikit predict hand`` is the
command-line front end.

Layering: imports ``geometry``, ``hand`` and (for the overlay) ``render``.
"""

from .image import LoadedImage, as_rgb_array, load_image
from .mediapipe_hands import (
    INSTALL_HINT, MEDIAPIPE_VERSION, Attempt, Detections, HandDetection, MediaPipeUnavailable,
    detect_hands, detection_attempts, mediapipe_available, require_mediapipe,
)
from .overlay import draw_overlay
from .smoothing import OneEuroConfig, OneEuroFilter, OneEuroState, one_euro_filter, one_euro_step, smoothing_factor
from .video import DEFAULT_FPS, IMAGE_SUFFIXES, VIDEO_CODECS, Frame, VideoError, VideoSource, VideoWriter, open_video, write_video
from .reconstruct import (
    DEFAULT_FOV_DEG, FittedHands, HandReconstruction, ReconstructConfig, as_intrinsics, default_intrinsics,
    fit_hands, hand_model, reconstruct_hand,
)
from .tracking import HandTracker, Track, TrackedDetection, TrackerConfig
from .video_fit import SMOOTHING_MODES, HandTrack, VideoConfig, VideoHands, reconstruct_video, smooth_track
from .video_run import draw_video_frame, jitter_per_frame, predict_video

__all__ = [
    "LoadedImage", "load_image", "as_rgb_array",
    "HandDetection", "Detections", "Attempt", "detect_hands", "detection_attempts",
    "MediaPipeUnavailable", "require_mediapipe", "mediapipe_available", "MEDIAPIPE_VERSION", "INSTALL_HINT",
    "ReconstructConfig", "HandReconstruction", "FittedHands", "fit_hands", "reconstruct_hand",
    "default_intrinsics", "as_intrinsics", "DEFAULT_FOV_DEG", "hand_model",
    "draw_overlay",
    "VideoError", "Frame", "VideoSource", "open_video", "VideoWriter", "write_video",
    "IMAGE_SUFFIXES", "VIDEO_CODECS", "DEFAULT_FPS",
    "OneEuroConfig", "OneEuroFilter", "OneEuroState", "one_euro_filter", "one_euro_step", "smoothing_factor",
    "HandTracker", "TrackerConfig", "Track", "TrackedDetection",
    "VideoConfig", "VideoHands", "HandTrack", "reconstruct_video", "smooth_track", "SMOOTHING_MODES",
    "predict_video", "draw_video_frame", "jitter_per_frame",
]
