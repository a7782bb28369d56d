"""Labels: the store and its log, automatic proposals against simulated truth, the label
commands (auto, set, list, review, show) on real simulated sessions, and cleaning.

Every test builds its own session: a copy of the recorded fixture session fixtures/sim/lab1
(7 takes, 0007 cut short by a crash), or a small fresh simulated capture."""

import csv
import json
import shutil
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
from cli_helpers import FIXTURES, reach, reach_json

from reach.capture.clean import clean_track, select_actor
from reach.capture.session import Session
from reach.capture.takefile import TakeWriter, read_take
from reach.core.frames import Body, SensorFrame, TakePlan
from reach.core.skeleton import JOINT, NOT_TRACKED, TRACKED
from reach.label.propose import label_session, propose
from reach.label.store import Label, LabelStore
from reach.label.truth import load_truth
from reach.viz.render import PICK_RGB, PLACE_RGB


def capture(path, takes, seed):
    reach("capture", path, "--source", "sim", "--takes", takes, "--seed", seed, "--yes",
          "--speed", "max", "--subject", f"P{seed:02d}", "--operator", "lab")
    return path


@pytest.fixture
def lab(tmp_path):
    """This test's own copy of the fixture session lab1, not yet labelled."""
    return Path(shutil.copytree(FIXTURES / "sim" / "lab1", tmp_path / "lab1"))


@pytest.fixture
def session(lab):
    """This test's own copy of lab1, labelled automatically (through the library, so the
    command under test is the only one a test runs)."""
    label_session(Session.open(lab), LabelStore(lab))
    return lab


def truth(s, tid):
    return load_truth(Session(s).truth_path(tid))


# --- the store -----------------------------------------------------------------------------
def test_store_round_trip_and_log_keep_every_version(tmp_path):
    Session.create_or_open(tmp_path / "S")
    store = LabelStore(tmp_path / "S")
    a = Label("0001", "auto", 10, 50, (0.1, 0.2, 2.0), (-0.3, 0.4, 2.1), (5, 80), "right",
              "auto", "t0", True, 0.42, "weak", "")
    store.apply([a], "auto", "auto")
    # The store numbers the versions: the first change of a take makes version 1.
    assert store.load() == {"0001": replace(a, version=1)}
    b = Label("0001", "confirmed", 12, 50, (0.1, 0.2, 2.0), (-0.3, 0.4, 2.1), (5, 80), "right",
              "P-07", "t1", False, None, "", "checked by eye")
    store.apply([b], "set", "P-07")
    store.apply([b], "set", "P-07")  # no change, no log line, no new version
    assert store.load()["0001"] == replace(b, version=2)
    log = store.history("1")
    assert [r["action"] for r in log] == ["auto", "set"]
    assert log[0]["old"] is None and log[1]["old"]["pick_frame"] == "10"
    assert log[1]["old"]["version"] == "1" and log[1]["new"]["version"] == "2"
    assert log[1]["new"]["pick_frame"] == "12" and log[1]["new"]["notes"] == "checked by eye"
    rows = list(csv.DictReader(open(store.path)))
    assert rows[0]["status"] == "confirmed" and rows[0]["pick_frame"] == "12"
    assert rows[0]["version"] == "2"


def test_auto_never_overwrites_confirmed_or_rejected(tmp_path):
    Session.create_or_open(tmp_path / "S")
    store = LabelStore(tmp_path / "S")
    store.apply([Label("0001", "confirmed", 3, 9, hands="left"),
                 Label("0002", "rejected", reason="dropped it"),
                 Label("0003", "auto", 1, 2)], "set")
    changed = store.propose([Label("0001", "auto", 4, 8), Label("0002", "auto", 4, 8),
                             Label("0003", "auto", 5, 9), Label("0004", "auto", 6, 7)])
    assert [c.take for c in changed] == ["0003", "0004"]
    labels = store.load()
    assert labels["0001"].pick_frame == 3 and labels["0002"].status == "rejected"
    assert labels["0003"].pick_frame == 5


