"""Reductions of per-sample loss terms over the samples that carry a label."""

from __future__ import annotations

from torch import Tensor

__all__ = ["masked_mean"]


def masked_mean(values: Tensor, mask: Tensor) -> Tensor:
    """Mean of ``values`` (B,) over the samples where ``mask`` (B,) is True.

    A sample outside the mask contributes exactly zero value and zero gradient; with an empty mask
    the result is 0 and still in the graph (so a batch without a label trains as usual).
    """
    m = mask.to(values.dtype)
    return (values * m).sum() / m.sum().clamp_min(1.0)
