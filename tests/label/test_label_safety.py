"""Labels that must land where they belong and nowhere else: the file name is the take's id,
writes never follow a link out of the session, the log repairs a CSV that lacks a change and
survives a torn line, takes with a clock running backwards are flagged, an output is never an
input, and non-finite goals are refused where they enter."""

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import FIXTURES, reach, reach_json

from reach.capture.session import Session
from reach.capture.takefile import TakeWriter, read_take, sidecar_path
from reach.core.frames import SensorFrame
from reach.label.propose import label_session
from reach.label.store import LabelStore


@pytest.fixture
def lab(tmp_path):
    return Path(shutil.copytree(FIXTURES / "sim" / "lab1", tmp_path / "lab1"))


def rewrite_take(src, dst, embedded_id, timestamps=None):
    """Write take `src` again as `dst`, with `embedded_id` inside the stream and, given, other
    timestamps."""
    take = read_take(src)
    w = TakeWriter(dst, {**take.metadata, "take_id": embedded_id})
    for i, f in enumerate(take.iter_frames()):
        ts = f.timestamp if timestamps is None else int(timestamps[i])
        w.write(SensorFrame(ts, f.bodies, f.floor), int(take.wall_time_ns[i]))
    w.close()


def one_line(stderr):
    return stderr.strip().count("\n") == 0


# --- the file name is the id ---------------------------------------------------------------
def test_a_copied_take_is_labelled_under_its_own_file_name(lab, tmp_path):
    reference = tmp_path / "ref"
    shutil.copytree(lab, reference)
    label_session(Session.open(reference), LabelStore(reference))
    takes = lab / "takes"
    shutil.copy(takes / "0002.arrows", takes / "0009.arrows")
    shutil.copy(sidecar_path(takes / "0002.arrows"), sidecar_path(takes / "0009.arrows"))
    rewrite_take(takes / "0003.arrows", takes / "0010.arrows", "../../x; not an id")
    proc = reach("label", "auto", lab)
    assert "0009.arrows: the stream calls itself take '0002'; labelled as take 0009" in proc.stderr
    assert "0010.arrows" in proc.stderr
    labels = LabelStore(lab).load()
    expected = LabelStore(reference).load()
    assert sorted(labels) == ["0001", "0002", "0003", "0004", "0005", "0006", "0007", "0009", "0010"]

    def frames(label):
        return (label.status, label.pick_frame, label.place_frame, label.pick, label.place)

    for tid in expected:
        assert frames(labels[tid]) == frames(expected[tid])
    assert frames(labels["0009"]) == frames(expected["0002"])
    assert frames(labels["0010"]) == frames(expected["0003"])
    assert labels["0002"].version == 1  # one proposal, not overwritten by its copy's


def test_label_auto_leaves_a_damaged_take_out_and_exits_3(lab):
    (lab / "takes" / "0008.arrows").mkdir()  # a folder named like a take
    proc = reach("label", "auto", lab, check=False)
    assert proc.returncode == 3, proc.stderr
    assert "left out: 1 damaged take(s)" in proc.stderr and "Traceback" not in proc.stderr
    rows = {r["take"]: r for r in reach_json("label", "list", lab, "--json")}
    assert rows["0008"]["status"] == "unlabeled" and "folder" in rows["0008"]["reason"]
    assert rows["0001"]["status"] == "auto"
    assert reach("label", "auto", lab, "--json", check=False).returncode == 3
    (lab / "takes" / "0008.arrows").rmdir()
    assert reach("label", "auto", lab, check=False).returncode == 0


# --- no write through a link ---------------------------------------------------------------
@pytest.mark.parametrize("name", ["labels.log.jsonl", "labels.csv"])
def test_a_label_file_linked_outside_the_session_is_never_written(lab, tmp_path, name):
    label_session(Session.open(lab), LabelStore(lab))
    outside = tmp_path / "elsewhere.txt"
    outside.write_bytes((lab / name).read_bytes())
    before = outside.read_bytes()
    (lab / name).unlink()
    (lab / name).symlink_to(outside)
    proc = reach("label", "set", lab, "2", "--reject", "dropped it", check=False)
    assert proc.returncode == 1 and one_line(proc.stderr)
    assert "outside" in proc.stderr and name in proc.stderr
    assert outside.read_bytes() == before
    assert (lab / name).is_symlink()


