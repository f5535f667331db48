"""Paired comparisons of two methods scored on the same samples: is a difference real or noise?

Ablation tables at a small budget differ by amounts comparable to the sample-to-sample spread;
:func:`paired_difference` gives the mean per-sample difference with a percentile-bootstrap
confidence interval (Efron and Tibshirani, "An Introduction to the Bootstrap", 1993, ch. 13), so a
table can mark which differences exclude zero. :func:`compare_per_sample` does it for every score
two evaluations share, :func:`ablation_table` for several variants against one base model.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

__all__ = ["PairedDifference", "paired_difference", "per_sample_scores", "sample_mask", "ScoreComparison", "Comparison",
           "compare_per_sample", "AblationRow", "AblationTable", "ablation_table", "check_bootstrap",
           "MIN_RESAMPLES", "MAX_BOOTSTRAP_BYTES"]

#: Fewest bootstrap resamples: the percentile interval of fewer is too coarse to call a difference
#: real (one resample gives a zero-width interval at a single resampled mean).
MIN_RESAMPLES = 100
#: Most memory one bootstrap may take: its (resamples, pairs) draw of int64 indices and the float64
#: values they pick, 16 bytes per resample and pair.
MAX_BOOTSTRAP_BYTES = 4 * 2**30


def check_bootstrap(level: float, resamples: int, pairs: int = 0) -> None:
    """Check a bootstrap's ``level`` (in (0, 1)) and ``resamples`` (at least :data:`MIN_RESAMPLES`,
    and within :data:`MAX_BOOTSTRAP_BYTES` for ``pairs`` pairs); the messages name the
    ``hoikit eval compare / ablation`` options.

    Raises:
        ValueError: a level outside (0, 1) or not a number, too few resamples, or a draw too big.
    """
    if isinstance(level, bool) or not isinstance(level, (int, float, np.integer, np.floating)) or not 0.0 < level < 1.0:
        raise ValueError(f"--level {level}: the interval's coverage must lie in (0, 1); fix: e.g. --level 0.95")
    if isinstance(resamples, bool) or not isinstance(resamples, (int, np.integer)) or resamples < MIN_RESAMPLES:
        raise ValueError(f"--resamples {resamples}: too few bootstrap resamples for an interval; fix: use at least "
                         f"{MIN_RESAMPLES} (default 4000)")
    need = 16 * int(resamples) * int(pairs)
    if need > MAX_BOOTSTRAP_BYTES:
        most = MAX_BOOTSTRAP_BYTES // (16 * int(pairs))
        raise ValueError(f"--resamples {resamples}: the bootstrap of {pairs} pairs would need about "
                         f"{need / 2**30:.1f} GiB of memory (16 bytes per resample and pair); fix: use at most "
                         f"{most} here (default 4000)")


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
        return self.format(2)

    def format(self, decimals: int = 2) -> str:
        """``mean [lo, hi]`` with ``decimals`` decimals, the mean in Markdown bold when significant."""
        star = "**" if self.significant else ""
        d = decimals
        return f"{star}{self.mean:+.{d}f}{star} [{self.lo:+.{d}f}, {self.hi:+.{d}f}]"

    def decimals(self) -> int:
        """Decimals that show the interval's two ends apart: 2 for widths from 1, one more per decade below, at most 6."""
        width = self.hi - self.lo
        if not np.isfinite(width) or width <= 0:
            return 2
        return int(min(6, max(2, 1 - np.floor(np.log10(width)))))


def paired_difference(a: Any, b: Any, level: float = 0.95, resamples: int = 4000, seed: int = 0) -> PairedDifference:
    """Mean per-sample difference ``a - b`` with a percentile-bootstrap interval.

    Args:
        a, b: (N,) per-sample scores of two methods on the same N samples (e.g. mean joint error per
            image, mm). Pairs where either is NaN or inf are left out.
        level: coverage of the interval, in (0, 1).
        resamples: bootstrap resamples of the N pairs (at least :data:`MIN_RESAMPLES`).
        seed: seed of the resampling (same inputs and seed: same interval).

    Returns:
        :class:`PairedDifference`.

    Raises:
        ValueError: different lengths, not 1-D, fewer than 2 finite pairs, or a level or resamples
            that :func:`check_bootstrap` rejects.
    """
    x, y = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if x.ndim != 1 or x.shape != y.shape:
        raise ValueError(f"a and b must be 1-D per-sample scores of the same length, got shapes {x.shape} and {y.shape}")
    check_bootstrap(level, resamples)
    ok = np.isfinite(x) & np.isfinite(y)
    d = x[ok] - y[ok]
    if len(d) < 2:
        raise ValueError(f"need at least 2 pairs where both scores are finite, got {len(d)}")
    check_bootstrap(level, resamples, len(d))
    rng = np.random.default_rng(seed)
    means = d[rng.integers(0, len(d), size=(resamples, len(d)))].mean(1)
    lo, hi = np.percentile(means, [50 * (1 - level), 50 * (1 + level)])
    return PairedDifference(mean=float(d.mean()), lo=float(lo), hi=float(hi), n=int(len(d)), level=float(level))


