"""Load the official MANO model files (``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl``) without chumpy.

The files are Python-2 pickles: numpy arrays, a ``scipy.sparse.csc_matrix`` joint regressor and
chumpy ``Ch`` objects (``shapedirs``, sometimes others). A restricted unpickler maps every chumpy
class to a stand-in that keeps the pickled state, from which the array is taken, so chumpy (which
does not install on current Python/numpy) is never imported. Only numpy, scipy.sparse and chumpy
classes are allowed; anything else in the file is refused.

MANO is distributed by the Max Planck Institute under its own licence after registration at
https://mano.is.tue.mpg.de ; hoikit neither ships nor downloads it.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np

__all__ = ["load_mano_pickle", "MANO_TIP_VERTEX_IDS", "MANOFormatError"]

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


def load_mano_pickle(path: str | Path) -> dict[str, np.ndarray]:
    """Read a MANO pickle into the arrays :class:`hoikit.hand.HandModel` uses.

    Args:
        path: ``MANO_RIGHT.pkl`` or ``MANO_LEFT.pkl`` as distributed (or a Python-3 re-pickle).

    Returns:
        dict with ``v_template (778, 3)``, ``faces (1538, 3)``, ``weights (778, 16)``,
        ``J_regressor (16, 778)`` (dense), ``shapedirs (778, 3, 10)``, ``posedirs (778, 3, 135)``,
        ``parents (16,)``, ``hands_mean (45,)``, ``hands_components (45, 45)``,
        ``tip_vertex_ids (5,)``.

    Raises:
        FileNotFoundError: the file does not exist (the message says where to obtain it).
        MANOFormatError: a key is missing or an array has the wrong shape.
    """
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
    return {
        "v_template": a["v_template"].astype(np.float64),
        "faces": a["f"].astype(np.int64),
        "weights": a["weights"].astype(np.float64),
        "J_regressor": a["J_regressor"].astype(np.float64),
        "shapedirs": a["shapedirs"].astype(np.float64),
        "posedirs": a["posedirs"].astype(np.float64),
        "parents": parents,
        "hands_mean": a["hands_mean"].astype(np.float64),
        "hands_components": a["hands_components"].astype(np.float64),
        "tip_vertex_ids": tips,
    }
