"""``hoikit hand ...``: the hand model's commands."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ._lock import writes_folder

__all__ = ["add_parser", "run_demo", "export_mesh"]


def export_mesh(vertices, faces, path: Path) -> Path:
    """Write a mesh as OBJ or PLY (by suffix) atomically through trimesh."""
    import trimesh

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    trimesh.Trimesh(vertices, faces, process=False).export(tmp)
    tmp.replace(path)
    return path


def run_demo(out: Path, model: str = "builtin", side: str = "right", poses=("flat", "spread", "relaxed", "pinch", "fist")) -> dict:
    """Pose the hand, write OBJ/PLY meshes and a turntable PNG under ``out``; returns a summary."""
    import numpy as np
    import torch

    from ..data.checks import check_output_dir
    from ..geometry import is_watertight
    from ..hand import HandModel, named_pose
    from ..report import gl_turntable_figure, turntable_figure

    out = check_output_dir(out, "--out")
    hand = HandModel(side=side, model=model)
    out.mkdir(parents=True, exist_ok=True)
    faces = hand.faces.numpy()
    meshes = []
    written = []
    with torch.no_grad():
        for name in poses:
            o = hand(named_pose(name, hand.joint_frames))
            v = o.vertices[0].numpy()
            meshes.append((name, v))
        # The posed meshes of the headline pose, in both formats.
        head_name, head = meshes[-1]
        written.append(export_mesh(head, faces, out / f"hand_{head_name}.obj"))
        written.append(export_mesh(head, faces, out / f"hand_{head_name}.ply"))
        for name, v in meshes[:-1]:
            written.append(export_mesh(v, faces, out / f"hand_{name}.obj"))
    try:  # OpenGL when EGL starts, else the matplotlib painter's-algorithm fallback
        png = gl_turntable_figure(meshes, faces, out / "turntable.png")
        renderer = "opengl"
    except RuntimeError:
        png = turntable_figure(meshes, faces, out / "turntable.png")
        renderer = "matplotlib"
    written.append(png)
    summary = {
        "model": hand.source, "side": side, "vertices": hand.num_vertices, "faces": int(len(faces)),
        "watertight": bool(is_watertight(faces)), "poses": list(poses), "renderer": renderer,
        "files": [str(p) for p in written],
        "hand_length_m": float(np.linalg.norm(meshes[0][1][hand.tip_vertex_ids[2].item()] - hand.J_template[0].numpy())),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def _demo(args: argparse.Namespace) -> int:
    s = run_demo(args.out, model=args.model, side=args.side)
    print(f"hoikit hand demo: {s['side']} hand ({s['model']}), {s['vertices']} vertices, {s['faces']} faces, watertight={s['watertight']}")
    for f in s["files"]:
        print(f"  wrote {f}")
    return 0


def _info(args: argparse.Namespace) -> int:
    from ..hand import HandModel

    hand = HandModel(side=args.side, model=args.model)
    print(hand)
    print("keypoints:", ", ".join(hand.joint_names))
    print("skeleton :", ", ".join(hand.skeleton_names))
    return 0


def _template(args: argparse.Namespace) -> int:
    from ..data.checks import check_output_file
    from ..hand.template.build import main as build_main

    if args.out:
        check_output_file(args.out, "--out")
    build_main(["--out", str(args.out)] if args.out else [])
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser("hand", help="the hand model: demo, info, template", description="Hand model commands.")
    hs = p.add_subparsers(dest="hand_cmd", required=True, metavar="{demo,info,template}")
    d = hs.add_parser("demo", help="pose the hand; write OBJ/PLY meshes and a turntable PNG",
                      description="Pose the built-in (or a MANO) hand in named poses; write meshes and a turntable PNG.")
    d.add_argument("--out", type=Path, default=Path("out/hand_demo"), help="output folder (default: out/hand_demo)")
    d.add_argument("--model", default="builtin", help="'builtin' or the path of MANO_RIGHT.pkl / MANO_LEFT.pkl")
    d.add_argument("--side", default="right", choices=("right", "left"))
    d.set_defaults(func=writes_folder(_demo))
    i = hs.add_parser("info", help="print the model's size, keypoints and skeleton", description="Describe a hand model.")
    i.add_argument("--model", default="builtin", help="'builtin' or a MANO pickle path")
    i.add_argument("--side", default="right", choices=("right", "left"))
    i.set_defaults(func=_info)
    t = hs.add_parser("template", help="rebuild the built-in template asset (deterministic)",
                      description="Regenerate the built-in hand template from its anatomical skeleton.")
    t.add_argument("--out", type=Path, default=None, help="output .npz (default: the packaged asset)")
    t.set_defaults(func=_template)