def per_sample_scores(doc: Any) -> dict[str, list]:
    """Every per-sample score list of an ``hoikit eval ...`` ``metrics.json`` document, by name.

    A score list is a list of numbers (None for a sample without a value) found under a
    ``per_sample`` key at any depth; its name is its path without the ``metrics`` and
    ``per_sample`` steps, e.g. ``gcn/cd_hand_cm2`` (rgbd_recon: mesher / score) or
    ``init_mesh/mpjpe_mm`` (da_pose: variant / score).

    Args:
        doc: the parsed JSON document.

    Returns:
        ``{name: [N] list}`` in document order.
    """
    out: dict[str, list] = {}

    def numeric(v: Any) -> bool:
        return isinstance(v, list) and len(v) > 0 and all(x is None or (isinstance(x, (int, float)) and not isinstance(x, bool))
                                                           for x in v)

    def walk(x: Any, path: tuple[str, ...], inside: bool) -> None:
        if isinstance(x, dict):
            for k, v in x.items():
                walk(v, path + (str(k),), inside or k == "per_sample")
        elif inside and numeric(x):
            out["/".join(p for p in path if p not in ("metrics", "per_sample"))] = x

    walk(doc, (), False)
    return out


@dataclass(frozen=True)
class ScoreComparison:
    """One per-sample score of two evaluations on the same samples.

    Attributes:
        name: the score's name (:func:`per_sample_scores`).
        mean_a, mean_b: means of A and of B over the pairs used (both finite).
        diff: the paired difference A - B with its interval.
    """

    name: str
    mean_a: float
    mean_b: float
    diff: PairedDifference


@dataclass(frozen=True)
class Comparison:
    """Result of :func:`compare_per_sample`.

    Attributes:
        rows: one :class:`ScoreComparison` per score both documents hold with at least two
            samples where both are finite.
        identical: scores equal in A and B for every sample (properties of the samples, such as
            their occlusion, or a part both models share), left out of ``rows``.
        only_a, only_b: scores one document holds and the other lacks.
    """

    rows: list[ScoreComparison]
    identical: list[str] = field(default_factory=list)
    only_a: list[str] = field(default_factory=list)
    only_b: list[str] = field(default_factory=list)


_OPS = {">=": np.greater_equal, "<=": np.less_equal, ">": np.greater, "<": np.less, "==": np.equal}


def sample_mask(doc: Any, where: str) -> np.ndarray:
    """Which samples of an evaluation document satisfy ``where``, e.g. ``"occlusion>=0.6"``.

    Args:
        doc: a parsed ``metrics.json`` document.
        where: ``NAME OP VALUE`` with NAME a per-sample list of ``doc`` (:func:`per_sample_scores`),
            OP one of ``>= <= > < ==`` and VALUE a number. A sample without a value is left out.

    Returns:
        (N,) bool.

    Raises:
        ValueError: a malformed condition or an unknown name (the message lists the names).
    """
    for op in (">=", "<=", "==", ">", "<"):
        name, sep, value = where.partition(op)
        if sep:
            break
    else:
        raise ValueError(f"--where expects NAME OP VALUE with OP one of >= <= > < ==, got {where!r}")
    name, value = name.strip(), value.strip()
    scores = per_sample_scores(doc)
    if name not in scores:
        raise ValueError(f"--where: no per-sample list {name!r}; the document has {sorted(scores)}")
    try:
        v = float(value)
    except ValueError as e:
        raise ValueError(f"--where: {value!r} in {where!r} is not a number") from e
    x = np.array([np.nan if t is None else t for t in scores[name]], np.float64)
    return np.isfinite(x) & _OPS[op](x, v)


