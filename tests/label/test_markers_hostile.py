"""Malformed stored detections and decompression bombs in a colour stream (issue 23 items 4
and 5): one bad frame is a one-line warning naming take and frame, never the end of
`label auto` for the session or of `export-video`."""

from __future__ import annotations

import hashlib
import json
import shutil
import struct

import cv2
import numpy as np
import pyarrow as pa
import pytest
from cli_helpers import reach, reach_json

pytest.importorskip("reach.capture.colour")


def rewrite_colour(path, change):
    """Rewrite a colour stream with `change(columns)` applied to its columns (a dict of Python
    lists), keeping its schema and metadata, and its sidecar's hash in step (so that only the
    changed frame is wrong, not the stream)."""
    with pa.OSFile(str(path), "rb") as f:
        table = pa.ipc.open_stream(f).read_all()
    columns = {name: table.column(name).to_pylist() for name in table.column_names}
    change(columns)
    new = pa.table({name: pa.array(columns[name], table.schema.field(name).type) for name in table.column_names},
                   schema=table.schema)
    with pa.OSFile(str(path), "wb") as f, pa.ipc.new_stream(f, table.schema) as w:
        w.write_table(new)
    side = path.with_name(path.name.replace(".arrows", ".json"))
    doc = json.loads(side.read_text())
    doc["sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
    side.write_text(json.dumps(doc))


@pytest.fixture(scope="module")
def captured(tmp_path_factory):
    path = tmp_path_factory.mktemp("markers_hostile") / "s"
    reach("capture", path, "--source", "sim", "--takes", 2, "--seed", 0, "--yes", "--speed", "max",
          "--subject", "P01", "--operator", "lab", "--colour", "--video-consent", "V1")
    return path


@pytest.fixture
def session(captured, tmp_path):
    s = tmp_path / "s"
    shutil.copytree(captured, s)
    return s


def _corrupt_detection(path, frame, **fields):
    def change(columns):
        det = json.loads(columns["detections"][frame])
        det.update(fields)
        columns["detections"][frame] = json.dumps(det)
    rewrite_colour(path, change)


@pytest.mark.parametrize("bad", [{"width": "wide"}, {"height": [1080]}, {"width": 0}, {"width": -1920},
                                 {"width": 10**12}, {"height": True}, {"ids": "abc"}, {"corners": 5}])
def test_a_malformed_stored_detection_is_one_warning_and_the_other_takes_get_marker_goals(session, bad):
    _corrupt_detection(session / "takes" / "0001.colour.arrows", 3, **bad)
    proc = reach("label", "auto", session, "--json", check=False)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    warnings = [line for line in proc.stderr.splitlines() if "0001" in line and "frame 3" in line]
    assert len(warnings) == 1, proc.stderr
    assert "hand goals only" in warnings[0]
    rows = {r["take"]: r for r in reach_json("label", "list", session, "--json")}
    assert rows["0001"]["status"] == "auto" and rows["0001"]["goal_source"] == "hands"
    assert rows["0001"]["pick"] is not None
    assert rows["0002"]["goal_source"] == "markers"


def test_export_video_warns_once_about_a_malformed_detection_and_writes_every_frame(session, tmp_path):
    _corrupt_detection(session / "takes" / "0001.colour.arrows", 3, width="wide")
    reach("label", "auto", session)
    video = tmp_path / "t.avi"
    proc = reach("export-video", session, "1", "--out", video, check=False)
    assert proc.returncode == 0, proc.stderr
    warnings = [line for line in proc.stderr.splitlines() if "frame 3" in line]
    assert len(warnings) == 1 and "take 0001" in warnings[0] and "width" in warnings[0], proc.stderr
    stored = json.loads((session / "takes" / "0001.colour.json").read_text())["frames"]
    assert int(cv2.VideoCapture(str(video)).get(cv2.CAP_PROP_FRAME_COUNT)) == stored


def _bomb(width, height):
    """A small JPEG, its start-of-frame header declaring width x height."""
    ok, data = cv2.imencode(".jpg", np.full((90, 160, 3), 90, np.uint8))
    data = bytearray(data.tobytes())
    sof = data.index(b"\xff\xc0")
    data[sof + 5:sof + 9] = struct.pack(">HH", height, width)
    return bytes(data)


@pytest.mark.parametrize("declared", [(30000, 30000), (4000, 4000)])
def test_a_decompression_bomb_frame_is_refused_with_a_warning(session, declared):
    """No detections stored, so label auto --goals markers decodes the frames to detect again:
    the frames declaring more than the camera's size are refused, named, and the rest searched."""
    def change(columns):
        columns["detections"] = [None] * len(columns["detections"])
        for k in range(2, len(columns["jpeg"]), 2):
            columns["jpeg"][k] = _bomb(*declared)
    rewrite_colour(session / "takes" / "0001.colour.arrows", change)
    proc = reach("label", "auto", session, "--goals", "markers", "--json", check=False)
    assert proc.returncode == 0, proc.stderr
    refused = [line for line in proc.stderr.splitlines() if "refused" in line]
    assert len(refused) == 1, proc.stderr
    assert "take 0001" in refused[0] and "frame 2" in refused[0] and f"{declared[0]}x{declared[1]}" in refused[0]
    rows = {r["take"]: r for r in reach_json("label", "list", session, "--json")}
    assert rows["0001"]["status"] == "auto" and rows["0002"]["goal_source"] == "markers"


def test_a_stream_of_bombs_only_keeps_the_hand_goals(session):
    def change(columns):
        columns["detections"] = [None] * len(columns["detections"])
        columns["jpeg"] = [_bomb(30000, 30000)] * len(columns["jpeg"])
    rewrite_colour(session / "takes" / "0001.colour.arrows", change)
    proc = reach("label", "auto", session, "--goals", "markers", check=False)
    assert proc.returncode == 0, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if "0001" in line and "30000x30000" in line]
    assert len(lines) == 1 and "hand goals only" in lines[0], proc.stderr
    rows = {r["take"]: r for r in reach_json("label", "list", session, "--json")}
    assert rows["0001"]["goal_source"] == "hands" and rows["0002"]["goal_source"] == "markers"


