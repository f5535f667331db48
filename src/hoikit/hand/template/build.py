"""Deterministic generator of hoikit's built-in open hand model.

Run ``python -m hoikit.hand.template.build`` (or ``make template``) to rebuild
``builtin_right.npz``. The steps:

1. an anatomical skeleton (:mod:`.skeleton`) of an average adult right hand;
2. a smooth implicit surface around it: tapered capsules along the phalanges, blended (polynomial
   smooth minimum, Quilez 2013) into a palm made of metacarpal capsules, a slab, thenar and
   hypothenar pads and a short, closed wrist stub;
3. marching cubes (Lorensen & Cline 1987) of that field, then quadric-error simplification
   (Garland & Heckbert 1997) to 778 vertices, MANO's count;
4. skinning weights by bone heat diffusion (Baran & Popovic 2007): ``(C + M H) w_j = M H p_j``
   with the clamped cotangent Laplacian ``C``, lumped areas ``M``, ``H = c / d^2`` from the
   distance to the nearest segment and ``p_j`` the nearest-segment indicator; non-negative and
   summing to one by construction, then sparsified;
5. a joint regressor (16 x V, non-negative, rows sum to one) reproducing the skeleton joints from
   rings of vertices, as MANO's ``J_regressor`` does;
6. ten shape directions, one per anatomical factor, as the displacement of each vertex under a
   one-standard-deviation change of that factor of the skeleton;
7. a PCA pose space from poses sampled from a grasp-synergy model inside the joint limits.

The output holds only numpy arrays and is byte-for-byte reproducible.
"""

from __future__ import annotations

import argparse
import io
import time
from pathlib import Path

import numpy as np

from ..joints import FINGER_OF_SKELETON_JOINT, SKELETON_PARENTS
from ..limits import JOINT_LIMITS_DEG
from .skeleton import FINGER_CHAINS, Skeleton, default_skeleton

__all__ = ["build_template", "main", "ASSET_PATH", "N_VERTICES"]

ASSET_PATH = Path(__file__).with_name("builtin_right.npz")
N_VERTICES = 778
TIP_ORDER = ("thumb", "index", "middle", "ring", "little")


# ----------------------------------------------------------------------------- implicit surface
def _seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance of points p (N, 3) to segment ab and the clamped parameter t in [0, 1]."""
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1), t


def _cone(p, a, b, ra, rb):
    d, t = _seg_dist(p, a, b)
    return d - (ra + t * (rb - ra))


def _smin(a, b, k):
    """Polynomial smooth minimum (Quilez): C1 blend of width k."""
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b * (1 - h) + a * h - k * h * (1 - h)


def _ellipsoid(p, c, r):
    """Approximate SDF of an axis-aligned ellipsoid (first-order, exact on the surface)."""
    q = (p - c) / r
    k0 = np.linalg.norm(q, axis=1)
    k1 = np.linalg.norm(q / r, axis=1)
    return k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)


def _round_box(p, c, h, r):
    q = np.abs(p - c) - (h - r)
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0) - r


def segments(sk: Skeleton) -> dict[int, tuple[np.ndarray, np.ndarray, float, float]]:
    """Axis segment (a, b, radius at a, radius at b) of each finger joint's phalanx (1..15)."""
    out = {}
    for name, chain in FINGER_CHAINS.items():
        ti = TIP_ORDER.index(name)
        for k, j in enumerate(chain):
            a = sk.joints[j]
            if k < 2:
                b, rb = sk.joints[chain[k + 1]], sk.radii[chain[k + 1]]
            else:
                d = sk.tips[ti] - a
                b = sk.tips[ti] - d / np.linalg.norm(d) * sk.tip_radii[ti]  # surface reaches the tip
                rb = sk.tip_radii[ti]
            out[j] = (a, b, sk.radii[j], rb)
    return out


