"""How a piece of library work ended, for the caller to act on (the command line maps it to
its exit status in one place, reach.cli.exits)."""

from __future__ import annotations

from enum import Enum


class Outcome(Enum):
    """COMPLETE: everything asked for was done. PARTIAL: some of it (what was left out is
    listed in the result). NOTHING: none of it; nothing was written."""

    COMPLETE = "complete"
    PARTIAL = "partial"
    NOTHING = "nothing"

    @classmethod
    def of(cls, done: int, left: int) -> Outcome:
        """The outcome of `done` items done and `left` left undone."""
        if done == 0:
            return cls.NOTHING
        return cls.PARTIAL if left else cls.COMPLETE


__all__ = ["Outcome"]