def test_bad_labels_file_is_a_one_line_error_naming_file_and_line(tmp_path):
    s = Session.create_or_open(tmp_path / "S")
    (s.root / "labels.csv").write_text("take,status,pick_frame\n0001,auto,3\n0002,maybe,4\n")
    proc = reach("label", "list", s.root, check=False)
    assert proc.returncode == 1
    line = proc.stderr.strip().splitlines()[-1]
    assert "labels.csv: line 3" in line and "maybe" in line


# --- automatic labels ----------------------------------------------------------------------
def test_auto_labels_match_truth(session):
    out = reach_json("label", "auto", session, "--check-truth", "--json")
    t = out["check_truth"]
    labels = LabelStore(session).load()
    proposed = [tid for tid, lab in labels.items() if lab.status == "auto"]
    # The six whole takes get proposals; 0007, cut after 55 frames, has no release to find.
    assert proposed == ["0001", "0002", "0003", "0004", "0005", "0006"]
    assert t["takes"] == 6 and labels["0007"].status == "unlabeled" and labels["0007"].review
    assert t["median_goal_error_cm"] <= 3.0 and t["p95_goal_error_cm"] <= 8.0
    assert t["hands_correct"] >= 0.9
    for tid in proposed:
        lab, tr = labels[tid], truth(session, tid)
        assert lab.hands in ("left", "right", "both")
        assert lab.segment[0] <= lab.pick_frame < lab.place_frame <= lab.segment[1]
        assert abs(lab.pick_frame - int(tr["pick_frame"])) <= 8


def test_auto_accuracy_on_100_takes(tmp_path):
    """Done when 1: median goal error <= 3 cm, 95th percentile <= 8 cm over >= 100 takes."""
    s = capture(tmp_path / "S100", 100, 7)
    out = reach_json("label", "auto", s, "--check-truth", "--json")["check_truth"]
    print({k: v for k, v in out.items() if k != "worst"})
    assert out["takes"] == 100 and out["passes"]
    assert out["median_goal_error_cm"] <= 3.0 and out["p95_goal_error_cm"] <= 8.0


def test_propose_on_a_take_without_hand_states_still_finds_the_goals(session):
    path = Session(session).take_paths()[0]
    take = read_take(path)
    take.hands[:] = 0  # Unknown: the sensor reported no hand states
    p = propose(take)
    tr = truth(session, path.stem)
    assert p.pick_frame is not None and "no closed hand state" in "; ".join(p.reasons)
    assert np.linalg.norm(p.pick - tr["pick"]) < 0.06 and np.linalg.norm(p.place - tr["place"]) < 0.06


# --- set, list, review, show ---------------------------------------------------------------
def test_set_frames_confirms_and_measures_goals(session):
    tr = truth(session, "0002")
    reach("label", "set", session, "2", "--pick-frame", int(tr["pick_frame"]),
          "--place-frame", int(tr["place_frame"]), "--note", "frames from the video", "--by", "P-07")
    lab = LabelStore(session).get("0002")
    assert lab.status == "confirmed" and not lab.review and lab.labelled_by == "P-07"
    assert (lab.pick_frame, lab.place_frame) == (int(tr["pick_frame"]), int(tr["place_frame"]))
    assert np.linalg.norm(np.subtract(lab.pick, tr["pick"])) < 0.03
    assert lab.notes == "frames from the video"


def test_set_goals_finds_frames_and_reject_survives_auto(session):
    tr = truth(session, "0003")
    pick = ",".join(f"{v:.4f}" for v in tr["pick"])
    place = ",".join(f"{v:.4f}" for v in tr["place"])
    seg = (int(tr["pick_frame"]) - 20, int(tr["place_frame"]) + 20)
    reach("label", "set", session, "0003", "--pick", pick, "--place", place, "--segment", f"{seg[0]}:{seg[1]}")
    lab = LabelStore(session).get("0003")
    assert abs(lab.pick_frame - int(tr["pick_frame"])) <= 4
    assert abs(lab.place_frame - int(tr["place_frame"])) <= 4
    assert lab.segment == seg and lab.status == "confirmed"

    reach("label", "set", session, "4", "--reject", "actor stumbled")
    reach("label", "auto", session, "--redo")
    labels = LabelStore(session).load()
    assert labels["0004"].status == "rejected" and labels["0004"].reason == "actor stumbled"
    assert labels["0003"].status == "confirmed" and labels["0003"].segment == seg
    history = LabelStore(session).history("0004")
    assert history[0]["new"]["status"] == "auto" and history[-1]["new"]["status"] == "rejected"


