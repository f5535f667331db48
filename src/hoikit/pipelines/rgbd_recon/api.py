"""The Python entry point of ``rgbd_recon``: load a trained model, reconstruct the hand and the
object of one RGB-D frame.

    from hoikit.pipelines import rgbd_recon
    model = rgbd_recon.load()                          # the shipped weights; or a checkpoint / weights path
    rec = model.predict(rgb, depth, K)                 # (H, W, 3) uint8, (H, W) metres, (3, 3) pixels
    rec.gcn.hand_vertices, rec.gcn.joints, rec.sdf     # GCN meshes, joints, SDF meshes (camera frame, metres)
    rec.refined.hand_vertices, rec.refined.joints      # the hand model fitted to the depth after the network

Readers for files users bring (:func:`load_rgb`, :func:`load_depth`: 16-bit PNG in millimetres or
``.npy``), the checks a frame must pass (:func:`check_inputs`) and the resizing to the network's
input (:func:`prepare_inputs`) live here too; ``hoikit predict rgbd-recon`` is this with files
written. Messages name the CLI's flags (``--depth``, ``--K``), which are these functions' arguments.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["load_rgb", "load_depth", "check_inputs", "prepare_inputs", "load_net", "load", "RGBDReconModel",
           "RGBDPrediction", "MIN_FRAME_SIDE"]


# ----------------------------------------------------------------------------- inputs
def load_rgb(path) -> np.ndarray:
    """(H, W, 3) uint8 RGB of an image file (alpha dropped, greyscale expanded)."""
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"--rgb: no such file {path}")
    try:
        with Image.open(path) as im:
            return np.asarray(im.convert("RGB"), dtype=np.uint8).copy()
    except (UnidentifiedImageError, OSError) as e:
        raise ValueError(f"--rgb: {path} is not a readable image ({e})") from None


def load_depth(path, depth_scale: float | None = None, nan_as_missing: bool = False) -> tuple[np.ndarray, float]:
    """A depth map in metres from a 16-bit PNG or an ``.npy`` array; 0 = no measurement.

    Args:
        path: ``.png`` (16-bit, one channel) or ``.npy`` ((H, W) or (H, W, 1)).
        depth_scale: metres per stored unit; default 0.001 for PNGs and integer arrays (millimetres),
            1 for float arrays (metres).
        nan_as_missing: turn NaN / inf into 0 (no measurement) instead of raising.

    Returns:
        ``(depth (H, W) float32 metres, the scale used)``.

    Raises:
        ValueError: unreadable, 8-bit or colour PNG, wrong shape, NaN without ``nan_as_missing``,
            no valid measurement, negative depths, or values implausible in metres.
    """
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"--depth: no such file {path}")
    if path.suffix.lower() == ".npy":
        try:
            raw = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as e:
            raise ValueError(f"--depth: {path} is not a readable .npy array ({e})") from None
        if raw.ndim == 3 and raw.shape[-1] == 1:
            raw = raw[..., 0]
        if raw.ndim != 2 or not (np.issubdtype(raw.dtype, np.floating) or np.issubdtype(raw.dtype, np.integer)):
            raise ValueError(f"--depth: {path} must hold a numeric (H, W) array, got {raw.dtype} {raw.shape}")
        default = 1.0 if np.issubdtype(raw.dtype, np.floating) else 0.001
    else:
        try:
            with Image.open(path) as im:
                mode = im.mode
                raw = np.asarray(im)
        except (UnidentifiedImageError, OSError) as e:
            raise ValueError(f"--depth: {path} is not a readable image ({e})") from None
        if raw.ndim != 2 or raw.dtype == np.uint8:
            raise ValueError(f"--depth: {path} is a {mode} image {raw.shape} {raw.dtype}; depth needs one 16-bit channel "
                             "(save it as a 16-bit PNG in millimetres or as an .npy array in metres)")
        default = 0.001
    scale = default if depth_scale is None else float(depth_scale)
    if not np.isfinite(scale) or scale <= 0:
        raise ValueError(f"--depth-scale must be a positive number of metres per unit, got {depth_scale!r}")
    d = raw.astype(np.float64) * scale
    bad = ~np.isfinite(d)
    if bad.any():
        if not nan_as_missing:
            raise ValueError(f"--depth: {int(bad.sum())} NaN/inf values in {path}; mark missing measurements with 0 "
                             "or pass --nan-as-missing")
        d[bad] = 0.0
    if (d < 0).any():
        raise ValueError(f"--depth: {int((d < 0).sum())} negative depths in {path}; depth is z in metres, 0 = missing")
    valid = d > 0
    if not valid.any():
        raise ValueError(f"--depth: {path} holds no measurement (every value is 0 or missing); check the file and that "
                         "it is the depth, not a mask")
    med = float(np.median(d[valid]))
    if med > 20.0:
        raise ValueError(f"--depth: median depth {med:.1f} m is implausible; the values look like millimetres: pass "
                         "--depth-scale 0.001")
    if med < 0.02:
        raise ValueError(f"--depth: median depth {med * 1000:.2f} mm is implausible; pass the right --depth-scale "
                         f"(metres per stored unit; used {scale:g})")
    return d.astype(np.float32), scale


#: Smallest side of an RGB-D frame, pixels (the frame is resized to the model's input: 64 or 128 px).
MIN_FRAME_SIDE = 16


def check_inputs(rgb: np.ndarray, depth: np.ndarray | None, K) -> np.ndarray:
    """Validate a frame; returns K as a (3, 3) float64 array.

    Raises:
        ValueError: missing depth or K, a frame under :data:`MIN_FRAME_SIDE` pixels a side, sizes
            that differ, a non-finite K, or a principal point outside the image.
    """
    if depth is None or np.ndim(depth) != 2:
        got = "none" if depth is None else f"shape {np.shape(depth)}"
        raise ValueError(f"--depth: expected an (H, W) depth map in metres, got {got}; rgbd-recon needs RGB-D frames "
                         "(hoikit data generate --preset rgbd, or a converted dataset with depth)")
    if K is None:
        raise ValueError("--K fx,fy,cx,cy is required: the model back-projects the depth with the colour camera's "
                         "intrinsics (from its calibration, e.g. the RealSense / Kinect SDK or the dataset's files)")
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"--K: expected a 3x3 matrix, got shape {K.shape}")
    if not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"--K: expected finite intrinsics with positive focal lengths, got {K.tolist()}")
    H, W = rgb.shape[:2]
    if min(H, W) < MIN_FRAME_SIDE:
        raise ValueError(f"--rgb is {W}x{H} pixels; fix: give a frame of at least {MIN_FRAME_SIDE} px a side "
                         "(the whole frame is resized to the model's input)")
    if depth.shape != (H, W):
        raise ValueError(f"--rgb is {W}x{H} but --depth is {depth.shape[1]}x{depth.shape[0]}; the depth must be "
                         "registered to the colour image (same size and camera): align it first (e.g. the sensor "
                         "SDK's depth-to-colour alignment)")
    if not (0 <= K[0, 2] <= W and 0 <= K[1, 2] <= H):
        raise ValueError(f"--K principal point ({K[0, 2]:g}, {K[1, 2]:g}) lies outside the {W}x{H} image; the order "
                         "is fx,fy,cx,cy in pixels of this image")
    return K


def prepare_inputs(rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, image_size: int):
    """The model's input tensors: the whole frame resized to ``image_size`` (as the pipeline's
    ``prepare_batch``: antialiased bilinear colour, nearest-neighbour depth, intrinsics through
    :func:`hoikit.geometry.camera.crop_intrinsics`).

    Returns:
        ``(rgb (1, 3, S, S) in [0, 1], depth (1, 1, S, S) metres, K (1, 3, 3))`` float32 tensors.
    """
    import torch
    from torch.nn import functional as F

    from ...geometry.camera import crop_intrinsics

    H, W = rgb.shape[:2]
    S = int(image_size)
    x = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1)[None].float() / 255.0
    d = torch.from_numpy(np.ascontiguousarray(depth, dtype=np.float32))[None, None]
    Kt = torch.as_tensor(K, dtype=torch.float32)[None]
    if (H, W) != (S, S):
        Kt = crop_intrinsics(Kt, torch.tensor([[0.0, 0.0, W, H]]), (S, S))
        x = F.interpolate(x, size=(S, S), mode="bilinear", align_corners=False, antialias=True)
        d = F.interpolate(d, size=(S, S), mode="nearest")
    return x, d, Kt


# ----------------------------------------------------------------------------- model
def load_net(path, device: str = "cpu"):
    """``(net, step)``: the :class:`~hoikit.pipelines.rgbd_recon.RGBDReconNet` of a ``hoikit train
    rgbd-recon`` checkpoint or weights file (``"shipped"``: the shipped model), in eval mode.

    Raises:
        FileNotFoundError: no such file.
        ValueError: not a checkpoint of this pipeline, weights that do not fit its config, or a
            device this machine lacks.
    """
    from .._config import config_from_dict
    from .config import RGBDReconConfig
    from .model import RGBDReconNet
    from .weights import read_weights, resolve_checkpoint
    from ...train import load_checkpoint
    from ...train.device import resolve_device

    dev = resolve_device(device, "--device")
    path = resolve_checkpoint(path)
    ckpt = read_weights(path) or load_checkpoint(path)
    cfg = json.loads(ckpt["config"]) if isinstance(ckpt["config"], str) else ckpt["config"]
    pc = cfg.get("pipeline") if isinstance(cfg, dict) else None
    cls = pc.get("_class", "") if isinstance(pc, dict) else ""
    if not cls.endswith("RGBDReconConfig"):
        raise ValueError(f"{path} is not an rgbd-recon checkpoint: its pipeline config is {cls or type(pc).__name__!r} "
                         "(train one with `hoikit train rgbd-recon`)")
    net = RGBDReconNet(config_from_dict(RGBDReconConfig, pc))
    state = (ckpt.get("modules") or {}).get("net")
    if state is None:
        raise ValueError(f"{path} has no 'net' module (modules: {sorted(ckpt.get('modules') or {})})")
    try:
        net.load_state_dict(state, strict=True)
    except RuntimeError as e:
        raise ValueError(f"the weights of {path} do not fit its config: {str(e).splitlines()[0]}") from e
    return net.to(dev).eval(), int(ckpt["step"])


@dataclass
class RGBDPrediction:
    """The reconstruction of one RGB-D frame (:meth:`RGBDReconModel.predict`), camera frame, metres.

    Attributes:
        gcn: the GCN meshes, joints, object box and centre (:class:`~hoikit.pipelines.rgbd_recon.Reconstruction`).
        sdf: the SDF decoders' meshes by marching cubes (joints and box as ``gcn``), or None when the
            model has no SDF decoders or ``sdf=False``.
        K: (3, 3) the frame's intrinsics.
        seconds_network: the network's forward time. seconds_meshing: marching cubes' time (0 without).
        refined: the depth-consistent refinement of the GCN reconstruction (``refine``; else None): the
            fitted hand model's mesh and joints; the object mesh with its seen side fitted to the depth
            (``DepthRefineConfig.object_deform_steps``), its box and centre moved by the mean offset
            (and by the rigid ICP, when the recipe runs it: ``object_steps``).
        refinement: its :class:`~hoikit.pipelines.rgbd_recon.DepthRefinement` (pose, shape, points used).
        seconds_refine: the refinement's time (0 without).
    """

    gcn: object
    sdf: object | None
    K: np.ndarray
    seconds_network: float
    seconds_meshing: float
    refined: object | None = None
    refinement: object | None = None
    seconds_refine: float = 0.0


class RGBDReconModel:
    """A trained ``rgbd_recon`` network (:func:`load`): ``predict`` one RGB-D frame.

    Attributes:
        net: the :class:`~hoikit.pipelines.rgbd_recon.RGBDReconNet` (eval mode).
        step: the training step of its weights.
        source: what it was loaded from (``"shipped"`` or a path).
    """

    def __init__(self, net, step: int, source: str):
        self.net, self.step, self.source = net, step, source

    @property
    def cfg(self):
        """The model's :class:`~hoikit.pipelines.rgbd_recon.RGBDReconConfig`."""
        return self.net.cfg

    def predict(self, rgb, depth, K, sdf: bool = True, resolution: int = 128,
                coarse_to_fine: bool = True, refine="depth") -> RGBDPrediction:
        """Hand and object meshes of one frame.

        Args:
            rgb: (H, W, 3) uint8 colour image.
            depth: (H, W) depth registered to ``rgb``, metres, 0 = no measurement.
            K: (3, 3) colour intrinsics, pixels.
            sdf: also mesh the SDF decoders (marching cubes; skipped when the model has none).
            resolution: marching-cubes grid points per axis (3..512).
            coarse_to_fine: evaluate the SDF only near its surface (the same mesh as the dense grid
                for a 1-Lipschitz SDF; see :func:`hoikit.geometry.marching_cubes_coarse_to_fine`).
            refine: ``"depth"`` (default), a :class:`~hoikit.pipelines.rgbd_recon.DepthRefineConfig`,
                or None / ``"none"`` (off): fit the hand model to the frame's depth after the network
                (:mod:`.refine`; 0.7-1.1 s on two CPU threads).

        Returns:
            :class:`RGBDPrediction`.
        """
        import torch

        from .evaluate import check_mesh_resolution, reconstructions_from_output
        from .refine import refine_reconstruction, resolve_depth_refinement

        refine_cfg = resolve_depth_refinement(refine)
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"rgb: expected an (H, W, 3) uint8 image, got {rgb.dtype} {tuple(rgb.shape)}")
        if sdf:
            check_mesh_resolution(resolution)
        K = check_inputs(rgb, None if depth is None else np.asarray(depth, np.float32), K)
        net = self.net
        x, d, Kc = prepare_inputs(rgb, np.asarray(depth, np.float32), K, net.cfg.image_size)
        dev = next(net.parameters()).device
        t0 = time.perf_counter()
        with torch.no_grad():
            out = net(x.to(dev) if net.cfg.uses_rgb else None, d.to(dev) if net.cfg.uses_depth else None, Kc.to(dev))
        t_net = time.perf_counter() - t0
        (gcn,) = reconstructions_from_output(net, out, "gcn")
        meshes, t_mesh = None, 0.0
        if sdf and net.scm is not None:
            t0 = time.perf_counter()
            (meshes,) = reconstructions_from_output(net, out, "sdf", resolution=resolution, coarse_to_fine=coarse_to_fine)
            t_mesh = time.perf_counter() - t0
        refined, refinement, t_ref = None, None, 0.0
        if refine_cfg is not None:
            t0 = time.perf_counter()
            refined, refinement = refine_reconstruction(gcn, d[0, 0], Kc[0], out.uv[0, :21].cpu(), refine_cfg)
            t_ref = time.perf_counter() - t0
        return RGBDPrediction(gcn=gcn, sdf=meshes, K=K, seconds_network=t_net, seconds_meshing=t_mesh,
                              refined=refined, refinement=refinement, seconds_refine=t_ref)


def load(spec: str | Path = "shipped", device: str = "cpu") -> RGBDReconModel:
    """A trained :class:`RGBDReconModel`: ``"shipped"`` (the weights that ship with hoikit), a
    ``hoikit train rgbd-recon`` checkpoint, or an exported weights file.

    Raises:
        FileNotFoundError: no such file. ValueError: not an rgbd-recon checkpoint, or a bad device.
    """
    net, step = load_net(spec, device)
    return RGBDReconModel(net, step, str(spec))