def _under(scores: dict[str, list], prefix: str) -> dict[str, list]:
    if not prefix:
        return scores
    p = prefix.rstrip("/") + "/"
    return {k[len(p):]: v for k, v in scores.items() if k.startswith(p)}


def compare_per_sample(a: Any, b: Any, keys: Sequence[str] = (), level: float = 0.95, resamples: int = 4000,
                       seed: int = 0, where: Sequence[str] = (), a_prefix: str = "", b_prefix: str = "") -> Comparison:
    """Paired differences A - B of every per-sample score two evaluation documents share.

    Args:
        a, b: parsed ``metrics.json`` documents of the same kind of evaluation, on the same samples
            in the same order (``hoikit eval da-pose`` / ``rgbd-recon`` with the same ``--data`` and
            ``--limit``).
        keys: keep only scores whose name contains one of these substrings (empty: all).
        level, resamples, seed: as :func:`paired_difference`.
        where: conditions on per-sample lists (:func:`sample_mask`, e.g. ``"occlusion>=0.6"``);
            only samples that satisfy all of them in both documents are compared.
        a_prefix, b_prefix: compare A's scores under ``a_prefix/`` with B's under ``b_prefix/``
            (named without the prefix), e.g. ``"sdf"`` and ``"gcn"``: one model's SDF meshes
            against another's GCN meshes. Empty: every score, by its full name.

    Returns:
        :class:`Comparison`.

    Raises:
        ValueError: no score in common (after ``keys``), a score with different sample counts,
            fewer than two samples satisfying ``where``, or a level or resamples that
            :func:`check_bootstrap` rejects.
    """
    check_bootstrap(level, resamples)
    sa, sb = _under(per_sample_scores(a), a_prefix), _under(per_sample_scores(b), b_prefix)
    pick = (lambda n: any(k in n for k in keys)) if keys else (lambda n: True)
    common = [n for n in sa if n in sb and pick(n)]
    check_bootstrap(level, resamples, max((min(len(sa[n]), len(sb[n])) for n in common), default=0))
    if not common:
        what = f" matching {list(keys)}" if keys else ""
        raise ValueError(f"the two documents share no per-sample score{what} (A has {sorted(sa)[:6]}, B has "
                         f"{sorted(sb)[:6]}); compare the metrics.json of two evaluations of the same kind")
    keep = None
    for w in where:
        m = sample_mask(a, w) & sample_mask(b, w)
        keep = m if keep is None else keep & m
    if keep is not None and keep.sum() < 2:
        raise ValueError(f"only {int(keep.sum())} sample(s) satisfy {list(where)}; loosen the condition")
    rows, identical = [], []
    for n in common:
        x = np.array([np.nan if v is None else v for v in sa[n]], np.float64)
        y = np.array([np.nan if v is None else v for v in sb[n]], np.float64)
        if x.shape != y.shape:
            raise ValueError(f"score {n!r} has {len(x)} samples in A and {len(y)} in B; evaluate both on the same "
                             "data with the same --limit")
        if keep is not None:
            if len(keep) != len(x):
                raise ValueError(f"score {n!r} has {len(x)} samples but the --where list has {len(keep)}")
            x, y = x[keep], y[keep]
        if np.array_equal(x, y, equal_nan=True):
            identical.append(n)
            continue
        ok = np.isfinite(x) & np.isfinite(y)
        if ok.sum() < 2:
            continue
        rows.append(ScoreComparison(n, float(x[ok].mean()), float(y[ok].mean()),
                                    paired_difference(x, y, level=level, resamples=resamples, seed=seed)))
    return Comparison(rows, identical, [n for n in sa if n not in sb and pick(n)], [n for n in sb if n not in sa and pick(n)])


@dataclass(frozen=True)
class AblationRow:
    """One variant of an :class:`AblationTable`.

    Attributes:
        name: the variant's name.
        cells: ``{score: variant - base}`` for every column; None where the variant lacks the score
            or has fewer than two samples where both values are finite.
    """

    name: str
    cells: dict[str, PairedDifference | None]