def test_set_refuses_bad_frames_and_writes_nothing(session):
    before = (session / "labels.csv").read_text()
    proc = reach("label", "set", session, "5", "--pick-frame", 50, "--place-frame", 10, check=False)
    assert proc.returncode == 1 and "pick frame < place frame" in proc.stderr
    proc = reach("label", "set", session, "5", "--pick", "1,2", "--place", "0,0,2", check=False)
    assert proc.returncode == 2
    assert (session / "labels.csv").read_text() == before


def test_list_json(session):
    reach("label", "set", session, "4", "--reject", "actor stumbled")
    rows = reach_json("label", "list", session, "--json")
    assert [r["take"] for r in rows] == [f"{i:04d}" for i in range(1, 8)]
    for r in rows:
        assert {"take", "status", "pick", "place", "pick_frame", "place_frame", "segment",
                "hands", "source"} <= set(r)
        assert r["source"] == "sim"
        if r["status"] in ("auto", "confirmed"):
            assert len(r["pick"]) == 3 and len(r["place"]) == 3 and len(r["segment"]) == 2
    # Versions count the changes: one proposal each, then the rejection of 0004.
    assert {r["take"]: r["version"] for r in rows} == {
        "0001": 1, "0002": 1, "0003": 1, "0004": 2, "0005": 1, "0006": 1, "0007": 1}
    rejected = reach_json("label", "list", session, "--status", "rejected", "--json")
    assert [r["take"] for r in rejected] == ["0004"]
    text = reach("label", "list", session).stdout
    assert "0004   rejected" in text


def test_review_prompts_and_resumes(tmp_path):
    s = capture(tmp_path / "R", 5, 3)
    reach("label", "auto", s)
    first = reach("label", "review", s, "--all", "--by", "P-02", input="c\nr\nhand hidden\n20,60\nq\n")
    assert "[1/5]" in first.stdout and "stopped" in first.stdout
    labels = LabelStore(s).load()
    assert labels["0001"].status == "confirmed" and labels["0001"].labelled_by == "P-02"
    assert labels["0002"].status == "rejected" and labels["0002"].reason == "hand hidden"
    assert (labels["0003"].status, labels["0003"].pick_frame, labels["0003"].place_frame) == ("confirmed", 20, 60)
    assert labels["0004"].status == "auto"
    assert (s / "previews" / "0001.png").exists() and (s / "previews" / "0004.png").exists()
    # A second sitting starts where the first stopped.
    second = reach("label", "review", s, "--all", input="nonsense\ns\nc\n")
    assert "[1/2] 0004" in second.stdout and "not understood" in second.stdout
    assert LabelStore(s).get("0005").status == "confirmed"


def test_show_png_and_gif_show_goals_and_labelled_frames(session, tmp_path):
    lab = LabelStore(session).get("0001")
    png, gif = tmp_path / "t.png", tmp_path / "t.gif"
    reach("label", "show", session, "1", "--out", png)
    reach("label", "show", session, "1", "--out", gif)
    img = cv2.imread(str(png))
    pink = (img == np.array(PICK_RGB[::-1], np.uint8)).all(axis=2)
    cyan = (img == np.array(PLACE_RGB[::-1], np.uint8)).all(axis=2)
    assert pink.sum() > 500 and cyan.sum() > 500
    ok, anim = cv2.imreadanimation(str(gif))
    n = read_take(Session(session).take_path("0001")).n_frames
    assert ok and len(anim.frames) == n
    # The labelled frames are held longer than the others.
    assert anim.durations[lab.pick_frame] > 3 * anim.durations[0]
    assert anim.durations[lab.place_frame] > 3 * anim.durations[0]


