"""Load the official MANO model files (``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl``) without chumpy.

The files are Python-2 pickles: numpy arrays, a ``scipy.sparse.csc_matrix`` joint regressor and
chumpy ``Ch`` objects (``shapedirs``, sometimes others). A restricted unpickler maps every chumpy
class to a stand-in that keeps the pickled state, from which the array is taken, so chumpy (which
does not install on current Python/numpy) is never imported. Only numpy, scipy.sparse and chumpy
classes are allowed; anything else in the file is refused.

**Left-hand shape directions.** The official ``MANO_LEFT.pkl`` is the right model mirrored in x
(``x -> -x``: template, joints, faces reversed, the y and z components of the axis-angle mean pose
and PCA basis negated), except ``shapedirs``, which it holds unmirrored: its x row has the wrong
sign, so a left hand's shape blend shapes are not the mirror of the right's. The defect is
documented in the smplx repository (https://github.com/vchoutas/smplx/issues/48) and fixed the same
way in the DexYCB toolkit: ``shapedirs[:, 0, :]`` is negated for the left model.
:func:`load_mano_pickle` applies that correction when the file is a left hand; the side is read from
the geometry (:func:`detect_mano_side`), never from the file name.

MANO is distributed by the Max Planck Institute under its own licence after registration at
https://mano.is.tue.mpg.de ; hoikit neither ships nor downloads it.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np

__all__ = ["load_mano_pickle", "detect_mano_side", "MANO_TIP_VERTEX_IDS", "MANOFormatError"]

#: Fingertip vertices of the official MANO mesh (thumb, index, middle, ring, little), as smplx uses.
MANO_TIP_VERTEX_IDS = (744, 320, 443, 554, 671)

_WHERE = "Obtain the official file from https://mano.is.tue.mpg.de (registration required; 'Models & Code')."


class MANOFormatError(ValueError):
    """A MANO file is missing a key or holds an array of the wrong shape."""


class _ChumpyStandIn:
    """Takes the place of any chumpy class during unpickling and keeps its state."""

    def __init__(self, *args, **kwargs):
        self._args = args
        self._state = None

    def __setstate__(self, state):
        self._state = state

    def to_numpy(self) -> np.ndarray:
        state = self._state
        if isinstance(state, tuple):  # (dict, slotstate)
            state = {k: v for part in state if isinstance(part, dict) for k, v in part.items()}
        if isinstance(state, dict):
            for key in ("x", "r", "a"):
                if key in state:
                    return np.asarray(_to_array(state[key]), dtype=np.float64)
            arrays = [v for v in state.values() if isinstance(v, np.ndarray)]
            if len(arrays) == 1:
                return np.asarray(arrays[0], dtype=np.float64)
        raise MANOFormatError("a chumpy object in the MANO file holds no array ('x') that hoikit can read")


class _MANOUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        if module == "chumpy" or module.startswith("chumpy."):
            return type(name, (_ChumpyStandIn,), {})
        if module.startswith("scipy.sparse"):
            import scipy.sparse

            if hasattr(scipy.sparse, name):
                return getattr(scipy.sparse, name)
        if module.split(".")[0] == "numpy" or module in ("copy_reg", "copyreg", "__builtin__", "builtins", "_codecs"):
            if module in ("__builtin__", "builtins") and name not in ("object", "set", "frozenset", "tuple", "list", "dict", "int", "float", "complex", "bytes", "str", "bytearray", "slice"):
                raise pickle.UnpicklingError(f"refusing to load {module}.{name} from a MANO file")
            if module.startswith("numpy.core") and not hasattr(np, "core"):
                module = module.replace("numpy.core", "numpy._core")
            return super().find_class(module, name)
        if module.startswith("scipy"):
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refusing to load {module}.{name} from a MANO file")


def _to_array(x) -> np.ndarray:
    if isinstance(x, _ChumpyStandIn):
        return x.to_numpy()
    if hasattr(x, "toarray"):  # scipy sparse
        return np.asarray(x.toarray())
    return np.asarray(x)


#: MANO skeleton indices (see ``hoikit.hand.joints.SKELETON_NAMES``) used by :func:`detect_mano_side`.
_FINGER_CHAINS = {"index": (1, 2, 3), "middle": (4, 5, 6), "ring": (10, 11, 12), "little": (7, 8, 9)}
_THUMB = (13, 14, 15)


def _rodrigues(aa: np.ndarray) -> np.ndarray:
    t = float(np.linalg.norm(aa))
    if t < 1e-12:
        return np.eye(3)
    k = aa / t
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(t) * K + (1.0 - np.cos(t)) * (K @ K)


def detect_mano_side(joints: np.ndarray, parents, hands_mean: np.ndarray) -> tuple[str | None, str]:
    """Decide whether a MANO-layout model is a right or a left hand from its geometry alone.

    Handedness is a chirality: with ``f`` the direction from the wrist to the four finger MCPs,
    ``l`` the direction from the little MCP to the index MCP (towards the thumb) and ``p`` the
    direction the palm faces, ``det[f, l, p] = (f x l) . p`` is negative for a right hand and
    positive for a left one in any rotated frame, and a mirror flips it. ``p`` comes from two
    anatomical cues, each used only when it is clear:

    1. **curl**: the model's mean pose (``hands_mean``, a relaxed hand) flexes the four fingers
       towards the palm; ``p`` is the mean displacement of their distal joints under it (all four
       fingers must agree);
    2. **thumb**: the thumb's MCP and IP lie on the palm side of the plane of the wrist and the
       finger MCPs.

    The skeleton must look like a hand first (each finger's bones pointing away from the wrist,
    the MCPs ordered index, middle, ring, little across the palm); otherwise, or when the cues are
    both unclear or disagree, the side is undetermined.

    Args:
        joints: (16, 3) rest joints in MANO's skeleton order (``J_regressor @ v_template``).
        parents: (16,) the kinematic tree (MANO's).
        hands_mean: (45,) mean finger pose, axis-angle (15 joints x 3).

    Returns:
        ``(side, reason)``: side ``"right"``, ``"left"`` or None, and a sentence saying why.
    """
    J = np.asarray(joints, dtype=np.float64)
    f = J[[c[0] for c in _FINGER_CHAINS.values()]].mean(0) - J[0]
    size = float(np.linalg.norm(f))
    if not np.isfinite(J).all() or size < 1e-9:
        return None, "the skeleton is degenerate"
    f = f / size
    for name, chain in _FINGER_CHAINS.items():
        bones = np.diff(J[[0, *chain]], axis=0)
        if np.any(bones @ f <= 0.2 * np.linalg.norm(bones, axis=1)):
            return None, f"the {name} finger's bones do not point away from the wrist: not a hand-shaped skeleton"
    l = J[1] - J[7]
    l = l - (l @ f) * f
    if np.linalg.norm(l) < 1e-3 * size:
        return None, "the finger MCPs are not spread across the palm"
    l = l / np.linalg.norm(l)
    across = [float(J[c[0]] @ l) for c in _FINGER_CHAINS.values()]  # index, middle, ring, little
    if not across[0] > across[1] > across[2] > across[3]:
        return None, "the MCPs are not ordered index, middle, ring, little across the palm"
    n = np.cross(f, l)  # points away from the palm of a right hand, into the palm of a left one

    votes = {}
    # 1. curl of the mean pose: forward kinematics of the rest joints with hands_mean.
    R = [np.eye(3)] + [_rodrigues(np.asarray(hands_mean, dtype=np.float64)[3 * i:3 * i + 3]) for i in range(15)]
    G, P = [None] * 16, [None] * 16
    for j in range(16):
        p = int(parents[j])
        if p < 0:
            G[j], P[j] = R[j], J[j]
        else:
            G[j], P[j] = G[p] @ R[j], G[p] @ (J[j] - J[p]) + P[p]
    curl = np.array([(P[c[2]] - J[c[2]]) @ n for c in _FINGER_CHAINS.values()])
    if np.all(np.abs(curl) > 0.02 * size) and (np.all(curl > 0) or np.all(curl < 0)):
        votes["curl"] = "right" if curl[0] < 0 else "left"
    # 2. the thumb lies on the palm side.
    h = (J[list(_THUMB[1:])].mean(0) - J[0]) @ n
    if abs(h) > 0.05 * size:
        votes["thumb"] = "right" if h < 0 else "left"
    sides = set(votes.values())
    if len(sides) == 1:
        side = sides.pop()
        return side, f"{side} hand: " + " and ".join(f"the {k} cue" for k in votes) + " (palm direction against the thumb side)"
    if not sides:
        return None, "neither the mean pose's curl nor the thumb shows which side the palm faces"
    return None, f"the cues disagree: {votes}"


def load_mano_pickle(path: str | Path, fix_left_shapedirs: bool = True, side: str | None = None) -> dict[str, np.ndarray]:
    """Read a MANO pickle into the arrays :class:`hoikit.hand.HandModel` uses.

    Args:
        path: ``MANO_RIGHT.pkl`` or ``MANO_LEFT.pkl`` as distributed (or a Python-3 re-pickle).
        fix_left_shapedirs: negate the x row of ``shapedirs`` when the model is a left hand (the
            official ``MANO_LEFT.pkl``'s sign error, see the module docstring). Turn it off for a
            left file whose shape directions were already corrected.
        side: the side the caller expects (``"right"``/``"left"``) or None. The side detected from
            the geometry (:func:`detect_mano_side`) wins; ``side`` decides only when the geometry
            is inconclusive, and a contradiction is an error.

    Returns:
        dict with ``v_template (778, 3)``, ``faces (1538, 3)``, ``weights (778, 16)``,
        ``J_regressor (16, 778)`` (dense), ``shapedirs (778, 3, 10)``, ``posedirs (778, 3, 135)``,
        ``parents (16,)``, ``hands_mean (45,)``, ``hands_components (45, 45)``,
        ``tip_vertex_ids (5,)``, ``side`` (``"right"``, ``"left"`` or None when neither the
        geometry nor ``side`` tells), ``side_reason`` (how it was decided) and
        ``shapedirs_corrected`` (True when the left-hand correction was applied).

    Raises:
        FileNotFoundError: the file does not exist (the message says where to obtain it).
        MANOFormatError: a key is missing or an array has the wrong shape.
        ValueError: ``side`` contradicts the side detected from the geometry.
    """
    if side not in (None, "right", "left"):
        raise ValueError(f"side must be 'right', 'left' or None, got {side!r}")
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"MANO model file not found: {path}. {_WHERE}")
    try:
        with path.open("rb") as fh:
            raw = _MANOUnpickler(fh, encoding="latin1").load()
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError) as e:
        raise MANOFormatError(f"{path} is not a readable MANO pickle ({e}). {_WHERE}") from e
    if not isinstance(raw, dict):
        raise MANOFormatError(f"{path} holds a {type(raw).__name__}, expected the MANO dict. {_WHERE}")
    required = ("v_template", "f", "weights", "J_regressor", "shapedirs", "posedirs", "kintree_table", "hands_components", "hands_mean")
    missing = [k for k in required if k not in raw]
    if missing:
        raise MANOFormatError(f"{path} lacks the key(s) {missing} of the official MANO schema. {_WHERE}")
    a = {k: _to_array(raw[k]) for k in required}
    V = a["v_template"].shape[0] if a["v_template"].ndim == 2 else -1
    expect = {
        "v_template": (V, 3), "f": (None, 3), "weights": (V, 16), "J_regressor": (16, V),
        "shapedirs": (V, 3, None), "posedirs": (V, 3, 135), "kintree_table": (2, 16),
        "hands_components": (None, 45), "hands_mean": (45,),
    }
    for k, shp in expect.items():
        got = a[k].shape
        if len(got) != len(shp) or any(s is not None and s != g for s, g in zip(shp, got)) or V <= 0:
            want = "(" + ", ".join("N" if s is None else str(s) for s in shp) + ")"
            raise MANOFormatError(f"{path}: '{k}' has shape {got}, expected {want}. {_WHERE}")
    parents = a["kintree_table"][0].astype(np.int64)
    parents[parents > 15] = -1  # the root's parent is stored as 2**32 - 1
    parents[0] = -1
    tips = np.asarray(MANO_TIP_VERTEX_IDS if V == 778 else [int(np.argmax(a["v_template"][:, 0]))] * 5, dtype=np.int64)
    shapedirs = a["shapedirs"].astype(np.float64)
    detected, reason = detect_mano_side(a["J_regressor"] @ a["v_template"], parents, a["hands_mean"])
    if detected is not None and side is not None and detected != side:
        raise ValueError(f"{path} is a {detected} hand model ({reason}), but side={side!r} was asked for; "
                         f"pass side={detected!r} or the {side} model's file")
    if detected is None and side is not None:
        reason = f"given as side={side!r} ({reason})"
    eff = detected or side
    corrected = bool(eff == "left" and fix_left_shapedirs)
    if corrected:
        shapedirs = shapedirs.copy()
        shapedirs[:, 0, :] *= -1.0
    return {
        "v_template": a["v_template"].astype(np.float64),
        "faces": a["f"].astype(np.int64),
        "weights": a["weights"].astype(np.float64),
        "J_regressor": a["J_regressor"].astype(np.float64),
        "shapedirs": shapedirs,
        "posedirs": a["posedirs"].astype(np.float64),
        "parents": parents,
        "hands_mean": a["hands_mean"].astype(np.float64),
        "hands_components": a["hands_components"].astype(np.float64),
        "tip_vertex_ids": tips,
        "side": eff,
        "side_reason": reason,
        "shapedirs_corrected": corrected,
    }
