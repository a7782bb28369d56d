"""Goal-pair files for `reach sample`: one goal pair per row, in metres, in the body frame.

The header names the frame: body_pick_x, body_pick_y, body_pick_z, body_place_x, body_place_y,
body_place_z are coordinates in the dataset's body frame (the root at the origin at frame 0,
Y up, facing -Z), the frame the model is trained and sampled in. Other columns are ignored.

A protocol (capture/protocol.py) names its planned goals pick_x ... place_z, in camera space:
a different frame under the same bare names. Goal files written before the body_ names are
still read: bare pick_x ... place_z columns are taken as body-frame goals, as they always
were; a file that is a protocol (its take, goal and hands header) is refused, since its
camera-space goals would be read as body-frame ones.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from reach.capture.protocol import COLUMNS as PROTOCOL_COLUMNS
from reach.core.checks import MAX_POSITION_M, finite_number
from reach.core.errors import InputFormatError
from reach.core.fileio import read_input_bytes
from reach.core.goals import Goals

BODY_GOAL_COLUMNS = ("body_pick_x", "body_pick_y", "body_pick_z", "body_place_x", "body_place_y", "body_place_z")
# Read for files written before the body_ names; the frame is the body frame all the same.
LEGACY_GOAL_COLUMNS = ("pick_x", "pick_y", "pick_z", "place_x", "place_y", "place_z")


def _columns(path: Path, fieldnames: list[str]) -> tuple[str, ...]:
    names = [n.strip() for n in fieldnames]
    if all(c in names for c in BODY_GOAL_COLUMNS):
        if any(c in names for c in LEGACY_GOAL_COLUMNS):
            raise InputFormatError(path, "line 1", "holds both body_pick_x ... and pick_x ... columns; "
                                                   "keep the body_ ones (metres in the body frame)")
        return BODY_GOAL_COLUMNS
    if all(c in names for c in LEGACY_GOAL_COLUMNS):
        if names[:len(PROTOCOL_COLUMNS)] == list(PROTOCOL_COLUMNS):
            raise InputFormatError(path, "line 1", "is a capture protocol (goals in camera space), not "
                                                   f"body-frame sample goals ({', '.join(BODY_GOAL_COLUMNS)})")
        return LEGACY_GOAL_COLUMNS
    missing = [c for c in BODY_GOAL_COLUMNS if c not in names]
    raise InputFormatError(path, "line 1", f"missing column(s) {', '.join(missing)} "
                                           f"(need {', '.join(BODY_GOAL_COLUMNS)}: metres in the body frame)")


def read_goals_csv(path) -> Goals:
    """The m goal pairs (body frame, metres) of a goal-pair CSV (see the module notes).

    Every cell must be a finite number within MAX_POSITION_M of the body's root; a bad cell
    is an InputFormatError naming the file, the line and the column."""
    path = Path(path)
    raw = read_input_bytes(path)  # refuses a FIFO, a device or a folder instead of hanging
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputFormatError(path, None, "not a UTF-8 text file") from None
    reader = csv.DictReader(io.StringIO(text, newline=""))
    try:
        fieldnames = reader.fieldnames or []
    except csv.Error as exc:
        raise InputFormatError(path, "line 1", f"not a CSV file ({exc})") from None
    columns = _columns(path, fieldnames)
    stripped = {n.strip(): n for n in fieldnames}
    rows = []
    try:
        for row in reader:
            where = f"{path}: line {reader.line_num}"
            values = []
            for c in columns:
                cell = row.get(stripped[c])
                values.append(finite_number(cell.strip() if isinstance(cell, str) else cell, f"{c} (metres)",
                                            low=-MAX_POSITION_M, high=MAX_POSITION_M, where=where))
            rows.append(values)
    except csv.Error as exc:
        raise InputFormatError(path, f"line {reader.line_num}", f"not a CSV file ({exc})") from None
    if not rows:
        raise InputFormatError(path, None, "no goal rows")
    return Goals.from_array(np.array(rows, dtype=np.float64), "body")


__all__ = ["read_goals_csv", "BODY_GOAL_COLUMNS", "LEGACY_GOAL_COLUMNS"]
