"""Putting a denoised track together: the model's fit inside the action segment, the filter
outside it, gaps and outliers filled, and no seam between them.

The model knows what a body can do but misses its own goals by a few centimetres; a low-pass
filter removes the sensor's small white jitter better than that, but follows every flip, swap
and jump and can only guess across a gap. So the model decides which samples to trust and what
to put where none can be trusted, and the observation keeps the say where it is trusted:

1. Inside the segment, a sample is an inlier when it is valid and within OUTLIER_M of the
   fitted motion. The residual (observation minus fit) is interpolated in time across the
   other samples, and they take fit + residual: the model's shape, shifted by the offset the
   observation shows on either side of the gap, so its own goal error does not show there.
2. Outside the segment the model says nothing: the dataset's cleaning (swap and jump repair,
   gaps interpolated) stands in.
3. One zero-lag Butterworth pass over the whole assembled track removes the jitter and blends
   the parts, so nothing jumps where the segment begins or ends.
"""

from __future__ import annotations

import numpy as np

from .filters import ButterworthParams, butterworth, fill_missing
from .observe import Observation

OUTLIER_M = 0.08  # a sample this far from the fit is treated as a gross error (a flip, a swap)


def assemble(obs: Observation, fitted: np.ndarray, smoothing: ButterworthParams = ButterworthParams(),
             outlier_m: float = OUTLIER_M) -> tuple[np.ndarray, np.ndarray]:
    """The denoised track (F, 25, 3) camera space, and (F, 25) which samples were filled
    (not inliers of the observation). `fitted` (S, 25, 3) is the fit on the segment's frames."""
    rows = obs.segment.rows
    track = obs.cleaned.copy()
    filled = ~obs.valid.copy()
    seg_raw = obs.raw[rows]
    with np.errstate(invalid="ignore"):
        dist = np.linalg.norm(seg_raw - fitted, axis=-1)
    inlier = obs.valid[rows] & (dist < outlier_m)
    residual = np.where(inlier[..., None], seg_raw - fitted, np.nan)
    residual = fill_missing(residual, inlier, obs.times[rows])
    residual = np.nan_to_num(residual)  # a joint with no inlier in the segment: the fit alone
    track[rows] = np.where(inlier[..., None], seg_raw, fitted + residual)
    filled[rows] = ~inlier
    everywhere = np.ones(track.shape[:2], bool)
    return butterworth(track, everywhere, obs.times, smoothing), filled


__all__ = ["assemble", "OUTLIER_M"]
