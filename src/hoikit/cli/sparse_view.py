"""``hoikit render sparse-view``: render trained seed 002 models for a pose from chosen cameras.

    hoikit render sparse-view --model out/sparse_view/cpu/checkpoints/step_00003000.pt \\
        --pose data/mv_hand --index 0 --camera turntable:8 --out out/render_sv

``--model`` takes one or two checkpoints of ``hoikit train sparse-view`` (a hand model and/or an
object model; together they make one scene). ``--pose`` is a JSON file
``{"hand": {"theta": [36], "L": [20]} | {"joints": [[x, y, z] x 21]}, "object": {"R": [[3x3]] |
"rot6d": [6], "T": [3]}}`` (metres, world frame) or a dataset folder (the sample ``--index``'s hand
joints and object pose). ``--camera`` is a JSON file ``{"K": [[3x3]], "cam_to_world": [[4x4]],
"size": [H, W]}`` (or a list of such), ``turntable:N`` (N cameras on a circle 0.45 m around the
scene, 20 degrees up, 256x256 or ``--size``), or, with a dataset ``--pose``, ``data`` (its cameras).
Writes ``view_XX.png``, ``mask_XX.png``, ``strip.png``, ``report.html`` and ``views.gif`` (the views as an
animation: a turntable) to ``--out``. :func:`add_render_parser`
adds the child to a ``render`` command's subparsers.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from ._lock import writes_folder

__all__ = ["add_render_parser", "load_models", "read_pose", "read_cameras", "turntable_cameras", "run_render"]


def load_models(paths: list[str]):
    """One :class:`~hoikit.pipelines.sparse_view.HOIScene` from hand and/or object checkpoints."""
    from ..pipelines.sparse_view import HOIScene, load_scene

    hand = obj = None
    cfg = None
    for p in paths:
        if not str(p).startswith("shipped:") and not Path(p).is_file():
            raise FileNotFoundError(f"no checkpoint at {p}")
        scene, c, extra = load_scene(p)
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

    from ..geometry.rotations import matrix_to_rotation_6d
    from ..hand.kinematics import joints_to_params
    from ..pipelines.sparse_view import HandPose, ObjectPose

    path = Path(spec)
    if path.is_dir():
        from ..data import HOIDataset

        s = HOIDataset(path)[index]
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
    d = json.loads(path.read_text())
    hp = op = None
    if "hand" in d:
        h = d["hand"]
        if "joints" in h:
            th, L = joints_to_params(torch.tensor(h["joints"], dtype=torch.float64)[None])
            hp = HandPose(th[0].float(), L[0].float())
        else:
            hp = HandPose(torch.tensor(h["theta"], dtype=torch.float32), torch.tensor(h["L"], dtype=torch.float32))
    if "object" in d:
        o = d["object"]
        r6 = torch.tensor(o["rot6d"]) if "rot6d" in o else matrix_to_rotation_6d(torch.tensor(o["R"])[None])[0]
        op = ObjectPose(r6.float(), torch.tensor(o["T"], dtype=torch.float32))
    if hp is None and op is None:
        raise ValueError(f"--pose {spec} names neither 'hand' nor 'object'")
    return hp, op, None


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


def read_cameras(spec: str, size: int, centre, sample=None):
    """``(K (V, 3, 3), c2w (V, 4, 4), (H, W))`` of ``--camera``."""
    import numpy as np
    import torch

    if spec.startswith("turntable:"):
        n = int(spec.split(":", 1)[1])
        if n < 1:
            raise ValueError(f"--camera {spec}: need at least one camera")
        K, c2w = turntable_cameras(centre, n, size)
        return K, c2w, (size, size)
    if spec == "data":
        if sample is None:
            raise ValueError("--camera data needs a dataset folder as --pose")
        from ..pipelines.sparse_view import cam_to_world

        K = torch.as_tensor(np.asarray(sample.K)).float()
        c2w = cam_to_world(torch.as_tensor(np.asarray(sample.cam_R)).float(), torch.as_tensor(np.asarray(sample.cam_t)).float())
        H, W = np.asarray(sample.rgb).shape[1:3]
        return K, c2w, (int(H), int(W))
    path = Path(spec)
    if not path.is_file():
        raise FileNotFoundError(f"--camera {spec}: not a JSON file, 'turntable:N' or 'data'")
    d = json.loads(path.read_text())
    cams = d if isinstance(d, list) else [d]
    K = torch.tensor([c["K"] for c in cams], dtype=torch.float32)
    c2w = torch.tensor([c["cam_to_world"] for c in cams], dtype=torch.float32)
    H, W = cams[0].get("size", [size, size])
    return K, c2w, (int(H), int(W))


def run_render(args: argparse.Namespace) -> int:
    import numpy as np
    import torch
    from PIL import Image

    torch.set_num_threads(max(1, args.threads))
    scene, cfg = load_models(args.model)
    hp, op, sample = read_pose(args.pose, args.index)
    if scene.hand is None:
        hp = None
    if scene.obj is None:
        op = None
    if hp is None and op is None:
        raise ValueError("the pose has no part that the given models can draw (a hand pose for a hand model, ...)")
    centre = hp.joints().mean(0) if hp is not None else op.T
    K, c2w, (H, W) = read_cameras(args.camera, args.size, centre.detach(), sample)
    from ..pipelines.sparse_view import render_views

    n_s, n_i = (args.samples, args.samples) if args.samples else (cfg.n_samples, cfg.n_importance)
    rv = render_views(scene, hp, op, K, c2w, H, W, n_samples=n_s, n_importance=n_i, up_steps=cfg.up_steps,
                      up_inv_s=cfg.up_inv_s, background=args.background)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    to8 = lambda x: (x.permute(1, 2, 0).numpy() * 255).round().clip(0, 255).astype(np.uint8)  # noqa: E731
    tiles = []
    for v in range(rv.rgb.shape[0]):
        rgb = to8(rv.rgb[v])
        Image.fromarray(rgb).save(out / f"view_{v:02d}.png")
        Image.fromarray(to8(rv.mask[v].clamp(0, 1))[..., 0]).save(out / f"mask_{v:02d}.png")
        tiles.append(rgb)
    Image.fromarray(np.concatenate(tiles, 1)).save(out / "strip.png")
    frames = [Image.fromarray(t) for t in tiles]  # the views as an animation (a turntable loops)
    frames[0].save(out / "views.gif", save_all=True, append_images=frames[1:], duration=250, loop=0)
    write_render_report(out, args.model, args.camera, H, W)
    print(f"rendered {len(tiles)} view(s) of {H}x{W} to {out} (strip.png, views.gif, view_XX.png, mask_XX.png, report.html)")
    return 0


def write_render_report(out: Path, models: list[str], camera: str, H: int, W: int) -> Path:
    """``out/report.html``: the animated ``views.gif`` (shown at 3x, pixels kept sharp) and
    ``strip.png`` of a render, one self-contained page (:mod:`hoikit.report.html`)."""
    import base64

    from ..report.html import Image, Section, Text, write_report

    gif = base64.b64encode((out / "views.gif").read_bytes()).decode("ascii")
    anim = (f'<figure><img class="px" width="{3 * W}" src="data:image/gif;base64,{gif}" alt="views">'
            f"<figcaption>the views as an animation ({camera})</figcaption></figure>")
    sections = [Section("Novel views", [Text(f"models {', '.join(models)}; cameras {camera}; {H}x{W} per view."),
                                        Text(anim, raw=True), Image(out / "strip.png", "every view")])]
    return write_report(out / "report.html", sections, title="hoikit render sparse-view (seed 002)")


def add_render_parser(sub) -> None:
    """Add ``sparse-view`` to a ``hoikit render`` command's subparsers."""
    p = sub.add_parser("sparse-view", help="render trained seed 002 hand / object models for a pose",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", action="append", required=True, help="checkpoint of `hoikit train sparse-view`, or shipped:hand / shipped:object "
                                                                   "(the models hoikit ships); repeat for hand + object")
    p.add_argument("--pose", required=True, help="pose JSON file or a dataset folder (with --index)")
    p.add_argument("--index", type=int, default=0, help="sample of a dataset --pose (default 0)")
    p.add_argument("--camera", default="turntable:8", help="camera JSON, turntable:N or data (default turntable:8)")
    p.add_argument("--size", type=int, default=256, help="image side of turntable cameras (default 256)")
    p.add_argument("--samples", type=int, default=0, help="coarse = fine samples per ray (default: the model's config)")
    p.add_argument("--background", type=float, default=0.0, help="grey level behind the models (default 0: black)")
    p.add_argument("--threads", type=int, default=1, help="CPU threads (default 1)")
    p.add_argument("--out", type=Path, default=Path("out/render_sparse_view"), help="output folder")
    p.set_defaults(func=writes_folder(run_render))
