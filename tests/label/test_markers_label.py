"""Marker goals in labelling, end to end on a simulated session: `label auto` with goals from
the markers, `label list --json` showing them, `label auto --check-truth` measuring them
against the object's true resting places, and the fall-back to hand goals without colour.

This branch has no colour stream yet (capture/colour.py is another branch's), so the marker
goals come through the library from frames the simulated camera renders from each take's
truth, detected and posed by the real code; the command line is tested on what the labels
then hold, and on a session without colour."""

import numpy as np
import pytest
from cli_helpers import reach, reach_json

from reach.bench.markers import simulated_detections
from reach.capture.session import Session
from reach.capture.sim.camera import KINECT_V2_COLOUR
from reach.capture.truth import read_truth
from reach.core.box import session_object
from reach.label.propose import label_session
from reach.label.store import LabelStore
from reach.label.truth import load_truth
from reach.markers.pose import marker_goals


def capture(path, takes, seed):
    reach("capture", path, "--source", "sim", "--takes", takes, "--seed", seed, "--yes",
          "--speed", "max", "--subject", "P01", "--operator", "lab")
    return path


def rendered_source(session, stride=3):
    """Marker goals from the take's frames rendered by the simulated camera (every
    `stride`-th frame, to keep the test short)."""
    obj = session_object(session)

    def source(take_id, take):
        truth = read_truth(session.truth_path(take_id))
        dets, times = simulated_detections(truth, obj, seed=int(take_id), stride=stride)
        return marker_goals(dets, times, KINECT_V2_COLOUR, obj, f"take {take_id}")
    return source


@pytest.fixture(scope="module")
def marked(tmp_path_factory):
    path = capture(tmp_path_factory.mktemp("markers") / "s", 2, 0)
    s = Session.open(path)
    summary = label_session(s, LabelStore(path), goals="both", marker_source=rendered_source(s))
    return path, summary


def test_marker_goals_land_on_the_object_resting_places(marked):
    path, summary = marked
    assert summary["marker_goals"] == 2 and summary["proposed"] == 2
    s = Session.open(path)
    labels = LabelStore(path).load()
    for tid, label in labels.items():
        truth = load_truth(s.truth_path(tid))
        assert label.goal_source == "markers"
        for name in ("pick", "place"):
            err = np.linalg.norm(np.subtract(getattr(label, f"marker_{name}"), truth[f"object_{name}"]))
            assert err < 0.025, f"take {tid} {name}: {err * 100:.2f} cm"
        # The hand goals stay what the dataset uses, a grip away from the box's centre.
        assert np.linalg.norm(np.subtract(label.pick, truth["pick"])) < 0.08


def test_label_list_and_check_truth_report_the_marker_goals(marked):
    path, _ = marked
    rows = reach_json("label", "list", path, "--json")
    assert [r["goal_source"] for r in rows] == ["markers", "markers"]
    assert all(len(r["marker_goals"]["pick"]) == 3 and len(r["marker_goals"]["place"]) == 3 for r in rows)
    out = reach_json("label", "auto", path, "--check-truth", "--json")
    assert out["goals"] == "hands"  # no colour stream: the default is the hands
    assert out["kept"] == 2  # automatic labels are not redone without --redo
    m = out["check_truth_markers"]
    assert m["takes"] == 2 and m["found_fraction"] == 1.0 and m["median_cm"] < 2.5
    assert "object_pick" in m["measured_against"]
    text = reach("label", "auto", path, "--check-truth").stdout
    assert "markers against the object's true resting places" in text
    info = reach_json("info", path, "--json")
    truth = load_truth(Session.open(path).truth_path(rows[0]["take"]))
    assert np.allclose(info["takes"][0]["truth"]["object_pick"], truth["object_pick"], atol=1e-5)


def test_no_colour_falls_back_to_hand_goals(tmp_path):
    path = capture(tmp_path / "s", 1, 1)
    proc = reach("label", "auto", path, "--goals", "markers", "--json")
    warnings = [line for line in proc.stderr.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "colour" in warnings[0] and "hand goals only" in warnings[0]
    rows = reach_json("label", "list", path, "--json")
    assert rows[0]["status"] == "auto" and rows[0]["goal_source"] == "hands"
    assert rows[0]["marker_goals"] is None
