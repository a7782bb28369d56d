"""The filters of reach denoise on signals with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from reach.denoise import filters
from reach.denoise.filters import HoltParams, fill_missing

FPS = 30.0


def track(values):
    """(F,) values -> a (F, 25, 3) track with every joint and axis following them."""
    v = np.asarray(values, float)
    return np.repeat(np.repeat(v[:, None, None], 25, 1), 3, 2)


def everything(f):
    return np.ones((f, 25), bool)


@pytest.mark.parametrize("method", ["holt", "butterworth", "savgol"])
def test_a_constant_stays_constant(method):
    x = track(np.full(90, 0.731))
    out = filters.apply(method, x, everything(90), np.arange(90) / FPS)
    np.testing.assert_allclose(out, 0.731, atol=1e-12)


@pytest.mark.parametrize("method", ["butterworth", "savgol"])
def test_a_ramp_passes_the_zero_lag_filters_unchanged(method):
    t = np.arange(120) / FPS
    x = track(0.2 + 0.5 * t)  # 0.5 m/s
    out = filters.apply(method, x, everything(120), t)
    np.testing.assert_allclose(out, x, atol=1e-9)


def test_a_ramp_settles_to_a_constant_offset_in_the_causal_holt_filter():
    """Holt's filter tracks a ramp's slope in its trend, so after its start-up the output
    keeps a constant offset from the input (a lag, or a lead where the prediction
    overshoots), never more than the max deviation radius (the SDK's clamp)."""
    t = np.arange(120) / FPS
    x = track(0.5 * t)
    out = filters.holt(x, everything(120), t, HoltParams())
    offset = x[60:, 0, 0] - out[60:, 0, 0]
    assert np.ptp(offset) < 1e-9
    assert abs(offset[0]) > 1e-4  # not zero-lag
    assert np.abs(x - out).max() <= 0.04 + 1e-12


def test_holt_step_response_is_the_white_papers():
    """A 1 mm step (inside the jitter radius) at frame 10 after a rest at 0, jitter and
    clamp off (radii 0 and huge), no prediction: the white paper's level and trend equations
    give, by hand, s10 = (1 - a) x = 0.5 mm, b10 = c (s10 - s9) = 0.25 mm,
    s11 = 0.5 x + 0.5 (s10 + b10) = 0.875 mm."""
    p = HoltParams(smoothing=0.5, correction=0.5, prediction=0.0, jitter_radius_m=0.0,
                   max_deviation_radius_m=1e9)
    x = track(np.r_[np.zeros(10), np.full(10, 0.001)])
    out = filters.holt(x, everything(20), np.arange(20) / FPS, p)
    assert out[9, 0, 0] == pytest.approx(0.0, abs=1e-15)
    assert out[10, 0, 0] == pytest.approx(0.0005)
    assert out[11, 0, 0] == pytest.approx(0.000875)


def test_holt_step_larger_than_the_max_deviation_is_followed_within_it():
    """A 20 cm step with the SDK defaults: the output never strays more than the max
    deviation radius (4 cm) from the raw position, so it is within 4 cm from the step on."""
    x = track(np.r_[np.zeros(10), np.full(20, 0.2)])
    out = filters.holt(x, everything(30), np.arange(30) / FPS)
    dist = np.linalg.norm(out[10:, 0] - x[10:, 0], axis=-1)  # the clamp is on the 3D distance
    assert np.all(dist <= 0.04 + 1e-12)
    assert dist[0] == pytest.approx(0.04)  # it binds at the step


def test_holt_jitter_radius_damps_small_moves():
    """A 1 cm move inside the 5 cm jitter radius is scaled by d / r = 0.2 before smoothing."""
    p = HoltParams(smoothing=0.0, correction=0.0, prediction=0.0, jitter_radius_m=0.05,
                   max_deviation_radius_m=1e9)
    x = track(np.r_[np.zeros(5), np.full(2, 0.01)])
    x[:, :, 1:] = 0  # a move along x only: d = 1 cm
    out = filters.holt(x, everything(7), np.arange(7) / FPS, p)
    assert out[5, 0, 0] == pytest.approx(0.01 * 0.2)


def test_missing_samples_are_filled_on_the_timestamps():
    t = np.array([0.0, 0.1, 0.2, 0.4])  # a dropped frame between 0.2 and 0.4
    x = track([0.0, 1.0, np.nan, 4.0])
    valid = everything(4)
    valid[2] = False
    out = fill_missing(x, valid, t)
    assert out[2, 0, 0] == pytest.approx(1.0 + 3.0 * (0.1 / 0.3))
    for method in ("holt", "butterworth", "savgol"):
        assert np.isfinite(filters.apply(method, x, valid, t)).all()


def test_butterworth_removes_jitter_above_its_cut_off():
    """A 12 Hz wobble (twice the 6 Hz cut-off) on a slow 0.5 Hz motion: the 4th-order zero-lag
    filter's gain there is 1 / (1 + 2^8)^0.5 per pass pair... measured against that bound."""
    t = np.arange(300) / FPS
    slow = 0.3 * np.sin(2 * np.pi * 0.5 * t)
    x = track(slow + 0.01 * np.sin(2 * np.pi * 12 * t))
    out = filters.butterworth(x, everything(300), t)
    resid = out[30:-30, 0, 0] - slow[30:-30]
    # 2nd order at 6 Hz, forward and backward: |H|^2 per pass = 1 / (1 + (12/6)^4) -> gain 1/17.
    assert np.abs(resid).max() < 0.01 / 17 * 1.5 + 1e-3


def test_bad_parameters_are_refused_in_one_line():
    from reach.core.errors import ReachError
    with pytest.raises(ReachError, match="cutoff_hz"):
        filters.make_params("butterworth", {"cutoff_hz": 20})
    with pytest.raises(ReachError, match="window"):
        filters.make_params("savgol", {"window": 8})
    with pytest.raises(ReachError, match="no parameter"):
        filters.make_params("holt", {"alpha": 0.3})
