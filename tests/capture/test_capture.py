"""The capture command end to end: sim, replay, protocols, crashes, Ctrl-C, info."""

import json
import os
import signal
import time

import numpy as np
import pytest
from cli_helpers import popen_reach, reach, reach_json

from reach.capture.session import Session
from reach.capture.takefile import read_take


@pytest.fixture(scope="module")
def sim_session(tmp_path_factory):
    s = tmp_path_factory.mktemp("cap") / "S"
    reach("capture", s, "--source", "sim", "--takes", 5, "--seed", 1, "--yes", "--speed", "max",
          "--subject", "P01", "--operator", "lab")
    return s


def test_sim_capture_gives_complete_takes_with_goals(sim_session):
    out = reach_json("info", sim_session, "--json")
    assert out["session"] == "S" and len(out["takes"]) == 5
    for t in out["takes"]:
        assert t["status"] == "complete" and t["source"] == "sim"
        assert 60 <= t["frames"] <= 200
        assert len(t["planned"]["pick"]) == 3 and len(t["truth"]["place"]) == 3
    for path in Session(sim_session).take_paths():
        take = read_take(path)
        assert take.joints.shape[1:] == (25, 3)
    info = json.loads((sim_session / "session.json").read_text())
    assert info["subject"] == "P01" and info["operator"] == "lab" and info["reach_version"]


def test_text_info_lists_each_take(sim_session):
    out = reach("info", sim_session).stdout.splitlines()
    assert len([row for row in out if row.startswith("000")]) == 5 and "complete" in out[1]


def test_replay_records_identical_frames(sim_session, tmp_path):
    reach("capture", tmp_path / "R", "--source", "replay", "--from", sim_session, "--yes", "--speed", "max")
    originals = Session(sim_session).take_paths()
    copies = Session(tmp_path / "R").take_paths()
    assert len(copies) == len(originals)
    for a_path, b_path in zip(originals, copies):
        a, b = read_take(a_path), read_take(b_path)
        assert b.metadata["source"] == "replay" and b.metadata["planned"] == a.metadata["planned"]
        np.testing.assert_array_equal(a.timestamps, b.timestamps)
        np.testing.assert_array_equal(a.row_frame, b.row_frame)
        np.testing.assert_array_equal(a.tracking_id, b.tracking_id)
        np.testing.assert_array_equal(a.joints, b.joints)
        np.testing.assert_array_equal(a.states, b.states)
        np.testing.assert_array_equal(a.hands, b.hands)
        np.testing.assert_array_equal(a.floor, b.floor)


def test_replay_at_real_time_takes_real_time(sim_session, tmp_path):
    take = read_take(Session(sim_session).take_paths()[0])
    t0 = time.monotonic()
    reach("capture", tmp_path / "R", "--source", "replay", "--from", sim_session / "takes" / "0001.arrows",
          "--yes", "--speed", "4")
    elapsed = time.monotonic() - t0
    assert elapsed >= take.duration_s / 4 * 0.9  # paced, not as fast as possible


def test_protocol_goals_become_planned_goals(tmp_path):
    reach("protocol", "make", tmp_path / "p.csv", "--takes", 6, "--seed", 3)
    lines = (tmp_path / "p.csv").read_text().splitlines()
    assert len(lines) == 7
    reach("capture", tmp_path / "S", "--source", "sim", "--protocol", tmp_path / "p.csv", "--takes", 2,
          "--yes", "--speed", "max")
    takes = reach_json("info", tmp_path / "S", "--json")["takes"]
    assert len(takes) == 2
    first = [float(v) for v in lines[1].split(",")[1:7]]
    assert takes[0]["planned"]["pick"] == pytest.approx(first[:3])
    assert takes[0]["planned"]["place"] == pytest.approx(first[3:])


def test_grid_protocol_covers_cells(tmp_path):
    reach("protocol", "make", tmp_path / "g.csv", "--takes", 30, "--grid", "2,1,1")
    rows = [row.split(",") for row in (tmp_path / "g.csv").read_text().splitlines()[1:]]
    pick_left = {float(r[1]) < 0 for r in rows}
    assert pick_left == {True, False}
    bad = reach("protocol", "make", tmp_path / "h.csv", "--takes", 3, "--grid", "2,x", check=False)
    assert bad.returncode == 2 and not (tmp_path / "h.csv").exists()


def test_protocol_hands_column_takes_the_three_hand_choices_and_refuses_others(tmp_path):
    from reach.capture.protocol import read_protocol
    from reach.core.errors import InputFormatError
    p = tmp_path / "p.csv"
    head = "take,pick_x,pick_y,pick_z,place_x,place_y,place_z,hands\n"
    p.write_text(head + "1,0,0,2,0,0,2,left\n2,0,0,2,0,0,2,both\n3,0,0,2,0,0,2,\n4,0,0,2,0,0,2,right\n")
    assert [plan.hands for plan in read_protocol(p)] == ["left", "both", None, "right"]
    p.write_text(head + "1,0,0,2,0,0,2,left\n2,0,0,2,0,0,2,Left hand\n")
    with pytest.raises(InputFormatError, match="line 3.*hands must be left, right or both, not 'Left hand'"):
        read_protocol(p)