def palm_parts(sk: Skeleton) -> list[tuple[str, object]]:
    """The palm's primitives as (name, sdf function of points)."""
    J = sk.joints
    parts: list[tuple[str, object]] = []
    # Metacarpals: from the carpus (near the wrist) to each MCP.
    for name in ("index", "middle", "ring", "little"):
        mcp = J[FINGER_CHAINS[name][0]]
        base = np.array([0.018, -0.002, mcp[2] * 0.55])
        parts.append((f"mc_{name}", lambda p, a=base, b=mcp: _cone(p, a, b, 0.0120, 0.0108)))
    parts.append(("slab", lambda p: _round_box(p, np.array([0.040, -0.0025, 0.0050]), np.array([0.038, 0.0105, 0.033]), 0.009)))
    parts.append(("thenar", lambda p: _ellipsoid(p, np.array([0.032, -0.0105, -0.0170]), np.array([0.026, 0.0120, 0.0150]))))
    parts.append(("hypothenar", lambda p: _ellipsoid(p, np.array([0.036, -0.0085, 0.0270]), np.array([0.030, 0.0100, 0.0110]))))
    parts.append(("wrist", lambda p: _ellipsoid(p, np.array([0.000, -0.0015, 0.0030]), np.array([0.024, sk.wrist_half_thickness, sk.wrist_half_width]))))
    return parts


def hand_sdf(sk: Skeleton, p: np.ndarray) -> np.ndarray:
    """Signed distance-like field of the hand (negative inside), metres. p: (N, 3)."""
    palm = None
    for _, f in palm_parts(sk):
        d = f(p)
        palm = d if palm is None else _smin(palm, d, 0.010)
    seg = segments(sk)
    out = None
    for name, chain in FINGER_CHAINS.items():
        finger = None
        for j in chain:
            a, b, ra, rb = seg[j]
            d = _cone(p, a, b, ra, rb)
            finger = d if finger is None else np.minimum(finger, d)
        k = 0.011 if name == "thumb" else 0.0075
        fd = _smin(palm, finger, k)
        out = fd if out is None else np.minimum(out, fd)
    return out


def part_sdfs(sk: Skeleton, p: np.ndarray) -> np.ndarray:
    """Per-segment fields (N, 16): column 0 the palm, column j the phalanx starting at joint j."""
    out = np.zeros((len(p), 16))
    palm = None
    for _, f in palm_parts(sk):
        d = f(p)
        palm = d if palm is None else _smin(palm, d, 0.010)
    out[:, 0] = palm
    for j, (a, b, ra, rb) in segments(sk).items():
        out[:, j] = _cone(p, a, b, ra, rb)
    return out


def bone_distances(sk: Skeleton, p: np.ndarray) -> np.ndarray:
    """Distance (N, 16) of points to each segment's bone axis (palm: its metacarpal axes)."""
    out = np.zeros((len(p), 16))
    J = sk.joints
    pd = []
    for name in ("index", "middle", "ring", "little"):
        mcp = J[FINGER_CHAINS[name][0]]
        pd.append(_seg_dist(p, np.array([0.0, 0.0, mcp[2] * 0.5]), mcp)[0])
    out[:, 0] = np.min(pd, axis=0)
    for j, (a, b, _, _) in segments(sk).items():
        out[:, j] = _seg_dist(p, a, b)[0]
    return out


# ----------------------------------------------------------------------------- meshing
def mesh_surface(sk: Skeleton, voxel: float = 0.0011) -> tuple[np.ndarray, np.ndarray]:
    """Marching cubes of the implicit hand, then QEM simplification to N_VERTICES vertices."""
    from skimage.measure import marching_cubes
    import fast_simplification
    import trimesh

    lo = np.array([-0.040, -0.065, -0.095])
    hi = np.array([0.205, 0.035, 0.070])
    n = np.ceil((hi - lo) / voxel).astype(int) + 1
    axes = [lo[i] + voxel * np.arange(n[i]) for i in range(3)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    field = np.concatenate([hand_sdf(sk, g[s:s + 400_000]) for s in range(0, len(g), 400_000)]).reshape(n)
    if field[0].min() <= 0 or field[-1].min() <= 0 or field[:, 0].min() <= 0 or field[:, -1].min() <= 0 \
            or field[:, :, 0].min() <= 0 or field[:, :, -1].min() <= 0:
        raise RuntimeError("hand surface touches the meshing box; enlarge lo/hi")
    v, f, _, _ = marching_cubes(field, level=0.0, spacing=(voxel,) * 3)
    v = v + lo
    f = f[:, ::-1]  # skimage winds faces inward for a negative-inside field with this spacing
    m = trimesh.Trimesh(v, f, process=True)
    # Keep the single largest component (marching cubes of a connected field gives one anyway).
    parts = m.split(only_watertight=False)
    m = max(parts, key=lambda c: len(c.faces))
    target_faces = 2 * N_VERTICES - 4  # Euler: V - E + F = 2 for a genus-0 closed mesh
    vs, fs = fast_simplification.simplify(m.vertices.astype(np.float32), m.faces.astype(np.int32), target_count=target_faces)
    out = trimesh.Trimesh(vs.astype(np.float64), fs.astype(np.int64), process=True)
    if out.volume < 0:
        out.invert()
    return np.asarray(out.vertices), np.asarray(out.faces)


# ----------------------------------------------------------------------------- skinning
def cotan_laplacian(v: np.ndarray, f: np.ndarray):
    """Clamped (non-negative) cotangent weights C (V, V) as a graph Laplacian, and lumped areas (V,)."""
    import scipy.sparse as sp

    V = len(v)
    rows, cols, vals = [], [], []
    area = np.zeros(V)
    for i in range(3):
        a, b, c = f[:, i], f[:, (i + 1) % 3], f[:, (i + 2) % 3]
        u, w = v[b] - v[a], v[c] - v[a]
        cross = np.linalg.norm(np.cross(u, w), axis=1)
        cot = np.einsum("ij,ij->i", u, w) / np.maximum(cross, 1e-20)
        cot = np.maximum(cot, 0.0) * 0.5
        rows += [b, c]
        cols += [c, b]
        vals += [cot, cot]
        area[a] += cross / 6.0
    W = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(V, V)).tocsr()
    L = sp.diags(np.asarray(W.sum(1)).ravel()) - W
    return L, area


