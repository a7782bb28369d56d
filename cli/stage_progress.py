"""Progress of work done in stages (the demo's capture then training, ablate's variants): one
Progress bar (rate and time left) per stage, and messages printed without breaking a bar.

The library reports through callbacks (a step count, a message); the command passes
`StageProgress.step` and `StageProgress.message` into them.
"""

from __future__ import annotations

import sys

from reach.cli.progress import Progress


class StageProgress:
    """Opens a bar when a stage's first step arrives and closes it when another stage starts,
    when a message arrives after the bar finished, or on close()."""

    def __init__(self, stream=None, tty: bool | None = None, clock=None):
        self._stream, self._tty, self._clock = stream, tty, clock
        self._stage: str | None = None
        self._bar: Progress | None = None

    def step(self, stage: str, done: float, total: float, unit: str = "") -> None:
        """`done` of `total` of `stage` are done."""
        if self._bar is None or stage != self._stage:
            self.close()
            self._stage = stage
            self._bar = Progress(total, stage, unit, stream=self._stream, tty=self._tty,
                                 **({"clock": self._clock} if self._clock else {}))
        self._bar.set(done)

    def message(self, text: str) -> None:
        """A line of its own: beneath a bar still running, or after the finished one."""
        if self._bar is not None and self._bar.done < self._bar.total:
            self._bar.message(text)
            return
        self.close()
        stream = self._stream if self._stream is not None else sys.stderr
        stream.write(text + "\n")
        stream.flush()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
        self._bar, self._stage = None, None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
