"""A pipeline's config dataclass rebuilt from the JSON dict a ``hoikit.train`` checkpoint stores
(shared by the pipelines' checkpoint loaders; not a pipeline itself)."""

from __future__ import annotations

import dataclasses
import typing
import warnings
from typing import Any, Mapping

__all__ = ["config_from_dict"]


def config_from_dict(cls: type, d: Mapping[str, Any]) -> Any:
    """``cls(**d)`` for the fields ``cls`` knows: JSON lists become tuples where the field is a tuple,
    ``_class`` is dropped, and fields this hoikit version does not know are ignored with a warning
    (a checkpoint written by a newer version still loads)."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names - {"_class"})
    if unknown:
        warnings.warn(f"checkpoint config fields unknown to this hoikit version ignored: {unknown}", stacklevel=3)
    kw = {k: tuple(v) if typing.get_origin(hints[k]) is tuple and isinstance(v, list) else v
          for k, v in d.items() if k in names}
    return cls(**kw)
