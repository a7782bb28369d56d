"""The action segment and its resampling (reach.dataset.segment), on timestamps and motions
whose answers are known: a joint moving at constant velocity resamples to that line exactly."""

from __future__ import annotations

import numpy as np
import pytest

from reach.dataset.segment import seconds_from_start, segment_and_resample

TIMES = np.array([0.0, 0.1, 0.3, 0.4, 0.6, 1.0])  # uneven, as a sensor's frames arrive


def _linear(times):
    """(F, 25, 3): every joint at x = 2 t, y = 1 - t, z = 0.5."""
    p = np.zeros((len(times), 25, 3))
    p[..., 0], p[..., 1], p[..., 2] = 2 * times[:, None], 1 - times[:, None], 0.5
    return p


def test_ticks_become_seconds_from_the_first_frame():
    assert seconds_from_start([5_000_000, 15_000_000, 20_000_000]) == pytest.approx([0.0, 1.0, 1.5])


def test_the_label_segment_is_widened_to_hold_pick_and_place():
    # Labelled segment frames 2..3, pick at 1 and place at 4: the segment becomes 1..4.
    out, seg = segment_and_resample(TIMES, _linear(TIMES), 1, 4, (2, 3), frames=6)
    assert (seg.start, seg.end, seg.source_frames) == (1, 4, 4)
    assert seg.span_s == pytest.approx(0.5)
    t = np.linspace(0.1, 0.6, 6)
    np.testing.assert_allclose(out[:, 0, 0], 2 * t, atol=1e-12)
    np.testing.assert_allclose(out[:, 7, 1], 1 - t, atol=1e-12)
    # Source frame 3 (t = 0.4) lies 0.3 s into 0.5 s: resampled frame 0.6 x 5 = 3.
    assert seg.resampled_frame(3) == 3 and seg.resampled_frame(1) == 0 and seg.resampled_frame(4) == 5
    assert list(range(6))[seg.rows] == [1, 2, 3, 4]


def test_without_a_segment_the_whole_take_is_resampled():
    out, seg = segment_and_resample(TIMES, _linear(TIMES), 2, 3, None, frames=8)
    assert (seg.start, seg.end) == (0, 5) and seg.span_s == pytest.approx(1.0)
    np.testing.assert_allclose(out[:, 3, 0], 2 * np.linspace(0, 1, 8), atol=1e-12)
