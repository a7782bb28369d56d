"""The recording path: one take from a source into a session, paced, stoppable, crash-safe."""

from __future__ import annotations

import contextlib
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from reach import __version__
from reach.capture.colour import DEFAULT_SIZE, ColourError, ColourWriter, check_camera
from reach.capture.session import Session, now_iso
from reach.capture.truth import SimTruth, write_truth
from reach.core.errors import ReachError
from reach.core.frames import TICKS_PER_SECOND, SensorFrame, TakePlan
from reach.core.locking import exclusive, lock_path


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
    colour: dict | None = None  # the colour stream's sidecar (frames, drops), when colour was on


def _goal_list(goal):
    return None if goal is None else [float(v) for v in goal]


def record_take(
    session: Session,
    source,
    plan: TakePlan,
    *,
    speed: float | None = 1.0,
    duration_s: float | None = None,
    signal: StopSignal | None = None,
    on_frame: Callable[[int, SensorFrame], None] | None = None,
    flush_interval_s: float = 0.25,
    colour: bool = False,
    colour_size: tuple[int, int] | None = None,
    colour_quality: int = 90,
    detector: Callable | None = None,
) -> TakeResult:
    """Record one take. `speed`: playback rate for sources with their own timeline (sim,
    replay); None plays as fast as possible. Live sources arrive in real time and ignore it.

    `colour`: also store the source's colour frames (takes/NNNN.colour.arrows) at
    `colour_size` (default 1280x720, or a replayed take's own size), running `detector` on
    each full frame. It needs the session's video consent and a source with a colour camera."""
    signal = signal or StopSignal()
    simulated = None
    if hasattr(source, "simulate"):
        camera = _colour_camera(session, source) if colour else None
        simulated = source.simulate(plan)
        frames = source.with_colour(simulated) if camera is not None else iter(simulated.frames)
        truth = simulated.truth
        planned = {"pick": _goal_list(truth.get("planned_pick", plan.pick)),
                   "place": _goal_list(truth.get("planned_place", plan.place))}
    else:
        frames = source.frames(plan)
        camera = _colour_camera(session, source) if colour else None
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
    if camera is not None:
        metadata["colour_camera"] = camera
    # The id is claimed by creating the take file; only then is the truth written under it.
    take_id, writer = session.open_new_take(metadata, flush_interval_s=flush_interval_s)
    path = writer.path
    # Held until the sidecar is written: readers (the studio) see the take as being recorded,
    # not as recovered, while its stream grows.
    with _recording(path):
        colour_writer = None
        if camera is not None:

            size = colour_size or getattr(source, "colour_size", None) or DEFAULT_SIZE
            try:
                colour_writer = ColourWriter(session.colour_path(take_id), camera, size, colour_quality,
                                             detector, take_id=take_id, flush_interval_s=flush_interval_s)
            except BaseException:
                writer.abandon()
                raise
        return _record(session, source, plan, writer, take_id, path, simulated, speed, duration_s,
                       signal, on_frame, frames, colour_writer)


def _colour_camera(session, source) -> dict | None:
    """The source's colour camera model, checked, once colour is allowed: the session has
    video consent and the source delivers colour. Either missing is a one-line refusal."""

    if session.video_consent() is None:
        raise ReachError(f"{session.root}: colour video shows the subject and needs their consent: "
                         "record it with --video-consent REF (or capture with --no-colour)")
    camera = source.colour_camera() if hasattr(source, "colour_camera") else None
    if camera is None and getattr(source, "colour_optional", False):
        return None  # a replayed take recorded without colour is replayed without it
    if camera is None:
        raise ReachError(f"the {source.kind} source delivers no colour here (capture with --no-colour)")
    return check_camera(camera, f"{source.kind} source")


@contextlib.contextmanager
def _recording(path):

    with exclusive(path, "already being recorded"):
        try:
            yield
        finally:
            with contextlib.suppress(OSError):
                os.unlink(lock_path(path))


def _record(session, source, plan, writer, take_id, path, simulated, speed, duration_s, signal, on_frame,
            frames, colour_writer=None) -> TakeResult:
    def abandon():
        writer.abandon()
        if colour_writer is not None:
            colour_writer.abandon()

    if simulated is not None:
        try:
            truth_path = session.truth_path(take_id)
            write_truth(truth_path, SimTruth.from_arrays(simulated.truth, truth_path))
        except BaseException:
            abandon()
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
            if colour_writer is not None and frame.colour is not None:
                colour_writer.submit(frame.colour)
            if on_frame is not None:
                on_frame(writer.frames, frame)
    except BaseException:
        # A crash or a second Ctrl-C: keep what was recorded, without a sidecar. The take is
        # then read back as recovered, never lost.
        abandon()
        raise
    finally:
        if hasattr(source, "stop"):
            source.stop()
    if signal.abort.is_set():
        abandon()
        return TakeResult(take_id, path, writer.frames, writer.duration_s, "aborted", None)
    extra = {"plan_index": plan.index}
    if hasattr(source, "take_summary"):
        extra.update(source.take_summary())
    colour_sidecar = None
    if colour_writer is not None:

        try:
            colour_sidecar = colour_writer.close("complete")
            extra["colour"] = {"frames": colour_sidecar["frames"], "drops": colour_sidecar["drops"]}
        except ColourError as exc:
            # The skeleton is whole and is kept as complete; the colour stream, as far as it
            # was written, reads back as recovered.
            colour_sidecar = {"error": str(exc)}
            extra["colour"] = {"error": str(exc)}
    sidecar = writer.close("complete", extra)
    return TakeResult(take_id, path, writer.frames, writer.duration_s, "complete", sidecar, colour_sidecar)
