"""Goals that carry their frame: a pick and a place position in metres, in camera space (what
`label set --pick` and a capture protocol give) or in a take's body frame (what the dataset
holds, `reach sample` and the model take). Converting between the two goes through the take's
BodyFrame; a goal in the wrong frame is refused where the frame matters instead of being read
as the other one.

`Goals` is a batch (n pairs) with `from_array((n, 6))` / `as_array()` for the pick-then-place
layout the dataset and the model use; `GoalPair` is one pair. Coordinates are checked where
they enter: finite and within checks.MAX_POSITION_M.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from reach.core.bodyframe import BodyFrame
from reach.core.checks import ValueRangeError, position
from reach.core.errors import GoalError

Frame = Literal["camera", "body"]
FRAMES: tuple[str, ...] = ("camera", "body")


def _frame(frame) -> str:
    if frame not in FRAMES:
        raise GoalError(f"goal frame must be one of {', '.join(FRAMES)}, not {frame!r}")
    return frame


def _checked(values, what: str, shape: tuple | None) -> np.ndarray:
    try:
        a = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise GoalError(f"{what} must be numbers, not {values!r}") from None
    if shape is not None and a.shape != shape:
        raise GoalError(f"{what} must have shape {shape}, got {a.shape}")
    try:
        a = position(a, what).copy()
    except ValueRangeError as exc:
        raise GoalError(str(exc)) from None
    a.flags.writeable = False
    return a


def _convert(points: np.ndarray, source: str, target: str, body_frame: BodyFrame | None) -> np.ndarray:
    if source == target:
        return points
    if body_frame is None:
        raise GoalError(f"goals in {source} space need the take's body frame to move to {target} space")
    return body_frame.to_body(points) if target == "body" else body_frame.to_camera(points)


@dataclass(frozen=True, eq=False)  # arrays: == would be elementwise
class GoalPair:
    """One pick and place (3,) each, metres, in `frame`."""

    pick: np.ndarray
    place: np.ndarray
    frame: Frame

    def __post_init__(self):
        object.__setattr__(self, "frame", _frame(self.frame))
        object.__setattr__(self, "pick", _checked(self.pick, "pick", (3,)))
        object.__setattr__(self, "place", _checked(self.place, "place", (3,)))

    def as_array(self) -> np.ndarray:
        """(6,): pick then place."""
        return np.concatenate([self.pick, self.place])

    def in_frame(self, frame: Frame, body_frame: BodyFrame | None = None) -> GoalPair:
        """The same pair in `frame`, through `body_frame` when the frame changes."""
        frame = _frame(frame)
        return GoalPair(_convert(self.pick, self.frame, frame, body_frame),
                        _convert(self.place, self.frame, frame, body_frame), frame)


@dataclass(frozen=True, eq=False)
class Goals:
    """n goal pairs: `pick` and `place` (n, 3) each, metres, in `frame`."""

    pick: np.ndarray
    place: np.ndarray
    frame: Frame

    def __post_init__(self):
        object.__setattr__(self, "frame", _frame(self.frame))
        pick = _checked(self.pick, "pick", None)
        if pick.ndim != 2 or pick.shape[1] != 3:
            raise GoalError(f"pick must have shape (n, 3), got {pick.shape}")
        object.__setattr__(self, "pick", pick)
        object.__setattr__(self, "place", _checked(self.place, "place", pick.shape))

    @classmethod
    def from_array(cls, goals, frame: Frame) -> Goals:
        """From (n, 6) pick then place."""
        try:
            a = np.asarray(goals, dtype=np.float64)
        except (TypeError, ValueError):
            raise GoalError(f"goals must be numbers, not {goals!r}") from None
        if a.ndim != 2 or a.shape[1] != 6:
            raise GoalError(f"goals must have shape (n, 6), pick then place, got {a.shape}")
        try:
            position(a, "goal")
        except ValueRangeError as exc:
            raise GoalError(str(exc)) from None
        return cls(a[:, :3], a[:, 3:], frame)

    @classmethod
    def of(cls, pairs: list[GoalPair]) -> Goals:
        """A batch of pairs, all in one frame."""
        frames = {p.frame for p in pairs}
        if len(frames) != 1:
            raise GoalError(f"a batch of goals holds one frame, not {sorted(frames) or 'none'}")
        return cls(np.stack([p.pick for p in pairs]), np.stack([p.place for p in pairs]), frames.pop())

    def as_array(self) -> np.ndarray:
        """(n, 6): pick then place."""
        return np.concatenate([self.pick, self.place], axis=1)

    def __len__(self) -> int:
        return len(self.pick)

    def __getitem__(self, i: int) -> GoalPair:
        return GoalPair(self.pick[i], self.place[i], self.frame)

    def repeat(self, k: int) -> Goals:
        """Each pair k times in a row (k samples per pair)."""
        return Goals(np.repeat(self.pick, k, 0), np.repeat(self.place, k, 0), self.frame)

    def in_frame(self, frame: Frame, body_frame: BodyFrame | None = None) -> Goals:
        """The same goals in `frame`, through `body_frame` when the frame changes."""
        frame = _frame(frame)
        return Goals(_convert(self.pick, self.frame, frame, body_frame),
                     _convert(self.place, self.frame, frame, body_frame), frame)

    def require(self, frame: Frame, what: str = "goals") -> Goals:
        """These goals, or GoalError when they are in another frame (no silent reading of
        camera-space goals as body-frame ones)."""
        if self.frame != _frame(frame):
            raise GoalError(f"{what} must be in {frame} space, got {self.frame} space")
        return self


__all__ = ["Frame", "FRAMES", "GoalPair", "Goals"]
