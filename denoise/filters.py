"""The joint filters labs use on Kinect v2 tracks, as baselines and as methods of their own.

Every filter takes a track on the take's own frames: positions (F, 25, 3) metres, `valid`
(F, 25) whether a sample may be used (tracked or inferred; False for not-tracked joints and
frames the body is absent), `inferred` (F, 25), and the timestamps in seconds. Missing samples
are filled first by linear interpolation on the timestamps (the nearest valid sample held
beyond the first and last), so each filter returns a complete track.

- holt: the Kinect SDK's double-exponential (Holt) smoothing, as Microsoft's "Skeletal Joint
  Smoothing White Paper" (M. Azimi, Microsoft Advanced Technology Group, 2012) gives it and the
  SDK's KinectJointFilter implements it: a jitter filter (moves smaller than the jitter radius
  are damped in proportion), Holt's level and trend smoothing, a prediction along the trend and
  a clamp so that the output never strays further than the maximum deviation radius from the
  raw position. Inferred joints get doubled radii, as in the SDK sample. Defaults are the SDK's
  published default set (NUI_TRANSFORM_SMOOTH_PARAMETERS: smoothing 0.5, correction 0.5,
  prediction 0.5, jitter radius 0.05 m, max deviation radius 0.04 m). It is causal, frame by
  frame, as the SDK runs it live; that is its lag.
- butterworth: the biomechanics habit (Winter, "Biomechanics and Motor Control of Human
  Movement"): a 2nd-order low-pass Butterworth run forward and backward (scipy.signal.butter +
  filtfilt), a 4th-order zero-lag filter overall, cut-off 6 Hz, on the track resampled to a
  uniform 30 Hz grid (Kinect rows are not evenly spaced) and back onto the frames.
- savgol: Savitzky-Golay smoothing (scipy.signal.savgol_filter), a 9-frame window (0.3 s at
  30 Hz) fitting cubics, on the same uniform grid: zero-lag, and polynomials up to the cubic
  pass unchanged.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from reach.core.checks import finite_number
from reach.core.errors import ReachError
from reach.core.skeleton import KINECT_FPS

GRID_FPS = KINECT_FPS  # the Kinect v2's nominal rate: the uniform grid butterworth and savgol run on
PAD_S = 2.0  # butterworth's padding each side, seconds


@dataclass(frozen=True)
class HoltParams:
    smoothing: float = 0.5
    correction: float = 0.5
    prediction: float = 0.5
    jitter_radius_m: float = 0.05
    max_deviation_radius_m: float = 0.04


@dataclass(frozen=True)
class ButterworthParams:
    cutoff_hz: float = 6.0
    order: int = 2  # per pass; run twice (forward, backward): 4th order, zero lag


@dataclass(frozen=True)
class SavgolParams:
    window: int = 9
    polyorder: int = 3


PARAMS = {"holt": HoltParams, "butterworth": ButterworthParams, "savgol": SavgolParams}


def fill_missing(positions: np.ndarray, valid: np.ndarray, times_s: np.ndarray) -> np.ndarray:
    """Positions (F, J, 3) with invalid samples linearly interpolated on the timestamps per
    joint (the nearest valid sample held at the ends). A joint never valid is left NaN."""
    out = np.array(positions, np.float64, copy=True)
    for j in range(out.shape[1]):
        ok = valid[:, j] & np.isfinite(out[:, j]).all(-1)
        if ok.all():
            continue
        if not ok.any():
            out[:, j] = np.nan
            continue
        for c in range(3):
            out[~ok, j, c] = np.interp(times_s[~ok], times_s[ok], out[ok, j, c])
    return out


def _on_grid(filled: np.ndarray, times_s: np.ndarray, fn) -> np.ndarray:
    """Apply `fn` (axis 0) to the track resampled on a uniform GRID_FPS grid, then back."""
    n = max(int(round((times_s[-1] - times_s[0]) * GRID_FPS)) + 1, 1)
    grid = times_s[0] + np.arange(n) / GRID_FPS
    flat = filled.reshape(len(filled), -1)
    on_grid = np.stack([np.interp(grid, times_s, flat[:, k]) for k in range(flat.shape[1])], 1)
    smoothed = fn(on_grid)
    back = np.stack([np.interp(times_s, grid, smoothed[:, k]) for k in range(flat.shape[1])], 1)
    return back.reshape(filled.shape)


def butterworth(positions, valid, times_s, params: ButterworthParams = ButterworthParams(), inferred=None):
    """Zero-lag low-pass (see the module docstring). Tracks too short for filtfilt's padding
    are returned filled but unfiltered."""
    from scipy.signal import butter, filtfilt

    filled = fill_missing(positions, valid, times_s)
    b, a = butter(params.order, params.cutoff_hz / (GRID_FPS / 2))

    def run(x):
        if len(x) <= 3 * max(len(a), len(b)):
            return x
        # Odd reflection (a ramp continues as a ramp) of up to PAD_S each side, long enough
        # for the start-up transient to die out; scipy's default (9 samples) leaves ~10 um.
        return filtfilt(b, a, x, axis=0, padlen=min(len(x) - 1, int(PAD_S * GRID_FPS)))

    return _finite_where_filled(_on_grid(filled, times_s, run), filled)


def savgol(positions, valid, times_s, params: SavgolParams = SavgolParams(), inferred=None):
    """Savitzky-Golay smoothing (see the module docstring)."""
    from scipy.signal import savgol_filter

    filled = fill_missing(positions, valid, times_s)

    def run(x):
        if len(x) < params.window:
            return x
        return savgol_filter(x, params.window, params.polyorder, axis=0, mode="interp")

    return _finite_where_filled(_on_grid(filled, times_s, run), filled)


def _finite_where_filled(out, filled):
    out[np.isnan(filled)] = np.nan
    return out


def holt(positions, valid, times_s, params: HoltParams = HoltParams(), inferred=None):
    """The SDK's double-exponential smoothing, frame by frame (see the module docstring).

    Per joint and frame, with raw x, previous filtered s and trend b (white paper, eqs. for
    the "double exponential smoothing" filter as the SDK implements it):
      jitter:   d = |x - s_prev|; x' = x * d/r + s_prev * (1 - d/r) when d <= r, else x
      level:    s = x' * (1 - smoothing) + (s_prev + b_prev) * smoothing
      trend:    b = (s - s_prev) * correction + b_prev * (1 - correction)
      predict:  p = s + b * prediction
      clamp:    if |p - x| > m: p = p * m/|p - x| + x * (1 - m/|p - x|)
    The first frame passes through; the second is the mean of the first two (the SDK's start).
    Missing samples are filled first (fill_missing), so the filter never resets.
    """
    x = fill_missing(positions, valid, times_s)
    f, j = x.shape[:2]
    scale = np.ones((f, j)) if inferred is None else np.where(inferred, 2.0, 1.0)
    jitter_r = params.jitter_radius_m * scale
    max_dev = params.max_deviation_radius_m * scale
    a, c, k = params.smoothing, params.correction, params.prediction
    out = np.empty_like(x)
    s_prev = x[0].copy()
    b_prev = np.zeros_like(x[0])
    out[0] = x[0]
    for t in range(1, f):
        raw = x[t]
        if t == 1:
            s = 0.5 * (raw + x[0])
            b = (s - s_prev) * c + b_prev * (1 - c)
        else:
            d = np.linalg.norm(raw - s_prev, axis=-1)
            r = jitter_r[t]
            w = np.where(d <= r, d / np.maximum(r, 1e-12), 1.0)[:, None]
            xj = raw * w + s_prev * (1 - w)
            s = xj * (1 - a) + (s_prev + b_prev) * a
            b = (s - s_prev) * c + b_prev * (1 - c)
        p = s + b * k
        dev = np.linalg.norm(p - raw, axis=-1)
        m = max_dev[t]
        over = dev > m
        ratio = np.where(over, m / np.maximum(dev, 1e-12), 1.0)[:, None]
        out[t] = p * ratio + raw * (1 - ratio)
        s_prev, b_prev = s, b
    return out


FILTERS = {"holt": holt, "butterworth": butterworth, "savgol": savgol}


def make_params(method: str, overrides: dict | None = None):
    """The method's parameters: its documented defaults with `overrides` (name -> value)."""
    cls = PARAMS[method]
    fields = asdict(cls())
    unknown = sorted(set(overrides or {}) - set(fields))
    if unknown:
        raise ReachError(f"{method} has no parameter {', '.join(unknown)} "
                         f"(its parameters: {', '.join(fields)})")
    params = cls(**{**fields, **(overrides or {})})
    _check(method, params)
    return params


def _check(method, p) -> None:
    if method == "holt":
        for name in ("smoothing", "correction", "prediction"):
            finite_number(getattr(p, name), f"holt {name}", low=0, high=1)
        finite_number(p.jitter_radius_m, "holt jitter_radius_m", low=0)
        finite_number(p.max_deviation_radius_m, "holt max_deviation_radius_m", low=0)
    elif method == "butterworth":
        finite_number(p.cutoff_hz, "butterworth cutoff_hz", low=0, high=GRID_FPS / 2, low_open=True)
        if p.cutoff_hz >= GRID_FPS / 2:
            raise ReachError(f"butterworth cutoff_hz must be below {GRID_FPS / 2:g} Hz (Nyquist)")
        if isinstance(p.order, bool) or int(p.order) != p.order or not 1 <= p.order <= MAX_BUTTERWORTH_ORDER:
            raise ReachError(f"butterworth order must be an integer from 1 to {MAX_BUTTERWORTH_ORDER}, "
                             f"got {p.order}")
        _check_butterworth_design(p)
    elif method == "savgol":
        if int(p.window) != p.window or p.window < 3 or p.window % 2 == 0 or p.window > MAX_SAVGOL_WINDOW:
            raise ReachError(f"savgol window must be an odd integer from 3 to {MAX_SAVGOL_WINDOW}, got {p.window}")
        if int(p.polyorder) != p.polyorder or not 0 <= p.polyorder < p.window:
            raise ReachError(f"savgol polyorder must be an integer below the window, got {p.polyorder}")
        _check_savgol_design(p)


# Beyond these the filters' designs are numerically meaningless (Butterworth in transfer-function
# form loses its poles to rounding; a huge window is seconds of cubic fitted as one).
MAX_BUTTERWORTH_ORDER = 8
MAX_SAVGOL_WINDOW = 301  # 10 s at 30 Hz


def _check_butterworth_design(p: ButterworthParams) -> None:
    """Refuse settings whose filter is singular or unstable in floating point (a cut-off so low
    that filtfilt's start-up system cannot be solved, say), naming the parameter, before any
    take is read: a low-pass Butterworth passes a constant unchanged, stably."""
    from scipy.linalg import LinAlgError  # scipy: only once a filter is chosen
    from scipy.signal import butter, lfilter_zi

    try:
        with np.errstate(all="ignore"):
            b, a = butter(int(p.order), p.cutoff_hz / (GRID_FPS / 2))
            zi = lfilter_zi(b, a)
            poles = np.abs(np.roots(a))
        usable = (np.isfinite(b).all() and np.isfinite(a).all() and np.isfinite(zi).all()
                  and (poles < 1 - 1e-9).all() and abs(b.sum() / a.sum() - 1) < 1e-6)
    except (LinAlgError, ValueError, OverflowError, ZeroDivisionError, FloatingPointError):
        usable = False
    if not usable:
        raise ReachError(f"butterworth cutoff_hz {p.cutoff_hz:g} with order {p.order} gives a singular or "
                         "unstable filter in floating point; raise cutoff_hz or lower order")


def _check_savgol_design(p: SavgolParams) -> None:
    """Refuse a window and polyorder whose least-squares fit cannot be computed (a polyorder
    near a large window overflows), naming the parameter: its coefficients must be finite and
    pass a constant unchanged."""
    from scipy.signal import savgol_coeffs  # scipy: only once a filter is chosen

    try:
        with np.errstate(all="ignore"):
            c = savgol_coeffs(int(p.window), int(p.polyorder))
        usable = np.isfinite(c).all() and abs(c.sum() - 1) < 1e-6
    except (ValueError, np.linalg.LinAlgError, OverflowError, FloatingPointError):
        usable = False
    if not usable:
        raise ReachError(f"savgol polyorder {p.polyorder} with window {p.window} gives a singular fit in "
                         "floating point; lower polyorder")


def apply(method: str, positions, valid, times_s, params=None, inferred=None) -> np.ndarray:
    """Run a filter by name with its parameters (defaults when None)."""
    params = params if params is not None else make_params(method)
    return FILTERS[method](positions, valid, times_s, params, inferred=inferred)


__all__ = ["HoltParams", "ButterworthParams", "SavgolParams", "FILTERS", "PARAMS", "fill_missing",
           "holt", "butterworth", "savgol", "make_params", "apply", "GRID_FPS"]
