"""Importers for recordings made elsewhere: NTU RGB+D .skeleton and KinectReader CSV.

Every bad file is made in tmp_path from the good fixtures; every import that fails must leave
the session exactly as it was.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from reach.bench.ntu import synthetic_ntu_recording
from reach.capture import ntu
from reach.capture.importer import import_files
from reach.capture.kinectreader import TRACKING_ID, format_kinectreader_csv, parse_kinectreader_csv
from reach.capture.ntu import TICKS_PER_FRAME, format_ntu_skeleton, parse_ntu_skeleton
from reach.capture.session import Session
from reach.capture.takefile import sidecar_path
from reach.core.errors import InputFormatError, ReachError

REPO = Path(__file__).resolve().parents[2]
NTU_FIXTURE = REPO / "fixtures" / "ntu" / "S099C001P001R001A006.skeleton"
KR_FIXTURE = REPO / "fixtures" / "kinectreader" / "synthetic_reach.csv"
REAL_KINECT = REPO / "fixtures" / "real-kinect"  # MIT, Microsoft (see its README)
ID_A, ID_B = 72057594037931101, 72057594037931102  # equal as float64


def ntu_lines() -> list[bytes]:
    return NTU_FIXTURE.read_bytes().split(b"\r\n")


def join(lines: list[bytes]) -> bytes:
    return b"\r\n".join(lines)


def kr_lines() -> list[bytes]:
    return KR_FIXTURE.read_bytes().split(b"\n")


def session_files(session: Session) -> list[str]:
    return sorted(p.name for p in session.takes_dir.iterdir()) if session.takes_dir.exists() else []


# --- NTU: good files ------------------------------------------------------------------------

def test_ntu_fixture_reads_frames_bodies_and_exact_ids():
    rec = ntu.read_ntu_skeleton(NTU_FIXTURE)
    assert rec.n_frames == 8
    assert rec.body_frame.tolist() == [0, 1, 3, 3, 4, 4, 5, 5, 6, 6, 7, 7]  # frame 2: nobody
    assert float(ID_A) == float(ID_B)  # why ids must never pass through a float
    assert rec.body_ids.dtype == np.int64
    assert rec.body_ids.tolist() == [ID_A, ID_A] + [ID_A, ID_B] * 5
    assert rec.distinct_body_ids() == [ID_A, ID_B]
    assert int((rec.states == 1).sum()) == 29
    assert rec.timestamps.tolist() == [k * 333_333 for k in range(8)]
    # The third body line of the file: "<id> 0 <lc> <ls> <rc> <rs> 0 ..." -> state first.
    fields = ntu_lines()[59].split()
    lc, ls, rc, rs = (int(v) for v in fields[2:6])
    assert rec.hands[2].tolist() == [ls, lc, rs, rc]
    first_joint = [float(v) for v in ntu_lines()[4].split()[:3]]
    np.testing.assert_array_equal(rec.joints[0, 0], np.float32(first_joint))


def test_fast_path_takes_well_formed_files_and_agrees_with_careful_path():
    data = NTU_FIXTURE.read_bytes()
    fast = ntu._scan_fast(data)
    assert fast is not None
    careful = ntu._scan_careful(data, NTU_FIXTURE)
    for name in ("body_frame", "body_line", "body_ids", "body_ints", "lean", "joint_values",
                 "joint_states"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(careful, name), err_msg=name)
    assert fast.n_frames == careful.n_frames == 8


def test_unusual_whitespace_falls_back_to_careful_path_with_same_result():
    good = parse_ntu_skeleton(NTU_FIXTURE.read_bytes(), NTU_FIXTURE)
    lines = [line.replace(b" ", b"  \t", 3) + b"  " for line in ntu_lines()]
    odd = b"\n".join(lines) + b"\n\n\n"
    assert ntu._scan_fast(odd) is None
    rec = parse_ntu_skeleton(odd, "odd.skeleton")
    for name in ("body_frame", "body_ids", "joints", "states", "hands"):
        np.testing.assert_array_equal(getattr(rec, name), getattr(good, name), err_msg=name)


def test_byte_order_mark_is_ignored():
    data = NTU_FIXTURE.read_bytes()
    good = parse_ntu_skeleton(data, NTU_FIXTURE)
    rec = parse_ntu_skeleton(b"\xef\xbb\xbf" + data, NTU_FIXTURE)
    np.testing.assert_array_equal(rec.joints, good.joints)
    kr = parse_kinectreader_csv(b"\xef\xbb\xbf" + KR_FIXTURE.read_bytes(), KR_FIXTURE)
    assert kr.n_frames == 12


def test_ntu_format_parse_round_trip():
    rng = np.random.default_rng(7)
    rec, extras = synthetic_ntu_recording(rng, 40, 2)
    back = parse_ntu_skeleton(format_ntu_skeleton(rec, **extras), "rt.skeleton")
    assert back.n_frames == 40
    np.testing.assert_array_equal(back.body_ids, rec.body_ids)
    np.testing.assert_array_equal(back.body_frame, rec.body_frame)
    np.testing.assert_array_equal(back.states, rec.states)
    np.testing.assert_array_equal(back.hands, rec.hands)
    # 7 significant digits of a few metres: within a micrometre.
    np.testing.assert_allclose(back.joints, rec.joints, rtol=1e-6, atol=1e-7)


def test_ntu_file_code():
    assert ntu.ntu_file_code("S001C002P003R002A006.skeleton") == {
        "setup": 1, "camera": 2, "performer": 3, "replication": 2, "action": 6}
    assert ntu.ntu_file_code("take.skeleton") is None


# --- NTU: bad files -------------------------------------------------------------------------
# Fixture layout (1-based lines): 1 frame count; 2 body count of frame 1; 3 body line; 4 joint
# count; 5-29 joints; frame 2 at 30-57; frame 3 (no body) at 58; frame 4 at 59 with bodies at
# 60 and 87; the file ends at line 333.

def _set(lines, index, value):
    lines[index] = value
    return lines


def _edit_field(index, field, value):
    def edit(lines):
        parts = lines[index].split(b" ")
        parts[field] = value
        lines[index] = b" ".join(parts)
        return lines
    return edit


def _seven_bodies(lines):
    frame1 = lines[2:29]
    return [b"1", b"7"] + frame1 * 7 + [b""]


BAD_NTU = {
    "empty": (lambda lines: [b""], None, "empty file"),
    "whitespace only": (lambda lines: [b"  ", b"", b""], None, "empty file"),
    "binary garbage": (lambda lines: [bytes(range(256)) * 8], "line 1", "binary data"),
    "binary in the middle": (lambda lines: _set(lines, 40, b"\x00\x9c\xff\x13"), "line 41",
                             "binary data"),
    "cut short": (lambda lines: lines[:300] + [b""], "frame 8",
                  "cut short: it ends after line 300, but its header promises 8 frames"),
    "cut mid-line": (lambda lines: lines[:200] + [lines[200][:30]], "line 201",
                     "should have 12 fields"),
    "joint line missing a field": (lambda lines: _set(lines, 6, lines[6].rsplit(b" ", 1)[0]),
                                   "line 7 (frame 1, body 1, joint 2 Neck)",
                                   "should have 12 fields, found 11"),
    "joint line with an extra field": (lambda lines: _set(lines, 6, lines[6] + b" 2"), "line 7",
                                       "should have 12 fields, found 13"),
    "body line missing a field": (lambda lines: _set(lines, 2, lines[2].rsplit(b" ", 1)[0]),
                                  "line 3 (frame 1, body 1)", "should have 10 fields, found 9"),
    "24 joints": (lambda lines: _set(lines, 3, b"24"), "line 4",
                  "joint count 24: a Kinect v2 body has 25 joints"),
    "a joint missing": (lambda lines: lines[:10] + lines[11:],
                        "line 29 (frame 1, body 1, joint 24 ThumbRight)",
                        "a joint line should have 12 fields, found 1"),
    "non-numeric coordinate": (_edit_field(8, 1, b"0.1x3"), "line 9 (frame 1, body 1, joint 4",
                               "y '0.1x3' is not a number"),
    "non-numeric body count": (lambda lines: _set(lines, 29, b"one"), "line 30 (frame 2)",
                               "body count 'one' is not a 64-bit integer"),
    "fractional frame count": (lambda lines: _set(lines, 0, b"8.0"), "line 1",
                               "frame count '8.0' is not a 64-bit integer"),
    "zero frames": (lambda lines: [b"0", b""], "line 1", "frame count is 0"),
    "NaN frame count": (lambda lines: _set(lines, 0, b"nan"), "line 1",
                        "frame count 'nan' is not a 64-bit integer"),
    "infinite body count": (lambda lines: _set(lines, 1, b"inf"), "line 2 (frame 1)",
                            "body count 'inf' is not a 64-bit integer"),
    "negative body count": (lambda lines: _set(lines, 1, b"-1"), "line 2 (frame 1)",
                            "body count -1: a Kinect v2 tracks 0 to 6 bodies"),
    "NaN coordinate": (_edit_field(4, 0, b"NaN"), "line 5 (frame 1, body 1, joint 0 SpineBase)",
                       "x is nan, not a finite number"),
    "infinite orientation": (_edit_field(70, 8, b"-inf"), "line 71 (frame 4, body 1, joint 9",
                             "orientationX is -inf, not a finite number"),
    "overflowing number": (_edit_field(70, 4, b"1e400"), "line 71", "depthY is inf"),
    # Odd but representable positions (behind the sensor, 40 m away) import with a flag
    # (tests/capture/test_plausibility.py); a number no float32 holds is no sensor's output.
    "x beyond float32": (_edit_field(100, 0, b"1e39"), "line 101 (frame 4, body 2, joint 12 HipLeft)",
                         "x = 1e+39 does not fit the 32-bit float a Kinect writes"),
    "tracking state 3": (_edit_field(5, 11, b"3"), "line 6", "trackingState 3 is outside 0..2"),
    "hand state 7": (_edit_field(2, 3, b"7"), "line 3 (frame 1, body 1)",
                     "handLeftState 7 is outside 0..4"),
    "body id beyond 64 bits": (_edit_field(2, 0, b"18446744073709551616"), "line 3",
                               "bodyID '18446744073709551616' is not a 64-bit integer"),
    "same body twice in a frame": (_edit_field(86, 0, str(ID_A).encode()), "line 87 (frame 4, body 2)",
                                   f"bodyID {ID_A} appears twice in one frame"),
    "zero bodies in every frame": (lambda lines: [b"3", b"0", b"0", b"0", b""], "frames 1-3",
                                   "no body in any frame"),
    "seven bodies": (_seven_bodies, "line 2 (frame 1)",
                     "body count 7: a Kinect v2 tracks 0 to 6 bodies"),
    "content after the last frame": (lambda lines: lines[:-1] + [b"1", b""], "line 334",
                                     "unexpected content after the 8 frames the header promises"),
}


@pytest.mark.parametrize("case", list(BAD_NTU))
def test_bad_ntu_file_is_rejected_naming_file_and_place(case, tmp_path):
    mutate, where, message = BAD_NTU[case]
    path = tmp_path / "S001C001P001R001A001.skeleton"
    path.write_bytes(join(mutate(ntu_lines())))
    with pytest.raises(InputFormatError) as err:
        ntu.read_ntu_skeleton(path)
    text = str(err.value)
    assert "\n" not in text
    assert text.startswith(f"{path}: "), text
    if where:
        assert err.value.where.startswith(where), text
    assert message in text, text

    session = Session.create_or_open(tmp_path / "S")
    import_files(session, [NTU_FIXTURE], "ntu")
    before = session_files(session)
    with pytest.raises(InputFormatError):
        import_files(session, [NTU_FIXTURE, path, NTU_FIXTURE], "ntu")
    assert session_files(session) == before == ["0001.arrows", "0001.json"]


# --- KinectReader ---------------------------------------------------------------------------

def test_kinectreader_fixture_reads_every_line_as_a_frame():
    rec = parse_kinectreader_csv(KR_FIXTURE.read_bytes(), KR_FIXTURE)
    assert rec.n_frames == len(kr_lines()) - 1 == 12
    assert rec.present.tolist() == [True] * 8 + [False] + [True] * 3
    assert int((rec.states == 1).sum()) == 24
    gaps = np.diff(rec.timestamps).tolist()
    assert gaps == [333_333] * 5 + [666_666] + [333_333] * 5
    assert rec.timestamps[0] == 93798244098
    assert rec.distinct_body_ids() == [TRACKING_ID]
    values = [float(v) for v in kr_lines()[0].split(b",")[1:4]]
    np.testing.assert_array_equal(rec.joints[0, 0], np.float32(values))
    frames = list(rec.frames())
    assert [len(f.bodies) for f in frames].count(0) == 1


def test_kinectreader_round_trip():
    rng = np.random.default_rng(3)
    joints = rng.normal([0, 0, 2.6], 0.3, (30, 25, 3))
    states = rng.integers(1, 3, (30, 25))
    ts = 10_000 + np.cumsum(rng.integers(329_000, 331_000, 30))
    rec = parse_kinectreader_csv(format_kinectreader_csv(ts, joints, states), "rt.csv")
    np.testing.assert_array_equal(rec.timestamps, ts)
    np.testing.assert_array_equal(rec.states, states)
    np.testing.assert_allclose(rec.joints, joints, rtol=1e-5, atol=1e-6)


def _kr_edit(index, field, value):
    def edit(lines):
        parts = lines[index].split(b",")
        parts[field] = value
        lines[index] = b",".join(parts)
        return lines
    return edit


BAD_KR = {
    "empty": (lambda lines: [b""], None, "empty file"),
    "binary garbage": (lambda lines: [bytes(range(255, -1, -1)) * 4], "line 1", "binary data"),
    "cut short": (lambda lines: lines[:5] + [lines[5][:lines[5].index(b".", 300) + 2]], "line 6",
                  "no trailing comma"),
    "cut at a field boundary": (lambda lines: lines[:5] + [lines[5][:lines[5].rindex(b",")]],
                                "line 6", "no trailing comma"),
    "24 joints": (lambda lines: _set(lines, 3, b",".join(lines[3].split(b",")[:-5]) + b","),
                  "line 4", "expected 101 fields (timestamp, then X, Y, Z, TrackingState for 25 "
                  "joints), found 97"),
    "extra field": (lambda lines: _set(lines, 3, lines[3] + b"1,"), "line 4", "found 102"),
    "seven bodies": (lambda lines: _set(lines, 2, lines[2] + lines[2].split(b",", 1)[1] * 6),
                     "line 3", "found 701"),
    "no trailing comma": (lambda lines: _set(lines, 7, lines[7][:-1]), "line 8",
                          "no trailing comma"),
    "blank line": (lambda lines: lines[:4] + [b""] + lines[4:], "line 5", "blank line"),
    "non-numeric coordinate": (_kr_edit(2, 5, b"0.2.5"), "line 3 (joint 1 SpineMid)",
                               "X '0.2.5' is not a number"),
    "non-numeric timestamp": (_kr_edit(2, 0, b"93798244098.5"), "line 3",
                              "timestamp '93798244098.5' is not an integer"),
    "NaN coordinate": (_kr_edit(4, 2, b"nan"), "line 5 (joint 0 SpineBase)",
                       "Y is nan, not a finite number"),
    "infinite coordinate": (_kr_edit(4, 11, b"inf"), "line 5 (joint 2 Neck)", "Z is inf"),
    "z beyond float32": (_kr_edit(9, 43, b"-4e38"), "line 10 (joint 10 WristRight)",
                         "z = -4e+38 does not fit the 32-bit float a Kinect writes"),
    "tracking state 3": (_kr_edit(1, 4, b"3"), "line 2 (joint 0", "TrackingState 3 is outside"),
    "timestamp going back": (_kr_edit(6, 0, b"93798244098"), "line 7",
                             "timestamp 93798244098 does not come after"),
    "zero bodies in every frame": (
        lambda lines: [format_kinectreader_csv([1, 2, 3], np.zeros((3, 25, 3)),
                                               np.zeros((3, 25), int))[:-1]],
        "lines 1-3", "no body in any frame"),
}


@pytest.mark.parametrize("case", list(BAD_KR))
def test_bad_kinectreader_file_is_rejected_naming_file_and_place(case, tmp_path):
    mutate, where, message = BAD_KR[case]
    path = tmp_path / "bad.csv"
    path.write_bytes(b"\n".join(mutate(kr_lines())))
    with pytest.raises(InputFormatError) as err:
        parse_kinectreader_csv(path.read_bytes(), path)
    text = str(err.value)
    assert "\n" not in text
    assert text.startswith(f"{path}: "), text
    if where:
        assert err.value.where.startswith(where), text
    assert message in text, text

    session = Session.create_or_open(tmp_path / "S")
    with pytest.raises(InputFormatError):
        import_files(session, [KR_FIXTURE, path], "kinectreader")
    assert session_files(session) == []


# --- import into a session ------------------------------------------------------------------

def test_import_ntu_writes_one_complete_take_per_file(tmp_path):
    session = Session.create_or_open(tmp_path / "S")
    steps = []

    class Steps:  # a Progress keeping its calls
        def start(self, total, label, unit=""):
            steps.append(("start", total, label))

        def advance(self, n=1, note=None):
            steps.append(n)

        def done(self):
            steps.append("done")

    results = import_files(session, [NTU_FIXTURE, NTU_FIXTURE], "ntu", progress=Steps())
    # Each file read, then each take written.
    assert steps == [("start", 2, "Reading"), 1, 1, "done", ("start", 2, "Importing"), 1, 1, "done"]
    assert results == [
        {"take": "0001", "file": str(NTU_FIXTURE), "frames": 8, "bodies": 2},
        {"take": "0002", "file": str(NTU_FIXTURE), "frames": 8, "bodies": 2},
    ]
    rec = ntu.read_ntu_skeleton(NTU_FIXTURE)
    take = session.read_take("0001")
    assert take.status == "complete"
    assert sidecar_path(take.path).exists()
    assert take.n_frames == 8
    assert np.diff(take.timestamps).tolist() == [TICKS_PER_FRAME] * 7
    assert sorted(take.body_ids()) == [ID_A, ID_B]
    np.testing.assert_array_equal(take.tracking_id, rec.body_ids)
    np.testing.assert_array_equal(take.row_frame, rec.body_frame)
    np.testing.assert_array_equal(take.joints, rec.joints)
    np.testing.assert_array_equal(take.states, rec.states)
    np.testing.assert_array_equal(take.hands, rec.hands)
    assert np.isnan(take.floor).all()
    _, _, _, present = take.track(ID_B)
    assert present.tolist() == [False] * 3 + [True] * 5
    meta = take.metadata
    assert meta["take_id"] == "0001" and meta["session"] == "S"
    assert meta["source"] == "import:ntu" and meta["planned"] is None
    assert meta["source_file"] == NTU_FIXTURE.name
    assert meta["ntu"]["action"] == 6
    assert len(meta["source_sha256"]) == 64
    entries = session.entries()
    assert [(e.take_id, e.frames, e.bodies, e.source) for e in entries] == [
        ("0001", 8, 2, "import:ntu"), ("0002", 8, 2, "import:ntu")]


def test_import_kinectreader_keeps_sensor_timestamps(tmp_path):
    session = Session.create_or_open(tmp_path / "S")
    (result,) = import_files(session, [KR_FIXTURE], "kinectreader")
    assert result == {"take": "0001", "file": str(KR_FIXTURE), "frames": 12, "bodies": 1}
    rec = parse_kinectreader_csv(KR_FIXTURE.read_bytes(), KR_FIXTURE)
    take = session.read_take(1)
    np.testing.assert_array_equal(take.timestamps, rec.timestamps)
    joints, states, hands, present = take.track(TRACKING_ID)
    assert present.tolist() == rec.present.tolist()
    np.testing.assert_array_equal(joints[present], rec.joints[present])
    np.testing.assert_array_equal(states[present], rec.states[present])
    assert (hands == 0).all()
    assert take.metadata["source"] == "import:kinectreader"


def test_failure_while_writing_removes_this_imports_takes_only(tmp_path, monkeypatch):
    from reach.capture import takefile

    session = Session.create_or_open(tmp_path / "S")
    import_files(session, [KR_FIXTURE], "kinectreader")
    real_close = takefile.TakeWriter.close
    calls = []

    def failing_close(self, *args, **kwargs):
        calls.append(self.path.name)
        if len(calls) == 2:
            self.abandon()
            raise OSError(28, "No space left on device")
        return real_close(self, *args, **kwargs)

    monkeypatch.setattr(takefile.TakeWriter, "close", failing_close)
    with pytest.raises(OSError):
        import_files(session, [NTU_FIXTURE] * 4, "ntu")
    assert session_files(session) == ["0001.arrows", "0001.json"]


def test_unknown_format_and_unreadable_file(tmp_path):
    session = Session.create_or_open(tmp_path / "S")
    with pytest.raises(ReachError, match="unknown import format 'c3d'"):
        import_files(session, [NTU_FIXTURE], "c3d")
    with pytest.raises(InputFormatError, match="missing.skeleton: no such file"):
        import_files(session, [tmp_path / "missing.skeleton"], "ntu")
    assert session_files(session) == []


# --- the real KinectReader recordings -------------------------------------------------------

REAL = [("Laban_Ges03_drawlines.csv", 213, 17, 5), ("Laban_Ges04_comehere.csv", 172, 9, 5),
        ("Laban_Ges05_demopoint.csv", 190, 3, 2)]


def test_real_kinectreader_files_import_with_their_measured_figures(tmp_path):
    session = Session.create_or_open(tmp_path / "S")
    results = import_files(session, [REAL_KINECT / name for name, *_ in REAL], "kinectreader")
    assert [r["frames"] for r in results] == [213, 172, 190]
    for (_name, frames, inferred, long_gaps), result in zip(REAL, results):
        take = session.read_take(result["take"])
        assert take.n_frames == frames and take.body_ids() == [TRACKING_ID]
        _, states, _, present = take.track(TRACKING_ID)
        assert present.all()
        assert int((states == 1).sum()) == inferred and int((states == 0).sum()) == 0
        gaps_ms = np.diff(take.timestamps) / 1e4
        assert round(float(np.median(gaps_ms)), 1) == 33.0
        assert int((gaps_ms > 50).sum()) == long_gaps


# --- the command line -----------------------------------------------------------------------
# These need reach.cli.capture_cmd (the `reach import` command, written by the lead).

def _need_cli():
    assert importlib.util.find_spec("reach.cli.capture_cmd") is not None, \
        "reach.cli.capture_cmd (the `reach import` command) is not there yet"


def test_cli_import_ntu(tmp_path):
    _need_cli()
    from click.testing import CliRunner

    from reach.cli.main import cli

    target = tmp_path / "S"
    Session.create_or_open(target)
    result = CliRunner().invoke(cli, ["import", str(target), str(NTU_FIXTURE), str(KR_FIXTURE),
                                      "--format", "ntu"])
    assert result.exit_code != 0  # the CSV is not a .skeleton file: nothing imported
    assert session_files(Session.open(target)) == []
    result = CliRunner().invoke(cli, ["import", str(target), str(NTU_FIXTURE), str(NTU_FIXTURE),
                                      "--format", "ntu"])
    assert result.exit_code == 0, result.output
    entries = Session.open(target).entries()
    assert [(e.take_id, e.frames, e.bodies) for e in entries] == [("0001", 8, 2), ("0002", 8, 2)]


def test_cli_import_bad_file_prints_one_line_and_writes_nothing(tmp_path):
    _need_cli()
    bad = tmp_path / "cut.skeleton"
    bad.write_bytes(join(ntu_lines()[:300]))
    target = tmp_path / "S"
    Session.create_or_open(target)
    proc = subprocess.run(
        [sys.executable, "-m", "reach.cli.main", "import", str(target), str(NTU_FIXTURE),
         str(bad), "--format", "ntu"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"Error: {bad}: frame 8: file cut short"), lines[0]
    assert session_files(Session.open(target)) == []
