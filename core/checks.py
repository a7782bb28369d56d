"""Numbers checked where they enter: finite, and inside a stated physical or practical bound.

Every option, CSV cell, JSON field and model file value that reach reads goes through one of
these, so a NaN, an infinity or a 1e308 is refused with the bound named instead of flowing on
into a dataset, a model or a written file.
"""

from __future__ import annotations

import math

import numpy as np

from reach.core.errors import ReachError

# A goal or joint position further than this from the camera (or the body's root) is not a
# place a person reaches in a lab: the Kinect v2 tracks bodies to about 4.5 m.
MAX_POSITION_M = 10.0
# A reach-and-place action segment longer than this is not one action (the fixtures' last
# about 3 s): the bound on a dataset's and a model's mean action duration.
MAX_MEAN_DURATION_S = 60.0


class ValueRangeError(ReachError):
    """A number is not finite or lies outside the bound stated for it."""


def _place(where: str | None) -> str:
    return f"{where}: " if where else ""


def finite_number(value, what: str, *, low: float | None = None, high: float | None = None,
                  where: str | None = None, low_open: bool = False) -> float:
    """`value` as a float, or ValueRangeError naming `what` (and `where`: a file and line,
    an option) when it is not a finite number within [low, high] (low excluded if low_open)."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueRangeError(f"{_place(where)}{what} must be a number, not {value!r}") from None
    if not math.isfinite(x):
        raise ValueRangeError(f"{_place(where)}{what} must be a finite number, not {value!r}")
    if low is not None and (x < low or (low_open and x == low)):
        op = ">" if low_open else ">="
        raise ValueRangeError(f"{_place(where)}{what} must be {op} {low:g}, not {x:g}")
    if high is not None and x > high:
        raise ValueRangeError(f"{_place(where)}{what} must be <= {high:g}, not {x:g}")
    return x


def finite_array(values, what: str, *, bound: float | None = None, where: str | None = None) -> np.ndarray:
    """`values` as a float64 array, or ValueRangeError when any entry is non-finite or, given
    `bound`, larger than it in absolute value. The message names the first offending entry."""
    a = np.asarray(values, dtype=np.float64)
    bad = ~np.isfinite(a)
    if bound is not None:
        bad |= np.abs(np.where(np.isfinite(a), a, 0.0)) > bound
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        # A plain float, so the message reads "found nan", not numpy's "np.float64(nan)".
        shown = float(a[index])
        at = f" at {list(index)}" if a.ndim else ""
        limit = f" within +-{bound:g}" if bound is not None else ""
        raise ValueRangeError(f"{_place(where)}{what} must be finite{limit}; found {shown:g}{at}")
    return a


def position(values, what: str, where: str | None = None) -> np.ndarray:
    """A 3D position (or an array of them) in metres: finite and within MAX_POSITION_M."""
    return finite_array(values, f"{what} (metres)", bound=MAX_POSITION_M, where=where)


__all__ = ["MAX_POSITION_M", "MAX_MEAN_DURATION_S", "ValueRangeError", "finite_number", "finite_array", "position"]
