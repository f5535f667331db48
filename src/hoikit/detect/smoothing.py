"""Causal smoothing of live keypoints: the 1€ filter (Casiez, Roussel and Vogel, CHI 2012).

The 1€ filter is a first-order low-pass filter whose cut-off frequency rises with the signal's
speed: slow motion is smoothed hard (little jitter), fast motion passes with little lag. Per sample
``i`` at time ``t_i`` (seconds), with ``T_e = t_i - t_{i-1}``:

* smoothing factor of a cut-off ``f_c`` (Hz): ``alpha(f_c) = 1 / (1 + tau / T_e)``,
  ``tau = 1 / (2 pi f_c)`` (the paper's Eq. 2, the discrete form of an RC low-pass);
* derivative: ``dx_i = (x_i - x_hat_{i-1}) / T_e``, against the previous *filtered* value as in the
  paper's pseudocode and the authors' reference code, low-passed at the fixed ``d_cutoff``:
  ``dx_hat_i = alpha(d_cutoff) dx_i + (1 - alpha(d_cutoff)) dx_hat_{i-1}``;
* adaptive cut-off: ``f_c = min_cutoff + beta |dx_hat_i|`` (Eq. 3);
* output: ``x_hat_i = alpha(f_c) x_i + (1 - alpha(f_c)) x_hat_{i-1}`` (Eq. 1).

The first sample passes unchanged (``x_hat_0 = x_0``, ``dx_hat_0 = 0``). Every element of an array
is filtered independently (its own derivative and cut-off), so one filter smooths ``(21, 2)``
keypoints, ``(2, 21, 3)`` joints of two hands or a ``(48,)`` pose vector alike. Timestamps may be
irregular (a variable frame rate): each step's ``T_e`` enters ``alpha``.

Tuning, as the paper suggests: set ``beta = 0`` and lower ``min_cutoff`` until the jitter of a still
hand is acceptable, then raise ``beta`` until fast motion no longer lags. ``beta`` has the unit of
1 / (signal unit), so its scale depends on whether the keypoints are pixels or metres.

The state is a small dataclass of numpy arrays (:class:`OneEuroState`); :func:`one_euro_step` is
the pure function, :class:`OneEuroFilter` a thin stateful wrapper for live use and
:func:`one_euro_filter` runs a whole recorded sequence.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, replace

import numpy as np

__all__ = ["OneEuroConfig", "OneEuroState", "OneEuroFilter", "one_euro_step", "one_euro_filter", "smoothing_factor"]


@dataclass(frozen=True)
class OneEuroConfig:
    """Parameters of the 1€ filter (Casiez et al., CHI 2012)."""

    min_cutoff: float = 1.0
    """Cut-off frequency at zero speed, Hz (> 0). Lower: less jitter, more lag when slow."""
    beta: float = 0.0
    """Speed coefficient, 1 / (signal unit) (>= 0): the cut-off grows by ``beta`` Hz per unit/s of
    filtered speed. 0 makes the filter a fixed first-order low-pass at ``min_cutoff``."""
    d_cutoff: float = 1.0
    """Cut-off frequency of the derivative's low-pass, Hz (> 0)."""

    def __post_init__(self) -> None:
        for name in ("min_cutoff", "d_cutoff", "beta"):
            v = getattr(self, name)
            ok = isinstance(v, numbers.Real) and math.isfinite(v) and (v >= 0 if name == "beta" else v > 0)
            if not ok:
                want = "a finite number >= 0" if name == "beta" else "a finite frequency > 0 Hz"
                raise ValueError(f"{name} must be {want}, got {v!r}")


@dataclass(frozen=True)
class OneEuroState:
    """State of the filter after a sample.

    Attributes:
        t: time of the last sample, seconds.
        x: (...) last filtered value ``x_hat``.
        dx: (...) last filtered derivative ``dx_hat``, signal unit per second.
    """

    t: float
    x: np.ndarray
    dx: np.ndarray


def smoothing_factor(te, cutoff):
    """``alpha = 1 / (1 + tau / T_e)`` with ``tau = 1 / (2 pi f_c)`` (Casiez et al. 2012, Eq. 2).

    Args:
        te: sampling period ``T_e``, seconds (scalar or array).
        cutoff: cut-off frequency ``f_c``, Hz (scalar or array, broadcast with ``te``).

    Returns:
        alpha in (0, 1), same broadcast shape.
    """
    tau = 1.0 / (2.0 * np.pi * np.asarray(cutoff, dtype=np.float64))
    return 1.0 / (1.0 + tau / np.asarray(te, dtype=np.float64))


def _as_sample(x) -> np.ndarray:
    if hasattr(x, "detach"):  # a torch tensor
        x = x.detach().cpu().numpy()
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"x must be a numeric array, got {type(x).__name__} ({e})") from e
    if not np.isfinite(a).all():
        bad = int((~np.isfinite(a)).sum())
        raise ValueError(f"x contains {bad} NaN or inf value(s); drop the frame or fill the missing keypoints before filtering")
    return a


