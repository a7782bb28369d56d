"""The operator's take loop: record a session's planned takes one by one, guided by prompts or
unattended.

For each planned take the operator is told which it is (take k of N, the planned goals),
starts it (Enter), may skip it or quit; a live sensor without a fixed duration records until
Enter. After the take they keep it, redo it (the redone take is kept on disk and marked
rejected in the session) or quit. Without a prompt (`reach capture --yes`, the demo) every
take is recorded in turn. Ctrl-C (`Operator.interrupt`) ends the current take cleanly and
stops after it; a second one aborts, leaving the current take as recorded so far (it reads
back as recovered).

Messages go to `logging.getLogger(__name__)`, progress (takes done) to a
reach.core.progress.Progress; the prompts to a `Prompt`, which the command line answers from
the terminal and tests from a script.
"""

from __future__ import annotations

import contextlib
import logging
import signal as signal_module
import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from reach.capture.recorder import StopSignal, TakeResult, record_take
from reach.capture.session import Session
from reach.core.frames import TakePlan
from reach.core.outcome import Outcome
from reach.core.progress import NULL_PROGRESS, Progress

log = logging.getLogger(__name__)

START_QUESTION = "  Enter to start, s to skip, q to quit"
KEEP_QUESTION = "  Enter to keep, r to redo, q to quit"
REDO_REASON = "redone by the operator"


class Prompt(Protocol):
    """What the operator answers: `ask` returns the answer to a question ("" for Enter);
    `watch_stop` arranges for the operator's Enter to set `stop.stop` while a live take
    records (it returns at once)."""

    def ask(self, question: str) -> str: ...

    def watch_stop(self, stop: StopSignal) -> None: ...


@dataclass
class RecordOptions:
    """How each take is recorded (see reach.capture.recorder.record_take)."""

    speed: float | None = 1.0       # playback rate of sim and replay; None: as fast as possible
    duration_s: float | None = None  # end each take after this long (else Enter or its own end)
    colour: bool = False
    colour_size: tuple[int, int] | None = None
    detector: Callable | None = None


@dataclass
class CaptureRun:
    """What an operator's session of takes recorded, in order (redone takes included)."""

    recorded: list[TakeResult] = field(default_factory=list)
    aborted: bool = False  # a second Ctrl-C ended it mid-take

    @property
    def complete(self) -> int:
        return sum(r.status == "complete" for r in self.recorded)

    @property
    def outcome(self) -> Outcome:
        return Outcome.of(self.complete, len(self.recorded) - self.complete)


def format_goal(goal) -> str:
    return "(" + ", ".join(f"{v:+.2f}" for v in goal) + ")" if goal is not None else "free"


class Operator:
    """Records `plans` from `source` into `session`, take by take. `prompt` None: unattended
    (every take in turn, no questions). `live`: the source is a live sensor, whose takes end
    on the operator's Enter when no duration is given. `announce` False: no line per take
    (the demo records hundreds unattended; the progress still counts them)."""

    def __init__(self, session: Session, source, plans: Sequence[TakePlan],
                 options: RecordOptions | None = None, prompt: Prompt | None = None,
                 progress: Progress = NULL_PROGRESS, live: bool = False, announce: bool = True):
        self.session, self.source, self.plans = session, source, list(plans)
        self.options = options or RecordOptions()
        self.prompt, self.progress, self.live, self.announce = prompt, progress, live, announce
        self.stop = StopSignal()
        self.interrupts = 0

    # --- Ctrl-C ------------------------------------------------------------------------
    def interrupt(self) -> None:
        """The operator's Ctrl-C: the first ends the current take cleanly and stops after it;
        the second aborts (raises KeyboardInterrupt where the loop is)."""
        self.interrupts += 1
        if self.interrupts == 1:
            log.info("\nCtrl-C: ending this take cleanly (press again to abort)")
            self.stop.stop.set()
            return
        self.stop.abort.set()
        raise KeyboardInterrupt

    @contextlib.contextmanager
    def sigint(self) -> Iterator[None]:
        """SIGINT calls `interrupt` while inside (only where signals can be handled: the main
        thread; elsewhere nothing is installed)."""
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        old = signal_module.signal(signal_module.SIGINT, lambda signum, frame: self.interrupt())
        try:
            yield
        finally:
            signal_module.signal(signal_module.SIGINT, old)

    # --- the loop ------------------------------------------------------------------------
    def run(self) -> CaptureRun:
        """Record the planned takes; returns what was recorded. A second Ctrl-C gives a run
        marked aborted (the take in hand kept as recorded so far)."""
        run = CaptureRun()
        n = len(self.plans)
        self.progress.start(n, "capture", "takes")
        try:
            self._loop(run, n)
        except KeyboardInterrupt:
            log.info("Aborted: the current take was kept as recorded so far (it reads back as recovered).")
            run.aborted = True
        finally:
            self.progress.done()
        return run

    def _loop(self, run: CaptureRun, n: int) -> None:
        opts, frames_so_far = self.options, 0
        k = 0
        while k < n:
            plan = self.plans[k]
            label = f"Take {k + 1} of {n}: pick {format_goal(plan.pick)}, place {format_goal(plan.place)}"
            if plan.hands:
                label += f", {plan.hands} hand(s)"
            self._say(label)
            if self.prompt is not None:
                answer = self._ask(START_QUESTION)
                if answer == "q":
                    return
                if answer == "s":
                    self.progress.advance(1, note="")
                    k += 1
                    continue
                if opts.duration_s is None and self.live:
                    self.prompt.watch_stop(self.stop)
                    log.info("  recording: Enter to stop")
            self.stop.reset()

            def on_frame(frames, frame, k=k):
                self.progress.advance(0, note=f"take {k + 1}: {frames} frames")

            result = record_take(
                self.session, self.source, plan, speed=opts.speed, duration_s=opts.duration_s,
                signal=self.stop, on_frame=on_frame,
                colour=opts.colour, colour_size=opts.colour_size, detector=opts.detector)
            frames_so_far += result.frames
            self._say(f"  take {k + 1}/{n} ({result.take_id}): {result.frames} frames, "
                      f"{result.duration_s:.2f} s, {result.status}; {frames_so_far} frames so far"
                      + _colour_note(result.colour))
            run.recorded.append(result)
            if self.interrupts:
                self.progress.advance(1, note="")
                return
            if self.prompt is not None:
                answer = self._ask(KEEP_QUESTION)
                if answer == "r":
                    self.session.reject_take(result.take_id, REDO_REASON)
                    log.info(f"  take {result.take_id} marked rejected (file kept); recording again")
                    continue
                if answer == "q":
                    self.progress.advance(1, note="")
                    return
            self.progress.advance(1, note="")
            k += 1

    def _say(self, text: str) -> None:
        if self.announce:
            log.info(text)

    def _ask(self, question: str) -> str:
        return self.prompt.ask(question).strip().lower()


def _colour_note(colour: dict | None) -> str:
    if not colour:
        return ""
    if "error" in colour:
        return f"; colour failed: {colour['error']}"
    return f"; colour {colour['frames']} frames, {colour['drops']} dropped"


__all__ = ["Operator", "Prompt", "RecordOptions", "CaptureRun", "format_goal",
           "START_QUESTION", "KEEP_QUESTION", "REDO_REASON"]
