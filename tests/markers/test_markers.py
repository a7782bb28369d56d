"""Markers: the object description, detection and pose on frames the simulated camera renders,
and marker goals joined to hand-derived labels."""

import numpy as np
import pytest

from reach.capture.sim.camera import KINECT_V2_COLOUR, Lighting, render_colour, yaw_rotation
from reach.core.box import ObjectDescription, object_from_info
from reach.core.camera import CalibrationError, CameraModel
from reach.core.errors import InputFormatError
from reach.label.propose import apply_marker_goals
from reach.label.store import Label, LabelStore
from reach.markers.detect import Detector, check_detection, correct_bias
from reach.markers.pose import MarkerGoals, box_pose

AWAY = np.tile([[0.0, -3.0, -1.0]], (25, 1))  # the actor behind the camera, out of view


def test_object_defaults_and_one_line_errors():
    obj = object_from_info({})
    assert obj.marker_size == 0.15 and obj.markers["front"] == 0
    assert obj.half_diagonal == pytest.approx(0.5 * np.sqrt(3 * 0.2 ** 2))
    for bad, word in (({"object": {"dictionary": "DICT_6X6_250"}}, "DICT_4X4_50"),
                      ({"object": {"markers": {"front": 99}}}, "0..49"),
                      ({"object": {"marker_size_m": 0.3}}, "does not fit"),
                      ({"object": {"size_m": [0.2, "x", 0.2]}}, "number")):
        with pytest.raises(InputFormatError, match=word) as exc:
            object_from_info(bad, "s/session.json")
        assert "\n" not in str(exc.value) and "session.json" in str(exc.value)


def test_missing_calibration_is_one_line():
    with pytest.raises(CalibrationError, match="no colour camera calibration"):
        CameraModel.from_metadata(None, "take 0001")
    meta = KINECT_V2_COLOUR.as_metadata()
    del meta["fx"]
    with pytest.raises(CalibrationError, match="lacks 'fx'"):
        CameraModel.from_metadata(meta, "take 0001")
    assert CameraModel.from_metadata(KINECT_V2_COLOUR.as_metadata()).fx == KINECT_V2_COLOUR.fx


def test_unknown_dictionary_refused():
    with pytest.raises(Exception, match="DICT_4X4_50"):
        check_detection({"ids": [0], "corners": [[[0, 0]] * 4], "dictionary": "DICT_5X5_100"}, "frame 3")


def test_bias_correction_moves_corners_inward_on_small_markers_only():
    square = np.array([[0, 0], [30, 0], [30, 30], [0, 30]], float)
    out = correct_bias(square, bias_px=0.45)
    # Each corner moves 0.45 px along its diagonal towards the centre (15, 15).
    assert np.allclose(np.linalg.norm(out - square, axis=1), 0.45)
    assert np.allclose(out[0], [0.45 / np.sqrt(2)] * 2)
    assert np.array_equal(correct_bias(square * 2, bias_px=0.45), square * 2)


@pytest.mark.parametrize("distance", [1.5, 3.0])
def test_static_box_centre_within_a_centimetre(distance):
    obj, cam = ObjectDescription(), KINECT_V2_COLOUR
    rng = np.random.default_rng(4)
    centre = cam.colour_to_camera[:3, 3] + [0.15, -0.1, distance]
    R = yaw_rotation(0.5)
    det = Detector()
    found = []
    for f in range(3):
        d = det(render_colour(cam, AWAY, (centre, R, None), obj, rng, f, Lighting()))
        assert len(d["ids"]) >= 2  # turned half a radian: the front and a side face the camera
        pose = box_pose(d["ids"], d["corners"], cam, obj)
        found.append(pose.centre)
    err = np.linalg.norm(np.mean(found, axis=0) - centre)
    assert err < 0.01, f"{err * 100:.2f} cm at {distance} m"


def test_marker_goals_join_and_flag_disagreement():
    obj = ObjectDescription()
    label = Label("0001", "auto", 10, 40, (0.0, 0.0, 2.0), (0.5, 0.0, 2.0), hands="right")
    near = MarkerGoals(np.zeros((1, 3)), pick=np.array([0.0, -0.13, 2.0]),
                       place=np.array([0.5, -0.13, 2.0]))
    ok = apply_marker_goals(label, near, obj)
    assert ok.goal_source == "markers" and not ok.review
    assert ok.marker_pick == (0.0, -0.13, 2.0) and ok.pick == label.pick  # hand goals kept
    far = MarkerGoals(np.zeros((1, 3)), pick=np.array([0.0, -0.25, 2.0]), place=near.place)
    flagged = apply_marker_goals(label, far, obj)
    assert flagged.review and "25 cm from the hand goal" in flagged.reason
    unrest = MarkerGoals(np.zeros((1, 3)), reasons=["markers: the object did not come to rest"])
    fb = apply_marker_goals(label, unrest, obj)
    assert fb.review and fb.goal_source == "hands" and fb.marker_pick is None
    assert apply_marker_goals(label, None, obj).goal_source == "hands"


