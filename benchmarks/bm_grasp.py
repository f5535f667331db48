"""Grasp synthesis speed and acceptance on random objects of every family, one thread.

    taskset -c 0 .venv/bin/python benchmarks/bm_grasp.py [--objects 50] [--grasps 4] [--seed 0]
    .venv/bin/python benchmarks/bm_grasp.py --sheet /tmp/grasps_sheet.png   # a contact sheet only

For each of ``--objects`` random objects (:func:`hoikit.data.synth.objects.random_object`) the
object's SDF grid is built once (timed on its own: the data engine keeps a pool of objects, so it is
paid once per object and process), then ``--grasps`` grasps are synthesised (types drawn per
attempt, right and left hands alternating). Prints markdown tables: milliseconds per grasp (mean and
p90, wall and CPU time, rejected attempts included), the cold cost of the first grasp on a fresh
object (grid included), and acceptance (accepted attempts / attempts) per grasp type and family.
Target: <= 30 ms per grasp on one core. ``--sheet`` renders eight grasps (every type, both hands)
from two viewpoints each with the GL renderer into a PNG instead.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
import torch

from hoikit.data.synth.grasp import GraspConfig, GraspStats, synthesize_grasp
from hoikit.data.synth._grasp_sdf import object_field
from hoikit.data.synth.objects import random_object
from hoikit.hand import HandModel


SHEET = (("cylinder", 4, "power", "right"), ("bottle", 5, "power", "left"), ("sphere", 6, "pinch", "right"),
         ("torus", 1, "pinch", "left"), ("cone", 9, "tripod", "right"), ("ellipsoid", 8, "tripod", "right"),
         ("box", 10, "lateral", "right"), ("bowl", 13, "lateral", "left"))


def _look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World -> OpenCV camera rotation and translation (x right, y down, z forward)."""
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(z, np.array([0.0, 1.0, 0.0]))
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z])
    return R, -R @ eye


