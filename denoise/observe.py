"""One take as the denoiser sees it: the actor's raw joints with a weight per sample, the
labelled action segment (dataset/segment.py's rule) and the dataset's body frame
(core/bodyframe.py), so a model's motion can be laid over the observation.

Weights follow the tracking state: tracked 1, inferred INFERRED_WEIGHT, not tracked or absent
0 (and joints where no body can be, capture/plausibility.py, 0 as cleaning treats them).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from reach.capture.actor import select_actor
from reach.capture.clean import CleanConfig, UnusableTake, clean_track
from reach.capture.plausibility import implausible_joints
from reach.capture.takefile import Take
from reach.core.bodyframe import BodyFrame
from reach.core.skeleton import INFERRED, NOT_TRACKED, PARENTS, bone_lengths, hand_point
from reach.dataset.segment import Segment, action_segment, segment_and_resample
from reach.denoise.filters import fill_missing
from reach.label.propose import AutoConfig, choose_hands
from reach.label.store import Label

# Inferred joints carry a usable, noisier position (docs/reference/kinect.md): a third of a tracked one's say.
INFERRED_WEIGHT = 0.3


@dataclass
class Observation:
    take: Take
    label: Label
    tracking_id: int
    raw: np.ndarray        # (F, 25, 3) float64, camera space, NaN where absent
    states: np.ndarray     # (F, 25) int8
    present: np.ndarray    # (F,) bool
    valid: np.ndarray      # (F, 25) bool: a usable sample (tracked or inferred, plausible)
    inferred: np.ndarray   # (F, 25) bool
    weights: np.ndarray    # (F, 25) float
    cleaned: np.ndarray    # (F, 25, 3) the dataset's cleaning of the track (swaps, jumps, gaps)
    times: np.ndarray      # (F,) seconds from the first frame
    segment: Segment
    frame: BodyFrame       # the body frame: its origin is the root at the segment's first frame
    pick: np.ndarray       # (3,) body frame
    place: np.ndarray      # (3,)
    hands: str
    lengths: np.ndarray    # (25,) the take's own bone lengths (median over valid frames)
    goal_warnings: list = field(default_factory=list)  # goals outside the model's training range


def observe(take: Take, label: Label, frames: int, mask: tuple[int, int] | None = None) -> Observation:
    """The take's observation for a model of `frames` frames. `mask` (first, last source
    frame, inclusive) blanks those frames on purpose (in-painting tests): they are weighted 0
    and left out of the cleaning's input as if the body had been absent.

    Raises UnusableTake when the take or label cannot be used."""
    n = take.n_frames
    if n < 2:
        raise UnusableTake("fewer than 2 frames recorded")
    if not label.usable:
        raise UnusableTake(f"no usable label ({label.status}); label it first (reach label auto)")
    pf, qf = label.pick_frame, label.place_frame
    if not 0 <= pf < qf < n:
        raise UnusableTake(f"label frames {pf}, {qf} do not fit the take's {n} frames")
    times = take.times_s
    if np.any(np.diff(times) <= 0):
        raise UnusableTake("timestamps do not increase")
    tid = select_actor(take)
    if tid is None:
        raise UnusableTake("no body tracked in any frame")
    raw, states, _, present = take.track(tid)
    raw = raw.astype(np.float64)
    if mask is not None:
        lo, hi = max(0, mask[0]), min(n - 1, mask[1])
        present = present.copy()
        present[lo:hi + 1] = False
        raw[lo:hi + 1] = np.nan
        states = states.copy()
        states[lo:hi + 1] = NOT_TRACKED
    plausible = ~implausible_joints(raw, states)
    valid = present[:, None] & (states != NOT_TRACKED) & plausible & np.isfinite(raw).all(-1)
    inferred = valid & (states == INFERRED)
    weights = np.where(valid, np.where(inferred, INFERRED_WEIGHT, 1.0), 0.0)
    cleaned = _cleaned(take, tid, raw, states, present, valid, times)
    seg = action_segment(times, pf, qf, label.segment, frames)
    resampled, _ = segment_and_resample(times, cleaned, pf, qf, label.segment, frames)
    frame = BodyFrame.of(take, resampled[0, 0])
    hands = label.hands
    if not hands:
        track = clean_track(take)
        hands, _ = choose_hands(track, times, AutoConfig())
    body_clean = frame.to_body(cleaned)
    pick = frame.to_body(label.pick) if label.pick else hand_point(body_clean[pf], hands)
    place = frame.to_body(label.place) if label.place else hand_point(body_clean[qf], hands)
    lengths = _take_lengths(raw, valid, cleaned)
    return Observation(take, label, tid, raw, states, present, valid, inferred, weights, cleaned, times,
                       seg, frame, np.asarray(pick), np.asarray(place), hands, lengths)


def _cleaned(take, tid, raw, states, present, valid, times) -> np.ndarray:
    """The dataset's cleaning (swap and jump repair, gaps filled) of the (possibly masked)
    track; falls back to gap filling alone when cleaning refuses the take."""
    try:
        masked = _with_track(take, tid, raw, states, present)
        return clean_track(
            masked,
            tracking_id=tid,
            config=CleanConfig(max_missing_fraction=0.95, max_jump_fraction=0.95, max_swapped_fraction=0.95),
        ).positions
    except UnusableTake:
        return fill_missing(raw, valid, times)


def _with_track(take: Take, tid: int, raw, states, present) -> Take:
    """A copy of the take holding only the actor's (masked) rows."""
    from dataclasses import replace
    rows = np.flatnonzero(present)
    return replace(take, row_frame=rows.astype(np.int32), tracking_id=np.full(len(rows), tid, np.int64),
                   joints=np.nan_to_num(raw[rows]).astype(np.float32), states=states[rows],
                   hands=np.zeros((len(rows), 4), np.int8))


def _take_lengths(raw, valid, cleaned) -> np.ndarray:
    """Median bone lengths over frames where both ends of a bone are valid (the cleaned
    track's where none are)."""
    parents = np.array([max(p, 0) for p in PARENTS])
    lengths = bone_lengths(raw)
    both = valid & valid[:, parents]
    out = np.median(bone_lengths(cleaned), axis=0)
    for j in range(1, len(parents)):
        if both[:, j].sum() >= 3:
            out[j] = np.median(lengths[both[:, j], j])
    out[0] = 0.0
    return out


__all__ = ["Observation", "observe", "INFERRED_WEIGHT"]
