"""Speed of the mesh and contact metrics on the CPU.

    .venv/bin/python benchmarks/bm_metrics.py

Chamfer + F-score on 30k x 30k points (KD-tree) against the naive brute-force distance matrix on
a subsample (its cost grows with N^2, extrapolated to 30k), and the three contact metrics of the
built-in hand (778 vertices) against a 20,480-face sphere (libigl signed distances).
"""

from __future__ import annotations

import time

import numpy as np
import trimesh

from hoikit.hand.model import load_builtin
from hoikit.metrics.contact import contact_ratio, intersection_volume_cm3, penetration_depth_cm
from hoikit.metrics.mesh import chamfer_cm2, fscore, surface_metrics


def best(fn, reps=5):
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return min(ts) * 1e3


def brute_chamfer(a, b, chunk=2000):
    a, b = a * 100, b * 100
    dab = np.concatenate([((a[i:i + chunk, None] - b[None]) ** 2).sum(-1).min(1) for i in range(0, len(a), chunk)])
    dba = np.concatenate([((b[i:i + chunk, None] - a[None]) ** 2).sum(-1).min(1) for i in range(0, len(b), chunk)])
    return dab.mean() + dba.mean()


def main() -> None:
    rng = np.random.default_rng(0)
    a = rng.uniform(-0.05, 0.05, (30000, 3))
    b = a + rng.normal(0, 0.002, a.shape)
    n_sub = 5000
    t_brute = best(lambda: brute_chamfer(a[:n_sub], b[:n_sub]), reps=2) * (30000 / n_sub) ** 2
    print("| operation | ms |")
    print("|---|---:|")
    print(f"| chamfer_cm2, 30k x 30k points (KD-tree) | {best(lambda: chamfer_cm2(a, b)):.0f} |")
    print(f"| fscore (2 thresholds), 30k x 30k | {best(lambda: fscore(a, b, (0.1, 0.5))):.0f} |")
    print(f"| surface_metrics (both, one query), 30k x 30k | {best(lambda: surface_metrics(a, b, (0.1, 0.5))):.0f} |")
    print(f"| naive brute-force Chamfer, 30k x 30k (extrapolated from 5k) | {t_brute:.0f} |")
    s1 = trimesh.creation.icosphere(subdivisions=5, radius=0.05)
    s2 = trimesh.creation.icosphere(subdivisions=5, radius=0.052)
    print(f"| chamfer + fscore of two 20,480-face meshes, sampling included | {best(lambda: (chamfer_cm2(s1, s2), fscore(s1, s2, (0.5, 1.0)))):.0f} |")
    d = load_builtin()
    hv, hf = d["v_template"], d["faces"]
    obj = trimesh.creation.icosphere(subdivisions=5, radius=0.04)
    obj.apply_translation(hv.mean(0) + np.array([0.0, 0.0, 0.03]))
    print(f"| contact_ratio, 778-vertex hand vs 20,480-face object | {best(lambda: contact_ratio([hv], [obj])):.0f} |")
    print(f"| penetration_depth_cm, same | {best(lambda: penetration_depth_cm(hv, obj)):.0f} |")
    print(f"| intersection_volume_cm3 (0.5 cm voxels), same | {best(lambda: intersection_volume_cm3((hv, hf), obj)):.0f} |")


if __name__ == "__main__":
    main()
