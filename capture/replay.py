"""Replay: recorded takes played back through the recording path, frame for frame."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from reach.capture.colour import colour_path, read_colour
from reach.capture.session import TAKE_RE, Session
from reach.capture.takefile import Take, read_take
from reach.core.errors import SessionError
from reach.core.frames import ColourImage, TakePlan


def resolve_takes(spec) -> list[Path]:
    """A take file, a session folder (all its takes), or SESSION/TAKE_ID."""
    p = Path(spec)
    if p.is_file() and p.suffix == ".arrows":
        return [p]
    if p.is_dir() and (p / "session.json").exists():
        paths = Session(p).take_paths()
        if not paths:
            raise SessionError(f"{p}: session has no takes to replay")
        return paths
    if not p.exists() and p.parent.is_dir() and (p.parent / "session.json").exists():
        return [Session(p.parent).take_path(p.name)]
    raise SessionError(f"{spec}: not a take file, a session, or SESSION/TAKE")


class ReplaySource:
    """Plays takes back in order; take k of the replay is the k-th source take.

    A take's colour stream, when it has one, is replayed with it: each colour frame rides on
    the body frame it was recorded beside (the first whose host time is not earlier), with its
    own device timestamp, JPEG bytes and detections unchanged."""

    kind = "replay"
    paced = True
    colour_optional = True  # takes recorded without colour replay without it

    def __init__(self, spec, colour: bool = True):
        self.paths = resolve_takes(spec)
        self.colour = bool(colour)  # False: colour streams are not even read
        self._current: Take | None = None
        self._colour = None
        self._unplaced = 0

    def plans(self) -> list[TakePlan]:
        plans = []
        for i, path in enumerate(self.paths, start=1):
            meta = read_take(path).metadata
            planned = meta.get("planned") or {}
            pick, place = planned.get("pick"), planned.get("place")
            plans.append(TakePlan(i, tuple(pick) if pick else None, tuple(place) if place else None))
        return plans

    def frames(self, plan: TakePlan):
        # Loaded here, not lazily, so take_metadata() can name the original before recording.
        self._current = read_take(self.paths[plan.index - 1])
        stream = colour_path(self._current.path)
        self._colour = read_colour(stream) if self.colour and stream.exists() else None
        if self._colour is None:
            return self._current.iter_frames()
        return self._with_colour(self._current, self._colour)

    def _with_colour(self, take: Take, stream):
        # Colour frame k goes with the first body frame that arrived at or after it; two
        # colour frames never share one body frame (each later one moves on a frame). Those
        # pushed past the last body frame are counted in the sidecar, not silently lost.
        at = _strictly_increasing(np.searchsorted(take.wall_time_ns, stream.host_time_ns, side="left"))
        by_frame = {int(f): k for k, f in enumerate(at) if f < take.n_frames}
        self._unplaced = stream.n_frames - len(by_frame)
        for f, frame in enumerate(take.iter_frames()):
            k = by_frame.get(f)
            if k is not None:
                frame.colour = ColourImage(int(stream.device_timestamps[k]), time.time_ns(), stream.frame(k),
                                           stream.jpeg_bytes(k), stream.detections(k))
            yield frame

    @property
    def colour_size(self):
        """The size the replayed take's colour was stored at: replayed frames keep it."""
        if self._colour is None:
            return None
        size = self._colour.metadata.get("stored_size")
        return tuple(size) if isinstance(size, list) and len(size) == 2 else None

    def colour_camera(self) -> dict | None:
        return None if self._colour is None else self._colour.camera

    def take_summary(self) -> dict:
        return {"colour_frames_not_replayed": self._unplaced} if self._colour is not None else {}

    def stop(self) -> None:
        pass

    def take_metadata(self) -> dict:
        if self._current is None:
            return {}
        return {"replay_of": str(self._current.path), "replay_of_status": self._current.status,
                "original_source": self._current.metadata.get("source")}


def _strictly_increasing(at: np.ndarray) -> np.ndarray:
    """Frame indices made strictly increasing by moving each clash one frame on."""
    out = np.array(at, np.int64)
    for k in range(1, len(out)):
        out[k] = max(out[k], out[k - 1] + 1)
    return out


def is_take_file(path) -> bool:
    return bool(TAKE_RE.match(Path(path).name))


def replay_inside(paths, session_dir) -> Path | None:
    """The first replayed take that lies inside `session_dir`, or None: a capture never writes
    into the session it replays from (its output is not an input)."""
    target = Path(session_dir).resolve()
    for p in paths:
        if target in Path(p).resolve().parents:
            return Path(p)
    return None