def test_a_lock_file_linked_outside_the_session_is_never_followed(lab, tmp_path):
    """The lock file is opened too: a link there must neither truncate nor touch its target,
    and the refusal is one line naming the lock file, not a bare OSError."""
    label_session(Session.open(lab), LabelStore(lab))
    outside = tmp_path / "precious.txt"
    outside.write_text("someone's data\n")
    lock = lab / ".labels.csv.lock"
    lock.unlink(missing_ok=True)
    lock.symlink_to(outside)
    before = (lab / "labels.csv").read_bytes()
    proc = reach("label", "set", lab, "2", "--reject", "dropped it", check=False)
    assert proc.returncode == 1 and one_line(proc.stderr), proc.stderr
    assert ".labels.csv.lock" in proc.stderr and "symbolic link" in proc.stderr
    assert "OSError" not in proc.stderr
    assert outside.read_text() == "someone's data\n" and (lab / "labels.csv").read_bytes() == before


# --- the log is the truth ------------------------------------------------------------------
def test_a_change_logged_but_missing_from_the_csv_is_replayed(lab):
    label_session(Session.open(lab), LabelStore(lab))
    csv_before = (lab / "labels.csv").read_text()
    # What a crash between the log append and the CSV rewrite leaves: written here by hand.
    old = next(r for r in csv.DictReader(csv_before.splitlines()) if r["take"] == "0003")
    new = {**old, "status": "rejected", "reason": "actor stumbled", "version": "2"}
    with open(lab / "labels.log.jsonl", "a") as f:
        f.write(json.dumps({"at": "t", "action": "set", "by": "P-01", "take": "0003",
                            "old": old, "new": new}) + "\n")
    proc = reach("label", "list", lab, "--json")
    rows = {r["take"]: r for r in json.loads(proc.stdout)}
    assert rows["0003"]["status"] == "rejected" and rows["0003"]["version"] == 2
    assert "replayed" in proc.stderr and "0003" in proc.stderr
    on_disk = {r["take"]: r for r in csv.DictReader(open(lab / "labels.csv"))}
    assert on_disk["0003"]["reason"] == "actor stumbled"
    assert reach("label", "list", lab).stderr == ""  # repaired once, quiet afterwards


def test_a_torn_last_log_line_is_skipped_and_the_next_append_starts_afresh(lab):
    label_session(Session.open(lab), LabelStore(lab))
    log = lab / "labels.log.jsonl"
    data = log.read_bytes()
    log.write_bytes(data[:-40])  # the last record cut short, as a full disk leaves it
    proc = reach("label", "set", lab, "2", "--reject", "hand hidden")
    assert "skipped" in proc.stderr and "line 7" in proc.stderr
    lines = log.read_bytes().split(b"\n")
    # (issue 23: the torn line is moved, whole, to the quarantine file instead of staying in
    # the log, so the new record follows the last whole one.)
    torn = data[:-40].split(b"\n")[-1]
    assert lines[-1] == b"" and lines[-3] == data.split(b"\n")[-3] and torn not in lines
    quarantined = json.loads((lab / "labels.log.quarantine.jsonl").read_text())
    assert bytes.fromhex(quarantined["bytes_hex"]) == torn
    last = json.loads(lines[-2])
    assert last["take"] == "0002" and last["new"]["status"] == "rejected"
    history = LabelStore(lab).history()
    assert len(history) == 7 and history[-1]["new"]["reason"] == "hand hidden"
    assert LabelStore(lab).get("2").status == "rejected"



def test_label_auto_shows_each_warning_once_and_lists_it_in_its_summary(lab):
    label_session(Session.open(lab), LabelStore(lab))
    log = lab / "labels.log.jsonl"
    log.write_bytes(log.read_bytes()[:-40])  # the last record torn
    # --check-truth reads the labels a second time, after the proposal did.
    proc = reach("label", "auto", lab, "--check-truth", "--json", check=False)
    torn = [line for line in proc.stderr.splitlines() if "skipped, not a whole label record" in line]
    assert len(torn) == 1 and torn[0].startswith(f"warning: {log}: line 7: "), proc.stderr
    summary = json.loads(proc.stdout)  # the JSON alone on stdout
    assert summary["warnings"] == [torn[0].removeprefix("warning: ")]


