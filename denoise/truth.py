"""Denoised tracks against the simulator's noise-free truth (takes/NNNN.truth.npz, the same
frames as the take: the simulator drops a frame from both). Truth is read here only, after
every method has run; no fit or filter sees it.

Per method, over the samples the sensor reported (tracked or inferred: the only ones raw has):
- error_mean_cm, error_p95_cm: distance to truth, pooled over samples; error_mean_cm_by_group
  over the joint groups of core/skeleton.py (spine_head, arms, hands, legs, feet);
- gross_error_fraction: frames with the body present where any such joint is > 10 cm off;
- jitter: docs/reference/kinect.md's measure (RMS distance from a centred 5-frame moving average, first and
  last 5 frames left out; mm, the median over joints), with the truth's own beside it;
- bone_length_cv: per bone the coefficient of variation of its length over a take, the mean
  over bones and takes (truth's is 0: the simulated body is rigid);
and, with gaps of 5, 10 and 20 frames masked inside the action segment (one per take, at a
seeded place), gap_error_median_cm: the median over takes of the mean error inside the gap.
"""

from __future__ import annotations

import numpy as np

from reach.core.skeleton import BONES, JOINT_GROUPS

GROSS_M = 0.10
GAP_LENGTHS = (5, 10, 20)
EDGE, WINDOW = 5, 5


def jitter_mm(track: np.ndarray) -> np.ndarray:
    """(25,) per joint RMS distance (mm) from the centred 5-frame moving average (NaN where
    no full window)."""
    f = len(track)
    out = np.full(track.shape[1], np.nan)
    if f < 2 * EDGE + 1:
        return out
    idx = np.arange(EDGE, f - EDGE)
    windows = np.stack([track[idx + k] for k in range(-(WINDOW // 2), WINDOW // 2 + 1)])
    mean = windows.mean(0)
    d2 = ((track[idx] - mean) ** 2).sum(-1)
    with np.errstate(invalid="ignore"):
        for j in range(track.shape[1]):
            ok = np.isfinite(d2[:, j])
            if ok.any():
                out[j] = np.sqrt(d2[ok, j].mean()) * 1000
    return out


def bone_cv(track: np.ndarray) -> float:
    vals = []
    for child, parent in BONES:
        length = np.linalg.norm(track[:, child] - track[:, parent], axis=-1)
        length = length[np.isfinite(length)]
        if len(length) >= 2 and length.mean() > 0:
            vals.append(length.std() / length.mean())
    return float(np.mean(vals)) if vals else float("nan")


class Tally:
    """Accumulates one method's figures over takes."""

    def __init__(self):
        self.errors, self.groups = [], {g: [] for g in JOINT_GROUPS}
        self.gross, self.frames = 0, 0
        self.jitter, self.truth_jitter, self.cv, self.gaps = [], [], [], {n: [] for n in GAP_LENGTHS}

    def add(self, track, truth, valid, present):
        d = np.linalg.norm(track - truth, axis=-1)
        self.errors.append(d[valid])
        for g, joints in JOINT_GROUPS.items():
            self.groups[g].append(d[:, list(joints)][valid[:, list(joints)]])
        masked = np.where(valid, d, 0.0)
        self.gross += int(((masked > GROSS_M).any(1) & present).sum())
        self.frames += int(present.sum())
        shown = np.where(valid[..., None], track, np.nan)
        self.jitter.append(jitter_mm(shown))
        self.truth_jitter.append(jitter_mm(np.where(valid[..., None], truth, np.nan)))
        self.cv.append(bone_cv(shown))

    def add_gap(self, length, track, truth, rows):
        self.gaps[length].append(float(np.linalg.norm(track[rows] - truth[rows], axis=-1).mean()))

    def figures(self) -> dict:
        e = np.concatenate(self.errors) * 100 if self.errors else np.zeros(0)

        def r(x, nd=3):
            return None if x is None or not np.isfinite(x) else round(float(x), nd)

        def med(arrays):
            a = np.concatenate(arrays) if arrays else np.zeros(0)
            a = a[np.isfinite(a)]
            return float(np.median(a)) if len(a) else None

        return {
            "error_mean_cm": r(e.mean() if len(e) else None),
            "error_p95_cm": r(np.percentile(e, 95) if len(e) else None),
            "error_mean_cm_by_group": {g: r(np.concatenate(v).mean() * 100 if v and sum(map(len, v)) else None)
                                       for g, v in self.groups.items()},
            "gross_error_fraction": r(self.gross / self.frames if self.frames else None, 5),
            "jitter": {"mm": r(med(self.jitter)), "truth_mm": r(med(self.truth_jitter))},
            "bone_length_cv": r(np.nanmean(self.cv) if self.cv else None, 5),
            "gap_error_median_cm": {str(n): r(np.median(v) * 100) if v else None for n, v in self.gaps.items()},
        }


def gap_rows(segment, length: int, rng: np.random.Generator) -> tuple[int, int] | None:
    """A seeded gap of `length` frames inside the segment (first, last), None if it does not fit."""
    lo, hi = segment.start + 1, segment.end - length
    if hi < lo:
        return None
    first = int(rng.integers(lo, hi + 1))
    return first, first + length - 1


__all__ = ["Tally", "jitter_mm", "bone_cv", "gap_rows", "GAP_LENGTHS", "GROSS_M"]