def test_protocol_make_replaces_a_protocol_but_no_other_file(tmp_path):
    session = tmp_path / "S"
    reach("capture", session, "--source", "sim", "--takes", 1, "--yes", "--speed", "max")
    before = (session / "session.json").read_bytes()
    proc = reach("protocol", "make", session / "session.json", "--takes", 2, check=False)
    assert proc.returncode == 1 and "not a protocol" in proc.stderr
    assert proc.stderr.strip().count("\n") == 0
    assert (session / "session.json").read_bytes() == before
    assert reach_json("info", session, "--json")["takes"][0]["id"] == "0001"
    # A protocol (or an empty file) is remade in place.
    p = tmp_path / "p.csv"
    p.write_text("")
    reach("protocol", "make", p, "--takes", 2, "--seed", 1)
    reach("protocol", "make", p, "--takes", 3, "--seed", 2)
    assert len(p.read_text().splitlines()) == 4


def test_bad_protocol_is_one_line_error(tmp_path):
    p = tmp_path / "p.csv"
    p.write_text("take,pick_x,pick_y,pick_z,place_x,place_y,place_z,hands\n1,0,0,2,0,0,2\n2,0,0,2,0,nan,2\n")
    proc = reach("capture", tmp_path / "S", "--source", "sim", "--protocol", p, "--yes", check=False)
    assert proc.returncode == 1
    assert proc.stderr.strip().count("\n") == 0 and "p.csv: line 3" in proc.stderr
    p.write_text("take,pick_x,pick_y,pick_z,place_x,place_y,place_z\n1,0,0,2,0,0,200\n")
    proc = reach("capture", tmp_path / "S2", "--source", "sim", "--protocol", p, "--yes", check=False)
    assert proc.returncode == 1 and "line 2" in proc.stderr and "outside" in proc.stderr


def test_kill_9_mid_take_loses_at_most_half_a_second(tmp_path):
    s = tmp_path / "S"
    proc = popen_reach("capture", s, "--source", "sim", "--takes", 4, "--seed", 2, "--yes", "--speed", "1")
    second = s / "takes" / "0002.arrows"
    deadline = time.monotonic() + 60
    while not second.exists() and time.monotonic() < deadline:
        time.sleep(0.02)
    assert second.exists(), proc.stderr.read() if proc.poll() is not None else "no second take"
    time.sleep(1.3)
    kill_ns = time.time_ns()
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    out = reach_json("info", s, "--json")
    status = {t["id"]: t for t in out["takes"]}
    assert status["0001"]["status"] == "complete"
    assert status["0002"]["status"] == "recovered" and status["0002"]["frames"] > 10
    # Every frame older than half a second at the kill is on disk: the first frame missing
    # from the recovered take was delivered less than 0.5 s before the kill.
    take = read_take(second)
    from reach.capture.sim.actor import SimSource
    planned = SimSource(seed=2).simulate(_plan(take.metadata["plan_index"]))
    n = take.n_frames
    assert n < len(planned.frames)
    np.testing.assert_array_equal(take.timestamps, [f.timestamp for f in planned.frames[:n]])
    first_missing_wall = take.wall_time_ns[0] + (planned.frames[n].timestamp - take.timestamps[0]) * 100
    assert kill_ns - first_missing_wall < 0.5e9
    # The next capture appends: a new take id, nothing overwritten.
    reach("capture", s, "--source", "sim", "--takes", 1, "--seed", 2, "--yes", "--speed", "max")
    ids = [t["id"] for t in reach_json("info", s, "--json")["takes"]]
    assert ids == ["0001", "0002", "0003"]


def _plan(index):
    from reach.core.frames import TakePlan
    return TakePlan(index)


def test_ctrl_c_ends_the_take_cleanly(tmp_path):
    s = tmp_path / "S"
    proc = popen_reach("capture", s, "--source", "sim", "--takes", 3, "--yes", "--speed", "1")
    first = s / "takes" / "0001.arrows"
    deadline = time.monotonic() + 60
    while not first.exists() and time.monotonic() < deadline:
        time.sleep(0.02)
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=30)
    takes = reach_json("info", s, "--json")["takes"]
    assert [t["status"] for t in takes] == ["complete"]  # stopped cleanly, no further take
    assert 10 < takes[0]["frames"] < 100


def test_interactive_redo_keeps_the_rejected_file(tmp_path):
    s = tmp_path / "S"
    # take 1: start, redo; again: start, keep; take 2: skip.
    reach("capture", s, "--source", "sim", "--takes", 2, "--speed", "max", input="\nr\n\n\ns\n")
    takes = reach_json("info", s, "--json")["takes"]
    assert [t["status"] for t in takes] == ["rejected", "complete"]
    assert (s / "takes" / "0001.arrows").exists()


def test_damaged_take_is_reported_with_its_file(sim_session, tmp_path):
    import shutil
    s = tmp_path / "S"
    shutil.copytree(sim_session, s)
    (s / "takes" / "0006.arrows").write_bytes((s / "takes" / "0001.arrows").read_bytes()[:60])
    takes = reach_json("info", s, "--json")["takes"]
    assert takes[-1]["status"] == "damaged" and "0006.arrows" in takes[-1]["error"]
    text = reach("info", s).stdout
    assert "damaged" in text and "0006.arrows" in text


def test_info_json_is_alone_on_stdout(sim_session):
    proc = reach("info", sim_session, "--json", "--quality")
    json.loads(proc.stdout)  # nothing else on stdout


def test_reach_help_lists_the_capture_commands():
    out = reach("--help").stdout
    for name in ("protocol", "capture", "import", "info"):
        assert name in out
    assert reach("--version").stdout.strip().endswith("0.1.0")