def test_proposing_counts_each_take_on_the_progress(lab):
    calls = []

    class Recorded:
        def start(self, total, label, unit=""):
            calls.append(("start", total, label, unit))

        def advance(self, n=1, note=None):
            calls.append(("advance", n))

        def done(self):
            calls.append(("done",))
    session = Session.open(lab)
    summary = label_session(session, LabelStore(lab), progress=Recorded())
    takes = len(session.take_paths())
    assert summary["takes"] == takes
    assert calls == [("start", takes, "Labelling", "takes"), *[("advance", 1)] * takes, ("done",)]

# --- a clock running backwards -------------------------------------------------------------
def test_timestamps_running_backwards_are_flagged_for_review(lab):
    takes = lab / "takes"
    ts = read_take(takes / "0001.arrows").timestamps.copy()
    ts[40], ts[41] = ts[41], ts[40]
    ts[60] = ts[59]
    rewrite_take(takes / "0001.arrows", takes / "0008.arrows", "0008", ts)
    out = reach_json("label", "auto", lab, "--json")
    assert out["proposed"] == 7
    labels = LabelStore(lab).load()
    assert labels["0001"].confidence == 1.0 and not labels["0001"].review
    flagged = labels["0008"]
    assert flagged.review and flagged.confidence < 0.6
    assert "timestamps do not increase at 2 frame(s)" in flagged.reason
    # Still a usable proposal: measured on evenly spaced frames, the goals stay near the
    # original take's (the simulator drops frames, so the moments can shift a few frames).
    assert np.linalg.norm(np.subtract(flagged.pick, labels["0001"].pick)) < 0.05
    assert np.linalg.norm(np.subtract(flagged.place, labels["0001"].place)) < 0.05


# --- an output is never an input -----------------------------------------------------------
def test_show_refuses_an_output_that_is_one_of_its_inputs(lab, tmp_path):
    label_session(Session.open(lab), LabelStore(lab))
    take = lab / "takes" / "0001.arrows"
    before = take.read_bytes(), (lab / "labels.csv").read_bytes()
    link = tmp_path / "preview.png"
    link.symlink_to(take)
    for out in (link, lab / "labels.csv", take):
        proc = reach("label", "show", lab, "1", "--out", out, check=False)
        assert proc.returncode == 1 and one_line(proc.stderr) and "one of the inputs" in proc.stderr
    assert (take.read_bytes(), (lab / "labels.csv").read_bytes()) == before


# --- non-finite goals ----------------------------------------------------------------------
@pytest.mark.parametrize("value,said", [("nan", "finite"), ("inf", "finite"), ("1e308", "10")])
def test_non_finite_or_far_goals_in_labels_csv_are_refused_naming_file_and_row(lab, value, said):
    (lab / "labels.csv").write_text(
        "take,status,pick_frame,place_frame,pick_x,pick_y,pick_z,place_x,place_y,place_z\n"
        "0001,auto,10,40,0.1,0.2,2.0,0.3,0.1,2.0\n"
        f"0002,auto,10,40,{value},0.2,2.0,0.3,0.1,2.0\n")
    for args in (("label", "list", lab), ("build-dataset", lab, "--out", lab.parent / "D")):
        proc = reach(*args, check=False)
        error = proc.stderr.strip().splitlines()[-1]  # build-dataset says "Building" first
        assert proc.returncode == 1 and error.startswith("Error: "), proc.stderr
        assert "labels.csv: line 3" in error and said in error
    assert not (lab.parent / "D").exists()


def test_label_set_refuses_non_finite_goals_and_writes_nothing(lab):
    for goal in ("nan,0,2", "0,inf,2", "0,0,-inf"):
        proc = reach("label", "set", lab, "1", "--pick", goal, "--place", "0.1,0.1,2", check=False)
        assert proc.returncode != 0 and one_line(proc.stderr) and "--pick" in proc.stderr
    assert not (lab / "labels.csv").exists() and not (lab / "labels.log.jsonl").exists()