@dataclass(frozen=True)
class AblationTable:
    """Result of :func:`ablation_table`: every variant against one base model, score by score.

    Attributes:
        base: the base model's name.
        scores: the columns, in order.
        base_means: ``{score: mean}`` of the base over its own finite samples (those the
            ``where`` conditions keep).
        rows: one :class:`AblationRow` per variant, in the order given.
    """

    base: str
    scores: list[str]
    base_means: dict[str, float]
    rows: list[AblationRow]

    def markdown(self) -> str:
        """The table in Markdown: a row of the base's means, then ``mean [lo, hi]`` per variant,
        bold where the interval excludes 0, with one number of decimals per column
        (:meth:`PairedDifference.decimals` of the column's widest need); "–" for a missing cell."""
        dec = {s: max([c.decimals() for r in self.rows if (c := r.cells[s]) is not None] or [2]) for s in self.scores}
        lines = ["| variant | " + " | ".join(self.scores) + " |", "|---|" + "---|" * len(self.scores),
                 f"| {self.base} (means) | " + " | ".join(f"{self.base_means[s]:.{dec[s] + 1}f}" for s in self.scores) + " |"]
        for r in self.rows:
            cells = ["–" if (c := r.cells[s]) is None else c.format(dec[s]) for s in self.scores]
            lines.append(f"| {r.name} | " + " | ".join(cells) + " |")
        return "\n".join(lines)


def ablation_table(base: Any, variants: Sequence[tuple[str, Any]], keys: Sequence[str] = (), level: float = 0.95,
                   resamples: int = 4000, seed: int = 0, where: Sequence[str] = (), base_name: str = "base") -> AblationTable:
    """An ablation table: each variant's paired difference to one base model, for every shared score.

    The layout of the Sensors 2026 RGB-D paper's Tables 5-7, with an interval per cell: rows are variants, columns
    scores, each cell ``variant - base`` over the same samples (:func:`compare_per_sample` of the
    variant against the base).

    Args:
        base: the base model's parsed ``metrics.json`` (e.g. the full model).
        variants: ``(name, document)`` pairs, evaluated on the same samples as ``base``.
        keys: keep scores whose name contains one of these substrings; the columns follow the
            order of the first key each matches, then the base document's order. Empty: all.
        level, resamples, seed, where: as :func:`compare_per_sample`.
        base_name: the base row's name.

    Returns:
        :class:`AblationTable`. Columns are the base's scores (after ``keys``) that at least one
        variant holds, less those equal to the base's in every sample of every variant (sample
        properties such as the occlusion, not scores of the models).

    Raises:
        ValueError: no variant, or any error of :func:`compare_per_sample` (different sample
            counts, no shared score, too few samples for ``where``).
    """
    check_bootstrap(level, resamples)
    if not variants:
        raise ValueError("an ablation table needs at least one variant besides the base model")
    pick = (lambda n: any(k in n for k in keys)) if keys else (lambda n: True)
    names = [n for n in per_sample_scores(base) if pick(n)]
    if keys:
        names.sort(key=lambda n: next(i for i, k in enumerate(keys) if k in n))  # stable: document order within a key
    comps = []
    for name, doc in variants:
        try:
            comps.append((name, compare_per_sample(doc, base, keys, level, resamples, seed, where)))
        except ValueError as e:
            raise ValueError(f"variant {name!r} against the base (A = the variant, B = the base): {e}") from e
    differs = {r.name for _, c in comps for r in c.rows}
    scores = [n for n in names if n in differs]
    if not scores:
        raise ValueError("every shared score equals the base's in every sample of every variant; nothing to tabulate "
                         "(are the variants evaluations of other models?)")
    keep = None
    for w in where:
        m = sample_mask(base, w)
        keep = m if keep is None else keep & m
    base_scores = per_sample_scores(base)
    base_means = {}
    for s in scores:
        x = np.array([np.nan if v is None else v for v in base_scores[s]], np.float64)
        x = x[keep] if keep is not None else x
        base_means[s] = float(np.nanmean(x)) if np.isfinite(x).any() else float("nan")
    rows = []
    for name, c in comps:
        got = {r.name: r.diff for r in c.rows}
        cells: dict[str, PairedDifference | None] = {}
        for s in scores:
            if s in got:
                cells[s] = got[s]
            elif s in c.identical:
                x = np.array([np.nan if v is None else v for v in base_scores[s]], np.float64)
                x = x[keep] if keep is not None else x
                n = int(np.isfinite(x).sum())
                cells[s] = PairedDifference(0.0, 0.0, 0.0, n, float(level)) if n >= 2 else None
            else:
                cells[s] = None
        rows.append(AblationRow(name, cells))
    return AblationTable(base_name, scores, base_means, rows)
