"""End-to-end online fitting of a dataset frame or sequence (backs ``hoikit fit sparse-view``).

For a frame: split its views into 3 fitting views and held-out views (Qu et al., ICCV 2023, B.1), initialise
(noisy ground truth, or MediaPipe keypoints with ``init="detect"``), fit (:func:`.fit.fit_frame`),
and score before and after: pose errors, PSNR / SSIM of the held-out views, contact metrics of
the scene's meshes. For a sequence (``video=True``): the same per frame, :func:`.video.fit_video`
over the frames, plus jitter and contact-region stability. Writes ``poses.json``,
``metrics.json`` and ``fit_strip.png`` (rows: observed, initial render, fitted render of every
fitting view and of one held-out view); with ``init="detect"``, ``detections.png`` (the first
frame's views with the detected keypoints, the boxes searched and the true joints in white) and
the views each frame's hand was found in (``metrics.json`` ``detection``).

``method="mesh-silhouette"`` fits Qu et al.'s parametric baseline instead
(:func:`.baselines.fit_mesh_silhouette`: the HandModel mesh and the object's ground-truth mesh
against the masks of the fitting views) and scores the pose errors and the contact metrics of
those two meshes. It renders no colour, so it has no held-out PSNR and writes no strip.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ...data.checks import check_output_dir
from ...geometry import crop_intrinsics
from ...jobs import FolderLock
from .analytic import AnalyticHOIScene
from .fit import FitConfig, fit_frame, object_points_of
from .fit_eval import (contact_metrics, contact_stability, jitter_mm, novel_view_metrics, pose_errors,
                       scene_meshes)
from .fit_detect import detect_views
from .fit_detect_figure import draw_detections
from .fit_init import bone_lengths, detect_init, noisy_init
from .scene import HOIScene, render_views
from .video import fit_video
from .views import FrameData, load_frame, load_sequence, sequence_ids, split_views

__all__ = ["FitRunConfig", "run_fit", "load_fit_scene", "write_strip"]


@dataclass
class FitRunConfig:
    """Settings of :func:`run_fit`."""

    index: int = 0
    """Sample index of the frame (single-frame mode)."""
    sequence: int | None = None
    """Sequence id (video mode; default: the first)."""
    video: bool = False
    """Fit a sequence with the video losses and sliding windows."""
    frames: tuple[int, int] | None = None
    """Video mode: fit only frames ``[start, stop)`` of the sequence (positions in frame order, as a
    Python slice; default: all). A shorter clip keeps a CPU fit of the neural models in minutes."""
    model: str = "analytic"
    """'analytic' (capsule hand, object from its mesh, observed colours) or a hand checkpoint of
    the sparse_view pipeline (with ``object_model``)."""
    object_model: str | None = None
    """Object checkpoint of the sparse_view pipeline (with a hand checkpoint in ``model``)."""
    method: str = "scene"
    """'scene' (Qu et al.'s fitting with the neural or analytic fields) or 'mesh-silhouette' (its
    parametric-model baseline, single frames)."""
    init: str = "noisy"
    """'noisy' (ground truth + noise) or 'detect' (MediaPipe keypoints, triangulated: :mod:`.fit_detect`)."""
    detect_views: str = "fit"
    """init 'detect': detect the hand in the 'fit' views only, or in 'all' the frame's views (the
    held-out ones too: more views find the small hand, and they see the frame only to initialise)."""
    detect_bone_lengths: str = "detected"
    """init 'detect': the hand's bone lengths, kept fixed by the fit: 'detected' (those of the
    triangulated keypoints) or 'hand' (the hand's own, as the noisy initialisation and Qu et al.'s
    offline stage give; its angles stay the detected ones)."""
    joint_noise_mm: float = 8.0
    obj_rot_deg: float = 10.0
    obj_trans_mm: float = 10.0
    seed: int = 0
    n_fit_views: int = 3
    contact: bool = True
    """Compute contact metrics (marching cubes + libigl; slower)."""
    novel_views: bool = True
    """Render the held-out views for PSNR / SSIM before and after (with neural models the slowest
    part of a video fit: every frame's held-out views, twice)."""
    mesh_resolution: int = 48
    strip_downsample: int = 1
    """Render the strip's views (``fit_strip.png``) at 1/n of the image size: n² fewer rays, the
    strip's share of a neural fit's time over n² (the scoring's renders stay full size)."""
    fit: FitConfig = field(default_factory=FitConfig)


def load_fit_scene(cfg: FitRunConfig, frame: FrameData):
    """The scene to fit with: the analytic fallback or the trained neural fields."""
    if cfg.model == "analytic":
        gt = frame.gt
        return AnalyticHOIScene.for_views(frame.views, None if gt is None else gt.object_vertices_local,
                                          None if gt is None else gt.object_faces)
    from .pipeline import load_scene

    if cfg.object_model is None:
        raise ValueError("a neural hand model needs --object-model (a checkpoint trained on single objects) too")
    loaded = []
    for what, path in (("--model", cfg.model), ("--object-model", cfg.object_model)):
        try:
            loaded.append(load_scene(path))
        except (ValueError, FileNotFoundError) as e:
            raise type(e)(f"{what} {path}: {e}") from None
    (hand, _, eh), (obj, _, eo) = loaded
    if eh["content"] != "hand" or eo["content"] != "object":
        raise ValueError(f"--model must be a hand checkpoint and --object-model an object one, got {eh['content']} and {eo['content']}")
    return HOIScene(hand=hand.hand, obj=obj.obj)


def _init(cfg: FitRunConfig, frame: FrameData, fitv, k: int, found: list | None = None):
    """The frame's initial (hand, object); with init 'detect', ``found`` (a list) receives the
    :class:`.fit_detect.MultiViewDetections` and the views they were made in."""
    if cfg.init == "detect":
        if frame.gt is None:
            raise ValueError("init 'detect' still needs the object pose; this frame has no ground truth")
        if cfg.detect_views not in ("fit", "all"):
            raise ValueError(f"detect_views must be 'fit' or 'all', got {cfg.detect_views!r}")
        if cfg.detect_bone_lengths not in ("detected", "hand"):
            raise ValueError(f"detect_bone_lengths must be 'detected' or 'hand', got {cfg.detect_bone_lengths!r}")
        _, obj = noisy_init(frame.gt, 0.0, cfg.obj_rot_deg, cfg.obj_trans_mm, cfg.seed + k)
        views = fitv if cfg.detect_views == "fit" else frame.views
        # the box about the object's initial position; the hand's size is known from the offline stage
        L = bone_lengths(frame.gt.joints)
        d = detect_views(views, frame.gt.hand_side, obj.T.detach(), float(L.sum()))
        if found is not None:
            found.append((views, d))
        hand = detect_init(views, L if cfg.detect_bone_lengths == "hand" else None, frame.gt.hand_side, detections=d)
        return hand, obj
    if cfg.init != "noisy":
        raise ValueError(f"init must be 'noisy' or 'detect', got {cfg.init!r}")
    if frame.gt is None:
        raise ValueError(f"sample {frame.index} has no ground truth for a noisy initialisation")
    return noisy_init(frame.gt, cfg.joint_noise_mm, cfg.obj_rot_deg, cfg.obj_trans_mm, cfg.seed + k)


def _frame_metrics(scene, frame, held, hand, obj, cfg: FitRunConfig, on_view=None, keep: list | None = None) -> dict:
    """The frame's scores; ``keep`` (a list) receives the held-out renders (V, 3, H, W) when made."""
    m = pose_errors(hand.joints().detach(), obj, frame.gt) if frame.gt is not None else {}
    if held is not None and cfg.novel_views:
        nv = novel_view_metrics(scene, held, hand, obj, on_view=on_view)
        m.update(heldout_psnr=nv["psnr"], heldout_ssim=nv["ssim"])
        if keep is not None:
            keep.append(nv["rendered"])
    if cfg.contact:
        try:
            h, o = scene_meshes(scene, hand, obj, cfg.mesh_resolution)
            m.update(contact_metrics(h, o))
        except ValueError as e:  # e.g. a density hand has no SDF
            m["contact_error"] = str(e)
    return m


class _Progress:
    """A :data:`.fit.StepCallback` drawing ``hoikit.train``'s progress bar (made on the first step,
    when the total is known): running losses, rays per second, ETA."""

    def __init__(self, rays_per_step: int):
        self.rays, self.bar, self.last = rays_per_step, None, time.perf_counter()

    def __call__(self, done: int, total: int, terms: dict) -> None:
        from ...jobs import ProgressBar

        if self.bar is None:
            self.bar = ProgressBar(total, label="fit", unit="rays")
        now = time.perf_counter()
        dt, self.last = now - self.last, now
        self.bar.update(done, {k: terms[k] for k in ("total", "color", "mask") if k in terms}, dt, self.rays / max(dt, 1e-9))

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


class _RenderProgress:
    """Progress of the scoring renders (called once per rendered view): ``hoikit.train``'s bar in
    views, with rays per second and ETA."""

    def __init__(self, total: int, image_size: tuple[int, int]):
        from ...jobs import ProgressBar

        self.bar = ProgressBar(max(total, 1), label="score", unit="rays") if total > 0 else None
        self.done, self.rays, self.last = 0, image_size[0] * image_size[1], time.perf_counter()

    def __call__(self) -> None:
        if self.bar is None:
            return
        now = time.perf_counter()
        dt, self.last = now - self.last, now
        self.done += 1
        self.bar.update(min(self.done, self.bar.total), {}, dt, self.rays / max(dt, 1e-9))

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _mean(ms: list[dict]) -> dict:
    keys = [k for k, v in ms[0].items() if isinstance(v, (int, float))]
    return {k: float(np.mean([float(m[k]) for m in ms])) for k in keys}


def run_fit(data, out, cfg: FitRunConfig | None = None, progress: bool = False) -> dict:
    """Fit a frame (or a sequence) of a multi-view dataset and write the results to ``out``.

    ``progress`` draws a progress bar of the optimisation on stderr and says when the (slower, with
    neural models) scoring of the frames starts.

    ``out`` is locked while it is written (:class:`hoikit.jobs.FolderLock`): a second job on it is
    refused, naming this one.

    Returns:
        the metrics written to ``metrics.json``.
    """
    cfg = cfg or FitRunConfig()
    if cfg.method not in ("scene", "mesh-silhouette"):
        raise ValueError(f"method must be 'scene' or 'mesh-silhouette', got {cfg.method!r}")
    if cfg.method == "mesh-silhouette" and cfg.video:
        raise ValueError("the mesh-silhouette baseline fits single frames; drop --video")
    if cfg.object_model is not None and (cfg.model == "analytic" or cfg.method != "scene"):
        raise ValueError(f"--object-model {cfg.object_model}: used only with a neural hand checkpoint as --model "
                         "(method 'scene'); fix: pass --model HAND_CHECKPOINT too, or drop --object-model")
    out = check_output_dir(out, "--out")  # made when the results are written: a failed fit leaves nothing
    with FolderLock(out):
        return _run_fit(data, out, cfg, progress)


def _run_fit(data, out: Path, cfg: FitRunConfig, progress: bool) -> dict:
    if cfg.method == "mesh-silhouette":
        return _run_mesh_baseline(data, out, cfg)
    if cfg.video:
        seq = cfg.sequence if cfg.sequence is not None else sequence_ids(data)[0]
        frames = load_sequence(data, seq)
        if cfg.frames is not None:
            a, b = (int(x) for x in cfg.frames)
            if not 0 <= a < b <= len(frames) or b - a < 2:
                raise ValueError(f"frames must be start:stop with 0 <= start < stop <= {len(frames)} (the sequence's "
                                 f"length) and at least 2 frames, got {a}:{b}")
            frames = frames[a:b]
    else:
        if cfg.frames is not None:
            raise ValueError("frames selects a clip of a sequence; it needs --video")
        frames = [load_frame(data, cfg.index)]
    fit_ids = None
    splits = []
    for fr in frames:
        fitv, held = split_views(fr.views, cfg.n_fit_views, fit_ids)
        fit_ids = [fr.views.view_ids.index(i) for i in fitv.view_ids]
        splits.append((fitv, held))
    H0, W0 = splits[0][0].image_size  # checked before the fit, not after it
    if not isinstance(cfg.strip_downsample, int) or cfg.strip_downsample < 1 or H0 % cfg.strip_downsample or W0 % cfg.strip_downsample:
        raise ValueError(f"strip_downsample must be an integer >= 1 that divides the image size {H0}x{W0}, "
                         f"got {cfg.strip_downsample!r}")
    scene = load_fit_scene(cfg, frames[0])
    found: list = []
    inits = [_init(cfg, fr, fitv, k, found) for k, (fr, (fitv, _)) in enumerate(zip(frames, splits))]
    on_step = _Progress(cfg.fit.rays_per_step * (min(cfg.fit.window, len(frames)) if cfg.video else 1)) if progress else None
    if cfg.video:
        res = fit_video(scene, [s[0] for s in splits], inits, cfg.fit, on_step=on_step)
        fitted = [(r.hand_pose, r.object_pose) for r in res.frames]
        seconds = res.seconds
    else:
        r = fit_frame(scene, splits[0][0], inits[0][0], inits[0][1], cfg.fit, on_step=on_step)
        fitted, seconds, res = [(r.hand_pose, r.object_pose)], r.seconds, r
    # the renders of scoring and of the strip, counted for the progress bar
    n_held = [0 if held is None or not cfg.novel_views else held.num_views for _, held in splits]
    n_renders = 2 * sum(n_held) + 2 * (splits[0][0].num_views + (splits[0][1] is not None and not n_held[0]))
    on_view = None
    if on_step is not None:
        on_step.close()
        what = [n for n, on in (("held-out views", cfg.novel_views), ("contact", cfg.contact)) if on]
        print(f"fit: scoring {len(frames)} frame(s) before and after" + (f" ({', '.join(what)})" if what else ""),
              file=sys.stderr, flush=True)
        on_view = _RenderProgress(n_renders, splits[0][0].image_size)
    kept: list = []
    before = [_frame_metrics(scene, fr, held, h, o, cfg, on_view, kept if k == 0 else None)
              for k, (fr, (_, held), (h, o)) in enumerate(zip(frames, splits, inits))]
    after = [_frame_metrics(scene, fr, held, h, o, cfg, on_view, kept if k == 0 else None)
             for k, (fr, (_, held), (h, o)) in enumerate(zip(frames, splits, fitted))]
    metrics = {"mode": "video" if cfg.video else "frame", "frames": [fr.index for fr in frames],
               "fit_views": list(splits[0][0].view_ids), "seconds": seconds, "before": _mean(before), "after": _mean(after),
               "per_frame": [{"before": b, "after": a} for b, a in zip(before, after)]}
    if found:
        metrics["detection"] = [d.summary(v.view_ids) for v, d in found]
    pts = object_points_of(scene) if cfg.video and len(frames) >= 3 else None
    if pts is not None:
        for tag, poses in (("before", inits), ("after", fitted)):
            J = torch.stack([h.joints().detach() for h, _ in poses])
            metrics[tag]["hand_jitter_mm"] = jitter_mm(J)
            metrics[tag].update(contact_stability(scene, [h for h, _ in poses], [o for _, o in poses], pts))
    if all(fr.gt is not None for fr in frames):
        # reference values: the scene's own fields at the true poses (the hand at its true pose is the
        # scene's hand fitted to the true joints, without noise). With learned fields they show what
        # the interaction loss asks of the truth: fields that overlap there push the fit away from it.
        true = [noisy_init(fr.gt, 0.0, 0.0, 0.0) for fr in frames]
        gt_m: dict = {}
        if cfg.contact:
            cm = _mean([_frame_metrics(scene, fr, None, h, o, cfg) for fr, (h, o) in zip(frames, true)])
            gt_m.update({k: v for k, v in cm.items() if k in ("in_contact", "penetration_depth_cm", "intersection_volume_cm3")})
        if pts is not None:
            # the two video measures on the true motion: what "smooth" and "stable" mean for this clip
            gt_m["hand_jitter_mm"] = jitter_mm(torch.stack([fr.gt.joints for fr in frames]))
            gt_m.update(contact_stability(scene, [h for h, _ in true], [o for _, o in true], pts))
        if gt_m:
            metrics["ground_truth"] = gt_m
    run_cfg = asdict(cfg)
    out.mkdir(parents=True, exist_ok=True)
    poses = {"config": run_cfg, "units": {"theta": "36 params of hoikit.hand.kinematics (6D, m, rad)", "L": "m",
                                          "object": "6D rotation + translation (m), object to world", "joints": "m, world"},
             "frames": [{"index": fr.index, "sequence_id": fr.sequence_id, "frame_index": fr.frame_index,
                         "init": {"theta": h0.theta.tolist(), "object": torch.cat([o0.rot6d, o0.T]).tolist()},
                         "theta": h.theta.tolist(), "L": h.L.tolist(), "object": torch.cat([o.rot6d, o.T]).tolist(),
                         "joints": h.joints().tolist()}
                        for fr, (h0, o0), (h, o) in zip(frames, inits, fitted)]}
    (out / "poses.json").write_text(json.dumps(poses, indent=1))
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    if found:
        _write_png(out / "detections.png", draw_detections(*found[0], reference=frames[0].gt.joints))
    held0 = (kept[0][:1], kept[1][:1]) if len(kept) == 2 else None  # the strip's held-out view, rendered above
    if on_view is not None:
        on_view.rays //= cfg.strip_downsample ** 2  # the strip's renders are smaller
    write_strip(scene, splits[0], inits[0], fitted[0], out / "fit_strip.png", held_renders=held0, on_view=on_view,
                downsample=cfg.strip_downsample)
    if on_view is not None:
        on_view.close()
    return metrics


def _write_png(path: Path, rgb: np.ndarray) -> Path:
    from PIL import Image

    Image.fromarray(rgb).save(path)
    return path


def _run_mesh_baseline(data, out: Path, cfg: FitRunConfig) -> dict:
    """:func:`run_fit` with Qu et al.'s parametric baseline (module docstring)."""
    from ...hand import HandModel
    from .baselines import MeshFitConfig, fit_mesh_silhouette, hand_model_from_joints

    frame = load_frame(data, cfg.index)
    if frame.gt is None:
        raise ValueError(f"sample {frame.index} has no ground truth: the mesh baseline needs the object's mesh")
    fitv, _ = split_views(frame.views, cfg.n_fit_views)
    h0, o0 = _init(cfg, frame, fitv, 0)
    gt = frame.gt
    model = HandModel(side=gt.hand_side, dtype=fitv.K.dtype)
    mcfg = MeshFitConfig(iterations=cfg.fit.iterations)
    r = fit_mesh_silhouette(fitv, h0.joints().detach(), o0, gt.object_vertices_local, gt.object_faces, mcfg, model=model,
                            side=gt.hand_side)
    faces = model.faces.numpy()

    def metrics(joints, opose, hand_vertices) -> dict:
        m = pose_errors(joints, opose, gt)
        if cfg.contact:
            ov = (gt.object_vertices_local @ opose.R.T + opose.T).detach().numpy()
            m.update(contact_metrics((hand_vertices.detach().numpy(), faces), (ov, gt.object_faces.numpy())))
        return m

    p0 = hand_model_from_joints(model, h0.joints().detach(), mcfg.init_steps)  # the mesh the fit starts from
    with torch.no_grad():
        v0 = model(p0["pose"], p0["shape"], p0["trans"]).vertices[0]
    before = metrics(h0.joints().detach(), o0, v0)
    after = metrics(r.joints, r.object_pose, r.vertices)
    metrics_d = {"mode": "frame", "method": cfg.method, "frames": [frame.index], "fit_views": list(fitv.view_ids),
                 "seconds": r.seconds, "before": before, "after": after, "per_frame": [{"before": before, "after": after}]}
    poses = {"config": asdict(cfg), "units": {"pose": "48 axis-angle (rad)", "shape": "10", "trans": "m",
                                              "object": "6D rotation + translation (m), object to world", "joints": "m, world"},
             "frames": [{"index": frame.index, "pose": r.pose.tolist(), "shape": r.shape.tolist(), "trans": r.trans.tolist(),
                         "object": torch.cat([r.object_pose.rot6d, r.object_pose.T]).tolist(), "joints": r.joints.tolist()}]}
    out.mkdir(parents=True, exist_ok=True)
    (out / "poses.json").write_text(json.dumps(poses, indent=1))
    (out / "metrics.json").write_text(json.dumps(metrics_d, indent=2))
    return metrics_d


def write_strip(scene, split, init, fitted, path, held_renders=None, on_view=None, downsample: int = 1) -> Path:
    """PNG: rows observed / initial render / fitted render, columns the fitting views and the
    first held-out view (marked by a red bar under it).

    ``held_renders``: ``(initial, fitted)`` (1, 3, H, W) renders of that held-out view over black,
    if already made (scoring renders them); ``on_view``: called after each view rendered here;
    ``downsample``: render at ``(H // n, W // n)``, the whole image as a crop resized by 1/n
    (:func:`hoikit.geometry.crop_intrinsics`: small pixel k sees the centre ``n k + (n - 1) / 2`` of
    its n x n block); the observed images and ``held_renders`` are averaged over those blocks.
    """
    from PIL import Image

    n = int(downsample)
    if n < 1:
        raise ValueError(f"downsample must be an integer >= 1, got {downsample!r}")
    fitv, held = split
    views = [fitv] + ([held.select([0])] if held is not None else [])
    H0, W0 = fitv.image_size
    if H0 % n or W0 % n:
        raise ValueError(f"downsample {n} does not divide the image size {H0}x{W0}; pick a divisor of both")
    pool = (lambda x: F.avg_pool2d(x, n)) if n > 1 else (lambda x: x)  # noqa: E731
    cols = []
    for k, v in enumerate(views):
        H, W = v.image_size[0] // n, v.image_size[1] // n
        if k == 1 and held_renders is not None:
            r0, r1 = (pool(r) for r in held_renders)
        else:
            box = torch.tensor([[0.0, 0.0, W * n, H * n]], dtype=v.K.dtype, device=v.K.device).expand(v.num_views, 4)
            K = crop_intrinsics(v.K, box, (H, W))
            r0 = render_views(scene, init[0], init[1], K, v.cam_to_world(), H, W, on_view=on_view).rgb
            r1 = render_views(scene, fitted[0], fitted[1], K, v.cam_to_world(), H, W, on_view=on_view).rgb
        obs = pool(v.rgb * v.mask)
        for i in range(v.num_views):
            col = torch.cat([obs[i], r0[i], r1[i]], 1)
            if k == 1:
                col[0, -2:, :], col[1:, -2:, :] = 1.0, 0.0
            cols.append(col)
    img = torch.cat(cols, 2).permute(1, 2, 0).clamp(0, 1).numpy()
    im = Image.fromarray((img * 255).round().astype(np.uint8))
    scale = max(1, -(-480 // im.height))
    im = im.resize((im.width * scale, im.height * scale), Image.NEAREST)
    im.save(path)
    return Path(path)
