"""Putting a denoised track together: the model's fit inside the action segment, the filter
outside it, gaps and outliers filled, and no seam between them.

The model knows what a body can do but misses its own goals by a few centimetres; a low-pass
filter removes the sensor's small white jitter better than that, but follows every flip, swap
and jump and can only guess across a gap. So the model decides which samples to trust and what
to put where none can be trusted, and the observation keeps the say where it is trusted:

1. Inside the segment, the residual (observation minus fit) is what the model could not
   explain. Its slow part is the model's own misfit (a goal missed by some centimetres); a
   flip, swap or jump is a sudden departure from it. A sample is an outlier when its residual
   is more than OUTLIER_M from the residual's running median (WINDOW frames) and the raw
   joint is as far from its own running median: the observation jumped and the model's
   motion does not explain the jump. (The raw test alone would flag fast, real motion; the
   residual test alone would flag every place a poor fit moves differently.)
   Outliers and missing samples are filled per joint: where the fit explained that joint's
   motion on the take's inliers (the residual's RMS departure from its running median below
   TRUST_M), by fit + the residual interpolated in time from the inliers around them (the
   model's shape, offset to meet the observation on either side of the gap); where it did
   not, by interpolating the inliers, as a filter would. A poor model so falls back to the
   filter instead of making things worse.
2. Outside the segment the model says nothing: the dataset's cleaning (swap and jump repair,
   gaps interpolated) stands in.
3. One zero-lag Butterworth pass over the whole assembled track removes the jitter and blends
   the parts, so nothing jumps where the segment begins or ends.
4. The body is rigid: the model's motion is bone directions on the take's own bone lengths
   (fit.py retargets it so), while the sensor's skeleton breathes, each joint sliding slowly
   along its bone (kinect.md's bone-length variation), which no low-pass removes. So the
   take's bone lengths (observe.py: the median over its valid frames) are imposed on the
   smoothed track: RIGID_PASSES passes over the bones from the root outwards, each setting
   one bone to its length by moving both ends equally along it (position-based projection:
   the least change of the two joints that restores the length).
"""

from __future__ import annotations

import numpy as np

from ..capture.skeleton import PARENTS, TOPOLOGICAL_ORDER
from .filters import ButterworthParams, butterworth, fill_missing
from .observe import Observation

OUTLIER_M = 0.08  # a residual this far from its running median is a gross error (a flip, a swap)
WINDOW = 13       # frames of that running median (0.43 s): a glitch of up to 6 frames is outvoted
TRUST_M = 0.02    # the fit's shape fills a joint's gaps when its residual wiggles less than this (RMS)
RIGID_PASSES = 10  # passes of the bone-length projection (every length within 0.5 mm after 10, measured)


def assemble(obs: Observation, fitted: np.ndarray, smoothing: ButterworthParams = ButterworthParams(),
             outlier_m: float = OUTLIER_M) -> tuple[np.ndarray, np.ndarray]:
    """The denoised track (F, 25, 3) camera space, and (F, 25) which samples were filled
    (not inliers of the observation). `fitted` (S, 25, 3) is the fit on the segment's frames."""
    rows = obs.segment.rows
    track = obs.cleaned.copy()
    filled = ~obs.valid.copy()
    seg_raw = obs.raw[rows]
    valid = obs.valid[rows]
    times = obs.times[rows]
    residual = np.where(valid[..., None], seg_raw - fitted, np.nan)
    shown = np.where(valid[..., None], seg_raw, np.nan)
    with np.errstate(invalid="ignore"):
        departure = np.linalg.norm(residual - running_median(residual, WINDOW), axis=-1)
        jump = np.linalg.norm(shown - running_median(shown, WINDOW), axis=-1)
    inlier = valid & ~((departure > outlier_m) & (jump > outlier_m))
    wiggle = np.sqrt(np.nanmean(np.where(inlier, departure, np.nan) ** 2, axis=0))  # (25,)
    trusted = np.nan_to_num(wiggle, nan=np.inf) < TRUST_M
    residual = np.where(inlier[..., None], residual, np.nan)
    residual = np.nan_to_num(fill_missing(residual, inlier, times))  # no inlier at all: the fit alone
    by_model = fitted + residual
    by_time = fill_missing(np.where(inlier[..., None], seg_raw, np.nan), inlier, times)
    by_time = np.where(np.isnan(by_time), by_model, by_time)
    fill = np.where(trusted[None, :, None], by_model, by_time)
    track[rows] = np.where(inlier[..., None], seg_raw, fill)
    filled[rows] = ~inlier
    everywhere = np.ones(track.shape[:2], bool)
    return rigid(butterworth(track, everywhere, obs.times, smoothing), obs.lengths), filled


def rigid(track: np.ndarray, lengths: np.ndarray, passes: int = RIGID_PASSES) -> np.ndarray:
    """The track (F, 25, 3) with every bone (joint, parent) projected to lengths[joint]: per
    pass, bones from the root outwards, both ends moved by half the length error along the
    bone. A bone of zero length in the track (both ends at one point) is left as it is."""
    x = np.array(track, np.float64, copy=True)
    for _ in range(passes):
        for j in TOPOLOGICAL_ORDER:
            p = PARENTS[j]
            if p < 0:
                continue
            v = x[:, j] - x[:, p]
            norm = np.linalg.norm(v, axis=-1, keepdims=True)
            ok = norm > 1e-9
            step = np.where(ok, 0.5 * (norm - lengths[j]) * v / np.where(ok, norm, 1.0), 0.0)
            x[:, j] -= step
            x[:, p] += step
    return x


def running_median(x: np.ndarray, window: int) -> np.ndarray:
    """The centred running median over time (axis 0) of x, ignoring NaN (NaN where a
    window holds none); the window shrinks at the ends."""
    import warnings

    half = window // 2
    padded = np.concatenate([np.full((half, *x.shape[1:]), np.nan), x, np.full((half, *x.shape[1:]), np.nan)])
    windows = np.lib.stride_tricks.sliding_window_view(padded, window, axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN windows
        return np.nanmedian(windows, axis=-1)


__all__ = ["assemble", "rigid", "running_median", "OUTLIER_M", "WINDOW", "TRUST_M", "RIGID_PASSES"]
