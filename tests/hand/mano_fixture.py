"""Writes pickles in the official MANO key schema with random contents (no MANO data involved)."""

from __future__ import annotations

import pickle
import sys
import types

import numpy as np
import scipy.sparse as sp

PARENTS = [-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14]


def make_mano_dict(seed: int = 0, n_verts: int = 778, n_faces: int = 1538) -> dict:
    rng = np.random.default_rng(seed)
    v = rng.normal(0, 0.03, (n_verts, 3))
    v[:, 0] += np.linspace(0.0, 0.15, n_verts)  # a hand-sized spread along x
    W = rng.random((n_verts, 16)) ** 4
    W /= W.sum(1, keepdims=True)
    R = sp.random(16, n_verts, density=0.02, random_state=seed, format="csc")
    R = sp.csc_matrix(R.multiply(1.0 / np.maximum(R.sum(1), 1e-9)))
    kintree = np.array([[2**32 - 1] + PARENTS[1:], list(range(16))], dtype=np.int64)
    return {
        "v_template": v,
        "f": rng.integers(0, n_verts, (n_faces, 3)).astype(np.uint32),
        "weights": W,
        "J_regressor": R,
        "shapedirs": rng.normal(0, 0.002, (n_verts, 3, 10)),
        "posedirs": rng.normal(0, 0.002, (n_verts, 3, 135)),
        "kintree_table": kintree,
        "J": np.asarray(R @ v),
        "hands_components": rng.normal(0, 0.3, (45, 45)),
        "hands_coeffs": rng.normal(0, 1.0, (1554, 45)),
        "hands_mean": rng.normal(0, 0.2, 45),
        "bs_style": "lbs",
        "bs_type": "lrotmin",
    }


def write_mano_pickle(path, d: dict, chumpy_keys=("shapedirs",)) -> None:
    """Pickle like the official files: protocol 2, the given keys wrapped in a chumpy.ch.Ch object."""
    chumpy = types.ModuleType("chumpy")
    ch = types.ModuleType("chumpy.ch")

    class Ch:  # stands for chumpy.ch.Ch; pickles its __dict__ as state, like the real class
        pass

    Ch.__module__, Ch.__qualname__, Ch.__name__ = "chumpy.ch", "Ch", "Ch"
    ch.Ch = Ch
    saved = {k: sys.modules.get(k) for k in ("chumpy", "chumpy.ch")}
    sys.modules["chumpy"], sys.modules["chumpy.ch"] = chumpy, ch
    try:
        out = dict(d)
        for k in chumpy_keys:
            obj = Ch.__new__(Ch)
            obj.__dict__.update({"x": np.asarray(d[k]), "_dirty_vars": set(), "_itr": None})
            out[k] = obj
        with open(path, "wb") as fh:
            pickle.dump(out, fh, protocol=2)
    finally:
        for k, m in saved.items():
            if m is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = m


def _random_rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def make_hand_mano_dict(seed: int = 0) -> dict:
    """A right hand in the official MANO key schema: hoikit's built-in right hand (778 vertices,
    MANO's skeleton) turned by a random rotation (so nothing depends on the file's frame), with
    random pose blend shapes. Anatomically a hand, unlike :func:`make_mano_dict`."""
    from hoikit.hand.model import load_builtin

    b = load_builtin("right")
    rng = np.random.default_rng(seed)
    Q = _random_rotation(rng)
    rot3 = lambda a: (a.reshape(*a.shape[:-1], -1, 3) @ Q.T).reshape(a.shape)  # noqa: E731 (axis-angle blocks)
    v = b["v_template"] @ Q.T + rng.normal(0, 0.05, 3)
    R = sp.csc_matrix(b["J_regressor"])
    kintree = np.array([[2**32 - 1] + PARENTS[1:], list(range(16))], dtype=np.int64)
    return {
        "v_template": v,
        "f": b["faces"].astype(np.uint32),
        "weights": b["weights"],
        "J_regressor": R,
        "shapedirs": np.einsum("ab,vbs->vas", Q, b["shapedirs"]),
        "posedirs": rng.normal(0, 0.002, (len(v), 3, 135)),
        "kintree_table": kintree,
        "J": np.asarray(R @ v),
        "hands_components": rot3(b["hands_components"]),
        "hands_coeffs": rng.normal(0, 1.0, (1554, 45)),
        "hands_mean": rot3(b["hands_mean"]),
        "bs_style": "lbs",
        "bs_type": "lrotmin",
    }


#: The mirror x -> -x that turns MANO_RIGHT.pkl into MANO_LEFT.pkl.
MIRROR_X = np.array([-1.0, 1.0, 1.0])


def mirror_to_left(d: dict, official_bug: bool = True) -> dict:
    """The left hand of a right MANO dict, built the way the official MANO_LEFT.pkl was: mirrored
    in x (template, joints; faces reversed; the y and z components of axis-angle means and PCA
    bases negated; pose blend shapes mirrored). With ``official_bug`` the shape directions are
    copied unmirrored, as in the official file (the x row of the left's ``shapedirs`` then has the
    wrong sign); otherwise their x row is negated too."""
    m = MIRROR_X
    aa = np.tile(-m, 15)  # axis-angle is a pseudo-vector: (x, y, z) -> (x, -y, -z)
    # Pose features are (R_j - I) row-major; R' = M R M scales entry (a, b) by m_a m_b.
    feat = np.tile(np.outer(m, m).ravel(), 15)
    out = dict(d)
    out["v_template"] = d["v_template"] * m
    out["J"] = np.asarray(d["J"]) * m
    out["f"] = d["f"][:, ::-1].copy()
    out["hands_mean"] = d["hands_mean"] * aa
    out["hands_components"] = d["hands_components"] * aa
    out["posedirs"] = d["posedirs"] * m[None, :, None] * feat[None, None, :]
    out["shapedirs"] = d["shapedirs"].copy() if official_bug else d["shapedirs"] * m[None, :, None]
    return out
