"""The one way library work reports how far it has got.

Long work takes a `Progress` and calls `start(total, label, unit)` once per stretch of work,
`advance(n)` as items finish (with an optional short `note` on the item in hand) and `done()`
at the end. The library never draws anything: reach.cli.progress renders it on stderr, and
`NULL_PROGRESS` (the default everywhere) ignores it. Messages and warnings do not go through
here but through `logging.getLogger(__name__)` under the "reach" logger.
"""

from __future__ import annotations

from typing import Protocol


class Progress(Protocol):
    def start(self, total: float, label: str, unit: str = "") -> None:
        """A stretch of `total` items called `label` begins (a new one ends the previous)."""

    def advance(self, n: float = 1, note: str | None = None) -> None:
        """`n` more items are done; `note` (if given) replaces the note on the item in hand."""

    def done(self) -> None:
        """The stretch of work is over."""


class NullProgress:
    """A Progress that shows nothing."""

    def start(self, total: float, label: str, unit: str = "") -> None:
        pass

    def advance(self, n: float = 1, note: str | None = None) -> None:
        pass

    def done(self) -> None:
        pass


NULL_PROGRESS = NullProgress()

__all__ = ["Progress", "NullProgress", "NULL_PROGRESS"]
