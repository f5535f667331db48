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
