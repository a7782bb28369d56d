"""NTU RGB+D `.skeleton` files: parse them into arrays, and write files in the same format.

The format (see the NTU section of the shared kinect notes) is a frame count, then per frame a
body count and per body one 10-field body line, a joint count (25) and 25 joint lines of 12
fields. It has no timestamps (frames are 30 Hz nominal) and no floor plane.

Parsing takes two paths that must agree:
- a fast one that lets Arrow split every line and convert every field in C, then walks the
  structure with the integer counts and checks, vectorised, that every line holds the number of
  fields its place in the structure calls for. It gives up (returns None) on anything it does
  not expect, including legal but unusual layouts (tabs, double spaces, trailing blank lines);
- a careful line-by-line one, run when the fast one gives up, that accepts any whitespace and
  stops at the first bad line with an error naming it.
The value checks (ranges, finiteness, numbers a float32 can hold) are shared by both and name
the line of the first offending value. Positions no body can have (behind the sensor, absurdly
far) are not refused: real sensors emit them for inferred and not-tracked joints, and
plausibility.implausible_joints flags them wherever takes are read. Body ids are 64-bit
integers that differ only in their last digits, so they are only ever converted as integers,
never through a float.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reach.capture import arrowbuf
from reach.capture.plausibility import too_large_for_float32
from reach.core.errors import InputFormatError
from reach.core.fileio import read_input_bytes
from reach.core.frames import TICKS_PER_FRAME, Body, SensorFrame  # NTU files carry no timestamps: nominal rate
from reach.core.skeleton import JOINT_NAMES, MAX_BODIES, N_JOINTS

BODY_FIELDS = ("bodyID", "clipedEdges", "handLeftConfidence", "handLeftState",
               "handRightConfidence", "handRightState", "isRestricted", "leanX", "leanY",
               "trackingState")
JOINT_FIELDS = ("x", "y", "z", "depthX", "depthY", "colorX", "colorY", "orientationW",
                "orientationX", "orientationY", "orientationZ", "trackingState")
# Integer fields of a body line other than the id, in file order.
_BODY_INT_COLUMNS = (1, 2, 3, 4, 5, 6, 9)
_LINES_PER_BODY = 2 + N_JOINTS  # body line, joint count, joint lines

UTF8_BOM = b"\xef\xbb\xbf"  # some Windows tools start text files with one
_FILE_CODE = re.compile(r"S(\d{3})C(\d{3})P(\d{3})R(\d{3})A(\d{3})")


@dataclass
class NtuRecording:
    """One parsed .skeleton file: one row per body per frame, in file order."""

    path: Path
    n_frames: int
    body_frame: np.ndarray  # (B,) int32: the frame of each body row
    body_ids: np.ndarray  # (B,) int64, exact
    joints: np.ndarray  # (B, 25, 3) float32, camera space, metres
    states: np.ndarray  # (B, 25) int8 TrackingState
    hands: np.ndarray  # (B, 4) int8: left state, left confidence, right state, right confidence

    @property
    def timestamps(self) -> np.ndarray:
        return np.arange(self.n_frames, dtype=np.int64) * TICKS_PER_FRAME

    def distinct_body_ids(self) -> list[int]:
        return [int(i) for i in dict.fromkeys(self.body_ids.tolist())]

    def body_rows(self):
        """(row_frame, tracking_id, joints, states, hands) for TakeWriter.write_block."""
        return self.body_frame, self.body_ids, self.joints, self.states, self.hands

    def frames(self) -> Iterator[SensorFrame]:
        starts = np.searchsorted(self.body_frame, np.arange(self.n_frames + 1))
        ids = self.body_ids.tolist()
        hands = self.hands.tolist()
        for f in range(self.n_frames):
            bodies = [Body(ids[r], self.joints[r], self.states[r], *hands[r])
                      for r in range(starts[f], starts[f + 1])]
            yield SensorFrame(timestamp=f * TICKS_PER_FRAME, bodies=bodies)


def ntu_file_code(name: str) -> dict | None:
    """Setup, camera, performer, replication and action from a name like S001C001P001R001A006."""
    m = _FILE_CODE.search(name)
    if not m:
        return None
    keys = ("setup", "camera", "performer", "replication", "action")
    return dict(zip(keys, (int(g) for g in m.groups())))


def read_ntu_skeleton(path) -> NtuRecording:
    path = Path(path)
    data = read_input_bytes(path)
    return parse_ntu_skeleton(data, path)


def parse_ntu_skeleton(data: bytes, path) -> NtuRecording:
    """Parse a .skeleton file's bytes. Raises InputFormatError naming the file and line."""
    path = Path(path)
    data = data.removeprefix(UTF8_BOM)
    scan = _scan_fast(data)
    if scan is None:
        scan = _scan_careful(data, path)
    _validate(scan, path)
    hands = scan.body_ints[:, [2, 1, 4, 3]]  # file order is confidence, state; takes keep state first
    return NtuRecording(
        path=path, n_frames=scan.n_frames,
        body_frame=scan.body_frame.astype(np.int32),
        body_ids=scan.body_ids.astype(np.int64),
        joints=scan.joint_values[..., :3].astype(np.float32),
        states=scan.joint_states.astype(np.int8),
        hands=hands.astype(np.int8),
    )


