"""Stored detections carry their layout's version, and the one upgrade reads older ones."""

from __future__ import annotations

import numpy as np
import pytest

from reach.markers.detect import DETECTION_VERSION, DetectionError, check_detection, detect_markers

CORNERS = [[[10.0, 20.0], [30.0, 20.0], [30.0, 40.0], [10.0, 40.0]]]


def test_the_detector_writes_the_current_version():
    det = detect_markers(np.full((120, 160, 3), 255, np.uint8))
    assert det["version"] == DETECTION_VERSION == 2 and det["ids"] == []


def test_a_version_1_apriltag_detection_gets_the_centre_correction_once():
    old = {"ids": [3], "corners": CORNERS, "refine": "apriltag"}  # no version, no centre_corrected
    _, corners = check_detection(old, "frame 0")
    np.testing.assert_allclose(corners, np.asarray(CORNERS) - 0.5)  # AprilTag's half pixel
    _, corrected = check_detection({**old, "centre_corrected": True}, "frame 0")
    np.testing.assert_allclose(corrected, CORNERS)
    # The current layout is never corrected again, whatever its flags say.
    _, current = check_detection({**old, "version": 2}, "frame 0")
    np.testing.assert_allclose(current, CORNERS)
    assert "version" not in old  # the stored dict is not changed in place


@pytest.mark.parametrize("version, message", [
    (3, "written by a newer reach"), ("2", "whole number"), (0, "whole number"), (True, "whole number")])
def test_an_unknown_version_is_refused_in_one_line(version, message):
    with pytest.raises(DetectionError, match=message):
        check_detection({"version": version, "ids": [3], "corners": CORNERS}, "take 0001 colour: frame 7")