# --- cleaning ------------------------------------------------------------------------------
def _sim_take(tmp_path, name="t.arrows", damage=None, extra_body=None, seed=4):
    """A noise-free simulated take written through TakeWriter, optionally damaged first."""
    from reach.capture.sim.actor import SimSource
    sim = SimSource(seed, noise=False).simulate(TakePlan(1))
    truth = sim.truth["positions"].astype(np.float64)
    frames = sim.frames
    if damage:
        frames = damage(frames)
    w = TakeWriter(tmp_path / name, {"take_id": "0001", "source": "sim"})
    for f in frames:
        bodies = list(f.bodies)
        if extra_body is not None:
            bodies.append(extra_body(f))
        w.write(SensorFrame(f.timestamp, bodies, f.floor), 0)
    w.close()
    return read_take(tmp_path / name), truth


def _edit(frames, fn):
    out = []
    for i, f in enumerate(frames):
        b = f.bodies[0]
        joints, states = b.joints.copy(), b.states.copy()
        fn(i, joints, states)
        out.append(SensorFrame(f.timestamp, [Body(b.tracking_id, joints, states, b.hand_left_state,
                                                b.hand_left_confidence, b.hand_right_state,
                                                b.hand_right_confidence)], f.floor))
    return out


def test_cleaning_repairs_swaps_jumps_and_gaps(tmp_path):
    arm = [(JOINT[a + "Left"], JOINT[a + "Right"]) for a in ("Elbow", "Wrist", "Hand", "HandTip", "Thumb")]

    def damage(frames):
        def fn(i, joints, states):
            if 30 <= i < 34:  # left and right arms exchanged for 4 frames
                for left, right in arm:
                    joints[[left, right]] = joints[[right, left]]
            if 50 <= i < 54:  # a foot recorded 40 cm off
                joints[JOINT["FootLeft"]] += (0.4, 0.0, -0.1)
            if 60 <= i < 63:  # a thumb not tracked: its position is meaningless
                states[JOINT["ThumbRight"]] = NOT_TRACKED
                joints[JOINT["ThumbRight"]] = (9.0, 9.0, 9.0)
        return _edit(frames, fn)

    take, truth = _sim_take(tmp_path, damage=damage)
    track = clean_track(take)
    assert track.counts["swapped_frames_repaired"] == 4
    assert track.counts["jumps_repaired"] >= 4 and track.counts["not_tracked_filled"] == 3
    err = np.linalg.norm(track.positions - truth, axis=-1)
    assert err[30:34].max() < 1e-6  # an exchange is undone exactly
    assert err[50:54, JOINT["FootLeft"]].max() < 0.05
    assert err[60:63, JOINT["ThumbRight"]].max() < 0.05
    assert track.repaired[30:34, JOINT["HandLeft"]].all() and not track.repaired[10].any()


def test_actor_is_the_longest_tracked_body_nearest_the_centre(tmp_path):
    def bystander(f):
        j = f.bodies[0].joints + np.array([1.4, 0.0, 1.5], np.float32)
        return Body(999, j, np.full(25, TRACKED, np.int8))

    take, _ = _sim_take(tmp_path, "a.arrows", extra_body=bystander)
    actor = int(take.body_ids()[0]) if take.body_ids()[0] != 999 else int(take.body_ids()[1])
    assert select_actor(take) == actor != 999


def test_auto_accounts_for_every_take_and_logs_only_changes(tmp_path):
    s = capture(tmp_path / "A", 3, 6)
    Session(s).reject_take("2", "redone: the actor dropped the cup")
    reach("label", "auto", s)
    labels = LabelStore(s).load()
    assert [labels[t].status for t in ("0001", "0002", "0003")] == ["auto", "rejected", "auto"]
    assert "dropped the cup" in labels["0002"].reason
    lines = (s / "labels.log.jsonl").read_text().splitlines()
    reach("label", "auto", s, "--redo")
    assert (s / "labels.log.jsonl").read_text().splitlines() == lines
    assert LabelStore(s).load() == labels


def test_check_truth_of_a_skeleton_only_session_reports_no_marker_figures(tmp_path):
    """Without colour, label auto looks for no markers: --check-truth must not report the
    markers as found in 0 % (a FAIL that would read as broken markers)."""
    s = tmp_path / "lab1"
    shutil.copytree(FIXTURES / "sim" / "lab1", s)
    proc = reach("label", "auto", s, "--check-truth", "--json")
    out = json.loads(proc.stdout)
    assert out["goals"] == "hands" and "check_truth_markers" not in out
    assert "markers against" not in proc.stderr
