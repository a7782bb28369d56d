"""Progress and messages of long work on stderr: a live bar with rate and time left on a
terminal, plain lines (every 5 %, also with rate and time left) in logs and pipes.

    with Progress(total=60, label="capture", unit="takes") as bar:
        for ...:
            bar.update(1)

Library code never prints. It reports progress through reach.core.progress.Progress, which
`StderrProgress` renders here, and messages through `logging.getLogger("reach")`, which
`install_logging()` sends to stderr (beneath a running bar without breaking it). Both look
up `sys.stderr` when they write, so a command run in-process with swapped streams writes to
the streams of that run; `--json` output stays alone on stdout.
"""

from __future__ import annotations

import contextlib
import logging
import sys
import time
from collections.abc import Iterator

# The bars open now, innermost last: a log message is written beneath the innermost one.
_OPEN_BARS: list = []


def format_duration(seconds: float) -> str:
    """Whole seconds as m:ss or h:mm:ss."""
    if seconds != seconds or seconds == float("inf"):
        return "?"
    s = int(round(max(seconds, 0.0)))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class Progress:
    """Counts `done` of `total` items and shows rate and estimated time left."""

    BAR_WIDTH = 24
    REDRAW_S = 0.1
    MIN_RATE_S = 1.0  # no rate or time left is shown before this much time has passed

    def __init__(self, total: float, label: str, unit: str = "", stream=None, tty: bool | None = None,
                 clock=time.monotonic):
        self.total = max(float(total), 0.0)
        self.label, self.unit = label, unit
        self.stream = stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.clock = clock
        self.started = clock()
        self.done = 0.0
        self._last_draw = float("-inf")
        self._last_step = -1
        self._note = ""
        self._open = True
        _OPEN_BARS.append(self)

    # what is shown
    def rate(self) -> float:
        elapsed = self.clock() - self.started
        return self.done / elapsed if elapsed > 0 else 0.0

    def eta_s(self) -> float:
        r = self.rate()
        return (self.total - self.done) / r if r > 0 else float("inf")

    def line(self) -> str:
        frac = min(self.done / self.total, 1.0) if self.total else 1.0
        unit = f" {self.unit}" if self.unit else ""
        count = f"{self.done:g}/{self.total:g}{unit}"
        rate = self.rate()
        if self.clock() - self.started < self.MIN_RATE_S:
            # Too soon to tell: one quick first step would promise thousands a second.
            tail = f"{count}, {format_duration(self.clock() - self.started)} elapsed"
            note = f" ({self._note})" if self._note else ""
            if self.tty:
                filled = int(round(frac * self.BAR_WIDTH))
                return f"{self.label} [{'#' * filled}{'-' * (self.BAR_WIDTH - filled)}] {frac * 100:3.0f}% {tail}{note}"
            return f"{self.label}: {frac * 100:.0f}% {tail}{note}"
        if rate == 0 or rate >= 1:
            rate_s = f"{rate:,.0f}{unit}/s" if rate >= 100 else f"{rate:.3g}{unit}/s"
        else:
            rate_s = f"{1 / rate:.3g} s each"
        tail = f"{count}, {rate_s}, {format_duration(self.clock() - self.started)} elapsed, " \
               f"{format_duration(self.eta_s())} left"
        note = f" ({self._note})" if self._note else ""
        if self.tty:
            filled = int(round(frac * self.BAR_WIDTH))
            bar = "#" * filled + "-" * (self.BAR_WIDTH - filled)
            return f"{self.label} [{bar}] {frac * 100:3.0f}% {tail}{note}"
        return f"{self.label}: {frac * 100:.0f}% {tail}{note}"

    # updates
    def update(self, n: float = 1, note: str | None = None) -> None:
        self.set(self.done + n, note)

    def set(self, done: float, note: str | None = None) -> None:
        self.done = min(float(done), self.total) if self.total else float(done)
        if note is not None:
            self._note = note
        self._draw()

    def _draw(self, final: bool = False) -> None:
        if self.tty:
            now = self.clock()
            if final or now - self._last_draw >= self.REDRAW_S:
                self._last_draw = now
                self.stream.write("\r\x1b[K" + self.line())
                self.stream.flush()
            return
        step = int(self.done / self.total * 20) if self.total else 20  # 5 % steps
        if step > self._last_step or final:
            if final and step == self._last_step:
                return
            self._last_step = step
            self.stream.write(self.line() + "\n")
            self.stream.flush()

    def message(self, text: str) -> None:
        """A line of its own that does not break the bar."""
        if self.tty:
            self.stream.write("\r\x1b[K" + text + "\n")
            self._last_draw = float("-inf")
            self._draw()
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        if not self._open:
            return
        self._open = False
        if self in _OPEN_BARS:
            _OPEN_BARS.remove(self)
        self._draw(final=True)
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


class StderrProgress:
    """reach.core.progress.Progress rendered on stderr: one bar per stretch of work, opened by
    start() (so that a command refused before any work prints its one error line alone)."""

    def __init__(self, stream=None, tty: bool | None = None, clock=None):
        self._stream, self._tty, self._clock = stream, tty, clock
        self.bar: Progress | None = None

    def start(self, total: float, label: str, unit: str = "") -> None:
        self.done()
        self.bar = Progress(total, label, unit, stream=self._stream, tty=self._tty,
                            **({"clock": self._clock} if self._clock else {}))

    def advance(self, n: float = 1, note: str | None = None) -> None:
        if self.bar is not None:
            self.bar.update(n, note)

    def done(self) -> None:
        if self.bar is not None:
            self.bar.close()
        self.bar = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.done()
        return False


class StderrHandler(logging.Handler):
    """Log records as lines on the stderr of the moment (looked up at each record), warnings
    as 'warning: ...', written beneath a running bar without breaking it."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            text = record.getMessage()
            if record.levelno >= logging.WARNING and not text.startswith("warning: "):
                text = f"warning: {text}"
            stream = sys.stderr
            while _OPEN_BARS and _OPEN_BARS[-1].stream is not stream:
                _OPEN_BARS.pop()  # a bar of an earlier run's streams, never closed
            if _OPEN_BARS:
                _OPEN_BARS[-1].message(text)
            else:
                stream.write(text + "\n")
                stream.flush()
        except Exception:
            self.handleError(record)


def install_logging(level: int = logging.INFO) -> None:
    """Send the "reach" logger's messages (info and above) to stderr; once per process."""
    logger = logging.getLogger("reach")
    logger.setLevel(level)
    if not any(isinstance(h, StderrHandler) for h in logger.handlers):
        logger.addHandler(StderrHandler())


class _Collector(logging.Handler):
    def __init__(self, into: list[str]):
        super().__init__(logging.WARNING)
        self.into = into

    def emit(self, record: logging.LogRecord) -> None:
        self.into.append(record.getMessage())


@contextlib.contextmanager
def collect_warnings() -> Iterator[list[str]]:
    """The warnings the library logs while inside, as a list of their texts (for a --json
    summary); they are shown on stderr as well."""
    collected: list[str] = []
    handler = _Collector(collected)
    logger = logging.getLogger("reach")
    logger.addHandler(handler)
    try:
        yield collected
    finally:
        logger.removeHandler(handler)


__all__ = ["Progress", "StderrProgress", "StderrHandler", "install_logging", "collect_warnings",
           "format_duration"]
