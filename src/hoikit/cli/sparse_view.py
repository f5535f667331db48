"""``hoikit render sparse-view``: render trained models of Qu et al. (ICCV 2023) for a pose from chosen
cameras (a thin layer over :mod:`hoikit.pipelines.sparse_view.api`).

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
from pathlib import Path

from ..pipelines.sparse_view.api import load_models, read_cameras, read_pose, turntable_count
from ._lock import writes_folder

__all__ = ["add_render_parser", "run_render"]


def run_render(args: argparse.Namespace) -> int:
    import numpy as np
    import torch
    from PIL import Image

    from ..data.checks import check_output_dir

    torch.set_num_threads(max(1, args.threads))
    if args.size < 1:
        raise ValueError(f"--size {args.size}: expected a positive image side in pixels; fix: e.g. --size 256")
    if args.samples < 0:
        raise ValueError(f"--samples {args.samples}: expected a number of samples per ray >= 1 (0: the model's)")
    out = check_output_dir(args.out, "--out")
    hp, op, sample = read_pose(args.pose, args.index)
    turntable = args.camera.startswith("turntable:")
    cams = None if turntable else read_cameras(args.camera, args.size, None, sample)  # checked before the models load
    if turntable:
        turntable_count(args.camera)
    scene, cfg = load_models(args.model)
    if scene.hand is None:
        hp = None
    if scene.obj is None:
        op = None
    if hp is None and op is None:
        raise ValueError("the pose has no part that the given models can draw (a hand pose for a hand model, ...)")
    centre = hp.joints().mean(0) if hp is not None else op.T
    K, c2w, (H, W) = cams if cams is not None else read_cameras(args.camera, args.size, centre.detach(), sample)
    from ..pipelines.sparse_view import render_views

    n_s, n_i = (args.samples, args.samples) if args.samples else (cfg.n_samples, cfg.n_importance)
    rv = render_views(scene, hp, op, K, c2w, H, W, n_samples=n_s, n_importance=n_i, up_steps=cfg.up_steps,
                      up_inv_s=cfg.up_inv_s, background=args.background)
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
    return write_report(out / "report.html", sections, title="hoikit render sparse-view (Qu et al. ICCV 2023)")


def add_render_parser(sub) -> None:
    """Add ``sparse-view`` to a ``hoikit render`` command's subparsers."""
    p = sub.add_parser("sparse-view", help="render trained Qu et al. (ICCV 2023) hand / object models for a pose",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", action="append", required=True, help="checkpoint of `hoikit train sparse-view`, or shipped:hand / shipped:object "
                                                                   "(the models hoikit ships); repeat for hand + object")
    p.add_argument("--pose", required=True, help="pose JSON file or a dataset folder (with --index)")
    p.add_argument("--index", type=int, default=0,
                   help="sample of a dataset --pose (default 0; negative counts from the end, -1: the last)")
    p.add_argument("--camera", default="turntable:8", help="camera JSON, turntable:N or data (default turntable:8)")
    p.add_argument("--size", type=int, default=256, help="image side of turntable cameras (default 256)")
    p.add_argument("--samples", type=int, default=0, help="coarse = fine samples per ray (default: the model's config)")
    p.add_argument("--background", type=float, default=0.0, help="grey level behind the models (default 0: black)")
    p.add_argument("--threads", type=int, default=1, help="CPU threads (default 1)")
    p.add_argument("--out", type=Path, default=Path("out/render_sparse_view"), help="output folder")
    p.set_defaults(func=writes_folder(run_render))