def test_degenerate_stored_corners_give_no_pose_not_a_crash(session):
    """Four corners on one point (a misread, or a corrupt detection): that frame measures no
    box; the take is labelled, the session goes on."""
    def change(columns):
        for k in range(0, len(columns["detections"]), 3):
            det = json.loads(columns["detections"][k])
            if det.get("ids"):
                det["corners"] = [[[5.0, 5.0]] * 4 for _ in det["ids"]]
                columns["detections"][k] = json.dumps(det)
    rewrite_colour(session / "takes" / "0001.colour.arrows", change)
    proc = reach("label", "auto", session, "--json", check=False)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr and "TypeError" not in proc.stderr, proc.stderr
    rows = {r["take"]: r for r in reach_json("label", "list", session, "--json")}
    assert rows["0001"]["status"] == "auto" and rows["0002"]["goal_source"] == "markers"


def test_export_video_shows_a_refused_frame_blank_and_warns_once(session, tmp_path):
    reach("label", "auto", session)

    def change(columns):
        for k in range(2, len(columns["jpeg"]), 2):
            columns["jpeg"][k] = _bomb(30000, 30000)
    rewrite_colour(session / "takes" / "0001.colour.arrows", change)
    video = tmp_path / "t.avi"
    proc = reach("export-video", session, "1", "--out", video, check=False)
    assert proc.returncode == 0, proc.stderr
    refused = [line for line in proc.stderr.splitlines() if "refused" in line]
    assert len(refused) == 2, proc.stderr  # the first one, then a count of the others
    assert "frame 2" in refused[0] and "30000x30000" in refused[0]
    stored = json.loads((session / "takes" / "0001.colour.json").read_text())["frames"]
    assert int(cv2.VideoCapture(str(video)).get(cv2.CAP_PROP_FRAME_COUNT)) == stored
