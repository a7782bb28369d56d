"""The operator's take loop in-process: scripted answers, unattended runs, Ctrl-C."""

import logging
import os
import signal

import pytest

from reach.capture.operator import KEEP_QUESTION, REDO_REASON, START_QUESTION, Operator, RecordOptions
from reach.capture.protocol import make_protocol
from reach.capture.session import Session
from reach.capture.sim.actor import SimSource
from reach.core.frames import TakePlan
from reach.core.outcome import Outcome


class Script:
    """Answers the questions from a list, in turn, and records what was asked."""

    def __init__(self, answers):
        self.answers = list(answers)
        self.asked = []

    def ask(self, question):
        self.asked.append(question)
        return self.answers.pop(0)

    def watch_stop(self, stop):
        raise AssertionError("a sim take ends by itself: nothing waits for Enter")


class Recorder:
    """A Progress that keeps every call."""

    def __init__(self, on_note=None):
        self.calls = []
        self.on_note = on_note

    def start(self, total, label, unit=""):
        self.calls.append(("start", total, label, unit))

    def advance(self, n=1, note=None):
        self.calls.append(("advance", n, note))
        if note and self.on_note:
            self.on_note(note)

    def done(self):
        self.calls.append(("done",))

    def advanced(self):
        return sum(c[1] for c in self.calls if c[0] == "advance")


def _session(tmp_path):
    return Session.create_or_open(tmp_path / "S", subject="P01", sensor_kind="sim")


def _statuses(session):
    return [(e.take_id, e.status) for e in session.entries()]


def test_redo_marks_the_take_rejected_and_records_it_again_then_skip(tmp_path, caplog):
    session = _session(tmp_path)
    plans = make_protocol(2, seed=0)
    # take 1: start, redo; again: start, keep; take 2: skip.
    script = Script(["", "r", "", "", "s"])
    progress = Recorder()
    with caplog.at_level(logging.INFO, logger="reach"):
        run = Operator(session, SimSource(seed=3), plans, RecordOptions(speed=None), prompt=script,
                       progress=progress).run()
    assert script.asked == [START_QUESTION, KEEP_QUESTION, START_QUESTION, KEEP_QUESTION, START_QUESTION]
    assert script.answers == []
    assert [r.take_id for r in run.recorded] == ["0001", "0002"] and not run.aborted
    assert _statuses(Session.open(session.root)) == [("0001", "rejected"), ("0002", "complete")]
    assert Session.open(session.root).info["takes_rejected"] == {"0001": REDO_REASON}
    # Both planned takes were for the first plan: the second plan was skipped.
    reopened = Session.open(session.root)
    assert [reopened.read_take(t).metadata["plan_index"] for t in ("0001", "0002")] == [plans[0].index] * 2
    # Two planned takes, both gone past (one kept, one skipped); the bar is closed.
    assert progress.calls[0] == ("start", 2, "capture", "takes") and progress.calls[-1] == ("done",)
    assert progress.advanced() == 2
    lines = [r.getMessage() for r in caplog.records]
    p = plans[0]
    first = f"Take 1 of 2: pick ({p.pick[0]:+.2f}, {p.pick[1]:+.2f}, {p.pick[2]:+.2f}), place ({p.place[0]:+.2f}"
    assert sum(line.startswith(first) for line in lines) == 2
    assert any(line.startswith("Take 2 of 2: ") for line in lines)
    assert "  take 0001 marked rejected (file kept); recording again" in lines


def test_quit_before_the_first_take_records_nothing(tmp_path):
    session = _session(tmp_path)
    script = Script(["q"])
    run = Operator(session, SimSource(seed=3), [TakePlan(0), TakePlan(1)], RecordOptions(speed=None),
                   prompt=script).run()
    assert run.recorded == [] and run.outcome is Outcome.NOTHING
    assert session.take_paths() == []


