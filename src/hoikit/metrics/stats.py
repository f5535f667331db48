"""Paired comparisons of two methods scored on the same samples: is a difference real or noise?

Ablation tables at a small budget differ by amounts comparable to the sample-to-sample spread;
:func:`paired_difference` gives the mean per-sample difference with a percentile-bootstrap
confidence interval (Efron and Tibshirani, "An Introduction to the Bootstrap", 1993, ch. 13), so a
table can mark which differences exclude zero.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["PairedDifference", "paired_difference"]


@dataclass(frozen=True)
class PairedDifference:
    """Mean of ``a - b`` over the paired samples and its bootstrap interval.

    Attributes:
        mean: mean difference (the unit of the inputs).
        lo, hi: the ``level`` percentile-bootstrap interval of the mean.
        n: number of pairs used (both values finite).
        level: the interval's coverage, e.g. 0.95.
    """

    mean: float
    lo: float
    hi: float
    n: int
    level: float

    @property
    def significant(self) -> bool:
        """The interval excludes 0."""
        return self.lo > 0 or self.hi < 0

    def __str__(self) -> str:
        star = "**" if self.significant else ""
        return f"{star}{self.mean:+.2f}{star} [{self.lo:+.2f}, {self.hi:+.2f}]"


def paired_difference(a: Any, b: Any, level: float = 0.95, resamples: int = 4000, seed: int = 0) -> PairedDifference:
    """Mean per-sample difference ``a - b`` with a percentile-bootstrap interval.

    Args:
        a, b: (N,) per-sample scores of two methods on the same N samples (e.g. mean joint error per
            image, mm). Pairs where either is NaN or inf are left out.
        level: coverage of the interval, in (0, 1).
        resamples: bootstrap resamples of the N pairs.
        seed: seed of the resampling (same inputs and seed: same interval).

    Returns:
        :class:`PairedDifference`.

    Raises:
        ValueError: different lengths, not 1-D, a level outside (0, 1), fewer than 2 finite pairs.
    """
    x, y = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if x.ndim != 1 or x.shape != y.shape:
        raise ValueError(f"a and b must be 1-D per-sample scores of the same length, got shapes {x.shape} and {y.shape}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level}")
    if resamples < 1:
        raise ValueError(f"resamples must be >= 1, got {resamples}")
    ok = np.isfinite(x) & np.isfinite(y)
    d = x[ok] - y[ok]
    if len(d) < 2:
        raise ValueError(f"need at least 2 pairs where both scores are finite, got {len(d)}")
    rng = np.random.default_rng(seed)
    means = d[rng.integers(0, len(d), size=(resamples, len(d)))].mean(1)
    lo, hi = np.percentile(means, [50 * (1 - level), 50 * (1 + level)])
    return PairedDifference(mean=float(d.mean()), lo=float(lo), hi=float(hi), n=int(len(d)), level=float(level))