def test_marker_columns_round_trip_and_list_json(tmp_path):
    store = LabelStore(tmp_path)
    lab = Label("0001", "auto", 10, 40, (0.0, 0.0, 2.0), (0.5, 0.0, 2.0), hands="right",
                marker_pick=(0.0, -0.13, 2.0), marker_place=(0.5, -0.13, 2.0), goal_source="markers")
    store.apply([lab], "auto")
    back = LabelStore(tmp_path).load()["0001"]
    assert back.marker_pick == (0.0, -0.13, 2.0) and back.goal_source == "markers"
    j = back.to_json()
    assert j["marker_goals"] == {"pick": [0.0, -0.13, 2.0], "place": [0.5, -0.13, 2.0]}
    assert j["goal_source"] == "markers"
    # A file from before the marker columns still reads.
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "labels.csv").write_text("take,status,pick_frame,place_frame\n0002,auto,3,9\n")
    old = LabelStore(tmp_path / "old").load()["0002"]
    assert old.marker_pick is None and old.to_json()["goal_source"] == "hands"


def test_take_renderer_draws_the_box_at_its_true_pick_and_repeats():
    from reach.capture.sim.actor import SimSource
    from reach.capture.sim.camera import TakeRenderer
    from reach.core.frames import TakePlan

    truth = SimSource(seed=0).simulate(TakePlan(1)).truth
    camera = KINECT_V2_COLOUR.as_metadata()  # as a take's metadata carries it
    frame = TakeRenderer(seed=0)(truth["positions"][3], camera=camera, truth=truth, frame=3)
    again = TakeRenderer(seed=0)(truth["positions"][3], camera=camera, truth=truth, frame=3)
    assert np.array_equal(frame, again)
    d = Detector()(frame)
    pose = box_pose(d["ids"], d["corners"], KINECT_V2_COLOUR, ObjectDescription())
    assert np.linalg.norm(pose.centre - truth["object_pick"]) < 0.02


def _pinhole(points) -> np.ndarray:
    """Skeleton camera-space points in Kinect v2 colour pixels, written out: the lens 5.2 cm
    to the sensor's right, x and y flipped, fx = fy = 960 / tan(42 deg), pixel centres at
    integers (OpenCV's convention: the image centre is 959.5, 539.5)."""
    f = 960 / np.tan(np.radians(42.0))
    p = np.asarray(points, float)
    x, y, z = -(p[:, 0] + 0.052), -p[:, 1], p[:, 2]
    return np.stack([f * x / z + 959.5, f * y / z + 539.5], -1)


def test_detected_corners_are_in_the_camera_models_pixel_convention():
    # AprilTag refinement reports corners with pixel centres at (0.5, 0.5): uncorrected, the
    # mean offset against the true corners is about +0.5 px in x and in y.
    obj, cam = ObjectDescription(), KINECT_V2_COLOUR
    rng = np.random.default_rng(2)
    offsets = []
    for centre, yaw in (([0.2, -0.1, 2.0], 0.1), ([-0.3, 0.1, 2.6], -0.4)):
        R = yaw_rotation(yaw)
        d = Detector()(render_colour(cam, AWAY, (np.array(centre), R, None), obj, rng, 0, Lighting()))
        assert d["centre_corrected"] and d["ids"]
        for mid, corners in zip(d["ids"], d["corners"]):
            offsets.append(np.asarray(corners) - _pinhole(centre + obj.marker_corners(mid) @ R.T))
    mean = np.concatenate(offsets).mean(axis=0)
    assert np.all(np.abs(mean) < 0.2), mean


def test_stored_apriltag_detections_without_the_centre_correction_are_corrected_on_reading():
    corners = [[[10.5, 20.5], [40.5, 20.5], [40.5, 50.5], [10.5, 50.5]]]
    old = {"ids": [0], "corners": corners, "dictionary": "DICT_4X4_50", "refine": "apriltag"}
    _, got = check_detection(old, "frame 0")
    assert np.allclose(got[0], np.array(corners[0]) - 0.5)
    for kept in ({**old, "centre_corrected": True}, {k: v for k, v in old.items() if k != "refine"}):
        _, got = check_detection(kept, "frame 0")
        assert np.array_equal(got[0], corners[0])
