"""The Python entry point of ``da_pose``: load a trained model, estimate the 3D hand in a photo.

    from hoikit.pipelines import da_pose
    model = da_pose.load()                          # the shipped weights; or a checkpoint / weights path
    pred = model.predict(rgb, bbox=(x, y, w, h))    # rgb: (H, W, 3) uint8; K optional
    pred.joints_3d, pred.joints_2d, pred.vertices   # camera frame (metres), photo pixels, the mesh

Cropping: with ``bbox = (x, y, w, h)`` around the hand the crop is the square of side
``context * max(w, h)`` centred on the box (default context: the training crops' framing, the hand
over 55-85 % of the side); without it, the square of side ``max(H, W)`` centred on the image.
Parts of the crop outside the photo are black. The square is resized to the model's input size
and its intrinsics follow from :func:`hoikit.geometry.camera.crop_intrinsics`. Without ``K`` the
photo's camera is a centred pinhole with :data:`hoikit.detect.DEFAULT_FOV_DEG` of horizontal field
of view (about that of phone main cameras and webcams). ``hoikit predict da-pose`` is this with
files written.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ...data.transforms import BOX_CONTEXT, crop_camera, crop_image, square_box
from ...geometry.camera import project
from ...train.device import resolve_device
from .evaluate import net_from_checkpoint, parameter_spread
from .model import DAPoseNet
from .refine import REFINEMENTS, DAPosePrediction, infer
from .weights import read_weights, resolve_checkpoint

__all__ = [
    "DEFAULT_CONTEXT", "MIN_BBOX_SIDE", "PLAUSIBLE_ARTICULATION_MS", "PLAUSIBLE_SHAPE_MS",
    "load_net", "load", "DAPoseModel", "PhotoPrediction", "photo_box", "predict_photo", "implausible_hand",
]

#: Crop side over the bbox's longer side (the synthetic training crops' hand fill is 0.55-0.85).
DEFAULT_CONTEXT = BOX_CONTEXT

#: Smallest hand box side of ``bbox``, pixels: a smaller box holds too few pixels of a hand for
#: the crop (resized to the model's 64-128 px input) to show one.
MIN_BBOX_SIDE = 16

#: Beyond these mean squares of p's articulation (rad^2) and shape coefficients a predicted hand
#: is far from any the data engine makes (its grasps: ~0.07; its shapes beta ~ N(0, 1): ~1).
PLAUSIBLE_ARTICULATION_MS = 1.0
PLAUSIBLE_SHAPE_MS = 9.0


def load_net(spec: str | Path = "shipped", device: str = "cpu") -> tuple[DAPoseNet, int]:
    """``(net, step)``: the :class:`~hoikit.pipelines.da_pose.DAPoseNet` (eval mode) of a
    ``hoikit train da-pose`` checkpoint or an exported weights file; ``"shipped"`` is the weights
    that ship with hoikit.

    Raises:
        FileNotFoundError: no such file.
        ValueError: a corrupt checkpoint, one of another pipeline, or a bad device name.
    """
    from ...train import load_checkpoint

    dev = resolve_device(device)
    path = resolve_checkpoint(spec)
    if not Path(path).is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    ckpt = read_weights(path) or load_checkpoint(path)
    return net_from_checkpoint(ckpt, dev), int(ckpt["step"])


def implausible_hand(spread: dict) -> str | None:
    """A warning when :func:`~hoikit.pipelines.da_pose.evaluate.parameter_spread` of a prediction
    is outside :data:`PLAUSIBLE_ARTICULATION_MS` / :data:`PLAUSIBLE_SHAPE_MS`, else None."""
    bad = []
    if spread["param_articulation_ms"] > PLAUSIBLE_ARTICULATION_MS:
        bad.append(f"articulation mean square {spread['param_articulation_ms']:.2f} rad^2 (training hands: ~0.07)")
    if spread["param_shape_ms"] > PLAUSIBLE_SHAPE_MS:
        bad.append(f"shape coefficients' mean square {spread['param_shape_ms']:.1f} (training hands: ~1)")
    if not bad:
        return None
    return ("the mesh is not a plausible hand: " + "; ".join(bad) + ". Weights trained without the parameter "
            "prior (w_pose_prior, w_shape_prior; the shipped cpu weights carry it) fit the joints with such "
            "meshes: trust the joints, not the mesh (docs/experiments.md, 2026-12-24, the parameter prior)")


def photo_box(size: tuple[int, int], bbox=None, context: float = DEFAULT_CONTEXT) -> tuple[float, float, float]:
    """:func:`~hoikit.data.transforms.square_box` ``(x0, y0, side)`` of a photo of ``size = (H, W)``
    around ``bbox = (x, y, w, h)``, after checking the box: finite, at least :data:`MIN_BBOX_SIDE`
    pixels on its longer side and with pixels inside the photo.

    Raises:
        ValueError: a box that fails those checks (naming ``--bbox``), or a non-positive context.
    """
    if not (isinstance(context, (int, float)) and math.isfinite(context) and context > 0):
        raise ValueError(f"--context {context!r}: must be a positive number")
    if bbox is None:
        return square_box(size, None, context)
    x, y, w, h = (float(v) for v in bbox)
    H, W = size
    text = f"{x:g},{y:g},{w:g},{h:g}"
    if not all(math.isfinite(v) for v in (x, y, w, h)) or w <= 0 or h <= 0:
        raise ValueError(f"--bbox {text}: expected finite x,y and positive w,h in pixels")
    if max(w, h) < MIN_BBOX_SIDE:
        raise ValueError(f"--bbox {text}: the box is {w:g}x{h:g} px, too small to show a hand; fix: give a box of at "
                         f"least {MIN_BBOX_SIDE} px on its longer side around the whole hand (or no --bbox)")
    if min(x + w, W) - max(x, 0.0) < 1.0 or min(y + h, H) - max(y, 0.0) < 1.0:
        raise ValueError(f"--bbox {text}: the box holds no pixel of the {W}x{H} image; fix: give x,y,w,h in this "
                         "image's pixels")
    return square_box(size, (x, y, w, h), context)


@dataclass
class PhotoPrediction:
    """The 3D hand in one photo (:meth:`DAPoseModel.predict`).

    Attributes:
        joints_3d: (21, 3) float64, camera frame (OpenCV), metres, after the refinement if run.
        joints_3d_no_refine: (21, 3) the network's estimate p(0) before the refinement.
        joints_2d: (21, 2) float64, ``joints_3d`` projected into the photo, pixels.
        vertices: (778, 3) float64 mesh vertices, camera frame, metres.
        faces: (F, 3) int64 mesh triangles.
        params: (P,) float64 the hand-model parameters of g_HME (pose, shape, camera; ``net.hme.layout``).
        K: (3, 3) the photo's intrinsics. K_crop: (3, 3) the crop's.
        box: ``(x0, y0, side)`` of the square crop, photo pixels (edge coordinates).
        crop: (S, S, 3) uint8, the network's input.
        seconds: the inference time (network and refinement).
        warning: :func:`implausible_hand`'s warning, or None.
        spread: :func:`~hoikit.pipelines.da_pose.evaluate.parameter_spread` of ``params``.
        raw: the batch-of-one :class:`~hoikit.pipelines.da_pose.DAPosePrediction` (x', x'', z, heatmaps, energy).
    """

    joints_3d: np.ndarray
    joints_3d_no_refine: np.ndarray
    joints_2d: np.ndarray
    vertices: np.ndarray
    faces: np.ndarray
    params: np.ndarray
    K: np.ndarray
    K_crop: np.ndarray
    box: tuple[float, float, float]
    crop: np.ndarray
    seconds: float
    warning: str | None
    spread: dict[str, float]
    raw: DAPosePrediction


def _check_photo(rgb: Any) -> np.ndarray:
    a = np.asarray(rgb)
    if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
        raise ValueError(f"image: expected an (H, W, 3) uint8 RGB array, got {a.dtype} {tuple(a.shape)}")
    if min(a.shape[:2]) < 1:
        raise ValueError(f"image: empty ({tuple(a.shape)})")
    return a


def _check_K(K: Any) -> np.ndarray:
    k = np.asarray(K, dtype=np.float64)
    if k.shape != (3, 3) or not np.isfinite(k).all() or k[0, 0] <= 0 or k[1, 1] <= 0:
        raise ValueError(f"K: expected a finite (3, 3) intrinsics matrix with positive focal lengths, got {k.tolist()}")
    return k


def predict_photo(net: DAPoseNet, rgb, K, bbox=None, context: float = DEFAULT_CONTEXT,
                  refine: bool = True) -> PhotoPrediction:
    """Crop, run Baek et al.'s Sec. 3.5 inference, and map the joints back to the photo.

    Args:
        net: a :class:`~hoikit.pipelines.da_pose.DAPoseNet`.
        rgb: (H, W, 3) uint8 photo.
        K: (3, 3) intrinsics of the photo, pixels.
        bbox: optional ``(x, y, w, h)`` around the hand, pixels.
        context: crop side over the bbox's longer side.
        refine: run the test-time refinement (Eq. 6, the recipe of ``net.cfg``).

    Returns:
        :class:`PhotoPrediction`.
    """
    rgb, K = _check_photo(rgb), _check_K(K)
    S = net.cfg.image_size
    box = photo_box(rgb.shape[:2], bbox, context)
    crop = crop_image(rgb, box, S)
    dev = next(net.parameters()).device
    Kc = crop_camera(K, box, S).float()
    x = torch.from_numpy(crop).permute(2, 0, 1)[None].float().div(255.0)
    t0 = time.perf_counter()
    pred = infer(net, x.to(dev), Kc.to(dev), refine=refine)
    seconds = time.perf_counter() - t0
    joints = pred.joints[0].detach().cpu().double()
    j2 = project(joints[None], torch.as_tensor(K)[None])[0]
    params = pred.params[0].detach().cpu().double().numpy()
    spread = parameter_spread(params[None], net.hme.layout)
    return PhotoPrediction(
        joints_3d=joints.numpy(), joints_3d_no_refine=pred.joints_norefine[0].detach().cpu().double().numpy(),
        joints_2d=j2.numpy(), vertices=pred.vertices[0].detach().cpu().double().numpy(),
        faces=net.hme.hand.faces.cpu().numpy().astype(np.int64), params=params, K=K, K_crop=Kc[0].double().numpy(),
        box=box, crop=crop, seconds=seconds, warning=implausible_hand(spread), spread=spread, raw=pred)


class DAPoseModel:
    """A trained ``da_pose`` estimator (:func:`load`): ``predict`` a photo.

    Attributes:
        net: the :class:`~hoikit.pipelines.da_pose.DAPoseNet` (eval mode).
        step: the training step of its weights.
        source: what it was loaded from (``"shipped"`` or a path).
    """

    def __init__(self, net: DAPoseNet, step: int, source: str):
        self.net, self.step, self.source = net, step, source

    @property
    def cfg(self):
        """The model's :class:`~hoikit.pipelines.da_pose.DAPoseConfig`."""
        return self.net.cfg

    def set_refinement(self, name: str | None = None, hold_depth: bool = False) -> None:
        """Use the named refinement recipe (:data:`~hoikit.pipelines.da_pose.REFINEMENTS`: ``eq6``,
        ``adam``, ``adam24``, ``lm``, ``lm-fingers``) instead of the weights' own; ``hold_depth``
        holds the camera depth."""
        if name is not None:
            if name not in REFINEMENTS:
                raise ValueError(f"refinement {name!r}: expected one of {sorted(REFINEMENTS)}")
            self.net.cfg = self.net.cfg.replace(**REFINEMENTS[name])
        if hold_depth:
            self.net.cfg = self.net.cfg.replace(refine_depth=False)

    def predict(self, image, K=None, bbox=None, context: float = DEFAULT_CONTEXT, refine: bool = True,
                fov_deg: float | None = None) -> PhotoPrediction:
        """The 3D hand in one photo.

        Args:
            image: (H, W, 3) uint8 RGB array.
            K: (3, 3) intrinsics, pixels; None: a centred pinhole of ``fov_deg`` horizontal field of view.
            bbox: ``(x, y, w, h)`` around the hand, pixels; None: the whole image.
            context: crop side over the bbox's longer side.
            refine: run the test-time refinement.
            fov_deg: the field of view when ``K`` is None (default :data:`hoikit.detect.DEFAULT_FOV_DEG`).

        Returns:
            :class:`PhotoPrediction`.
        """
        from ...detect.reconstruct import DEFAULT_FOV_DEG, default_intrinsics

        rgb = _check_photo(image)
        if K is None:
            fov = DEFAULT_FOV_DEG if fov_deg is None else float(fov_deg)
            if not 1.0 < fov < 179.0:
                raise ValueError(f"fov_deg must be in (1, 179) degrees, got {fov}")
            K = default_intrinsics(rgb.shape[:2], fov).numpy()
        return predict_photo(self.net, rgb, K, bbox, context, refine)


def load(spec: str | Path = "shipped", device: str = "cpu", refinement: str | None = None) -> DAPoseModel:
    """A trained :class:`DAPoseModel`: ``"shipped"`` (the weights that ship with hoikit), a
    ``hoikit train da-pose`` checkpoint, or an exported weights file.

    Args:
        spec: ``"shipped"`` or a path.
        device: ``cpu``, ``cuda``, ``cuda:N`` or ``auto``.
        refinement: a recipe of :data:`~hoikit.pipelines.da_pose.REFINEMENTS` instead of the weights' own.

    Raises:
        FileNotFoundError: no such file. ValueError: not a da_pose checkpoint, or a bad device.
    """
    net, step = load_net(spec, device)
    model = DAPoseModel(net, step, str(spec))
    model.set_refinement(refinement)
    return model