def skinning_weights(sk: Skeleton, v: np.ndarray, f: np.ndarray, heat: float = 1.0, min_weight: float = 0.02, max_influences: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Bone-heat skinning weights (V, 16) and the part label (V,) of each vertex."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    psd = part_sdfs(sk, v)
    label = np.argmin(psd, axis=1)
    d = bone_distances(sk, v)[np.arange(len(v)), label]
    d = np.maximum(d, 0.004)
    L, area = cotan_laplacian(v, f)
    # Cut the Laplacian between vertices of different fingers, so heat crosses from one finger to
    # another only through the palm (the webs would leak it otherwise).
    finger = np.asarray(FINGER_OF_SKELETON_JOINT)[label]
    C = L.tocoo()
    keep = (C.row == C.col) | (finger[C.row] < 0) | (finger[C.col] < 0) | (finger[C.row] == finger[C.col])
    off = sp.coo_matrix((np.where(keep & (C.row != C.col), C.data, 0.0), (C.row, C.col)), shape=L.shape).tocsr()
    L = sp.diags(-np.asarray(off.sum(1)).ravel()) + off
    H = heat / d ** 2
    A = (L + sp.diags(area * H)).tocsc()
    solve = spla.factorized(A)
    W = np.zeros((len(v), 16))
    for j in range(16):
        p = (label == j).astype(np.float64)
        W[:, j] = solve(area * H * p)
    W = np.clip(W, 0.0, None)
    # Locality: a vertex follows only its own segment, its parent and its children, so a joint
    # never moves another finger (heat leaks across the webs otherwise).
    allowed = np.zeros((16, 16), dtype=bool)
    for j in range(16):
        allowed[j, j] = True
        if SKELETON_PARENTS[j] >= 0:
            allowed[j, SKELETON_PARENTS[j]] = True
        for c, p in enumerate(SKELETON_PARENTS):
            if p == j:
                allowed[j, c] = True
    W = W * allowed[label]
    # A proximal phalanx follows the palm only near its knuckle: the palm's weight fades out
    # linearly over 2 radii along the bone (diffused palm heat otherwise drags the middle of a
    # flexed proximal phalanx and folds its skin).
    seg = segments(sk)
    for j in (1, 4, 7, 10):
        idx = np.where(label == j)[0]
        a, b, ra, _ = seg[j]
        dvec = (b - a) / np.linalg.norm(b - a)
        t = (v[idx] - a) @ dvec
        W[idx, 0] *= np.clip(1.0 - t / (2.0 * ra), 0.0, 1.0)
    # Likewise the palm follows a finger only near that finger's first segment: beyond 1.5 radii
    # from its bone the finger's weight fades out linearly over 2 radii.
    palm = np.where(label == 0)[0]
    for j in (1, 4, 7, 10, 13):
        a, b, ra, _ = seg[j]
        dist, _ = _seg_dist(v[palm], a, b)
        W[palm, j] *= np.clip(1.0 - (dist - 1.5 * ra) / (2.0 * ra), 0.0, 1.0)
    W /= W.sum(1, keepdims=True)
    # Sparsify: at most max_influences joints per vertex, none below min_weight.
    order = np.argsort(-W, axis=1, kind="stable")
    W[np.arange(len(W))[:, None], order[:, max_influences:]] = 0.0
    W[W < min_weight] = 0.0
    W /= W.sum(1, keepdims=True)
    return W, label


def joint_regressor(sk: Skeleton, v: np.ndarray, W: np.ndarray) -> np.ndarray:
    """Non-negative, row-normalised (16, V) regressor with ``R @ v ~= skeleton joints``.

    For each joint, the vertices near the joint (within 1.8 radii) that belong to the joint's
    segment or its parent's are combined by non-negative least squares with a small ridge.
    """
    from scipy.optimize import nnls

    R = np.zeros((16, len(v)))
    for j in range(16):
        c = sk.joints[j]
        par = SKELETON_PARENTS[j]
        if j == 0:
            near = np.where(np.abs(v[:, 0] - c[0]) < 0.005)[0]
        else:
            r = sk.radii[j]
            dist = np.linalg.norm(v - c, axis=1)
            owners = (W[:, j] > 0.05) | (W[:, max(par, 0)] > 0.05)
            near = np.where((dist < 1.8 * r + 0.004) & owners)[0]
        X = v[near].T  # (3, n)
        lam = 50.0
        A = np.vstack([lam * X, lam * np.ones((1, len(near))), 1e-3 * np.eye(len(near))])
        b = np.concatenate([lam * c, [lam], np.zeros(len(near))])
        w, _ = nnls(A, b, maxiter=5000)
        R[j, near] = w / w.sum()
    return R


# ----------------------------------------------------------------------------- shape space
SHAPE_FACTORS = (
    ("size", 0.06), ("palm_width", 0.07), ("palm_thickness", 0.10), ("palm_length", 0.06),
    ("finger_length", 0.07), ("finger_thickness", 0.08), ("thumb_length", 0.07),
    ("thumb_thickness", 0.08), ("thumb_placement", 0.004), ("digit_ratio", 0.04),
)


def _deformed_skeleton(sk: Skeleton, factor: str, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Skeleton joints (16, 3), tips (5, 3) and per-segment radial scale (16,) under ``factor = s``."""
    J, T = sk.joints.copy(), sk.tips.copy()
    radial = np.ones(16)
    palm_affine = np.eye(3)
    if factor == "size":
        return J * (1 + s), T * (1 + s), radial * (1 + s)
    if factor == "palm_width":
        palm_affine = np.diag([1.0, 1.0, 1 + s])
    if factor == "palm_thickness":
        palm_affine = np.diag([1.0, 1 + s, 1.0])
    if factor == "palm_length":
        palm_affine = np.diag([1 + s, 1.0, 1.0])
    # Move every finger root with the palm, keeping the finger's shape.
    for name, chain in FINGER_CHAINS.items():
        ti = TIP_ORDER.index(name)
        pts = np.vstack([J[list(chain)], T[ti:ti + 1]])
        root = pts[0].copy()
        new_root = palm_affine @ root
        if factor == "thumb_placement" and name == "thumb":
            new_root = root + np.array([s, 0.0, 0.0])
        rel = pts - root
        scale = 1.0
        if factor == "finger_length" and name != "thumb":
            scale = 1 + s
        if factor == "thumb_length" and name == "thumb":
            scale = 1 + s
        if factor == "digit_ratio":
            scale = {"index": 1 + s, "ring": 1 - s}.get(name, 1.0)
        pts = new_root + rel * scale
        J[list(chain)] = pts[:3]
        T[ti] = pts[3]
        if factor == "finger_thickness" and name != "thumb":
            radial[list(chain)] = 1 + s
        if factor == "thumb_thickness" and name == "thumb":
            radial[list(chain)] = 1 + s
    if factor in ("palm_width", "palm_thickness", "palm_length"):
        radial[0] = np.nan  # marker: palm deforms by palm_affine
        sk.extra["palm_affine"] = palm_affine
    return J, T, radial


def shape_directions(sk: Skeleton, v: np.ndarray, W: np.ndarray) -> np.ndarray:
    """(V, 3, 10) displacement of each vertex per unit of each shape coefficient.

    Every vertex is expressed in the frame of each segment it is skinned to (position along the
    bone and radial offset); under a changed skeleton it is rebuilt in each new segment frame and
    blended with its skinning weights, so the shape change is smooth across joints.
    """
    seg_end = {j: sk.child_point(j) for j in range(1, 16)}
    S = np.zeros((len(v), 3, len(SHAPE_FACTORS)))
    for k, (factor, sigma) in enumerate(SHAPE_FACTORS):
        sk.extra.pop("palm_affine", None)
        J2, T2, radial = _deformed_skeleton(sk, factor, sigma)
        sk2 = Skeleton(joints=J2, tips=T2, radii=sk.radii, tip_radii=sk.tip_radii)
        new = np.zeros_like(v)
        for j in range(16):
            w = W[:, j]
            idx = np.where(w > 0)[0]
            if len(idx) == 0:
                continue
            p = v[idx]
            if j == 0:
                if factor == "size":
                    q = p * (1 + sigma)
                elif np.isnan(radial[0]):
                    q = p @ sk.extra["palm_affine"].T
                else:
                    q = p
            else:
                a, b = sk.joints[j], seg_end[j]
                a2, b2 = sk2.joints[j], sk2.child_point(j)
                d = (b - a) / np.linalg.norm(b - a)
                t = (p - a) @ d
                r = p - a - t[:, None] * d
                L, L2 = np.linalg.norm(b - a), np.linalg.norm(b2 - a2)
                d2 = (b2 - a2) / L2
                # Segment directions are unchanged by every factor, so the radial basis carries over.
                q = a2 + (t * L2 / L)[:, None] * d2 + radial[j] * r
            new[idx] += w[idx, None] * q
        S[:, :, k] = new - v  # the maps are linear in the factor: one standard deviation per unit beta
    sk.extra.pop("palm_affine", None)
    return S


def deformed_joints(sk: Skeleton, beta: np.ndarray) -> np.ndarray:
    """Skeleton joints (16, 3) for small shape coefficients (linearised), for tests and checks."""
    J = sk.joints.copy()
    for k, (factor, sigma) in enumerate(SHAPE_FACTORS):
        J2, _, _ = _deformed_skeleton(sk, factor, sigma)
        sk.extra.pop("palm_affine", None)
        J += beta[k] * (J2 - sk.joints)
    return J


# ----------------------------------------------------------------------------- pose space
def synergy_poses(frames: np.ndarray, n: int = 20000, seed: int = 0) -> np.ndarray:
    """(n, 45) finger poses (axis-angle, MANO layout, world-aligned parent frames).

    A grasp-synergy model: a shared closing factor, per-finger deviations, a spread factor and a
    thumb opposition factor, expressed as (flexion, abduction, twist) angles in each joint's
    anatomical frame and clipped to the joint limits.
    """
    rng = np.random.default_rng(seed)
    lim = np.deg2rad(np.asarray(JOINT_LIMITS_DEG))  # (15, 3, 2)
    g = rng.uniform(0.0, 1.0, (n, 1))
    fl = np.clip(g + 0.25 * rng.standard_normal((n, 5)), 0.0, 1.0)  # per finger (thumb..little)
    spread = rng.normal(0.0, 0.5, (n, 1))
    opp = np.clip(rng.uniform(0, 1, (n, 1)) * 0.6 + 0.4 * g, 0, 1)
    local = np.zeros((n, 15, 3))
    finger_of = {"index": 1, "middle": 2, "ring": 3, "little": 4}
    spread_sign = {"index": 1.0, "middle": 0.2, "ring": -0.6, "little": -1.0}  # + abducts radially
    for name, chain in FINGER_CHAINS.items():
        if name == "thumb":
            f = fl[:, 0]
            local[:, 12, 0] = 0.5 * opp[:, 0] * lim[12, 0, 1]
            local[:, 12, 1] = opp[:, 0] * lim[12, 1, 1] * 0.8
            local[:, 12, 2] = opp[:, 0] * lim[12, 2, 1] * 0.7
            local[:, 13, 0] = f * lim[13, 0, 1] * 0.8
            local[:, 14, 0] = f * lim[14, 0, 1] * 0.8
            continue
        f = fl[:, finger_of[name]]
        j0 = chain[0] - 1
        local[:, j0, 0] = f * lim[j0, 0, 1] * 0.85
        local[:, j0, 1] = spread[:, 0] * spread_sign[name] * lim[j0, 1, 1] * (1 - 0.7 * f)
        local[:, j0 + 1, 0] = f * lim[j0 + 1, 0, 1] * 0.85
        local[:, j0 + 2, 0] = f * lim[j0 + 2, 0, 1] * 0.75
    local += 0.03 * rng.standard_normal(local.shape)
    local = np.clip(local, lim[None, :, :, 0], lim[None, :, :, 1])
    aa = np.einsum("jab,njb->nja", frames[1:], local)
    return aa.reshape(n, 45)


def pose_pca(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean (45,) and components (45, 45), rows ordered by decreasing variance, scaled by std."""
    mean = poses.mean(0)
    X = poses - mean
    _, s, Vt = np.linalg.svd(X, full_matrices=False)
    std = s / np.sqrt(len(poses) - 1)
    # Deterministic sign: the largest-magnitude entry of each component is positive.
    sign = np.sign(Vt[np.arange(len(Vt)), np.abs(Vt).argmax(1)])
    Vt = Vt * sign[:, None]
    return mean, Vt * std[:, None]


# ----------------------------------------------------------------------------- assembly
def fingertip_vertices(sk: Skeleton, v: np.ndarray) -> np.ndarray:
    """Index (5,) of the vertex that reaches furthest along each distal phalanx (thumb..little)."""
    ids = []
    for name in TIP_ORDER:
        j = FINGER_CHAINS[name][2]
        ti = TIP_ORDER.index(name)
        d = sk.tips[ti] - sk.joints[j]
        d /= np.linalg.norm(d)
        near = np.linalg.norm(v - sk.tips[ti], axis=1) < 0.012
        score = np.where(near, (v - sk.joints[j]) @ d, -np.inf)
        ids.append(int(np.argmax(score)))
    return np.asarray(ids)


def build_template(verbose: bool = True) -> dict[str, np.ndarray]:
    """Build every array of the built-in right-hand model."""
    t0 = time.time()
    sk = default_skeleton()
    v, f = mesh_surface(sk)
    if verbose:
        print(f"[template] mesh: {len(v)} vertices, {len(f)} faces ({time.time() - t0:.1f}s)")
    W, label = skinning_weights(sk, v, f)
    R = joint_regressor(sk, v, W)
    S = shape_directions(sk, v, W)
    frames = sk.frames()
    mean, comps = pose_pca(synergy_poses(frames))
    tips = fingertip_vertices(sk, v)
    if verbose:
        err = np.abs(R @ v - sk.joints).max()
        print(f"[template] weights, regressor (max joint error {err * 1000:.3f} mm), shape and pose spaces ({time.time() - t0:.1f}s)")
    return {
        "v_template": v.astype(np.float64),
        "faces": f.astype(np.int64),
        "weights": W.astype(np.float64),
        "J_regressor": R.astype(np.float64),
        "shapedirs": S.astype(np.float64),
        "parents": np.asarray(SKELETON_PARENTS, dtype=np.int64),
        "tip_vertex_ids": tips.astype(np.int64),
        "part_labels": label.astype(np.int64),
        "joint_frames": frames.astype(np.float64),
        "hands_mean": mean.astype(np.float64),
        "hands_components": comps.astype(np.float64),
        "skeleton_joints": sk.joints.astype(np.float64),
        "skeleton_tips": sk.tips.astype(np.float64),
        "shape_factor_names": np.asarray([n for n, _ in SHAPE_FACTORS]),
    }


def save_npz(arrays: dict[str, np.ndarray], path: Path) -> None:
    """Write an .npz deterministically (fixed zip timestamps) and atomically."""
    import zipfile

    path = Path(path)
    tmp = path.with_suffix(".tmp")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for k in sorted(arrays):
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(arrays[k]), allow_pickle=False)
            info = zipfile.ZipInfo(k + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, buf.getvalue())
    tmp.replace(path)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="Rebuild hoikit's built-in hand template asset.")
    ap.add_argument("--out", type=Path, default=ASSET_PATH, help="output .npz (default: the packaged asset)")
    args = ap.parse_args(argv)
    save_npz(build_template(), args.out)
    print(f"[template] wrote {args.out}")


if __name__ == "__main__":
    main()
