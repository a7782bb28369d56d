"""Putting a denoised track together: the model's fit inside the action segment, the filter
outside it, gaps and outliers filled, and no seam between them.

The model knows what a body can do but misses its own goals by a few centimetres; a low-pass
filter removes the sensor's small white jitter better than that, but follows every flip, swap
and jump and can only guess across a gap. So the model decides which samples to trust and what
to put where none can be trusted, and the observation keeps the say where it is trusted:

1. Inside the segment, the residual (observation minus fit) is what the model could not
   explain. Its slow part is the model's own misfit (a goal missed by some centimetres); a
   flip, swap or jump is a sudden departure from it. Per sample, the residual's departure
   from its running median (WINDOW frames) and the raw joint's departure from its own:
   - where the fit explains the joint's motion around the sample (the departure's running
     median below TRUST_M), the residual's departure alone decides: the model knows where
     the joint should be, even while it moves fast;
   - elsewhere both must exceed the threshold: the observation jumped and the model's motion
     does not explain the jump (the raw test alone flags fast, turning motion; the residual
     test alone, every place a poor fit moves differently).
   A sample is an outlier when that departure exceeds OUTLIER_M (the dataset cleaning's jump
   threshold, capture/clean.py) and it is more than OUTLIER_M from what would replace it
   (below: else it was no gross error, and the observation stays).
   Outliers and missing samples are filled per joint: where the fit explained that joint's
   motion on the take's inliers (the residual's RMS departure from its running median below
   FILL_TRUST_M), by fit + the residual interpolated in time from the inliers around them (the
   model's shape, offset to meet the observation on either side of the gap); where it did
   not, by interpolating the inliers, as a filter would. A poor model so falls back to the
   filter instead of making things worse.
2. Outside the segment the model says nothing: the dataset's cleaning (swap and jump repair,
   gaps interpolated) stands in.
3. One zero-lag Butterworth pass over the whole assembled track removes the jitter and blends
   the parts, so nothing jumps where the segment begins or ends.
4. The body is rigid: the model's motion is bone directions on the take's own bone lengths
   (fit.py retargets it so), while the sensor's skeleton breathes, each joint sliding slowly
   along its bone (docs/reference/kinect.md's bone-length variation), which no low-pass removes. So the
   take's bone lengths (observe.py: the median over its valid frames) are imposed on the
   smoothed track: RIGID_PASSES passes over the bones from the root outwards, each setting
   one bone to its length by moving both ends equally along it (position-based projection:
   the least change of the two joints that restores the length).
docs/benchmarks/denoise.md has what each step does on a validation session.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reach.core.skeleton import PARENTS, TOPOLOGICAL_ORDER
from reach.denoise.filters import ButterworthParams, butterworth, fill_missing
from reach.denoise.observe import Observation

OUTLIER_M = 0.12  # a sample departing this far from the fit's and its own run is a gross error
WINDOW = 13       # frames of the running medians (0.43 s): a glitch of up to 6 frames is outvoted
TRUST_M = 0.02    # the fit explains a joint's motion where its residual departs less than this
FILL_TRUST_M = 0.05  # the fit's shape fills a joint's gaps where its residual wiggles less than this (RMS)
RIGID_PASSES = 10  # passes of the bone-length projection (every length within 0.5 mm after 10, measured)


@dataclass(frozen=True)
class AssembleParams:
    outlier_m: float = OUTLIER_M
    window: int = WINDOW
    trust_m: float = TRUST_M
    fill_trust_m: float = FILL_TRUST_M
    rigid_passes: int = RIGID_PASSES


def assemble(obs: Observation, fitted: np.ndarray, smoothing: ButterworthParams = ButterworthParams(),
             params: AssembleParams = AssembleParams()) -> tuple[np.ndarray, np.ndarray]:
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
        departure = np.nan_to_num(np.linalg.norm(residual - running_median(residual, params.window), axis=-1))
        jump = np.nan_to_num(np.linalg.norm(shown - running_median(shown, params.window), axis=-1))
    explained = running_median(np.where(valid, departure, np.nan)[..., None], params.window)[..., 0]
    explained = np.nan_to_num(explained, nan=np.inf) < params.trust_m
    score = np.where(explained, departure, np.minimum(departure, jump))
    inlier = valid & ~(score > params.outlier_m)
    wiggle = np.sqrt(np.nanmean(np.where(inlier, departure, np.nan) ** 2, axis=0))  # (25,)
    trusted = np.nan_to_num(wiggle, nan=np.inf) < params.fill_trust_m
    residual = np.where(inlier[..., None], residual, np.nan)
    residual = np.nan_to_num(fill_missing(residual, inlier, times))  # no inlier at all: the fit alone
    by_model = fitted + residual
    by_time = fill_missing(np.where(inlier[..., None], seg_raw, np.nan), inlier, times)
    by_time = np.where(np.isnan(by_time), by_model, by_time)
    fill = np.where(trusted[None, :, None], by_model, by_time)
    # An outlier as near its fill as the threshold was no gross error: the observation stays.
    inlier |= valid & (np.linalg.norm(np.nan_to_num(seg_raw) - fill, axis=-1) <= params.outlier_m)
    track[rows] = np.where(inlier[..., None], seg_raw, fill)
    filled[rows] = ~inlier
    everywhere = np.ones(track.shape[:2], bool)
    return rigid(butterworth(track, everywhere, obs.times, smoothing), obs.lengths, params.rigid_passes), filled


def rigid(track: np.ndarray, lengths: np.ndarray, passes: int = RIGID_PASSES) -> np.ndarray:
    """The track (F, 25, 3) with every bone (joint, parent) projected to lengths[joint]: per
    pass, bones from the root outwards, both ends moved by half the length error along the
    bone. A bone of zero length in the track (both ends at one point) is left as it is."""
    x = np.ascontiguousarray(np.transpose(np.asarray(track, np.float64), (1, 2, 0)))  # (25, 3, F)
    bones = [(j, PARENTS[j], float(lengths[j])) for j in TOPOLOGICAL_ORDER if PARENTS[j] >= 0]
    for _ in range(passes):
        for j, p, length in bones:
            v = x[j] - x[p]
            norm = np.sqrt((v * v).sum(0))
            ok = norm > 1e-9
            step = v * np.where(ok, 0.5 * (norm - length) / np.where(ok, norm, 1.0), 0.0)
            x[j] -= step
            x[p] += step
    return np.transpose(x, (2, 0, 1)).copy()


def running_median(x: np.ndarray, window: int) -> np.ndarray:
    """The centred running median over time (axis 0) of x, ignoring NaN (NaN where a
    window holds none); the window shrinks at the ends."""
    half = window // 2
    padded = np.concatenate([np.full((half, *x.shape[1:]), np.nan), x, np.full((half, *x.shape[1:]), np.nan)])
    windows = np.sort(np.lib.stride_tricks.sliding_window_view(padded, window, axis=0), axis=-1)  # NaN last
    count = np.isfinite(windows).sum(-1)
    lo = np.take_along_axis(windows, np.maximum((count - 1) // 2, 0)[..., None], -1)[..., 0]
    hi = np.take_along_axis(windows, np.maximum(count // 2, 0)[..., None], -1)[..., 0]
    return np.where(count > 0, 0.5 * (lo + hi), np.nan)


__all__ = ["assemble", "AssembleParams", "rigid", "running_median", "OUTLIER_M", "WINDOW", "TRUST_M",
           "FILL_TRUST_M", "RIGID_PASSES"]