@dataclass
class _Scan:
    """What either parsing path found, before the value checks."""

    n_frames: int
    body_frame: np.ndarray  # (B,)
    body_line: np.ndarray  # (B,) 1-based line number of each body line
    body_ids: np.ndarray  # (B,) int64
    body_ints: np.ndarray  # (B, 7) int64: the _BODY_INT_COLUMNS fields
    lean: np.ndarray  # (B, 2) float64
    joint_values: np.ndarray  # (B, 25, 11) float64: every joint field but trackingState
    joint_states: np.ndarray  # (B, 25) int64


# --- fast path ------------------------------------------------------------------------------

def _scan_fast(data: bytes) -> _Scan | None:
    """Parse a well-formed file in a few C calls, or return None to leave it to the careful path."""
    if not data.isascii() or not data.endswith(b"\n"):
        return None
    import pyarrow as pa
    import pyarrow.compute as pc

    newlines = np.flatnonzero(np.frombuffer(data, np.uint8) == 10)
    offsets = np.empty(len(newlines) + 1, np.int64)
    offsets[0] = 0
    offsets[1:] = newlines + 1
    lines = pa.LargeStringArray.from_buffers(len(newlines), pa.py_buffer(offsets),
                                             pa.py_buffer(data))
    tokens = pc.split_pattern(pc.ascii_rtrim(lines, characters="\r\n"), pattern=" ")
    counts = arrowbuf.values(pc.list_value_length(tokens)).astype(np.int64)
    flat = pc.list_flatten(tokens)
    try:
        values = arrowbuf.values(pc.cast(flat, pa.float64()), np.float64)
    except pa.ArrowInvalid:  # an empty token (blank line, double space) or a non-number
        return None
    first_token = np.zeros(len(counts) + 1, np.int64)
    np.cumsum(counts, out=first_token[1:])

    n_lines = len(counts)
    per_line, line_start = counts.tolist(), first_token.tolist()  # Python ints walk faster
    n_frames = _count(float(values[0]))
    if per_line[0] != 1 or not n_frames:
        return None
    count_lines, body_lines, body_frame = [], [], []
    line = 1
    for f in range(n_frames):
        if line >= n_lines or per_line[line] != 1:
            return None
        n_bodies = _count(float(values[line_start[line]]))
        if n_bodies is None or n_bodies > MAX_BODIES:
            return None
        count_lines.append(line)
        for k in range(n_bodies):
            body_lines.append(line + 1 + k * _LINES_PER_BODY)
            body_frame.append(f)
        line += 1 + n_bodies * _LINES_PER_BODY
    if line != n_lines:
        return None

    bl = np.asarray(body_lines, np.int64)
    expected = np.full(n_lines, len(JOINT_FIELDS), np.int64)
    expected[0] = 1
    expected[count_lines] = 1
    expected[bl] = len(BODY_FIELDS)
    expected[bl + 1] = 1
    if not np.array_equal(counts, expected):
        return None
    if not np.all(values[first_token[bl + 1]] == N_JOINTS):
        return None

    joint_lines = bl[:, None] + 2 + np.arange(N_JOINTS)  # (B, 25)
    joint_first = first_token[joint_lines]
    body_first = first_token[bl]
    # Integer fields are converted again as integers, strictly: "2.0" is not a count, and a
    # 64-bit body id must not pass through a float.
    int_index = np.concatenate([
        first_token[[0] + count_lines],
        body_first,
        (body_first[:, None] + np.array(_BODY_INT_COLUMNS)).ravel(),
        (joint_first + len(JOINT_FIELDS) - 1).ravel(),
    ])
    try:
        # from_buffers, not pa.array: pa.array makes pyarrow import pandas (a quarter second).
        index = pa.Array.from_buffers(pa.int64(), len(int_index), [None, pa.py_buffer(int_index)])
        ints = arrowbuf.values(pc.cast(flat.take(index), pa.int64()), np.int64)
    except pa.ArrowInvalid:
        return None
    n_b = len(bl)
    ints = ints[1 + n_frames:]
    body_ids, ints = ints[:n_b], ints[n_b:]
    body_ints, joint_states = ints[:n_b * 7].reshape(n_b, 7), ints[n_b * 7:].reshape(n_b, N_JOINTS)
    joint_values = values[joint_first[..., None] + np.arange(len(JOINT_FIELDS) - 1)]
    lean = values[body_first[:, None] + np.array([7, 8])]
    return _Scan(n_frames, np.asarray(body_frame, np.int64).reshape(-1), bl + 1, body_ids,
                 body_ints, lean.reshape(n_b, 2), joint_values.reshape(n_b, N_JOINTS, 11),
                 joint_states)