def one_euro_step(state: OneEuroState | None, x, t: float, config: OneEuroConfig = OneEuroConfig()) -> tuple[np.ndarray, OneEuroState]:
    """One sample of the 1€ filter (pure: the input state is not modified).

    Args:
        state: the state after the previous sample, or None for the first sample.
        x: (...) the new sample (any shape, the same on every call), finite.
        t: its time, seconds, greater than ``state.t``.
        config: :class:`OneEuroConfig`.

    Returns:
        ``(x_hat (...) float64, new state)``.

    Raises:
        ValueError: NaN/inf in ``x``, a shape that differs from the state's, or a time that does
            not increase.
    """
    a = _as_sample(x)
    t = float(t)
    if not math.isfinite(t):
        raise ValueError(f"t must be a finite time in seconds, got {t}")
    if state is None:
        return a.copy(), OneEuroState(t=t, x=a.copy(), dx=np.zeros_like(a))
    if a.shape != state.x.shape:
        raise ValueError(f"x has shape {a.shape} but the filter holds shape {state.x.shape}; call reset() (or pass state=None) for a new signal")
    te = t - state.t
    if not te > 0:
        raise ValueError(f"timestamps must increase: got t={t} after t={state.t}; drop repeated frames or reset()")
    dx = (a - state.x) / te
    ad = smoothing_factor(te, config.d_cutoff)
    dx_hat = ad * dx + (1.0 - ad) * state.dx
    cutoff = config.min_cutoff + config.beta * np.abs(dx_hat)
    alpha = smoothing_factor(te, cutoff)
    x_hat = alpha * a + (1.0 - alpha) * state.x
    return x_hat, OneEuroState(t=t, x=x_hat.copy(), dx=dx_hat)


class OneEuroFilter:
    """Stateful 1€ filter (Casiez, Roussel and Vogel, CHI 2012) for live samples.

    Args:
        min_cutoff: cut-off at zero speed, Hz.
        beta: speed coefficient, 1 / (signal unit).
        d_cutoff: cut-off of the derivative, Hz.
        rate: nominal sample rate, Hz, used when a call gives no timestamp: sample ``n`` after a
            reset is then at ``t = n / rate`` s. None: every call must pass ``t``.

    Example::

        f = OneEuroFilter(min_cutoff=1.0, beta=0.05)
        for frame in frames:
            keypoints_smooth = f(keypoints_2d, t=frame.timestamp)   # (21, 2) in, (21, 2) out
    """

    def __init__(self, min_cutoff: float = 1.0, beta: float = 0.0, d_cutoff: float = 1.0, rate: float | None = None) -> None:
        self.config = OneEuroConfig(min_cutoff=min_cutoff, beta=beta, d_cutoff=d_cutoff)
        if rate is not None and not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"rate must be a sample rate > 0 Hz or None, got {rate!r}")
        self.rate = rate
        self.state: OneEuroState | None = None
        self._count = 0

    def __call__(self, x, t: float | None = None) -> np.ndarray:
        """Filter one sample ``x (...)`` taken at time ``t`` (seconds); returns ``x_hat (...)`` float64."""
        if t is None:
            if self.rate is None:
                raise ValueError("t is required (seconds) when the filter has no rate; pass t=... or build it with rate=fps")
            t = self._count / self.rate
        y, self.state = one_euro_step(self.state, x, t, self.config)
        self._count += 1
        return y

    def reset(self) -> None:
        """Forget the past: the next sample passes unchanged (e.g. when the tracked hand is lost)."""
        self.state = None
        self._count = 0

    def __repr__(self) -> str:
        c = self.config
        return f"OneEuroFilter(min_cutoff={c.min_cutoff}, beta={c.beta}, d_cutoff={c.d_cutoff}, rate={self.rate})"


def one_euro_filter(xs, timestamps=None, rate: float | None = None, config: OneEuroConfig | None = None, **params) -> np.ndarray:
    """Run the 1€ filter causally over a recorded sequence.

    Args:
        xs: (T, ...) samples, time first.
        timestamps: (T,) increasing times, seconds, or None to use ``rate``.
        rate: sample rate, Hz, when ``timestamps`` is None.
        config: :class:`OneEuroConfig`; or pass ``min_cutoff``, ``beta``, ``d_cutoff`` as keywords.

    Returns:
        (T, ...) float64 filtered samples; sample ``i`` depends on samples ``0..i`` only.
    """
    if config is None:
        config = OneEuroConfig(**params)
    elif params:
        config = replace(config, **params)
    a = _as_sample(xs)
    if a.ndim < 1 or a.shape[0] == 0:
        raise ValueError(f"xs must be (T, ...) with T >= 1, got shape {a.shape}")
    if timestamps is None:
        if rate is None or not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"pass timestamps (T,) in seconds or a rate > 0 Hz, got rate={rate!r}")
        ts = np.arange(a.shape[0], dtype=np.float64) / rate
    else:
        ts = np.asarray(timestamps, dtype=np.float64)
        if ts.shape != (a.shape[0],):
            raise ValueError(f"timestamps must be (T,) = ({a.shape[0]},), got shape {ts.shape}")
    out = np.empty_like(a)
    state = None
    for i in range(a.shape[0]):
        out[i], state = one_euro_step(state, a[i], ts[i], config)
    return out
