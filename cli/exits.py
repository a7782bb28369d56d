"""The command line's exit statuses for the library's outcomes: the one place they are mapped."""

from __future__ import annotations

from reach.core.outcome import Outcome

EXIT_CODES = {Outcome.COMPLETE: 0, Outcome.PARTIAL: 3, Outcome.NOTHING: 1}


def exit_code(outcome: Outcome) -> int:
    """0 when the work was complete, 3 when partial, 1 when nothing was done."""
    return EXIT_CODES[outcome]


__all__ = ["exit_code", "EXIT_CODES"]