def _count(value: float) -> int | None:
    """A count read as a float: the int it is, or None (fractional, negative, NaN, inf)."""
    if math.isfinite(value) and value >= 0 and value == int(value):
        return int(value)
    return None


# --- careful path ---------------------------------------------------------------------------

_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\Z")
_NON_FINITE = re.compile(r"[+-]?(?:nan|inf|infinity)\Z", re.IGNORECASE)
_INTEGER = re.compile(r"[+-]?\d+\Z")
_NOT_TEXT = re.compile(rb"[^\t\n\r\x20-\x7e]")
_INT64_MAX = 2**63 - 1


def _shown(token: str) -> str:
    return repr(token if len(token) <= 24 else token[:21] + "...")


def check_text(data: bytes, path) -> None:
    """Raise on an empty file or on bytes no text format holds (binary data)."""
    if not data.strip():
        raise InputFormatError(path, None, "empty file")
    bad = _NOT_TEXT.search(data)
    if bad:
        line = data.count(b"\n", 0, bad.start()) + 1
        raise InputFormatError(path, f"line {line}",
                               f"binary data (byte 0x{data[bad.start()]:02x}), not a text file")


def parse_number(token: str) -> float | None:
    """A decimal number as float (NaN or inf included, for the value checks), else None."""
    if _NUMBER.match(token) or _NON_FINITE.match(token):
        return float(token)
    return None


def parse_integer(token: str) -> int | None:
    if _INTEGER.match(token):
        value = int(token)
        if -_INT64_MAX - 1 <= value <= _INT64_MAX:
            return value
    return None


class _Reader:
    """Lines of a .skeleton file, numbered from 1, with errors that name where they are."""

    def __init__(self, text: str, path: Path):
        self.path = path
        self.lines = text.split("\n")
        self.end = len(self.lines)
        while self.end and not self.lines[self.end - 1].strip():
            self.end -= 1
        self.pos = 0
        self.n_frames = 0
        self.frame = self.body = self.joint = None

    def where(self, line: int) -> str:
        parts = [f"frame {self.frame + 1}"] if self.frame is not None else []
        if self.body is not None:
            parts.append(f"body {self.body + 1}")
        if self.joint is not None:
            parts.append(f"joint {self.joint} {JOINT_NAMES[self.joint]}")
        return f"line {line}" + (f" ({', '.join(parts)})" if parts else "")

    def fail(self, line: int, message: str):
        raise InputFormatError(self.path, self.where(line), message)

    def next_fields(self, n: int, what: str) -> tuple[int, list[str]]:
        if self.pos >= self.end:
            complete = self.frame if self.frame is not None else 0
            raise InputFormatError(
                self.path, f"frame {complete + 1}",
                f"file cut short: it ends after line {self.end}, but its header promises "
                f"{self.n_frames} frames ({complete} complete)")
        self.pos += 1
        fields = self.lines[self.pos - 1].split()
        if len(fields) != n:
            blank = " (blank line)" if not fields else ""
            self.fail(self.pos, f"{what} should have {n} fields, found {len(fields)}{blank}")
        return self.pos, fields

    def integer(self, line: int, token: str, name: str) -> int:
        value = parse_integer(token)
        if value is None:
            self.fail(line, f"{name} {_shown(token)} is not a 64-bit integer")
        return value

    def number(self, line: int, token: str, name: str) -> float:
        value = parse_number(token)
        if value is None:
            self.fail(line, f"{name} {_shown(token)} is not a number")
        return value


