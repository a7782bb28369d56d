"""core/goals.py: goal pairs that carry their frame (camera or body)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from reach.core.bodyframe import BodyFrame
from reach.core.errors import GoalError
from reach.core.goals import GoalPair, Goals


def test_batches_keep_pick_then_place_and_their_frame():
    a = np.array([[0.1, 0.2, 0.3, 0.4, 0.5, 0.6], [-1.0, -2.0, -3.0, 1.0, 2.0, 3.0]])
    goals = Goals.from_array(a, "body")
    assert goals.frame == "body" and len(goals) == 2
    np.testing.assert_array_equal(goals.pick, [[0.1, 0.2, 0.3], [-1.0, -2.0, -3.0]])
    np.testing.assert_array_equal(goals.place, [[0.4, 0.5, 0.6], [1.0, 2.0, 3.0]])
    np.testing.assert_array_equal(goals.as_array(), a)
    pair = goals[1]
    assert isinstance(pair, GoalPair) and pair.frame == "body"
    np.testing.assert_array_equal(pair.as_array(), a[1])
    np.testing.assert_array_equal(goals.repeat(3).as_array(), np.repeat(a, 3, 0))
    np.testing.assert_array_equal(Goals.of([goals[0], goals[1]]).as_array(), a)
    with pytest.raises(GoalError, match="one frame"):
        Goals.of([goals[0], GoalPair([0, 0, 1], [0, 0, 2], "camera")])


def test_goals_are_frozen_and_their_arrays_read_only():
    source = np.array([0.1, 0.2, 0.3])
    pair = GoalPair(source, [0.0, 0.0, 1.0], "camera")
    source[0] = 9.0  # a copy was taken
    assert pair.pick[0] == 0.1
    with pytest.raises(ValueError):
        pair.pick[0] = 1.0
    with pytest.raises(AttributeError):
        pair.frame = "body"


@pytest.mark.parametrize("bad, match", [
    (np.nan, "finite"), (np.inf, "finite"), (11.0, "within"), ("x", "numbers"),
])
def test_non_finite_or_far_goals_are_refused(bad, match):
    a = np.zeros((2, 6))
    a[1, 4] = bad if not isinstance(bad, str) else 0.0
    if isinstance(bad, str):
        with pytest.raises(GoalError, match=match):
            GoalPair(["x", 0, 0], [0, 0, 0], "body")
        return
    with pytest.raises(GoalError, match=match):
        Goals.from_array(a, "body")
    with pytest.raises(GoalError, match=match):
        GoalPair([0, 0, 0], a[1, 3:], "camera")


def test_shapes_and_frames_are_checked():
    with pytest.raises(GoalError, match=r"\(n, 6\)"):
        Goals.from_array(np.zeros((2, 5)), "body")
    with pytest.raises(GoalError, match="shape"):
        GoalPair([0, 0], [0, 0, 0], "body")
    with pytest.raises(GoalError, match="shape"):
        Goals(np.zeros((2, 3)), np.zeros((3, 3)), "body")
    with pytest.raises(GoalError, match="frame must be one of camera, body"):
        GoalPair([0, 0, 0], [0, 0, 0], "world")
    goals = Goals.from_array(np.zeros((1, 6)), "camera")
    with pytest.raises(GoalError, match="must be in body space, got camera space"):
        goals.require("body")
    assert goals.require("camera") is goals


def test_converting_frames_goes_through_the_body_frame():
    """Level sensor, stance root at (0.2, -0.1, 2.5): a camera-space pick 0.4 m right of and
    0.3 m above the root is (0.4, 0.3, 0) in the body frame, and back."""
    frame = BodyFrame.of(SimpleNamespace(floor=np.tile([0.0, 1.0, 0.0, 1.1], (2, 1))), [0.2, -0.1, 2.5])
    camera = GoalPair([0.6, 0.2, 2.5], [0.2, -0.1, 2.0], "camera")
    body = camera.in_frame("body", frame)
    assert body.frame == "body"
    np.testing.assert_allclose(body.pick, [0.4, 0.3, 0.0], atol=1e-12)
    np.testing.assert_allclose(body.place, [0.0, 0.0, -0.5], atol=1e-12)
    back = Goals.of([body]).in_frame("camera", frame)
    np.testing.assert_allclose(back.as_array(), [camera.as_array()], atol=1e-12)
    same = camera.in_frame("camera")
    assert same.frame == "camera"
    np.testing.assert_array_equal(same.as_array(), camera.as_array())
    with pytest.raises(GoalError, match="body frame"):
        camera.in_frame("body")
