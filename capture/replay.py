"""Replay: recorded takes played back through the recording path, frame for frame."""

from __future__ import annotations

from pathlib import Path

from ..errors import SessionError
from .frames import TakePlan
from .session import TAKE_RE, Session
from .takefile import Take, read_take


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
    """Plays takes back in order; take k of the replay is the k-th source take."""

    kind = "replay"
    paced = True

    def __init__(self, spec):
        self.paths = resolve_takes(spec)
        self._current: Take | None = None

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
        return self._current.iter_frames()

    def stop(self) -> None:
        pass

    def take_metadata(self) -> dict:
        if self._current is None:
            return {}
        return {"replay_of": str(self._current.path), "replay_of_status": self._current.status,
                "original_source": self._current.metadata.get("source")}


def is_take_file(path) -> bool:
    return bool(TAKE_RE.match(Path(path).name))