def _scan_careful(data: bytes, path: Path) -> _Scan:
    check_text(data, path)
    reader = _Reader(data.decode("ascii"), path)
    line, (token,) = reader.next_fields(1, "the frame count line")
    n_frames = reader.integer(line, token, "frame count")
    if n_frames < 1:
        reader.fail(line, f"frame count is {n_frames}: the file holds no frames")
    reader.n_frames = n_frames
    body_frame, body_line, body_ids, body_ints, lean = [], [], [], [], []
    joint_values, joint_states = [], []
    for f in range(n_frames):
        reader.frame, reader.body, reader.joint = f, None, None
        line, (token,) = reader.next_fields(1, "a body count line")
        n_bodies = reader.integer(line, token, "body count")
        if not 0 <= n_bodies <= MAX_BODIES:
            reader.fail(line, f"body count {n_bodies}: a Kinect v2 tracks 0 to {MAX_BODIES} bodies")
        for k in range(n_bodies):
            reader.body, reader.joint = k, None
            line, fields = reader.next_fields(len(BODY_FIELDS), "a body line")
            body_id = reader.integer(line, fields[0], "bodyID")
            ints = [reader.integer(line, fields[c], BODY_FIELDS[c]) for c in _BODY_INT_COLUMNS]
            leans = [reader.number(line, fields[c], BODY_FIELDS[c]) for c in (7, 8)]
            line, (token,) = reader.next_fields(1, "a joint count line")
            n_joints = reader.integer(line, token, "joint count")
            if n_joints != N_JOINTS:
                reader.fail(line, f"joint count {n_joints}: a Kinect v2 body has {N_JOINTS} joints")
            values, states = [], []
            for j in range(N_JOINTS):
                reader.joint = j
                line, fields = reader.next_fields(len(JOINT_FIELDS), "a joint line")
                values.append([reader.number(line, t, n) for t, n in zip(fields[:-1], JOINT_FIELDS)])
                states.append(reader.integer(line, fields[-1], "trackingState"))
            body_frame.append(f)
            body_line.append(line - N_JOINTS - 1)
            body_ids.append(body_id)
            body_ints.append(ints)
            lean.append(leans)
            joint_values.append(values)
            joint_states.append(states)
    reader.frame = reader.body = reader.joint = None
    if reader.pos < reader.end:
        reader.fail(reader.pos + 1, f"unexpected content after the {n_frames} frames the header promises")
    n_b = len(body_ids)
    return _Scan(
        n_frames, np.asarray(body_frame, np.int64), np.asarray(body_line, np.int64),
        np.asarray(body_ids, np.int64), np.asarray(body_ints, np.int64).reshape(n_b, 7),
        np.asarray(lean, np.float64).reshape(n_b, 2),
        np.asarray(joint_values, np.float64).reshape(n_b, N_JOINTS, 11),
        np.asarray(joint_states, np.int64).reshape(n_b, N_JOINTS))


# --- value checks, shared by both paths -----------------------------------------------------

def float32_message(axis: int, value: float) -> str:
    return (f"{'xyz'[axis]} = {value:g} does not fit the 32-bit float a Kinect writes: "
            "not a sensor's value")


