"""The 1€ filter (Casiez, Roussel and Vogel, CHI 2012): analytic responses, jitter and lag."""

import math

import numpy as np
import pytest

from hoikit.detect import OneEuroConfig, OneEuroFilter, one_euro_filter, one_euro_step, smoothing_factor


def jitter(x):
    """Mean squared second difference along time (axis 0)."""
    return float(np.mean(np.diff(x, n=2, axis=0) ** 2))


def lag_frames(y, ref, max_lag=30):
    """Integer delay (frames) of ``y`` behind ``ref`` that minimises their mean squared difference."""
    errs = [np.mean((y[k:] - ref[: len(ref) - k]) ** 2) for k in range(max_lag)]
    return int(np.argmin(errs))


def test_smoothing_factor_is_the_papers_eq2():
    te, fc = 1 / 30, 1.0
    tau = 1 / (2 * math.pi * fc)
    assert smoothing_factor(te, fc) == pytest.approx(1 / (1 + tau / te), rel=1e-15)
    assert smoothing_factor(te, fc) == pytest.approx(2 * math.pi * fc * te / (2 * math.pi * fc * te + 1), rel=1e-15)


def test_constant_signal_passes_unchanged():
    x = np.full((50, 21, 3), 0.3172)
    for beta in (0.0, 5.0):
        y = one_euro_filter(x, rate=30, min_cutoff=0.5, beta=beta)
        assert np.allclose(y, x, rtol=0, atol=1e-15)


def test_step_response_is_the_first_order_exponential():
    """With beta = 0 the 1€ filter is the first-order low-pass: y_k = 1 - (1 - alpha)^k after a
    unit step, which tends to the RC response 1 - exp(-t / tau) as T_e / tau -> 0."""
    rate, fc = 1000.0, 1.0
    x = np.r_[0.0, np.ones(400)]
    y = one_euro_filter(x, rate=rate, min_cutoff=fc, beta=0.0, d_cutoff=7.0)
    alpha = smoothing_factor(1 / rate, fc)
    k = np.arange(len(x))
    assert np.allclose(y, 1 - (1 - alpha) ** k, rtol=0, atol=1e-13)
    tau = 1 / (2 * math.pi * fc)
    assert np.allclose(y, 1 - np.exp(-k / rate / tau), rtol=0, atol=2e-3)


def test_variable_frame_rate_uses_each_steps_period():
    ts = np.cumsum(np.r_[0.0, np.random.default_rng(0).uniform(0.01, 0.08, 40)])
    x = np.r_[0.0, np.ones(40)]
    y = one_euro_filter(x, timestamps=ts, min_cutoff=2.0, beta=0.0)
    expect = 1 - np.cumprod(np.r_[1.0, 1 - smoothing_factor(np.diff(ts), 2.0)])
    assert np.allclose(y, expect, rtol=0, atol=1e-14)
    # A regular clock given as timestamps equals the rate form.
    xs = np.random.default_rng(1).normal(size=(30, 4))
    assert np.array_equal(one_euro_filter(xs, timestamps=np.arange(30) / 30.0, beta=0.3),
                          one_euro_filter(xs, rate=30.0, beta=0.3))


def test_noisy_slow_sine_jitter_reduced_with_bounded_lag():
    rate, T = 30.0, 600
    t = np.arange(T) / rate
    clean = np.sin(2 * np.pi * 0.5 * t)
    noisy = clean + np.random.default_rng(3).normal(0, 0.05, T)
    y = one_euro_filter(noisy, rate=rate, min_cutoff=1.0, beta=0.0)
    factor = jitter(noisy) / jitter(y)
    assert factor > 30, factor  # measured: 67x
    # The lag is the first-order filter's phase delay at 0.5 Hz: -arg H / omega with
    # H = a / (1 - (1 - a) exp(-i omega T_e)): 4.3 frames (0.144 s) at 30 Hz.
    a = smoothing_factor(1 / rate, 1.0)
    w = 2 * np.pi * 0.5 / rate
    delay = -np.angle(a / (1 - (1 - a) * np.exp(-1j * w))) / w
    lag = lag_frames(y, clean)
    assert abs(lag - delay) <= 1, (lag, delay)
    # With a speed term the filter keeps part of the reduction and lags less.
    y2 = one_euro_filter(noisy, rate=rate, min_cutoff=1.0, beta=0.3)
    assert jitter(noisy) / jitter(y2) > 10  # measured: 15x
    assert lag_frames(y2, clean) < lag  # measured: 2 frames against 4


