"""Marker goals from constructed detection sequences: the box's corners projected exactly
through the Kinect v2 colour camera along a known track, with frames where it is hidden or
out of view, so where the pick and place were found (or why not) is known in advance."""

import math

import numpy as np
import pytest

from reach.capture.sim.camera import KINECT_V2_COLOUR, yaw_rotation
from reach.core.box import ObjectDescription
from reach.markers.pose import marker_goals

# The Kinect v2 colour camera's focal length, from its published 84 degrees across 1920 px.
F_PX = 960 / math.tan(math.radians(42.0))

CAM, OBJ = KINECT_V2_COLOUR, ObjectDescription()
PICK = np.array([0.3, -0.2, 2.0])
PLACE = np.array([-0.4, 0.1, 2.3])
N, PICK_F, PLACE_F = 90, 30, 60  # rests at PICK before frame 30, at PLACE from frame 60


def detection(centre, rotation) -> dict:
    """What a perfect detector reports for the box at `centre`: every marker whose face
    looks towards the lens, its corners projected by the pinhole model (written out here, not
    the camera's own projection)."""
    lens = CAM.colour_to_camera[:3, 3]
    ids, corners = [], []
    for face, mid in sorted(OBJ.markers.items(), key=lambda fm: fm[1]):
        c, n, _, _ = OBJ.face_frame(face)
        if np.dot(rotation @ n, lens - (centre + rotation @ c)) <= 0:
            continue
        world = centre + OBJ.marker_corners(mid) @ rotation.T
        # Skeleton camera space -> colour camera: x and y flip, the lens 5.2 cm to the side.
        colour = np.stack([-(world[:, 0] + 0.052), -world[:, 1], world[:, 2]], -1)
        uv = np.stack([F_PX * colour[:, 0] / colour[:, 2] + 959.5,
                       F_PX * colour[:, 1] / colour[:, 2] + 539.5], -1)
        ids.append(mid)
        corners.append(uv.tolist())
    return {"ids": ids, "corners": corners, "dictionary": "DICT_4X4_50", "width": 1920, "height": 1080}


def track(seen) -> tuple[list, np.ndarray]:
    """The detections of a take (None where `seen(frame)` is false) and its times (30 Hz)."""
    R = yaw_rotation(0.3)
    dets = []
    for f in range(N):
        u = np.clip((f - PICK_F) / (PLACE_F - PICK_F), 0, 1)
        centre = PICK + (PLACE - PICK) * u + [0, 0.25 * np.sin(np.pi * u), 0]
        dets.append(detection(centre, R) if seen(f) else None)
    return dets, np.arange(N) / 30.0


def test_fully_seen_take_finds_both_resting_places():
    g = marker_goals(*track(lambda f: True), CAM, OBJ)
    assert g.found and not g.reasons
    assert np.linalg.norm(g.pick - PICK) < 1e-3 and np.linalg.norm(g.place - PLACE) < 1e-3
    assert g.pick_frames[1] < PICK_F + 3 and g.place_frames[0] > PLACE_F - 3


def test_pick_out_of_view_is_not_a_box_that_never_moved():
    # The box above the frame at its pick (a high shelf) and while carried: seen only resting
    # at the place. The search from the start and the one from the end used to land on the
    # same stretch and call it "the object never moved" (the 67 % of takes with goals).
    g = marker_goals(*track(lambda f: f >= PLACE_F), CAM, OBJ)
    assert not any("never moved" in r for r in g.reasons), g.reasons
    assert g.pick is None and g.place is None
    assert any("one place only" in r and "out of the camera's view" in r for r in g.reasons)


def test_pick_hidden_but_carry_seen_keeps_the_place():
    g = marker_goals(*track(lambda f: f >= PICK_F + 15), CAM, OBJ)
    assert g.pick is None and np.linalg.norm(g.place - PLACE) < 1e-3
    assert any("not seen at rest before it was lifted" in r for r in g.reasons), g.reasons


def test_place_hidden_after_release_keeps_the_pick():
    g = marker_goals(*track(lambda f: f < PLACE_F - 10), CAM, OBJ)
    assert g.place is None and np.linalg.norm(g.pick - PICK) < 1e-3
    assert any("not seen at rest after it was released" in r for r in g.reasons), g.reasons


@pytest.mark.parametrize("gap", [False, True])
def test_a_box_that_stays_put_never_moved(gap):
    R = yaw_rotation(0.3)
    dets = [None if gap and 40 <= f < 50 else detection(PICK, R) for f in range(N)]
    g = marker_goals(dets, np.arange(N) / 30.0, CAM, OBJ)
    assert g.pick is None and g.place is None
    assert any("never moved" in r for r in g.reasons), g.reasons
