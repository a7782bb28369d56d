"""Overlays on colour frames: the skeleton, the detected box and the goals drawn over what
the camera saw (`reach label show`'s colour panel, `reach export-video`), checked to hold the
goal colours pick (255, 0, 200) and place (0, 220, 255) where the goals project.

The colour stream (capture/colour.py) is another branch's, so the library is tested here on
frames the simulated camera renders from a captured take's truth, served by a small stand-in
with the stream's reading interface; the command line is tested on what needs no colour."""

import math
from functools import lru_cache

import cv2
import numpy as np
import pytest
from cli_helpers import reach

from reach.capture.session import Session
from reach.capture.sim.camera import KINECT_V2_COLOUR, Lighting, object_track, render_colour
from reach.core.box import ObjectDescription
from reach.label.store import Label
from reach.label.truth import load_truth
from reach.markers.detect import Detector
from reach.viz.overlay import draw_overlay, frame_box, write_video
from reach.viz.preview import draw_take

# The Kinect v2 colour camera's focal length, from its published 84 degrees across 1920 px.
F_PX = 960 / math.tan(math.radians(42.0))

PICK_BGR, PLACE_BGR = (200, 0, 255), (255, 220, 0)
OBJ = ObjectDescription()


def pinhole(point):
    """Pixel of a skeleton camera-space point in the 1920x1080 Kinect v2 colour frame, by
    hand: x and y flip, the lens 5.2 cm aside, fx = fy = 960 / tan(42 deg), centre (959.5, 539.5)."""
    x, y, z = -(point[0] + 0.052), -point[1], point[2]
    return int(round(F_PX * x / z + 959.5)), int(round(F_PX * y / z + 539.5))


class RenderedStream:
    """A colour stream's reading interface over frames rendered from a take's truth."""

    def __init__(self, truth):
        pos, ts = truth["positions"], truth["timestamps"]
        self.positions = pos
        self.track = object_track(pos, (ts - ts[0]) / 1e7, str(truth["hands"]), int(truth["pick_frame"]),
                                  int(truth["place_frame"]), truth["object_offset"],
                                  tuple(float(v) for v in truth["object_yaw"]))
        self.metadata = {"colour_camera": KINECT_V2_COLOUR.as_metadata()}
        self.device_timestamps = np.asarray(ts, np.int64)
        self.n_frames = len(ts)
        self.detector = Detector()

    @lru_cache(maxsize=8)  # noqa: B019  (one stand-in per test: the cache goes with it)
    def frame(self, i):
        t = self.track
        return render_colour(KINECT_V2_COLOUR, self.positions[i], (t.centres[i], t.rotations[i], None),
                             OBJ, np.random.default_rng(i), i, Lighting())

    def detections(self, i):
        return self.detector(self.frame(i))


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    path = tmp_path_factory.mktemp("overlay") / "s"
    reach("capture", path, "--source", "sim", "--takes", 1, "--seed", 0, "--yes", "--speed", "max",
          "--subject", "P01", "--operator", "lab")
    s = Session.open(path)
    return s, s.read_take("0001"), load_truth(s.truth_path("0001"))


def test_overlay_draws_goals_where_they_project_and_the_box(take):
    _, _, truth = take
    stream = RenderedStream(truth)
    f = 3  # the box resting at the pick, in view, the hands still by the sides
    image = stream.frame(f)
    box = frame_box(stream.detections(f), KINECT_V2_COLOUR, OBJ, "frame")
    assert box is not None and np.linalg.norm(box.centre - truth["object_pick"]) < 0.02
    out = draw_overlay(image, KINECT_V2_COLOUR, truth["positions"][f], box, OBJ,
                       hand_goals=(truth["pick"], truth["place"]),
                       marker_goals=(truth["object_pick"], truth["object_place"]))
    for goal, bgr in ((truth["pick"], PICK_BGR), (truth["place"], PLACE_BGR)):
        u, v = pinhole(goal)
        assert tuple(int(c) for c in out[v, u]) == bgr
    assert (np.abs(out.astype(int) - image).sum(-1) > 0).any()
    green = (out[..., 1] >= 200) & (out[..., 0] < 100) & (out[..., 2] < 100)
    u, v = pinhole(truth["object_pick"])
    assert green[max(0, v - 150):v + 150, u - 150:u + 150].sum() > 200  # the box's edges


def test_video_holds_every_frame_with_the_goal_colours(take, tmp_path):
    _, _, truth = take
    stream = RenderedStream(truth)
    frames = [draw_overlay(stream.frame(i), KINECT_V2_COLOUR, truth["positions"][i],
                           hand_goals=(truth["pick"], truth["place"])) for i in range(3)]
    out = tmp_path / "t.mp4"
    assert write_video(out, iter(frames), 30.0) == 3
    cap = cv2.VideoCapture(str(out))
    back = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        back.append(img)
    assert len(back) == 3
    u, v = pinhole(truth["pick"])
    patch = back[0][v - 2:v + 3, u - 2:u + 3].reshape(-1, 3).mean(0)
    assert np.abs(patch - PICK_BGR).max() < 40  # mp4v is lossy
    with pytest.raises(Exception, match="mp4 or .avi"):
        write_video(tmp_path / "t.mkv", iter(frames), 30.0)
    assert not (tmp_path / "t.mkv").exists()


def test_label_show_picture_gains_the_colour_frames(take, tmp_path):
    s, tk, truth = take
    stream = RenderedStream(truth)
    label = Label("0001", "auto", int(truth["pick_frame"]), int(truth["place_frame"]),
                  tuple(truth["pick"]), tuple(truth["place"]), hands=str(truth["hands"]),
                  marker_pick=tuple(truth["object_pick"]), marker_place=tuple(truth["object_place"]))
    plain = cv2.imread(str(draw_take(tk, label, tmp_path / "plain.png", "t")))
    both = cv2.imread(str(draw_take(tk, label, tmp_path / "colour.png", "t", stream, OBJ)))
    assert both.shape[1] == plain.shape[1] and both.shape[0] > plain.shape[0] + 100
    panel = both[plain.shape[0]:]
    for bgr in (PICK_BGR, PLACE_BGR):
        near = np.abs(panel.astype(int) - bgr).max(-1) <= 30
        assert near.sum() >= 10, bgr


def test_export_video_without_colour_is_one_line(take, tmp_path):
    s, _, _ = take
    out = tmp_path / "v.mp4"
    proc = reach("export-video", s.root, "1", "--out", out, check=False)
    assert proc.returncode != 0 and "colour" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not out.exists()
    bad = reach("export-video", s.root, "1", "--out", tmp_path / "v.gif", check=False)
    assert bad.returncode != 0 and "mp4 or .avi" in bad.stderr
    shown = reach("label", "show", s.root, "1", "--out", tmp_path / "show.png")
    assert "colour frames" not in shown.stdout and (tmp_path / "show.png").exists()


def test_frames_without_stored_detections_are_detected_again(take):
    from reach.viz.overlay import take_overlay_frames

    _, tk, truth = take

    class Undetected(RenderedStream):
        def detections(self, i):
            return None  # recorded without a detector

    stream = Undetected(truth)
    label = Label("0001", "auto", 10, 40, tuple(truth["pick"]), tuple(truth["place"]))
    (out,) = take_overlay_frames(stream, truth["positions"], stream.device_timestamps, label,
                                 OBJ, "take 0001", indices=[3])
    green = (out[..., 1] >= 200) & (out[..., 0] < 100) & (out[..., 2] < 100)
    u, v = pinhole(truth["object_pick"])
    assert green[max(0, v - 150):v + 150, u - 150:u + 150].sum() > 200
