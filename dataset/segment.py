"""The action segment of a labelled take and its resampling to the dataset's frame count: the
one rule that `reach build-dataset` applies to the sensor's joints and `reach evaluate` to a
simulated take's noise-free truth, so that the two line up frame by frame.

The segment is the label's (start, end) source frames, or the whole take, widened to hold the
pick and place frames; the joints are linearly interpolated on the take's own timestamps at
`frames` evenly spaced times from the segment's first to its last frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reach.core.frames import TICKS_PER_SECOND


def seconds_from_start(timestamps) -> np.ndarray:
    """Kinect RelativeTime ticks (100 ns) -> seconds since the take's first frame: what
    Take.times_s gives for a take file, for timestamps read from elsewhere (a truth file)."""
    ticks = np.asarray(timestamps)
    return (ticks - ticks[0]) / TICKS_PER_SECOND


def resample(times: np.ndarray, values: np.ndarray, t_new: np.ndarray) -> np.ndarray:
    """Linear interpolation of values (F, ...) sampled at increasing `times` onto `t_new`."""
    i = np.clip(np.searchsorted(times, t_new, side="right") - 1, 0, len(times) - 2)
    span = times[i + 1] - times[i]
    w = np.clip((t_new - times[i]) / np.where(span > 0, span, 1), 0, 1)
    w = w.reshape(-1, *([1] * (values.ndim - 1)))
    return values[i] * (1 - w) + values[i + 1] * w


@dataclass(frozen=True)
class Segment:
    """Where a take's action lies in its source frames and how it was resampled."""

    start: int               # first source frame of the segment
    end: int                 # last source frame (inclusive)
    times: np.ndarray        # (F,) the take's timestamps, seconds from its first frame
    frames: int              # resampled frame count

    @property
    def span_s(self) -> float:
        """The action's duration: from the segment's first to its last frame, seconds."""
        return float(self.times[self.end] - self.times[self.start])

    @property
    def source_frames(self) -> int:
        return self.end - self.start + 1

    @property
    def rows(self) -> slice:
        """The segment's source frames, for per-frame quantities (e.g. inferred joints)."""
        return slice(self.start, self.end + 1)

    def resampled_frame(self, source_frame: int) -> int:
        """The resampled frame nearest in time to a source frame (a label's pick or place)."""
        t = (self.times[source_frame] - self.times[self.start]) / self.span_s
        return int(np.clip(np.rint(t * (self.frames - 1)), 0, self.frames - 1))


def action_segment(times_s: np.ndarray, pick_frame: int, place_frame: int,
                   segment: tuple[int, int] | None, frames: int) -> Segment:
    """The labelled segment (or the whole take) widened to hold the pick and place frames."""
    n = len(times_s)
    start, end = segment if segment else (0, n - 1)
    start, end = max(0, min(start, pick_frame)), min(n - 1, max(end, place_frame))
    return Segment(int(start), int(end), np.asarray(times_s, np.float64), int(frames))


def segment_and_resample(times_s: np.ndarray, positions: np.ndarray, pick_frame: int, place_frame: int,
                         segment: tuple[int, int] | None, frames: int) -> tuple[np.ndarray, Segment]:
    """positions (F, 25, 3) on `times_s` -> (frames, 25, 3) over the action segment, and the
    segment (for the label frames' resampled positions and the action's duration)."""
    seg = action_segment(times_s, pick_frame, place_frame, segment, frames)
    t_new = np.linspace(seg.times[seg.start], seg.times[seg.end], frames)
    return resample(seg.times, positions, t_new), seg


__all__ = ["seconds_from_start", "resample", "Segment", "action_segment", "segment_and_resample"]