def test_unattended_records_every_planned_take_in_turn(tmp_path):
    session = _session(tmp_path)
    plans = [TakePlan(5), TakePlan(6), TakePlan(7)]
    progress = Recorder()
    run = Operator(session, SimSource(seed=3), plans, RecordOptions(speed=None), progress=progress).run()
    assert run.complete == 3 and run.outcome is Outcome.COMPLETE
    assert _statuses(session) == [("0001", "complete"), ("0002", "complete"), ("0003", "complete")]
    assert [session.read_take(t).metadata["plan_index"] for t in ("0001", "0002", "0003")] == [5, 6, 7]
    assert progress.advanced() == 3
    # A note per frame while a take records, naming the take.
    notes = [c[2] for c in progress.calls if c[0] == "advance" and c[1] == 0]
    assert notes and all(n.startswith("take ") and n.endswith(" frames") for n in notes)
    assert {n.split(":")[0] for n in notes} == {"take 1", "take 2", "take 3"}
    last = [n for n in notes if n.startswith("take 1:")][-1]
    assert last == f"take 1: {run.recorded[0].frames} frames"


def test_ctrl_c_once_ends_the_take_cleanly_and_stops(tmp_path):
    session = _session(tmp_path)
    plans = [TakePlan(0), TakePlan(1), TakePlan(2)]

    def at_frame(note):
        if note == "take 1: 12 frames":
            os.kill(os.getpid(), signal.SIGINT)  # the operator's Ctrl-C

    operator = Operator(session, SimSource(seed=3), plans, RecordOptions(speed=1.0), progress=Recorder(at_frame))
    before = signal.getsignal(signal.SIGINT)
    with operator.sigint():
        run = operator.run()
    assert signal.getsignal(signal.SIGINT) is before  # the handler is put back
    assert not run.aborted and len(run.recorded) == 1
    full = len(SimSource(seed=3).simulate(plans[0]).frames)
    assert run.recorded[0].status == "complete" and 12 <= run.recorded[0].frames < full
    assert _statuses(Session.open(session.root)) == [("0001", "complete")]  # no further take


def test_ctrl_c_in_an_interactive_run_asks_nothing_more(tmp_path):
    session = _session(tmp_path)
    script = Script([""])
    operator = Operator(session, SimSource(seed=3), [TakePlan(0), TakePlan(1)], RecordOptions(speed=1.0),
                        prompt=script)
    operator.progress = Recorder(lambda note: note == "take 1: 5 frames" and operator.interrupt())
    run = operator.run()
    assert script.asked == [START_QUESTION] and len(run.recorded) == 1
    assert run.recorded[0].status == "complete"


def test_a_second_ctrl_c_aborts_keeping_the_take_as_recorded(tmp_path, caplog):
    session = _session(tmp_path)
    operator = Operator(session, SimSource(seed=3), [TakePlan(0), TakePlan(1)], RecordOptions(speed=1.0))

    def at_frame(note):
        if note == "take 1: 10 frames":
            operator.interrupt()
            operator.interrupt()

    operator.progress = Recorder(at_frame)
    with caplog.at_level(logging.INFO, logger="reach"):
        run = operator.run()
    assert run.aborted
    assert any(r.getMessage().startswith("Aborted: the current take was kept") for r in caplog.records)
    entries = Session.open(session.root).entries()
    assert [e.take_id for e in entries] == ["0001"]
    # Cut mid-take: on disk as far as it got, without a sidecar (it reads back as recovered).
    assert run.recorded == [] and entries[0].status == "recovered" and entries[0].frames == 10


@pytest.mark.parametrize("answer", ["q", "Q "])
def test_quit_after_a_take_keeps_it(tmp_path, answer):
    session = _session(tmp_path)
    script = Script(["", answer])
    run = Operator(session, SimSource(seed=3), [TakePlan(0), TakePlan(1)], RecordOptions(speed=None),
                   prompt=script).run()
    assert len(run.recorded) == 1 and _statuses(session) == [("0001", "complete")]
