"""The Python entry point of ``sparse_view`` (Qu et al., ICCV 2023): load trained hand / object
models into one scene, read poses and cameras, render, fit.

    from hoikit.pipelines import sparse_view
    scene, cfg = sparse_view.load_models(["shipped:hand"])          # or checkpoints of hoikit train sparse-view
    hand, obj, sample = sparse_view.read_pose("data/mv_hand", 0)    # a dataset folder or a pose JSON
    K, c2w = sparse_view.turntable_cameras(hand.joints().mean(0), 8, 256)
    views = sparse_view.render_views(scene, hand, obj, K, c2w, 256, 256)
    sparse_view.run_fit(sparse_view.FitRunConfig(data="data/seq0", index=3, ...))   # fit poses to views

``hoikit render sparse-view`` and ``hoikit fit sparse-view`` are these with files written. Messages
name the CLI's flags (``--model``, ``--pose``, ``--camera``), which are these functions' arguments.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

__all__ = ["load_models", "read_pose", "read_cameras", "turntable_cameras", "turntable_count"]


def load_models(paths: list[str]):
    """One :class:`~hoikit.pipelines.sparse_view.HOIScene` from hand and/or object checkpoints."""
    from . import HOIScene, load_scene

    hand = obj = None
    cfg = None
    for p in paths:
        if not str(p).startswith("shipped:") and not Path(p).is_file():
            raise FileNotFoundError(f"--model {p}: no checkpoint there")
        try:
            scene, c, extra = load_scene(p)
        except ValueError as e:
            raise ValueError(f"--model {p}: {e}") from None
        cfg = cfg or c
        if extra["content"] == "hand":
            if hand is not None:
                raise ValueError("two hand models given; pass one hand and/or one object checkpoint")
            hand = scene.hand
        else:
            if obj is not None:
                raise ValueError("two object models given; pass one hand and/or one object checkpoint")
            obj = scene.obj
    return HOIScene(hand, obj).eval(), cfg


def read_pose(spec: str, index: int = 0):
    """``(HandPose | None, ObjectPose | None, dataset sample | None)`` from a JSON file or a dataset folder."""
    import numpy as np
    import torch

    from ...geometry.rotations import matrix_to_rotation_6d
    from ...hand.kinematics import joints_to_params
    from . import HandPose, ObjectPose

    path = Path(spec)
    if path.is_dir():
        from ...data import HOIDataset, resolve_index

        ds = HOIDataset(path)
        s = ds[resolve_index(index, len(ds), "--index", str(path))]
        hp = op = None
        if s.joints_3d is not None:
            th, L = joints_to_params(torch.as_tensor(np.asarray(s.joints_3d)).double()[None], side=s.hand_side or "right")
            hp = HandPose(th[0].float(), L[0].float())
        if s.object_R is not None:
            op = ObjectPose(matrix_to_rotation_6d(torch.as_tensor(np.asarray(s.object_R)).float()[None])[0],
                            torch.as_tensor(np.asarray(s.object_t)).float())
        return hp, op, s
    if not path.is_file():
        raise FileNotFoundError(f"--pose {spec}: no such JSON file or dataset folder")
    d = _read_json(path, "--pose")
    form = ('{"hand": {"theta": [36], "L": [20]} or {"joints": [21 x [x, y, z]]}, "object": {"R": 3x3 or '
            '"rot6d": [6], "T": [3]}}')
    if not isinstance(d, dict) or ("hand" not in d and "object" not in d):
        raise ValueError(f"--pose {spec} names neither 'hand' nor 'object'; fix: give {form}")
    hp = op = None
    try:
        if "hand" in d:
            h = d["hand"]
            if "joints" in h:
                J = _floats(h["joints"], (21, 3), "hand.joints", torch.float64)
                th, L = joints_to_params(J[None])
                hp = HandPose(th[0].float(), L[0].float())
            else:
                hp = HandPose(_floats(h["theta"], (36,), "hand.theta"), _floats(h["L"], (20,), "hand.L"))
        if "object" in d:
            o = d["object"]
            r6 = (_floats(o["rot6d"], (6,), "object.rot6d") if "rot6d" in o
                  else matrix_to_rotation_6d(_floats(o["R"], (3, 3), "object.R")[None])[0])
            op = ObjectPose(r6.float(), _floats(o["T"], (3,), "object.T"))
    except (KeyError, TypeError, ValueError) as e:
        what = f"lacks {e}" if isinstance(e, KeyError) else str(e)
        raise ValueError(f"--pose {spec}: {what}; fix: give {form}") from None
    return hp, op, None


def _read_json(path: Path, what: str):
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        why = "an empty file" if path.stat().st_size == 0 else f"invalid JSON: {e}"
        raise ValueError(f"{what} {path}: {why}; fix: give a JSON file (format: hoikit render sparse-view --help)") from None


def _floats(value, shape: tuple[int, ...], name: str, dtype=None):
    """A tensor (float32, or ``dtype``) of ``shape`` with finite values, from JSON numbers."""
    import torch

    try:
        t = torch.tensor(value, dtype=dtype or torch.float32)
    except (TypeError, ValueError, RuntimeError):
        raise ValueError(f"{name} must be numbers of shape {list(shape)}, got {str(value)[:60]}") from None
    if tuple(t.shape) != shape or not torch.isfinite(t).all():
        raise ValueError(f"{name} must be finite numbers of shape {list(shape)}, got shape {list(t.shape)}")
    return t


def turntable_cameras(centre, n: int, size: int, radius: float = 0.45, elevation_deg: float = 20.0):
    """``(K (n, 3, 3), cam_to_world (n, 4, 4))``: OpenCV cameras on a circle about ``centre`` looking at it."""
    import torch

    K = torch.tensor([[1.2 * size, 0.0, (size - 1) / 2], [0.0, 1.2 * size, (size - 1) / 2], [0.0, 0.0, 1.0]])
    el = math.radians(elevation_deg)
    c2w = []
    for k in range(n):
        az = 2 * math.pi * k / n
        pos = centre + radius * torch.tensor([math.cos(el) * math.cos(az), -math.sin(el), math.cos(el) * math.sin(az)])
        z = torch.nn.functional.normalize(centre - pos, dim=0)
        x = torch.nn.functional.normalize(torch.linalg.cross(torch.tensor([0.0, 1.0, 0.0]), z), dim=0)
        y = torch.linalg.cross(z, x)
        M = torch.eye(4)
        M[:3, :3] = torch.stack([x, y, z], -1)
        M[:3, 3] = pos
        c2w.append(M)
    return K.expand(n, 3, 3).clone(), torch.stack(c2w)


def turntable_count(spec: str) -> int:
    """N of ``--camera turntable:N`` (at least 1)."""
    try:
        n = int(spec.split(":", 1)[1])
    except ValueError:
        raise ValueError(f"--camera {spec}: expected turntable:N with N a number of cameras, e.g. turntable:8") from None
    if n < 1:
        raise ValueError(f"--camera {spec}: need at least one camera")
    return n


def read_cameras(spec: str, size: int, centre, sample=None):
    """``(K (V, 3, 3), c2w (V, 4, 4), (H, W))`` of ``--camera`` (``centre`` is used by turntables only).

    Raises:
        ValueError: a bad spec, or a camera JSON without finite intrinsics of positive focal
            length, rigid 4x4 poses or a positive size.
    """
    import numpy as np
    import torch

    if size < 1:
        raise ValueError(f"--size {size}: expected a positive image side in pixels; fix: e.g. --size 256")
    if spec.startswith("turntable:"):
        n = turntable_count(spec)
        K, c2w = turntable_cameras(centre, n, size)
        return K, c2w, (size, size)
    if spec == "data":
        if sample is None:
            raise ValueError("--camera data needs a dataset folder as --pose")
        from . import cam_to_world

        K = torch.as_tensor(np.asarray(sample.K)).float()
        c2w = cam_to_world(torch.as_tensor(np.asarray(sample.cam_R)).float(), torch.as_tensor(np.asarray(sample.cam_t)).float())
        H, W = np.asarray(sample.rgb).shape[1:3]
        return K, c2w, (int(H), int(W))
    path = Path(spec)
    if not path.is_file():
        raise FileNotFoundError(f"--camera {spec}: not a JSON file, 'turntable:N' or 'data'")
    d = _read_json(path, "--camera")
    cams = d if isinstance(d, list) else [d]
    form = '{"K": [[3x3]], "cam_to_world": [[4x4]], "size": [H, W]} or a non-empty list of such'
    try:
        if not cams or not all(isinstance(c, dict) for c in cams):
            raise ValueError("no camera")
        K = torch.stack([_floats(c["K"], (3, 3), "K") for c in cams])
        c2w = torch.stack([_floats(c["cam_to_world"], (4, 4), "cam_to_world") for c in cams])
        hw = cams[0].get("size", [size, size])
        if not (isinstance(hw, list) and len(hw) == 2 and all(isinstance(x, int) and x > 0 for x in hw)):
            raise ValueError(f"size must be two positive integers [H, W], got {hw!r}")
    except (KeyError, ValueError) as e:
        what = f"lacks {e}" if isinstance(e, KeyError) else str(e)
        raise ValueError(f"--camera {spec}: {what}; fix: give {form}") from None
    bad = [i for i in range(len(cams)) if not (K[i, 0, 0] > 0 and K[i, 1, 1] > 0 and K[i, 2, 2] != 0)]
    if bad:
        raise ValueError(f"--camera {spec}: camera {bad[0]} has focal lengths K[0][0]={K[bad[0], 0, 0]:g}, "
                         f"K[1][1]={K[bad[0], 1, 1]:g} and K[2][2]={K[bad[0], 2, 2]:g}; fix: positive focal lengths in "
                         "pixels and K[2][2] = 1")
    R = c2w[:, :3, :3].double()
    eye = torch.eye(3, dtype=torch.float64)
    rigid = ((R.transpose(-1, -2) @ R - eye).abs().amax((-2, -1)) < 1e-3) & (torch.linalg.det(R) > 0)
    if not rigid.all():
        i = int((~rigid).nonzero()[0, 0])
        raise ValueError(f"--camera {spec}: camera {i}'s cam_to_world is not a rigid motion (its 3x3 block must be a "
                         "rotation); fix: give the camera-to-world pose [[R, t], [0, 0, 0, 1]]")
    return K, c2w, (int(hw[0]), int(hw[1]))
