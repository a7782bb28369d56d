"""The recording path: one take from a source into a session, paced, stoppable, crash-safe."""

from __future__ import annotations

import contextlib
import os
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .. import __version__
from .frames import TICKS_PER_SECOND, BodyFrame, TakePlan
from .session import Session, now_iso


@dataclass
class StopSignal:
    """Set by the operator (Enter, Ctrl-C) to end the current take; `abort` to end everything."""

    stop: threading.Event = field(default_factory=threading.Event)
    abort: threading.Event = field(default_factory=threading.Event)

    def reset(self):
        self.stop.clear()


@dataclass
class TakeResult:
    take_id: str
    path: object
    frames: int
    duration_s: float
    status: str  # complete, aborted (stream left without sidecar: read back as recovered)
    sidecar: dict | None


def _goal_list(goal):
    return None if goal is None else [float(v) for v in goal]


def save_truth(path, truth: dict) -> None:
    """Write a simulated take's truth (npz) whole, before its frames are recorded and only
    under an id this process has claimed. It is linked into place rather than renamed, so
    even then it never replaces a file another process made (FileExistsError instead)."""
    arrays = {}
    for key, value in truth.items():
        if isinstance(value, str):
            arrays[key] = np.array(value)
        else:
            arrays[key] = np.asarray(value)
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".npz", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
        os.chmod(tmp, 0o644)
        os.link(tmp, path)
    finally:
        os.unlink(tmp)


def record_take(
    session: Session,
    source,
    plan: TakePlan,
    *,
    speed: float | None = 1.0,
    duration_s: float | None = None,
    signal: StopSignal | None = None,
    on_frame: Callable[[int, BodyFrame], None] | None = None,
    flush_interval_s: float = 0.25,
) -> TakeResult:
    """Record one take. `speed`: playback rate for sources with their own timeline (sim,
    replay); None plays as fast as possible. Live sources arrive in real time and ignore it."""
    signal = signal or StopSignal()
    simulated = None
    if hasattr(source, "simulate"):
        simulated = source.simulate(plan)
        frames = iter(simulated.frames)
        truth = simulated.truth
        planned = {"pick": _goal_list(truth.get("planned_pick", plan.pick)),
                   "place": _goal_list(truth.get("planned_place", plan.place))}
    else:
        frames = source.frames(plan)
        planned = ({"pick": _goal_list(plan.pick), "place": _goal_list(plan.place)}
                   if plan.pick is not None else None)
    metadata = {
        "session": session.name,
        "source": source.kind,
        "planned": planned,
        "plan_index": plan.index,
        "hands_planned": plan.hands,
        "started": now_iso(),
        "reach_version": __version__,
        **source.take_metadata(),
    }
    # The id is claimed by creating the take file; only then is the truth written under it.
    take_id, writer = session.open_new_take(metadata, flush_interval_s=flush_interval_s)
    path = writer.path
    # Held until the sidecar is written: readers (the studio) see the take as being recorded,
    # not as recovered, while its stream grows.
    with _recording(path):
        return _record(session, source, plan, writer, take_id, path, simulated, speed, duration_s,
                       signal, on_frame, frames)


@contextlib.contextmanager
def _recording(path):
    from ..locking import exclusive, lock_path

    with exclusive(path, "already being recorded"):
        try:
            yield
        finally:
            with contextlib.suppress(OSError):
                os.unlink(lock_path(path))


def _record(session, source, plan, writer, take_id, path, simulated, speed, duration_s, signal, on_frame,
            frames) -> "TakeResult":
    if simulated is not None:
        try:
            save_truth(session.truth_path(take_id), simulated.truth)
        except BaseException:
            writer.abandon()
            raise
    paced = getattr(source, "paced", source.kind in ("sim", "replay")) and speed is not None
    t0_wall = None
    ts0 = None
    try:
        for frame in frames:
            if ts0 is None:
                ts0, t0_wall = frame.timestamp, time.monotonic()
            elapsed_s = (frame.timestamp - ts0) / TICKS_PER_SECOND
            if duration_s is not None and elapsed_s > duration_s:
                break
            if paced:
                due = t0_wall + elapsed_s / speed
                while True:
                    wait = due - time.monotonic()
                    if wait <= 0 or signal.stop.is_set():
                        break
                    time.sleep(min(wait, 0.05))
            if signal.stop.is_set():
                break
            writer.write(frame)
            if on_frame is not None:
                on_frame(writer.frames, frame)
    except BaseException:
        # A crash or a second Ctrl-C: keep what was recorded, without a sidecar. The take is
        # then read back as recovered, never lost.
        writer.abandon()
        raise
    finally:
        if hasattr(source, "stop"):
            source.stop()
    if signal.abort.is_set():
        writer.abandon()
        return TakeResult(take_id, path, writer.frames, writer.duration_s, "aborted", None)
    extra = {"plan_index": plan.index}
    if hasattr(source, "take_summary"):
        extra.update(source.take_summary())
    sidecar = writer.close("complete", extra)
    return TakeResult(take_id, path, writer.frames, writer.duration_s, "complete", sidecar)