def _validate(scan: _Scan, path: Path) -> None:
    """Raise for the first bad value in file order, naming its line."""
    problems: list[tuple[int, int, int | None, str]] = []  # line, body row, joint, message

    def body_problem(bad: np.ndarray, message):
        if bad.any():
            row = int(np.argmax(bad))
            problems.append((int(scan.body_line[row]), row, None, message(row)))

    def joint_problem(bad: np.ndarray, message):
        if bad.any():
            row, joint = np.unravel_index(int(np.argmax(bad)), bad.shape)
            problems.append((int(scan.body_line[row]) + 2 + int(joint), int(row), int(joint),
                             message(int(row), int(joint))))

    ints = scan.body_ints
    body_problem(scan.body_ids < 0, lambda r: f"bodyID {scan.body_ids[r]} is negative")
    ranges = [(0, 0, 15), (1, 0, 1), (2, 0, 4), (3, 0, 1), (4, 0, 4), (5, 0, 1), (6, 0, 2)]
    for col, lo, hi in ranges:
        name = BODY_FIELDS[_BODY_INT_COLUMNS[col]]
        body_problem((ints[:, col] < lo) | (ints[:, col] > hi),
                     lambda r, c=col, n=name, lo=lo, hi=hi:
                     f"{n} {ints[r, c]} is outside {lo}..{hi}")
    body_problem(~np.isfinite(scan.lean).all(axis=1),
                 lambda r: f"lean {scan.lean[r].tolist()} is not finite")

    values = scan.joint_values
    finite = np.isfinite(values)
    joint_problem(~finite.all(axis=2), lambda r, j: (
        f"{JOINT_FIELDS[int(np.argmin(finite[r, j]))]} is "
        f"{values[r, j, int(np.argmin(finite[r, j]))]}, not a finite number"))
    states = scan.joint_states
    joint_problem((states < 0) | (states > 2),
                  lambda r, j: f"trackingState {states[r, j]} is outside 0..2")
    huge = too_large_for_float32(values[..., :3])
    joint_problem(huge.any(axis=2), lambda r, j: float32_message(
        int(np.argmax(huge[r, j])), values[r, j, int(np.argmax(huge[r, j]))]))

    if len(scan.body_ids):
        order = np.lexsort((scan.body_ids, scan.body_frame))
        same = ((np.diff(scan.body_frame[order]) == 0) & (np.diff(scan.body_ids[order]) == 0))
        if same.any():
            rows = order[1:][same]
            row = int(rows.min())
            problems.append((int(scan.body_line[row]), row, None,
                             f"bodyID {scan.body_ids[row]} appears twice in one frame"))

    if problems:
        line, row, joint, message = min(problems, key=lambda p: p[0])
        k = row - int(np.searchsorted(scan.body_frame, scan.body_frame[row]))
        where = f"line {line} (frame {scan.body_frame[row] + 1}, body {k + 1}"
        where += f", joint {joint} {JOINT_NAMES[joint]})" if joint is not None else ")"
        raise InputFormatError(path, where, message)
    if not len(scan.body_ids):
        raise InputFormatError(path, f"frames 1-{scan.n_frames}",
                               "no body in any frame: nothing was tracked")


# --- writing --------------------------------------------------------------------------------

def format_ntu_skeleton(recording: NtuRecording, pixels: np.ndarray | None = None,
                        orientations: np.ndarray | None = None,
                        lean: np.ndarray | None = None, crlf: bool = True) -> bytes:
    """A .skeleton file holding `recording`, numbers written as the NTU files write them
    (7 significant digits). `pixels` (B, 25, 4) are depthX, depthY, colorX, colorY and
    `orientations` (B, 25, 4) quaternions W first; both default to a rough pinhole
    projection and zero (the SDK's value for end joints)."""
    n_b = len(recording.body_ids)
    xyz = recording.joints.astype(np.float64)
    if pixels is None:
        z = np.where(xyz[..., 2] > 0.1, xyz[..., 2], 0.1)
        u, v = xyz[..., 0] / z, xyz[..., 1] / z
        pixels = np.stack([256 + 365 * u, 212 - 365 * v, 960 + 1060 * u, 540 - 1060 * v], -1)
    if orientations is None:
        orientations = np.zeros((n_b, N_JOINTS, 4))
    if lean is None:
        lean = np.zeros((n_b, 2))
    joint_rows = np.concatenate([xyz, pixels, orientations], axis=-1).tolist()
    states = recording.states.tolist()
    hands = recording.hands.tolist()
    starts = np.searchsorted(recording.body_frame, np.arange(recording.n_frames + 1))
    fmt = " ".join(["{:.7g}"] * 11) + " {}"
    out = [str(recording.n_frames)]
    for f in range(recording.n_frames):
        out.append(str(starts[f + 1] - starts[f]))
        for r in range(starts[f], starts[f + 1]):
            hls, hlc, hrs, hrc = hands[r]
            out.append(f"{recording.body_ids[r]} 0 {hlc} {hls} {hrc} {hrs} 0 "
                       f"{lean[r, 0]:.7g} {lean[r, 1]:.7g} 2")
            out.append(str(N_JOINTS))
            out.extend(fmt.format(*joint_rows[r][j], states[r][j]) for j in range(N_JOINTS))
    newline = "\r\n" if crlf else "\n"
    # C#'s float formatting, which wrote the NTU files, spells exponents with a capital E.
    return (newline.join(out) + newline).replace("e", "E").encode("ascii")
