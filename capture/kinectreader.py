"""KinectReader CSV files (Microsoft's Kinect SDK 2.0 recorder in microsoft/LabanotationSuite).

One frame per line, no header: the RelativeTime timestamp (100-ns ticks), then X, Y, Z (metres,
camera space) and TrackingState for the 25 joints in JointType order, and a trailing comma.
The tool records a single body and no id, hand states or floor plane, so the body gets the
fixed tracking id 1. A line whose 25 joints are all NotTracked is a frame without a body.
Every line must be a frame: a file with N lines is N frames, or it is rejected. Positions no
body can have are kept (plausibility.py flags them where takes are read).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reach.capture.ntu import UTF8_BOM, check_text, float32_message, parse_integer, parse_number
from reach.capture.plausibility import too_large_for_float32
from reach.core.errors import InputFormatError
from reach.core.fileio import read_input_bytes
from reach.core.frames import Body, SensorFrame
from reach.core.skeleton import JOINT_NAMES, N_JOINTS, NOT_TRACKED

TRACKING_ID = 1
FIELDS_PER_LINE = 1 + 4 * N_JOINTS
_AXES = ("X", "Y", "Z", "TrackingState")


@dataclass
class KinectReaderRecording:
    path: Path
    timestamps: np.ndarray  # (F,) int64, 100-ns ticks as the sensor gave them
    joints: np.ndarray  # (F, 25, 3) float32
    states: np.ndarray  # (F, 25) int8
    present: np.ndarray  # (F,) bool: False where every joint is NotTracked

    @property
    def n_frames(self) -> int:
        return len(self.timestamps)

    def distinct_body_ids(self) -> list[int]:
        return [TRACKING_ID] if self.present.any() else []

    def body_rows(self):
        """(row_frame, tracking_id, joints, states, hands) for TakeWriter.write_block."""
        rows = np.flatnonzero(self.present)
        return (rows, np.full(len(rows), TRACKING_ID, np.int64), self.joints[rows],
                self.states[rows], np.zeros((len(rows), 4), np.int8))

    def frames(self) -> Iterator[SensorFrame]:
        for f in range(self.n_frames):
            bodies = [Body(TRACKING_ID, self.joints[f], self.states[f])] if self.present[f] else []
            yield SensorFrame(timestamp=int(self.timestamps[f]), bodies=bodies)


def read_kinectreader_csv(path) -> KinectReaderRecording:
    path = Path(path)
    data = read_input_bytes(path)
    return parse_kinectreader_csv(data, path)


def parse_kinectreader_csv(data: bytes, path) -> KinectReaderRecording:
    """Parse a KinectReader CSV's bytes. Raises InputFormatError naming the file and line."""
    path = Path(path)
    data = data.removeprefix(UTF8_BOM)
    check_text(data, path)
    lines = data.decode("ascii").split("\n")
    if lines[-1] == "":
        lines.pop()  # the newline that ends the last line
    n = len(lines)
    timestamps = np.zeros(n, np.int64)
    values = np.zeros((n, N_JOINTS, 4), np.float64)
    previous = None
    for i, line in enumerate(lines):
        number = i + 1

        def fail(message, joint=None):
            where = f"line {number}" + (f" (joint {joint} {JOINT_NAMES[joint]})"  # noqa: B023 (used within this iteration)
                                        if joint is not None else "")
            raise InputFormatError(path, where, message)

        line = line.removesuffix("\r")
        if not line.strip():
            fail("blank line: every line of a KinectReader file must be one frame")
        if not line.endswith(","):
            fail("no trailing comma: the line is cut short, or this is not a KinectReader file")
        fields = line[:-1].split(",")
        if len(fields) != FIELDS_PER_LINE:
            fail(f"expected {FIELDS_PER_LINE} fields (timestamp, then X, Y, Z, TrackingState "
                 f"for {N_JOINTS} joints), found {len(fields)}")
        ts = parse_integer(fields[0].strip())
        if ts is None:
            fail(f"timestamp {fields[0][:24]!r} is not an integer")
        if ts < 0:
            fail(f"timestamp {ts} is negative")
        if previous is not None and ts <= previous:
            fail(f"timestamp {ts} does not come after the previous line's {previous}")
        previous = ts
        timestamps[i] = ts
        for k, token in enumerate(fields[1:]):
            joint, axis = divmod(k, 4)
            token = token.strip()
            value = parse_integer(token) if axis == 3 else parse_number(token)
            if value is None:
                kind = "an integer" if axis == 3 else "a number"
                fail(f"{_AXES[axis]} {token[:24]!r} is not {kind}", joint)
            if axis < 3 and not np.isfinite(value):
                fail(f"{_AXES[axis]} is {value}, not a finite number", joint)
            if axis == 3 and not 0 <= value <= 2:
                fail(f"TrackingState {value} is outside 0..2", joint)
            values[i, joint, axis] = value
        huge = too_large_for_float32(values[i, :, :3])
        if huge.any():
            joint, axis = np.unravel_index(int(np.argmax(huge)), huge.shape)
            fail(float32_message(int(axis), values[i, joint, axis]), int(joint))

    states = values[..., 3].astype(np.int8)
    present = (states != NOT_TRACKED).any(axis=1)
    if not present.any():
        raise InputFormatError(path, f"lines 1-{n}",
                               "no body in any frame: every joint on every line is NotTracked")
    return KinectReaderRecording(path, timestamps, values[..., :3].astype(np.float32), states,
                                 present)


def format_kinectreader_csv(timestamps, joints, states) -> bytes:
    """A KinectReader CSV of (F,) ticks, (F, 25, 3) positions and (F, 25) states, numbers
    written with 6 significant digits as the tool writes them."""
    joints = np.asarray(joints, np.float64)
    states = np.asarray(states)
    out = []
    for f, ts in enumerate(np.asarray(timestamps).tolist()):
        cells = [str(ts)]
        for (x, y, z), s in zip(joints[f].tolist(), states[f].tolist()):
            cells += [f"{x:.6g}", f"{y:.6g}", f"{z:.6g}", str(s)]
        out.append(",".join(cells) + ",\n")
    return "".join(out).encode("ascii")
