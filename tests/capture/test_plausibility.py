"""Physically odd joint positions import with a flag; files that are not what they claim are
still refused.

A real KinectReader capture of a seated person was once refused whole because an inferred foot
joint sat at z = -0.03 m, behind the sensor. The same value is written here into the KinectReader
and NTU fixtures and taken through the command line, quality figures and cleaning.
"""

from pathlib import Path

import numpy as np
import pytest
from cli_helpers import reach, reach_json

from reach.capture.clean import clean_track
from reach.capture.plausibility import implausible_joints
from reach.capture.session import Session
from reach.capture.takefile import read_take
from reach.core.skeleton import INFERRED, JOINT, NOT_TRACKED, TRACKED

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures"
KR_FIXTURE = FIXTURES / "kinectreader" / "synthetic_reach.csv"
NTU_FIXTURE = FIXTURES / "ntu" / "S099C001P001R001A006.skeleton"
FOOT = JOINT["FootLeft"]


def kinectreader_with(line_index: int, joint: int, x=None, y=None, z=None, state=None,
                      data: bytes | None = None) -> bytes:
    """The KinectReader fixture (or `data`) with one joint's fields replaced (fields: timestamp,
    then X, Y, Z, TrackingState per joint)."""
    lines = (KR_FIXTURE.read_bytes() if data is None else data).split(b"\n")
    fields = lines[line_index].split(b",")
    for axis, value in enumerate((x, y, z, state)):
        if value is not None:
            fields[1 + 4 * joint + axis] = str(value).encode()
    lines[line_index] = b",".join(fields)
    return b"\n".join(lines)


def ntu_with(line_index: int, x=None, y=None, z=None, state=None) -> bytes:
    """The NTU fixture with one joint line's x, y, z or trackingState replaced."""
    lines = NTU_FIXTURE.read_bytes().split(b"\r\n")
    fields = lines[line_index].split(b" ")
    for field, value in ((0, x), (1, y), (2, z), (11, state)):
        if value is not None:
            fields[field] = str(value).encode()
    lines[line_index] = b" ".join(fields)
    return b"\r\n".join(lines)


def only_take(session: Path):
    return read_take(Session.open(session).take_paths()[0])


def test_inferred_foot_behind_the_sensor_imports_flagged_and_is_cleaned_as_missing(tmp_path):
    # Line 4 of the fixture is frame 3 (0-based); its neighbours are ordinary frames.
    source = tmp_path / "seated.csv"
    source.write_bytes(kinectreader_with(3, FOOT, z=-0.03, state=INFERRED))
    session = tmp_path / "S"
    proc = reach("import", session, source, "--format", "kinectreader")
    assert proc.returncode == 0

    take = only_take(session)
    joints, states, _, _ = take.track(take.body_ids()[0])
    assert joints[3, FOOT, 2] == np.float32(-0.03) and states[3, FOOT] == INFERRED  # kept as recorded
    flagged = implausible_joints(joints, states)
    assert np.argwhere(flagged).tolist() == [[3, FOOT]]

    out = reach_json("info", session, "--quality", "--json")
    assert out["takes"][0]["implausible_samples"] == 1
    assert out["session"]["implausible_samples"] == 1
    text = reach("info", session, "--quality").stdout
    assert "implausible" in text

    track = clean_track(take)
    assert track.counts["implausible_filled"] == 1
    assert track.repaired[3, FOOT] and not track.inferred[3, FOOT]
    # Filled from its neighbours in time: in front of the sensor, between frames 2 and 4.
    neighbours = joints[[2, 4], FOOT].astype(np.float64)
    t = take.times_s
    w = (t[3] - t[2]) / (t[4] - t[2])
    np.testing.assert_allclose(track.positions[3, FOOT], (1 - w) * neighbours[0] + w * neighbours[1], atol=1e-6)


def test_ntu_joint_behind_the_sensor_imports_flagged(tmp_path):
    # Line 6 is frame 1, body 1, joint 1 (SpineMid).
    source = tmp_path / "S001C001P001R001A006.skeleton"
    source.write_bytes(ntu_with(5, z=-0.03, state=INFERRED))
    session = tmp_path / "S"
    reach("import", session, source, "--format", "ntu")
    out = reach_json("info", session, "--quality", "--json")
    take = only_take(session)
    actor = out["takes"][0]["actor_tracking_id"]
    joints, states, _, _ = take.track(actor)
    flagged_in_actor = int(implausible_joints(joints, states).sum())
    assert out["takes"][0]["implausible_samples"] == flagged_in_actor
    # The edited body is the first one of frame 1; whichever body is the actor, the flag is in
    # the take exactly once.
    everyone = implausible_joints(take.joints, take.states)
    assert np.argwhere(everyone).tolist() == [[0, JOINT["SpineMid"]]]


def test_odd_values_of_every_kind_are_flagged_and_not_tracked_ones_are_not(tmp_path):
    source = tmp_path / "odd.csv"
    hand_far_left = kinectreader_with(1, JOINT["HandRight"], x=-11, state=TRACKED)
    source.write_bytes(kinectreader_with(2, JOINT["Head"], y=40, state=INFERRED, data=hand_far_left))
    session = tmp_path / "S"
    reach("import", session, source, "--format", "kinectreader")
    assert reach_json("info", session, "--quality", "--json")["takes"][0]["implausible_samples"] == 2
    # A NotTracked joint's position means nothing: it is already missing, never flagged.
    joints = np.zeros((1, 25, 3))
    joints[0, 5] = [0, 0, -4.0]
    assert not implausible_joints(joints, np.full((1, 25), NOT_TRACKED)).any()
    assert implausible_joints(joints, np.full((1, 25), TRACKED))[0].tolist() == [False] * 5 + [True] + [False] * 19


@pytest.mark.parametrize("fmt", ["kinectreader", "ntu"])
def test_tracked_joint_with_nan_is_still_refused_naming_file_and_line(fmt, tmp_path):
    if fmt == "kinectreader":
        source = tmp_path / "nan.csv"
        source.write_bytes(kinectreader_with(3, FOOT, z="nan", state=TRACKED))
        place = "line 4 (joint 15 FootLeft)"
    else:
        source = tmp_path / "S001C001P001R001A006.skeleton"
        source.write_bytes(ntu_with(5, z="nan", state=TRACKED))
        place = "line 6 (frame 1, body 1, joint 1 SpineMid)"
    session = tmp_path / "S"
    proc = reach("import", session, source, "--format", fmt, check=False)
    assert proc.returncode != 0
    message = proc.stderr.strip()
    assert "\n" not in message and str(source) in message and place in message, message
    assert "not a finite number" in message
    assert not (session / "takes").exists() or not any((session / "takes").iterdir())
