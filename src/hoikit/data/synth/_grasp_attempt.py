"""One grasp attempt of :mod:`.grasp`: hand look-ups, placement at the surface and finger closing.

See :mod:`hoikit.data.synth.grasp` for the method; this module holds its machinery.
"""

from __future__ import annotations

import weakref

import numpy as np
import torch

from ...geometry.rotations import matrix_to_axis_angle
from ...hand.limits import JOINT_LIMITS_DEG
from ...hand.model import HandModel
from ._grasp_kin import FINGER_JOINTS, HandRig, rodrigues
from ._grasp_sdf import ObjectField
from ._grasp_types import FINGER_ORDER, GraspType
from ...geometry.transforms import unit

LIMITS_RAD = np.deg2rad(np.asarray(JOINT_LIMITS_DEG, dtype=np.float64))  # (15, 3, 2)


class _HandInfo:
    """What the sampler needs from a hand model: the numpy rig plus vertex sets and moving sets."""

    def __init__(self, hand: HandModel) -> None:
        if hand.use_pca:
            raise ValueError("synthesize_grasp needs an axis-angle HandModel (use_pca=False)")
        if not hand.flat_hand_mean:
            raise ValueError("synthesize_grasp needs HandModel(flat_hand_mean=True): grasp poses are absolute angles")
        self.rig = rig = HandRig(hand)
        w = rig.weights
        # the sweeps look at about every other vertex (farthest-point order within each segment)
        keep = np.zeros(len(w), bool)
        for j in range(16):
            ids = np.flatnonzero(rig.labels == j)
            if len(ids):
                keep[ids[_farthest_points(rig.v_template[ids], max(8, (len(ids) + 1) // 2))]] = True
        self.moving: dict[tuple[str, int], np.ndarray] = {}
        for f, js in FINGER_JOINTS.items():
            for a in range(3):
                self.moving[f, a] = np.flatnonzero(keep & (w[:, list(js[a:])].sum(1) > 1e-3))
        self.sub_ids = np.flatnonzero(keep)
        self.finger_of_vertex = np.full(len(w), -1)
        self.segment_of_vertex = np.full(len(w), -1)
        for k, f in enumerate(FINGER_ORDER):
            for s, j in enumerate(FINGER_JOINTS[f]):
                self.finger_of_vertex[rig.labels == j] = k
                self.segment_of_vertex[rig.labels == j] = s
        v, J = rig.v_template, rig.J_template
        fwd, rad, palmar = _hand_axes(J, rig.side)
        c = J[0] + 0.55 * (J[[1, 4, 10, 7]].mean(0) - J[0])
        d = v - c
        along = d @ palmar
        side = np.linalg.norm(d - along[:, None] * palmar, axis=1)
        cand = np.flatnonzero((rig.labels == 0) & (side < 0.012))
        self.palm_ids = cand[np.argsort(-along[cand])[:6]]
        self.index2_ids = np.flatnonzero(rig.labels == FINGER_JOINTS["index"][1])
        self.tip_ids = {f: int(rig.tip_ids[k]) for k, f in enumerate(FINGER_ORDER)}
        # the vertices the placement needs, posed together: probe subsample, palm centre, tips, index2
        groups = {"probe": self.sub_ids, "palm": self.palm_ids, "index2": self.index2_ids}
        groups.update({f: np.array([i]) for f, i in self.tip_ids.items()})
        self.place_ids = np.unique(np.concatenate(list(groups.values())))
        self.place_pos = {k: np.searchsorted(self.place_ids, v) for k, v in groups.items()}


def _farthest_points(x: np.ndarray, k: int) -> np.ndarray:
    """Indices of ``k`` of the points ``x`` (n, 3) picked by farthest-point sampling (deterministic)."""
    k = min(k, len(x))
    out = [int(np.argmin(x @ np.array([1.0, 2.0, 3.0])))]
    d = np.linalg.norm(x - x[out[0]], axis=1)
    for _ in range(k - 1):
        out.append(int(np.argmax(d)))
        d = np.minimum(d, np.linalg.norm(x - x[out[-1]], axis=1))
    return np.asarray(out)


_HANDS: dict[str, HandModel] = {}
_INFOS: dict[int, tuple[weakref.ref, _HandInfo]] = {}


def default_hand(side: str = "right") -> HandModel:
    """The built-in hand of ``side``, made once per process."""
    if side not in _HANDS:
        _HANDS[side] = HandModel(side=side)
    return _HANDS[side]


def hand_info(hand: HandModel) -> _HandInfo:
    """The :class:`_HandInfo` of ``hand``, made once per model instance."""
    hit = _INFOS.get(id(hand))
    if hit is not None and hit[0]() is hand:
        return hit[1]
    info = _HandInfo(hand)
    _INFOS[id(hand)] = (weakref.ref(hand), info)
    return info


def _hand_axes(J: np.ndarray, side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hand-frame unit axes: forward (wrist -> middle MCP), radial (towards the thumb), palmar."""
    fwd = unit(J[4] - J[0])
    rad = J[1] - J[7]
    rad = unit(rad - (rad @ fwd) * fwd)
    palmar = np.cross(rad, fwd) * (1.0 if side == "right" else -1.0)
    return fwd, rad, palmar


def rng_of(seed) -> np.random.Generator:
    """A numpy Generator from an int seed (or the Generator itself)."""
    if isinstance(seed, np.random.Generator):
        return seed
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        return np.random.default_rng(int(seed))
    raise ValueError(f"seed must be an int or a numpy Generator, got {type(seed).__name__}")


def angles(table: dict, finger: str) -> np.ndarray:
    """(3, 3) anatomical angles of ``finger`` in a pre-shape / closing table, radians."""
    return np.deg2rad(np.asarray(table[finger], dtype=np.float64))


def finger_rows(finger: str) -> list[int]:
    """Rows of ``finger``'s joints in a (15, 3) array of finger-joint angles (MANO order)."""
    return [j - 1 for j in FINGER_JOINTS[finger]]


def clip_local(local: np.ndarray) -> np.ndarray:
    """(15, 3) anatomical angles clipped to :data:`hoikit.hand.JOINT_LIMITS_DEG`."""
    return np.clip(local, LIMITS_RAD[..., 0], LIMITS_RAD[..., 1])


# ----------------------------------------------------------------------------- one attempt
class Attempt:
    """State of one attempt: hand shape, object, placement and the finger-closing sweeps."""

    def __init__(self, info: _HandInfo, fld: ObjectField, cfg, betas: np.ndarray):
        self.info, self.fld, self.cfg = info, fld, cfg
        self.rig = info.rig
        self.v, self.J = self.rig.shaped(betas)
        self.fwd, self.rad, self.palmar = _hand_axes(self.J, self.rig.side)

    # object-frame positions of hand-frame points
    def to_object(self, q: np.ndarray) -> np.ndarray:
        return q @ self.R.T + self.c

    def _set_pose(self, R: np.ndarray, trans: np.ndarray) -> None:
        self.R, self.trans = R, trans
        self.c = self.J[0] - self.J[0] @ R.T + trans

    def place(self, gt: GraspType, local: np.ndarray, rng: np.random.Generator) -> bool:
        """Orient and position the pre-shaped hand at the surface; False when it cannot be placed."""
        cfg, fld, info = self.cfg, self.fld, self.info
        verts = self.rig.pose_vertices(local[None], self.J, self.v, info.place_ids)[0]
        pos = info.place_pos
        if gt.approach == "palm":
            q_ref, u_h, c_h = verts[pos["palm"]].mean(0), self.palmar, self.fwd
        elif gt.approach == "tips":
            # the pinch point is where the closing fingertips meet (closing targets), so the
            # object put there lies on every closing finger's path
            closed = local.copy()
            for f in gt.closing:
                closed[finger_rows(f)] = angles(gt.close, f)
            ids = np.array([info.tip_ids[f] for f in gt.tips])
            met = self.rig.pose_vertices(closed[None], self.J, self.v, ids)[0]
            tips = verts[[pos[f][0] for f in gt.tips]]
            q_ref, u_h = met.mean(0), self.palmar
            c_h = tips[1] - tips[0]
        else:  # lateral: the radial side of the index middle phalanx
            seg = verts[pos["index2"]]
            q_ref, u_h, c_h = seg[np.argmax(seg @ self.rad)], self.rad, self.fwd
        c_h = unit(c_h - (c_h @ u_h) * u_h)
        M, K = cfg.surface_candidates, cfg.roll_candidates
        P, N = fld.sample_surface(rng, M)
        e1 = unit(np.cross(N, np.where(np.abs(N[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])))
        e2 = np.cross(N, e1)
        roll = (np.arange(K) + rng.random()) * (2 * np.pi / K)
        C = np.cos(roll)[None, :, None] * e1[:, None] + np.sin(roll)[None, :, None] * e2[:, None]  # (M, K, 3)
        if gt.approach == "lateral":
            to_c = fld.centroid - P
            to_c = unit(to_c - np.einsum("md,md->m", to_c, N)[:, None] * N + 1e-12)
            score = 3.0 * np.einsum("mkd,md->mk", C, to_c)
        else:
            S = fld.samples[None] - P[:, None]  # (M, S, 3)
            depth = -np.einsum("msd,md->ms", S, N)
            near = (depth > -0.005) & (depth < gt.reach)
            slab = (np.abs(np.einsum("msd,mkd->mks", S, np.cross(N[:, None], C))) < 0.012) & near[:, None]
            proj = np.einsum("msd,mkd->mks", S, C)
            width = np.where(slab, proj, -np.inf).max(2) - np.where(slab, proj, np.inf).min(2)
            width = np.where(np.isfinite(width), width, 0.0)
            pref, scale = gt.width
            score = -(((width - pref) / scale) ** 2)
        # a surface point whose outward normal ray runs back into the object within a hand's
        # length is on a concave, hidden side (inside a mug, the hole of a torus): avoid it
        ray = np.arange(0.004, 0.1, 0.006)
        hidden = (fld.grid(P[:, None] + ray[None, :, None] * N[:, None]) < 0).any(1)
        if not hidden.all():
            score = np.where(hidden[:, None], -np.inf, score)
        p = np.exp(score - score.max()).ravel()
        k = rng.choice(p.size, p=p / p.sum())
        m, r = divmod(int(k), K)
        u_o, c_o = -N[m], C[m, r]
        Bh = np.stack([u_h, c_h, np.cross(u_h, c_h)], 1)
        Bo = np.stack([u_o, c_o, np.cross(u_o, c_o)], 1)
        R = Bo @ Bh.T
        n = N[m]
        offset = rng.uniform(*gt.offset)
        if gt.approach == "tips":  # the pinch line goes a fraction of the local thickness deep
            offset = -float(np.clip(offset * self._thickness(P[m], n), 0.003, 0.03))
        target = P[m] + n * offset
        self._set_pose(R, target - (q_ref - self.J[0]) @ R.T - self.J[0])
        clearance = rng.uniform(*cfg.clearance)
        moved = 0.0
        probe = verts[pos["probe"]]
        for _ in range(10):
            d = float(fld.grid(self.to_object(probe)).min())
            step = d - clearance
            if gt.approach == "tips":  # back off when touching, but never come closer than placed
                step = min(step, moved)
            if abs(step) < 1e-4:
                break
            self._set_pose(R, self.trans - n * step)
            moved -= step
            if moved > cfg.max_retreat:
                return False
        self.local = local.copy()
        return d > -cfg.penetration_tol

    def _thickness(self, p: np.ndarray, n: np.ndarray, reach: float = 0.08) -> float:
        """Depth of the object below surface point ``p`` along ``-n`` (first exit on a 1 mm ray march), metres."""
        t = np.arange(0.001, reach, 0.001)
        inside = self.fld.grid(p[None] - t[:, None] * n[None]) < 0
        out = np.flatnonzero(~inside)
        return float(t[out[0]]) if len(out) else reach

    def close(self, gt: GraspType) -> None:
        """Close the type's fingers onto the object (see the module docstring, step 3).

        Each round sweeps every still-moving finger at once: its moving joints go from their
        current angles to the closing target in ``flexion_steps`` steps; the first step that comes
        within ``contact_target`` of the surface, or leaves the free space certified by the SDF at
        its two ends, is refined in ``refine_steps`` steps; the finger stops at the last safe
        refined step (or the first one within the target), and its joints up to the touching
        segment are fixed. A finger that touches nothing reaches its closing target.
        """
        cfg = self.cfg
        target = cfg.contact_target
        first = {f: 0 for f in gt.closing}  # finger -> first moving joint (3: done)
        end = {f: angles(gt.close, f) for f in gt.closing}
        coarse = np.linspace(0.0, 1.0, cfg.flexion_steps + 1)
        unit = np.linspace(0.0, 1.0, cfg.refine_steps + 1)
        for _ in range(8):
            moving = [f for f in gt.closing if first[f] < 3]
            if not moving:
                break
            items = [(f, first[f], coarse) for f in moving]
            pts, sd = self._sweeps(items, end)
            refine = []
            for i, f in enumerate(moving):
                k = self._first_flag(pts[i], sd[i], target)
                if k < 0:  # reached the closing target without touching
                    self._apply(f, first[f], end[f], 1.0)
                    first[f] = 3
                elif k == 0:  # already touching
                    first[f] = self._stop_segment(f, first[f], sd[i][0]) + 1
                else:
                    refine.append((f, coarse[k - 1], coarse[k], pts[i][k - 1], sd[i][k - 1]))
            if not refine:
                continue
            items = [(f, first[f], t0 + (t1 - t0) * unit) for f, t0, t1, _, _ in refine]
            pts, sd = self._sweeps(items, end)
            for j, (f, t0, t1, p0, s0) in enumerate(refine):
                pts[j][0], sd[j][0] = p0, s0  # step 0 of the refinement is the last safe coarse step
                a = first[f]
                m = self._first_flag(pts[j], sd[j], target)
                if m < 0:  # a false alarm of the coarse free-space test: go on from t1 next round
                    self._apply(f, a, end[f], t1)
                    continue
                smin = sd[j][m].min()
                stop = m if -0.5 * cfg.penetration_tol <= smin <= target else m - 1
                self._apply(f, a, end[f], items[j][2][stop])
                first[f] = self._stop_segment(f, a, sd[j][stop]) + 1

    def _sweeps(self, items: list, end: dict) -> tuple[list, list]:
        """Positions (T, n_f, 3) and grid SDF (T, n_f) of the moving vertices of several fingers.

        ``items`` holds ``(finger, first moving joint, path parameters (T,))``; the moving joints go
        from their current angles (t = 0) to the closing target (t = 1). All the fingers' joint
        frames come from one batched forward kinematics, their vertices from one GEMM each, and
        the SDF from one grid look-up.
        """
        F, T = len(items), len(items[0][2])
        local = np.repeat(self.local[None, None], F * T, 0).reshape(F, T, 15, 3)
        for k, (f, a, ts) in enumerate(items):
            rows = finger_rows(f)[a:]
            cur = self.local[rows]
            local[k][:, rows] = cur[None] + ts[:, None, None] * (end[f][a:] - cur)[None]
        G_rot, G_pos = self.rig.forward(local.reshape(F * T, 15, 3), self.J)
        A = self.rig.transforms(G_rot, G_pos, self.J).reshape(F, T, 16, 12)
        parts = []
        for k, (f, a, _) in enumerate(items):
            ids = self.info.moving[f, a]
            parts.append(self.rig.skin_shared(A[k], self.v, ids))  # (T, n, 3)
        flat = self.to_object(np.concatenate([q.reshape(-1, 3) for q in parts]))
        sdf = self.fld.grid(flat)
        pts, sd, o = [], [], 0
        for q in parts:
            n = q.shape[0] * q.shape[1]
            pts.append(flat[o:o + n].reshape(q.shape))
            sd.append(sdf[o:o + n].reshape(q.shape[:2]))
            o += n
        return pts, sd

    def _apply(self, f: str, a: int, end: np.ndarray, t: float) -> None:
        rows = finger_rows(f)[a:]
        self.local[rows] = self.local[rows] + t * (end[a:] - self.local[rows])

    @staticmethod
    def _first_flag(pts: np.ndarray, sd: np.ndarray, target: float) -> int:
        """First step of a sweep within ``target`` of the surface or leaving certified free space, -1: none.

        A vertex moving from ``a`` to ``b`` stays in free space when ``sd(a) + sd(b) >= |b - a|``
        (the balls of radius ``sd`` about the two ends cover the segment).

        Args:
            pts: (T, n, 3) vertex positions along the sweep; sd: (T, n) their signed distances.
        """
        flag = sd.min(1) <= target
        step = np.sqrt((np.diff(pts, axis=0) ** 2).sum(2))
        flag[1:] |= ((sd[:-1] + sd[1:]) < step).any(1)
        return int(flag.argmax()) if flag.any() else -1

    def _stop_segment(self, f: str, a: int, sd: np.ndarray) -> int:
        """Segment (0..2) of finger ``f`` whose vertex is closest to the surface (at least ``a``)."""
        v = self.info.moving[f, a][int(np.argmin(sd))]
        seg = self.info.segment_of_vertex[v]
        return max(a, int(seg)) if self.info.finger_of_vertex[v] == FINGER_ORDER.index(f) else a

    def hand_vertices(self) -> np.ndarray:
        return self.to_object(self.rig.pose_vertices(self.local[None], self.J, self.v)[0])


def finger_contacts(info: _HandInfo, sd: np.ndarray, tol: float) -> tuple[str, ...]:
    out = []
    for k, f in enumerate(FINGER_ORDER):
        if sd[info.finger_of_vertex == k].min() <= tol:
            out.append(f)
    return tuple(out)


def pose_vector(rig: HandRig, R: np.ndarray, local: np.ndarray) -> np.ndarray:
    g = matrix_to_axis_angle(torch.as_tensor(R, dtype=torch.float64)).numpy()
    aa = np.einsum("jab,jb->ja", rig.frames[1:], local).reshape(45)
    return np.concatenate([g, aa]).astype(np.float32)


#: Vertices the grid puts farther than ``contact_tol`` + this from the surface skip the exact check
#: (the grid's error is below a few millimetres, see :mod:`._grasp_sdf`), metres.
EXACT_BAND = 0.004


def grasp_vertices_np(rig: HandRig, g) -> np.ndarray:
    """(V, 3) object-frame vertices of a grasp's stored float32 parameters (the rig's float64 skinning)."""
    v, J = rig.shaped(g.shape.astype(np.float64))
    aa = g.pose.astype(np.float64)
    local = np.einsum("jba,jb->ja", rig.frames[1:], aa[3:].reshape(15, 3))
    R = rodrigues(aa[:3])
    q = rig.pose_vertices(local[None], J, v)[0]
    return (q - J[0]) @ R.T + J[0] + g.trans.astype(np.float64)