def test_fast_signal_lags_less_with_beta():
    rate = 60.0
    t = np.arange(240) / rate
    ramp = 0.5 * t  # 0.5 units per second
    err0 = ramp[-1] - one_euro_filter(ramp, rate=rate, min_cutoff=1.0, beta=0.0)[-1]
    err1 = ramp[-1] - one_euro_filter(ramp, rate=rate, min_cutoff=1.0, beta=10.0)[-1]
    # beta = 0: the first-order filter's steady ramp lag v * tau (discrete: v * T_e (1 - a) / a).
    a = smoothing_factor(1 / rate, 1.0)
    assert err0 == pytest.approx(0.5 * (1 / rate) * (1 - a) / a, rel=1e-6)
    assert 0 < err1 < 0.5 * err0
    fast = np.sin(2 * np.pi * 3.0 * t)
    l0 = lag_frames(one_euro_filter(fast, rate=rate, min_cutoff=1.0, beta=0.0), fast)
    l1 = lag_frames(one_euro_filter(fast, rate=rate, min_cutoff=1.0, beta=1.0), fast)
    assert l1 < l0


def test_elements_are_filtered_independently_and_deterministically():
    rng = np.random.default_rng(7)
    xs = np.cumsum(rng.normal(0, 0.01, (80, 2, 21, 3)), axis=0)
    y = one_euro_filter(xs, rate=30, min_cutoff=0.7, beta=4.0)
    one = one_euro_filter(xs[:, 1, 5, 2], rate=30, min_cutoff=0.7, beta=4.0)
    assert np.array_equal(y[:, 1, 5, 2], one)
    assert y.tobytes() == one_euro_filter(xs, rate=30, min_cutoff=0.7, beta=4.0).tobytes()
    f = OneEuroFilter(min_cutoff=0.7, beta=4.0, rate=30)
    assert np.array_equal(np.stack([f(x) for x in xs]), y)


def test_reset_and_purity():
    f = OneEuroFilter(rate=10)
    f(np.zeros(3))
    assert not np.array_equal(f(np.ones(3)), np.ones(3))
    f.reset()
    assert np.array_equal(f(np.ones(3)), np.ones(3))
    y0, s0 = one_euro_step(None, np.zeros(2), 0.0)
    y1, s1 = one_euro_step(s0, np.ones(2), 0.1)
    y0[:] = 5.0  # the returned arrays do not alias the state
    assert np.array_equal(s0.x, np.zeros(2)) and s0.t == 0.0
    assert np.array_equal(one_euro_step(s0, np.ones(2), 0.1)[0], y1)


def test_torch_input_is_accepted():
    torch = pytest.importorskip("torch")
    f = OneEuroFilter(rate=30)
    assert np.array_equal(f(torch.ones(21, 2)), np.ones((21, 2)))


@pytest.mark.parametrize("kw, match", [
    (dict(min_cutoff=0.0), "min_cutoff must be a finite frequency > 0"),
    (dict(d_cutoff=-1.0), "d_cutoff must be"),
    (dict(beta=-0.1), "beta must be a finite number >= 0"),
    (dict(beta=float("nan")), "beta must be"),
])
def test_bad_parameters(kw, match):
    with pytest.raises(ValueError, match=match):
        OneEuroConfig(**kw)
    with pytest.raises(ValueError, match=match):
        OneEuroFilter(**kw)


def test_bad_samples_and_times():
    f = OneEuroFilter()
    with pytest.raises(ValueError, match="t is required"):
        f(np.zeros(3))
    f(np.zeros(3), t=1.0)
    with pytest.raises(ValueError, match="timestamps must increase: got t=1.0 after t=1.0"):
        f(np.zeros(3), t=1.0)
    with pytest.raises(ValueError, match=r"shape \(4,\) but the filter holds shape \(3,\); call reset"):
        f(np.zeros(4), t=2.0)
    with pytest.raises(ValueError, match="1 NaN or inf"):
        f(np.array([0.0, np.nan, 0.0]), t=2.0)
    with pytest.raises(ValueError, match="rate must be"):
        OneEuroFilter(rate=0)
    with pytest.raises(ValueError, match="timestamps must be"):
        one_euro_filter(np.zeros((5, 2)), timestamps=np.arange(4.0))
    with pytest.raises(ValueError, match="pass timestamps"):
        one_euro_filter(np.zeros((5, 2)))