def render_sheet(path: str, size: int = 320) -> None:
    """Render :data:`SHEET`'s grasps, two views each (thumb side, fingertips and little-finger side), into one PNG."""
    from PIL import Image

    from hoikit.data.synth.grasp import grasp_hand_vertices
    from hoikit.data.synth.objects import make_object
    from hoikit.geometry.rotations import axis_angle_to_matrix
    from hoikit.render.gl import GLRenderer
    from hoikit.render.scene import Lights, MeshInstance

    gl = GLRenderer(size, size)
    K = np.array([[1.2 * size, 0, size / 2], [0, 1.2 * size, size / 2], [0, 0, 1.0]])
    lights = Lights(ambient=0.4, directions=((0.3, -0.5, -1.0), (-0.5, 0.3, -0.6)), intensities=(0.5, 0.3))
    tiles = []
    for fam, seed, gtype, side in SHEET:
        obj, hand = make_object(fam, seed), HandModel(side=side)
        g = synthesize_grasp(obj, seed, hand=hand, grasp_type=gtype)
        if g is None:
            print(f"{fam} seed {seed} {gtype} {side}: no grasp")
            continue
        hv = grasp_hand_vertices(g, hand)
        R = axis_angle_to_matrix(torch.as_tensor(g.pose[:3]).double()).numpy()
        palmar, fwd, ulnar = -R[:, 1], R[:, 0], R[:, 2] * (1 if side == "right" else -1)
        ctr = 0.5 * (hv.mean(0) + obj.vertices.mean(0))
        dist = 2.2 * np.linalg.norm(np.concatenate([hv, obj.vertices]) - ctr, axis=1).max()
        views = []
        for d in (-0.5 * palmar - 0.9 * ulnar + 0.3 * fwd, 0.9 * fwd + 0.7 * ulnar - 0.4 * palmar):  # radial, fingertips
            d = d / np.linalg.norm(d)
            Rc, tc = _look_at(ctr + dist * d, ctr, fwd)
            meshes = [MeshInstance(obj.vertices @ Rc.T + tc, obj.faces, colors=np.tile([0.45, 0.6, 0.85], (len(obj.vertices), 1))),
                      MeshInstance(hv @ Rc.T + tc, hand.faces.numpy(), colors=np.tile([0.92, 0.72, 0.6], (len(hv), 1)))]
            views.append(gl.render(meshes, K, lights=lights, background=(1.0, 1.0, 1.0), depth=False, mask=False).rgb)
        tiles.append(np.concatenate(views, 1))
        print(f"{fam} seed {seed} {gtype} {side}: contacts {g.contact_fingers}, penetration {g.penetration_mm:.2f} mm, "
              f"{g.attempts} attempts")
    rows = [np.concatenate(tiles[i:i + 2], 1) for i in range(0, len(tiles) - 1, 2)]
    Image.fromarray(np.concatenate(rows, 0)).save(path)
    print(f"wrote {path}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--objects", type=int, default=50)
    ap.add_argument("--grasps", type=int, default=4, help="grasps per object")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sheet", help="write a contact sheet of rendered grasps to this PNG and exit")
    args = ap.parse_args()
    if args.sheet:
        render_sheet(args.sheet)
        return
    torch.set_num_threads(1)
    hands = {"right": HandModel(), "left": HandModel(side="left")}
    cfg = GraspConfig()
    objs = [random_object(args.seed * 100_000 + i, object_id=i) for i in range(args.objects)]
    synthesize_grasp(random_object(10**6), 0, hand=hands["right"])  # warm-up: hand look-ups, imports

    grid_ms, cold_ms, wall, cpu = [], [], [], []
    per_family, total = {}, GraspStats()
    for i, obj in enumerate(objs):
        obj.sdf(np.zeros((1, 3)))  # the object's own AABB tree (shared with the exact checks)
        t0 = time.perf_counter()
        object_field(obj, cells=cfg.grid_cells, min_cell=cfg.grid_cell_range[0], max_cell=cfg.grid_cell_range[1])
        grid_ms.append(1e3 * (time.perf_counter() - t0))
        fam = per_family.setdefault(obj.family, GraspStats())
        for k in range(args.grasps):
            side = "right" if (i + k) % 2 == 0 else "left"
            st = GraspStats()
            w0, c0 = time.perf_counter(), time.process_time()
            synthesize_grasp(obj, 1000 * i + k, hand=hands[side], stats=st)
            w1, c1 = time.perf_counter(), time.process_time()
            wall.append(w1 - w0)
            cpu.append(c1 - c0)
            for s in (total, fam):
                s.calls += st.calls
                s.grasps += st.grasps
                s.attempts += st.attempts
                for t, n in st.type_attempts.items():
                    s.type_attempts[t] = s.type_attempts.get(t, 0) + n
                for t, n in st.type_accepted.items():
                    s.type_accepted[t] = s.type_accepted.get(t, 0) + n
                for r, n in st.rejections.items():
                    s.rejections[r] = s.rejections.get(r, 0) + n
        cold_ms.append(grid_ms[-1] + 1e3 * wall[-args.grasps])

    wall_ms, cpu_ms = 1e3 * np.array(wall), 1e3 * np.array(cpu)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, load {os.getloadavg()[0]:.1f}; "
          f"{args.objects} objects x {args.grasps} grasps, torch threads 1")
    print()
    print("| ms per grasp (grid cached) | mean | p90 | target |")
    print("|---|---|---|---|")
    print(f"| wall | {wall_ms.mean():.1f} | {np.percentile(wall_ms, 90):.1f} | 30 |")
    print(f"| CPU | {cpu_ms.mean():.1f} | {np.percentile(cpu_ms, 90):.1f} | 30 |")
    print(f"| SDF grid build, once per object | {np.mean(grid_ms):.1f} | {np.percentile(grid_ms, 90):.1f} | |")
    print(f"| first grasp on a fresh object (grid + grasp) | {np.mean(cold_ms):.1f} | {np.percentile(cold_ms, 90):.1f} | |")
    print()
    print(f"calls succeeded: {total.grasps}/{total.calls}; attempts per grasp {total.attempts / max(total.calls, 1):.2f}; "
          f"rejections {dict(sorted(total.rejections.items()))}")
    print()
    print("| grasp type | attempts | accepted | acceptance |")
    print("|---|---|---|---|")
    for t, r in sorted(total.type_acceptance().items()):
        print(f"| {t} | {total.type_attempts[t]} | {total.type_accepted.get(t, 0)} | {100 * r:.0f}% |")
    print(f"| all | {total.attempts} | {total.grasps} | {100 * total.acceptance_rate:.0f}% |")
    print()
    types = sorted(total.type_attempts)
    print("| family | objects | attempts | acceptance | " + " | ".join(types) + " |")
    print("|---|---|---|---|" + "---|" * len(types))
    for f, s in sorted(per_family.items()):
        acc = s.type_acceptance()
        cells = " | ".join(f"{100 * acc[t]:.0f}% ({s.type_attempts[t]})" if t in acc else "-" for t in types)
        print(f"| {f} | {s.calls // args.grasps} | {s.attempts} | {100 * s.acceptance_rate:.0f}% | {cells} |")


if __name__ == "__main__":
    main()
