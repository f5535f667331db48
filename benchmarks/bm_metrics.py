"""Speed of the mesh and contact metrics on the CPU.

    .venv/bin/python benchmarks/bm_metrics.py

Chamfer + F-score on 30k x 30k points (KD-tree) against the naive brute-force distance matrix on
a subsample (its cost grows with N^2, extrapolated to 30k), and the three contact metrics of the
built-in hand (778 vertices) against a 20,480-face sphere (libigl signed distances).

``--protocol`` adds the agreement with the official evaluators' formulas, written out here as
references: the AlignSDF / gSDF Chamfer and F-score with independent ``trimesh`` samples of each
surface (mean of 3 draws), against hoikit's and against sampling both surfaces from one stream
(which pairs the points of meshes that share a topology); and gSDF's intersection-volume lattice
(float32 running sums from one cell below the bounding-box overlap, libigl signs) against
hoikit's ``grid="protocol"`` and ``grid="centred"``, on 12 posed built-in hands against balls.
"""

from __future__ import annotations

import argparse
import time

import igl
import numpy as np
import torch
import trimesh
from scipy.spatial import cKDTree

from hoikit.geometry import sample_surface
from hoikit.hand import NAMED_POSES, HandModel, named_pose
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


def reference_surface(mesh_a, mesh_b, n=30000, draws=3, threshold_cm=0.5):
    """The AlignSDF / gSDF formula: independent trimesh samples of each surface, KD-tree distances."""
    cds, fs = [], []
    for k in range(draws):
        pa = trimesh.sample.sample_surface(mesh_a, n, seed=2 * k)[0] * 100
        pb = trimesh.sample.sample_surface(mesh_b, n, seed=2 * k + 1)[0] * 100
        d_ab, d_ba = cKDTree(pb).query(pa)[0], cKDTree(pa).query(pb)[0]
        cds.append(np.mean(d_ab**2) + np.mean(d_ba**2))
        p, r = np.mean(d_ab < threshold_cm), np.mean(d_ba < threshold_cm)
        fs.append(2 * p * r / (p + r))
    return float(np.mean(cds)), float(np.mean(fs))


def one_stream_surface(mesh_a, mesh_b, n=30000, draws=3, threshold_cm=0.5):
    """Both surfaces sampled from one generator seeded alike: the points of one topology pair up."""
    cds, fs = [], []
    for k in range(draws):
        pts = []
        for m in (mesh_a, mesh_b):
            g = torch.Generator().manual_seed(k)
            pts.append(sample_surface(torch.from_numpy(np.asarray(m.vertices)), torch.from_numpy(np.asarray(m.faces)),
                                      n, g)[0].numpy() * 100)
        d_ab, d_ba = cKDTree(pts[1]).query(pts[0])[0], cKDTree(pts[0]).query(pts[1])[0]
        cds.append(np.mean(d_ab**2) + np.mean(d_ba**2))
        p, r = np.mean(d_ab < threshold_cm), np.mean(d_ba < threshold_cm)
        fs.append(2 * p * r / (p + r))
    return float(np.mean(cds)), float(np.mean(fs))


def gsdf_intersection_volume_cm3(hv, hf, ov, of, res=0.005):
    lo, hi = np.maximum(hv.min(0), ov.min(0)), np.minimum(hv.max(0), ov.max(0))
    if not (hi > lo).all():
        return 0.0
    start, stop = lo - res, hi + res
    axes = []
    for i in range(3):
        x = [np.float32(start[i])]
        for _ in range(int((stop[i] - start[i]) / res)):
            x.append(np.float32(x[-1] + np.float32(res)))
        axes.append(np.array(x, dtype=np.float64))
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    inside = pts[igl.signed_distance(pts, hv, hf)[0] < 0]
    return float((igl.signed_distance(inside, ov, of)[0] < 0).sum()) * round(res * 100, 9) ** 3


def protocol() -> None:
    print("\n| pair (30k samples per surface, mean of 3 draws) | reference CD cm² / F | hoikit | one stream |")
    print("|---|---|---|---|")
    a = trimesh.creation.icosphere(subdivisions=4, radius=0.050)
    b = trimesh.creation.icosphere(subdivisions=4, radius=0.052)
    perm = trimesh.Trimesh(b.vertices, np.asarray(b.faces)[np.random.default_rng(0).permutation(len(b.faces))],
                           process=False)
    hand = HandModel(dtype=torch.float64)
    pose = torch.zeros(2, 48, dtype=torch.float64)
    pose[1, 3:] = torch.from_numpy(np.random.default_rng(2).normal(scale=0.05, size=45))
    hv = hand(pose).vertices.numpy()
    gt, pred = (trimesh.Trimesh(hv[k], hand.faces.numpy(), process=False) for k in (0, 1))
    pairs = [("icospheres r 5.0 / 5.2 cm, one topology (exact surfaces: 0.0800), F@2.2mm", a, b, 0.22),
             ("the same, the second's faces permuted, F@2.2mm", a, perm, 0.22),
             ("built-in hands, poses 0.05 rad apart (same topology), F@1mm", pred, gt, 0.1)]
    for name, x, y, t in pairs:
        ref = reference_surface(x, y, threshold_cm=t)
        ours = [surface_metrics(x, y, t, n=30000, seed=k) for k in range(3)]
        cd, f = np.mean([o.chamfer_cm2 for o in ours]), np.mean([o.fscore[t] for o in ours])
        one = one_stream_surface(x, y, threshold_cm=t)
        print(f"| {name} | {ref[0]:.4f} / {ref[1]:.3f} | {cd:.4f} / {f:.3f} ({cd / ref[0] - 1:+.1%}) "
              f"| {one[0]:.4f} / {one[1]:.3f} ({one[0] / ref[0] - 1:+.1%}) |")
    hand = HandModel().to(torch.float64)
    faces = hand.faces.numpy().astype(np.int64)
    rng = np.random.default_rng(0)
    rows = []
    for name in list(NAMED_POSES) * 2:  # each named pose against two balls
        v = hand(named_pose(name, hand.joint_frames).double()).vertices[0].numpy()
        ball = trimesh.creation.icosphere(subdivisions=3, radius=0.03)
        ball.apply_translation(v[rng.integers(len(v))] + rng.normal(scale=0.01, size=3))
        o = (np.asarray(ball.vertices), np.asarray(ball.faces))
        rows.append((gsdf_intersection_volume_cm3(v, faces, *o), intersection_volume_cm3((v, faces), o),
                     intersection_volume_cm3((v, faces), o, grid="centred")))
    r = np.array(rows)
    same = int((np.abs(r[:, 1] - r[:, 0]) < 1e-9).sum())
    print(f"\n| Iv, {len(r)} posed built-in hands vs 3 cm balls | gSDF lattice | grid=protocol | grid=centred |")
    print("|---|---|---|---|")
    print(f"| mean cm³ | {r[:, 0].mean():.3f} | {r[:, 1].mean():.3f} ({same}/{len(r)} frames equal) | {r[:, 2].mean():.3f} "
          f"({r[:, 2].mean() / r[:, 0].mean() - 1:+.1%}) |")
    print(f"| largest single-frame difference from the lattice, cm³ | | {np.abs(r[:, 1] - r[:, 0]).max():.3f} "
          f"| {np.abs(r[:, 2] - r[:, 0]).max():.3f} |")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--protocol", action="store_true", help="also measure the agreement with the official formulas")
    args = ap.parse_args()
    main()
    if args.protocol:
        protocol()
