"""Dataset adapters: read the public hand(-object) datasets into hoikit's :class:`HOISample`.

Each adapter module documents the published format it reads (file names, layout, keys, units,
joint order, camera convention) and where that convention comes from, and the splits the papers
use. ``open_<name>(root, split, ...)`` returns a ``torch.utils.data.Dataset`` of single-view
:class:`HOISample` in hoikit's conventions (metres, OpenCV camera frame, hoikit joint order);
fields a dataset lacks are left ``None``. A wrong root, a missing file or a mismatched version
raises an error naming what was expected where. ``hoikit data convert --from <name>`` writes one
into hoikit's sharded store.

=========  ==========================================  ==========================================
name       dataset                                     splits (default first)
=========  ==========================================  ==========================================
obman      ObMan (Hasson et al. 2019)                  test, train, val (filtered, Sensors 2026)
dexycb     DexYCB (Chao et al. 2021)                   s0_test, s0_train, s0_val, s1-s3_*
ho3d       HO-3D v2 / v3 (Hampali et al. 2020)         evaluation, train
freihand   FreiHAND (Zimmermann et al. 2019)           evaluation, training
stb        STB (Zhang et al. 2017)                     test (B1), train (B2-B6)
rhd        RHD (Zimmermann & Brox 2017)                evaluation, training
do         Dexter+Object (Sridhar et al. 2016)         test (fingertips)
ed         EgoDexter (Mueller et al. 2017)             test (annotated fingertip subset)
=========  ==========================================  ==========================================
"""

from __future__ import annotations

from typing import Callable

from ._common import AdapterDataset, DatasetFormatError
from .conversion import AdapterMaker, convert
from .dexter_object import DexterObjectDataset, open_do
from .dexycb import DexYCBDataset, open_dexycb
from .ego_dexter import EgoDexterDataset, open_ed
from .freihand import FreiHANDDataset, open_freihand
from .ho3d import HO3DDataset, ho3d_submission, open_ho3d
from .obman import ObManDataset, open_obman
from .rhd import RHDDataset, open_rhd
from .stb import STBDataset, open_stb

__all__ = [
    "convert", "AdapterMaker",
    "ADAPTERS", "SPLITS", "PROTOCOL_OF", "open_dataset", "AdapterDataset", "DatasetFormatError",
    "open_obman", "open_dexycb", "open_ho3d", "open_freihand", "open_stb", "open_rhd", "open_do", "open_ed",
    "ObManDataset", "DexYCBDataset", "HO3DDataset", "FreiHANDDataset", "STBDataset", "RHDDataset",
    "DexterObjectDataset", "EgoDexterDataset", "ho3d_submission",
]

#: Every adapter: ``name -> open_<name>(root, split, **options)``.
ADAPTERS: dict[str, Callable[..., AdapterDataset]] = {
    "obman": open_obman, "dexycb": open_dexycb, "ho3d": open_ho3d, "freihand": open_freihand,
    "stb": open_stb, "rhd": open_rhd, "do": open_do, "ed": open_ed,
}

#: The splits each adapter accepts (the first is the default / benchmark split).
SPLITS: dict[str, tuple[str, ...]] = {
    "obman": ("test", "train", "val"),
    "dexycb": ("s0_test", "s0_train", "s0_val", "s1_train", "s1_val", "s1_test", "s2_train", "s2_val", "s2_test",
               "s3_train", "s3_val", "s3_test"),
    "ho3d": ("evaluation", "train"),
    "freihand": ("evaluation", "training"),
    "stb": ("test", "train"),
    "rhd": ("evaluation", "training"),
    "do": ("test",),
    "ed": ("test",),
}

#: The ``hoikit.metrics.protocols`` protocol each dataset's benchmark uses.
PROTOCOL_OF: dict[str, str] = {
    "obman": "obman", "dexycb": "dexycb", "ho3d": "ho3d", "freihand": "freihand", "stb": "stb", "rhd": "rhd",
    "do": "do", "ed": "ed",
}


def open_dataset(name: str, root, split: str | None = None, **options) -> AdapterDataset:
    """``ADAPTERS[name](root, split or its default, **options)`` with a clear error for unknown names."""
    if name not in ADAPTERS:
        raise ValueError(f"unknown dataset {name!r}; choose one of {sorted(ADAPTERS)}")
    return ADAPTERS[name](root, split or SPLITS[name][0], **options)
