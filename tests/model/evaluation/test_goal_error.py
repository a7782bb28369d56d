"""One goal error: the training metric, the hard goal loss (and the soft loss it bounds) and
`reach evaluate` give the same errors and success on constructed motions with known answers.

The hands rest at a point 0.6 m from the pick goal and 0.3 m from the place goal, except at
the frames where the motion is made to touch a goal. The rule under test: the place counts
only on frames strictly after the pick frame.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from test_evaluate import FAST, write_dataset
from test_measures import rest_pose

from reach.core.skeleton import HAND_LEFT, HAND_RIGHT
from reach.model.evaluation import evaluate
from reach.model.goals import hard_goal_loss, soft_goal_loss, training_goal_metrics
from reach.model.measures import goal_errors, goal_summary

FRAMES = 32
PICK_FRAME, PLACE_FRAME = 10, 20


def _rest_point(pick, place):
    """0.3 m beyond the place goal, on the line from the pick: |rest - place| = 0.3 m and
    |rest - pick| = |place - pick| + 0.3 m."""
    away = (place - pick) / np.linalg.norm(place - pick)
    return place + 0.3 * away


def motion(pick, place, kind: str) -> np.ndarray:
    """(FRAMES, 25, 3): "in order": both hands at the pick at frame 10 and at the place at
    frame 20; "same frame": at frame 10 the right hand is at the pick and the left hand at the
    place, and the place is never touched again."""
    m = np.broadcast_to(rest_pose(), (FRAMES, 25, 3)).copy()
    m[:, [HAND_LEFT, HAND_RIGHT]] = _rest_point(pick, place)
    if kind == "in order":
        m[PICK_FRAME, [HAND_LEFT, HAND_RIGHT]] = pick
        m[PLACE_FRAME, [HAND_LEFT, HAND_RIGHT]] = place
    else:
        m[PICK_FRAME, HAND_RIGHT] = pick
        m[PICK_FRAME, HAND_LEFT] = place
    return m


# Known answers, metres: (pick error, place error).
EXPECTED = {"in order": (0.0, 0.0), "same frame": (0.0, 0.3)}
PICK, PLACE = np.array([0.3, 0.1, -0.5]), np.array([-0.3, 0.4, -0.5])


@pytest.mark.parametrize("kind", ["in order", "same frame"])
def test_metric_losses_and_measure_agree_on_known_motions(kind):
    m = motion(PICK, PLACE, kind)[None]
    pick_m, place_m = EXPECTED[kind]
    errors = goal_errors(m, PICK, PLACE)
    assert errors.pick[0] == pytest.approx(pick_m, abs=1e-9)
    assert errors.place[0] == pytest.approx(place_m, abs=1e-9)
    assert errors.pick_frame[0] == PICK_FRAME
    if kind == "in order":
        assert errors.place_frame[0] == PLACE_FRAME
    else:  # the place touched on the pick frame itself does not count
        assert errors.place_frame[0] > PICK_FRAME

    ok_place = float(place_m <= 0.10)
    report = goal_summary(errors)
    assert report["success_10cm"] == {"pick": 1.0, "place": ok_place, "both": ok_place}
    metrics = training_goal_metrics(m, PICK[None], PLACE[None])
    assert metrics == {"goal_error_pick_cm": pytest.approx(pick_m * 100, abs=1e-7),
                       "goal_error_place_cm": pytest.approx(place_m * 100, abs=1e-7),
                       "goal_success_pick": 1.0, "goal_success_place": ok_place,
                       "goal_success_both": ok_place, "goal_success_strict_both": ok_place}

    goals = torch.tensor(np.concatenate([PICK, PLACE])[None])
    hard = hard_goal_loss(torch.tensor(m), goals)
    assert hard[0] == pytest.approx(pick_m + place_m, abs=1e-9)
    # The soft loss pairs a place with picks before it: at a low temperature it is the hard
    # value (here touching the place first would cost 0.6 m + 0, more than 0 + 0.3 m).
    soft = float(soft_goal_loss(torch.tensor(m), goals, temperature=1e-4)[0])
    assert soft == pytest.approx(pick_m + place_m, abs=1e-3)


class ConstructedModel:
    """Answers every goal pair with the constructed motion of `kind` at those goals."""

    frames, fps = FRAMES, 10.0

    def __init__(self, kind: str):
        self.kind = kind

    def sample(self, pick, place, n, seed):
        pick, place = np.broadcast_to(pick, (n, 3)), np.broadcast_to(place, (n, 3))
        return np.stack([motion(pick[i], place[i], self.kind) for i in range(n)])


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return evaluate.read_dataset(write_dataset(tmp_path_factory.mktemp("ds") / "DS"))


@pytest.mark.parametrize("kind", ["in order", "same frame"])
def test_reach_evaluate_reports_the_same_errors(data, kind):
    pick_m, place_m = EXPECTED[kind]
    report = evaluate.evaluate(ConstructedModel(kind), data, FAST).report
    assert report["goal_error_cm"]["pick"] == pytest.approx(pick_m * 100, abs=1e-6)
    assert report["goal_error_cm"]["place"] == pytest.approx(place_m * 100, abs=1e-6)
    ok_place = float(place_m <= 0.10)
    assert report["success_10cm"] == {"pick": 1.0, "place": ok_place, "both": ok_place}
