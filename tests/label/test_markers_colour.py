"""Marker goals and overlays from a real colour stream: a simulated session captured with
colour (`capture --source sim --colour`), labelled, shown and exported through the command
line. Needs the colour stream (capture/colour.py, merged from its own branch)."""

import json

import cv2
import numpy as np
import pytest
from cli_helpers import reach, reach_json

pytest.importorskip("reach.capture.colour")

from reach.capture.session import Session  # noqa: E402
from reach.label.truth import load_truth  # noqa: E402


def test_label_auto_show_and_export_from_the_colour_stream(tmp_path):
    path = tmp_path / "s"
    reach("capture", path, "--source", "sim", "--takes", 1, "--seed", 0, "--yes", "--speed", "max",
          "--subject", "P01", "--operator", "lab", "--colour", "--video-consent", "V1")
    out = json.loads(reach("label", "auto", path, "--check-truth", "--json").stdout)
    assert out["goals"] == "both" and out["marker_goals"] == 1  # colour exists: both by default
    m = out["check_truth_markers"]
    assert m["found_fraction"] == 1.0 and m["median_cm"] < 2.5
    rows = reach_json("label", "list", path, "--json")
    truth = load_truth(Session.open(path).truth_path("0001"))
    assert rows[0]["goal_source"] == "markers"
    assert np.linalg.norm(np.subtract(rows[0]["marker_goals"]["pick"], truth["object_pick"])) < 0.025
    shown = reach("label", "show", path, "1", "--out", tmp_path / "show.png")
    assert "colour frames" in shown.stdout
    video = tmp_path / "t.mp4"
    reach("export-video", path, "1", "--out", video, subprocess_run=True)
    cap = cv2.VideoCapture(str(video))
    stored = json.loads((path / "takes" / "0001.colour.json").read_text())["frames"]
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == stored > 50
