"""Exception types. Every error a user can cause is a ReachError with a one-line message."""

from __future__ import annotations


class ReachError(Exception):
    """An error the command line reports as one line, without a traceback."""


class InputFormatError(ReachError):
    """A file does not hold what its format promises. Names the file and the place."""

    def __init__(self, path, where: str | None, message: str):
        self.path, self.where, self.message = str(path), where, message
        place = f"{self.path}: {where}" if where else self.path
        super().__init__(f"{place}: {message}")


class TakeDamagedError(ReachError):
    """A take stream holds nothing that can be recovered."""


class SessionError(ReachError):
    """A session folder is missing, malformed or would be overwritten."""


class GoalError(ReachError):
    """A goal is malformed or outside what can be used."""
