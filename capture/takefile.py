"""Take files: an Arrow IPC stream written while the take is recorded, plus a sidecar.

A take is `takes/NNNN.arrows`. Each row is one body in one frame (a frame with no body is one
row whose tracking_id is null), so every frame keeps its timestamp. Record batches are written
and flushed at most `flush_interval_s` apart, so a crash loses at most that much; the stream
format keeps every complete batch readable when the file is cut short. When a take ends
normally `takes/NNNN.json` (status, frames, duration, sha256) is written atomically; a take
without it is read back as far as it is whole and reported as recovered.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa

from .. import __version__
from .errors import TakeDamagedError
from .fileio import atomic_write_json, sha256_file
from .frames import TICKS_PER_SECOND, Body, BodyFrame
from .skeleton import N_JOINTS, NOT_TRACKED

FORMAT_VERSION = 1
META_KEY = b"reach.take"

SCHEMA_FIELDS = [
    pa.field("frame", pa.int32(), nullable=False),
    pa.field("timestamp", pa.int64(), nullable=False),  # sensor RelativeTime, 100-ns ticks
    pa.field("wall_time_ns", pa.int64(), nullable=False),  # host clock, for syncing devices
    pa.field("tracking_id", pa.int64()),  # null: the frame had no body
    pa.field("joints", pa.list_(pa.float32(), N_JOINTS * 3)),  # metres, camera space
    pa.field("states", pa.list_(pa.int8(), N_JOINTS)),
    pa.field("hand_left_state", pa.int8()),
    pa.field("hand_left_confidence", pa.int8()),
    pa.field("hand_right_state", pa.int8()),
    pa.field("hand_right_confidence", pa.int8()),
    pa.field("floor", pa.list_(pa.float32(), 4)),  # null when the source gives no floor plane
]


def take_schema(metadata: dict) -> pa.Schema:
    meta = {"format_version": FORMAT_VERSION, "reach_version": __version__, **metadata}
    return pa.schema(SCHEMA_FIELDS, metadata={META_KEY: json.dumps(meta).encode()})


class TakeWriter:
    """Records one take. Call `write(frame)` per frame and `close()` when the take ends."""

    def __init__(self, path, metadata: dict, flush_interval_s: float = 0.25):
        self.path = Path(path)
        self.metadata = dict(metadata)
        self.flush_interval_s = flush_interval_s
        # O_EXCL: a take file is never overwritten, even by a second capture racing this one.
        fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self._file = os.fdopen(fd, "wb", buffering=0)
        self._sink = pa.PythonFile(self._file, mode="w")
        self._schema = take_schema(self.metadata)
        self._writer = pa.ipc.new_stream(self._sink, self._schema)
        self._file.flush()
        os.fsync(self._file.fileno())
        self._reset_buffer()
        self.frames = 0
        self.first_timestamp: int | None = None
        self.last_timestamp: int | None = None
        self._last_flush = time.monotonic()
        self.closed = False

    def _reset_buffer(self):
        self._frame, self._ts, self._wall, self._tid = [], [], [], []
        self._joints, self._states, self._hands, self._floor = [], [], [], []

    def write(self, frame: BodyFrame, wall_time_ns: int | None = None) -> None:
        wall = time.time_ns() if wall_time_ns is None else wall_time_ns
        index = self.frames
        bodies = frame.bodies or (None,)
        for body in bodies:
            self._frame.append(index)
            self._ts.append(frame.timestamp)
            self._wall.append(wall)
            self._floor.append(frame.floor)
            if body is None:
                self._tid.append(None)
                self._joints.append(None)
                self._states.append(None)
                self._hands.append(None)
            else:
                self._tid.append(body.tracking_id)
                self._joints.append(body.joints)
                self._states.append(body.states)
                self._hands.append((body.hand_left_state, body.hand_left_confidence,
                                    body.hand_right_state, body.hand_right_confidence))
        self.frames += 1
        if self.first_timestamp is None:
            self.first_timestamp = frame.timestamp
        self.last_timestamp = frame.timestamp
        now = time.monotonic()
        if now - self._last_flush >= self.flush_interval_s:
            self.flush()
            self._last_flush = now

    def flush(self) -> None:
        if not self._frame:
            return
        self._writer.write_batch(self._build_batch())
        self._reset_buffer()

    def _build_batch(self) -> pa.RecordBatch:
        n = len(self._frame)
        present = np.array([j is not None for j in self._joints])
        joints = np.zeros((n, N_JOINTS * 3), np.float32)
        states = np.full((n, N_JOINTS), NOT_TRACKED, np.int8)
        hands = np.zeros((n, 4), np.int8)
        if present.any():
            idx = np.flatnonzero(present)
            joints[idx] = np.stack([self._joints[i] for i in idx]).reshape(len(idx), -1)
            states[idx] = np.stack([self._states[i] for i in idx])
            hands[idx] = np.array([self._hands[i] for i in idx], np.int8)
        mask = pa.array(~present)
        has_floor = np.array([f is not None for f in self._floor])
        floor = np.zeros((n, 4), np.float32)
        if has_floor.any():
            idx = np.flatnonzero(has_floor)
            floor[idx] = np.array([self._floor[i] for i in idx], np.float32)

        def fixed(values: np.ndarray, width: int, null_mask=None):
            arr = pa.FixedSizeListArray.from_arrays(pa.array(values.ravel()), width)
            if null_mask is None:
                return arr
            return pa.FixedSizeListArray.from_arrays(
                pa.array(values.ravel()), width, mask=null_mask)

        columns = [
            pa.array(self._frame, pa.int32()),
            pa.array(self._ts, pa.int64()),
            pa.array(self._wall, pa.int64()),
            pa.array(self._tid, pa.int64()),
            fixed(joints, N_JOINTS * 3, mask),
            fixed(states, N_JOINTS, mask),
            pa.array(hands[:, 0], pa.int8(), mask=~present),
            pa.array(hands[:, 1], pa.int8(), mask=~present),
            pa.array(hands[:, 2], pa.int8(), mask=~present),
            pa.array(hands[:, 3], pa.int8(), mask=~present),
            fixed(floor, 4, pa.array(~has_floor)),
        ]
        return pa.RecordBatch.from_arrays(columns, schema=self._schema)

    def close(self, status: str = "complete", extra: dict | None = None) -> dict:
        """Flush, close the stream and write the sidecar. Returns the sidecar's contents."""
        if self.closed:
            raise RuntimeError("take already closed")
        self.flush()
        self._writer.close()
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()
        self.closed = True
        sidecar = {
            "take_id": self.metadata.get("take_id"),
            "status": status,
            "frames": self.frames,
            "duration_s": self.duration_s,
            "sha256": sha256_file(self.path),
            **(extra or {}),
        }
        atomic_write_json(sidecar_path(self.path), sidecar)
        return sidecar

    def abandon(self) -> None:
        """Flush what was recorded and close the stream without a sidecar (an aborted take)."""
        if self.closed:
            return
        self.flush()
        self._writer.close()
        self._file.close()
        self.closed = True

    @property
    def duration_s(self) -> float:
        if self.first_timestamp is None:
            return 0.0
        return (self.last_timestamp - self.first_timestamp) / TICKS_PER_SECOND


def sidecar_path(take_path) -> Path:
    return Path(take_path).with_suffix(".json")


@dataclass
class Take:
    """A take read back from disk, as arrays.

    Rows are bodies in frames: `row_frame[i]` is the frame of row i. Per frame: `timestamps`,
    `wall_time_ns`, `floor` (NaN where the source gave none).
    """

    path: Path
    metadata: dict
    status: str  # complete, recovered
    timestamps: np.ndarray  # (F,) int64 ticks
    wall_time_ns: np.ndarray  # (F,) int64
    floor: np.ndarray  # (F, 4) float32, NaN when absent
    row_frame: np.ndarray  # (N,) int32
    tracking_id: np.ndarray  # (N,) int64
    joints: np.ndarray  # (N, 25, 3) float32
    states: np.ndarray  # (N, 25) int8
    hands: np.ndarray  # (N, 4) int8: left state, left confidence, right state, right confidence
    sidecar: dict | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def take_id(self) -> str:
        return str(self.metadata.get("take_id", self.path.stem))

    @property
    def n_frames(self) -> int:
        return len(self.timestamps)

    @property
    def times_s(self) -> np.ndarray:
        if not len(self.timestamps):
            return np.zeros(0)
        return (self.timestamps - self.timestamps[0]) / TICKS_PER_SECOND

    @property
    def duration_s(self) -> float:
        return float(self.times_s[-1]) if self.n_frames else 0.0

    def body_ids(self) -> list[int]:
        """Tracking ids, most frames first."""
        ids, counts = np.unique(self.tracking_id, return_counts=True)
        return [int(i) for i in ids[np.argsort(-counts, kind="stable")]]

    def body_frames_count(self) -> dict[int, int]:
        ids, counts = np.unique(self.tracking_id, return_counts=True)
        return {int(i): int(c) for i, c in zip(ids, counts)}

    def track(self, tracking_id: int):
        """One body over every frame: joints (F, 25, 3) NaN where absent, states (F, 25),
        hands (F, 4), present (F,) bool."""
        f = self.n_frames
        joints = np.full((f, N_JOINTS, 3), np.nan, np.float32)
        states = np.full((f, N_JOINTS), NOT_TRACKED, np.int8)
        hands = np.zeros((f, 4), np.int8)
        rows = np.flatnonzero(self.tracking_id == tracking_id)
        frames = self.row_frame[rows]
        joints[frames] = self.joints[rows]
        states[frames] = self.states[rows]
        hands[frames] = self.hands[rows]
        present = np.zeros(f, bool)
        present[frames] = True
        return joints, states, hands, present

    def multi_body_frames(self) -> int:
        if not len(self.row_frame):
            return 0
        counts = np.bincount(self.row_frame, minlength=self.n_frames)
        return int((counts > 1).sum())

    def iter_frames(self):
        """The take as BodyFrames again, in order (for replay)."""
        starts = np.searchsorted(self.row_frame, np.arange(self.n_frames + 1))
        has_floor = ~np.isnan(self.floor[:, 0])
        for f in range(self.n_frames):
            bodies = [
                Body(int(self.tracking_id[r]), self.joints[r], self.states[r],
                     int(self.hands[r, 0]), int(self.hands[r, 1]),
                     int(self.hands[r, 2]), int(self.hands[r, 3]))
                for r in range(starts[f], starts[f + 1])
            ]
            floor = tuple(float(v) for v in self.floor[f]) if has_floor[f] else None
            yield BodyFrame(int(self.timestamps[f]), bodies, floor)


def read_metadata(path) -> dict:
    """The take-level metadata from a stream's schema, without reading its batches."""
    path = Path(path)
    try:
        with pa.OSFile(str(path), "rb") as f:
            reader = pa.ipc.open_stream(f)
            return _schema_metadata(reader.schema)
    except (pa.ArrowInvalid, OSError, ValueError) as exc:
        raise TakeDamagedError(f"{path}: damaged take, no readable header ({exc})") from None


def _schema_metadata(schema: pa.Schema) -> dict:
    raw = (schema.metadata or {}).get(META_KEY)
    return json.loads(raw) if raw else {}


def read_take(path) -> Take:
    """Read a take, as far as it is whole. Raises TakeDamagedError when nothing is readable."""
    path = Path(path)
    sidecar = None
    sp = sidecar_path(path)
    if sp.exists():
        sidecar = json.loads(sp.read_text())
    batches = []
    try:
        f = pa.OSFile(str(path), "rb")
    except OSError as exc:
        raise TakeDamagedError(f"{path}: cannot open take ({exc})") from None
    with f:
        try:
            reader = pa.ipc.open_stream(f)
        except (pa.ArrowInvalid, OSError, ValueError):
            raise TakeDamagedError(f"{path}: damaged take, no readable header") from None
        schema = reader.schema
        cut = False
        while True:
            try:
                batches.append(reader.read_next_batch())
            except StopIteration:
                break
            except (pa.ArrowInvalid, OSError, ValueError):
                cut = True
                break
    metadata = _schema_metadata(schema)
    table = pa.Table.from_batches(batches, schema=schema)
    take = _take_from_table(path, metadata, table, sidecar)
    if sidecar is None or sidecar.get("status") != "complete" or cut:
        take.status = "recovered"
    if take.n_frames == 0:
        raise TakeDamagedError(f"{path}: damaged take, no complete frames recorded")
    if sidecar is not None and take.status == "complete" and sidecar.get("frames") != take.n_frames:
        take.status = "recovered"
        take.notes.append(f"sidecar says {sidecar.get('frames')} frames, stream holds {take.n_frames}")
    return take


def _take_from_table(path, metadata, table: pa.Table, sidecar) -> Take:
    n = table.num_rows
    frame = table.column("frame").to_numpy().astype(np.int32) if n else np.zeros(0, np.int32)
    ts = table.column("timestamp").to_numpy() if n else np.zeros(0, np.int64)
    wall = table.column("wall_time_ns").to_numpy() if n else np.zeros(0, np.int64)
    tid_col = table.column("tracking_id")
    valid = ~np.asarray(tid_col.is_null().to_numpy(zero_copy_only=False)) if n else np.zeros(0, bool)
    # The last frame of a cut batch may be split across batches only at frame boundaries,
    # since a frame's rows are always written in one batch.
    n_frames = int(frame.max()) + 1 if n else 0
    first = np.searchsorted(frame, np.arange(n_frames))
    timestamps = ts[first].astype(np.int64)
    wall_f = wall[first].astype(np.int64)
    floor_col = table.column("floor")
    floor_rows = _fixed_to_numpy(floor_col, 4, np.float32, fill=np.nan)
    floor = floor_rows[first] if n else np.zeros((0, 4), np.float32)

    rows = np.flatnonzero(valid)
    tids = tid_col.fill_null(-1).to_numpy()[rows].astype(np.int64) if n else np.zeros(0, np.int64)
    joints = _fixed_to_numpy(table.column("joints"), N_JOINTS * 3, np.float32)[rows]
    states = _fixed_to_numpy(table.column("states"), N_JOINTS, np.int8)[rows]
    hands = np.stack([
        table.column(c).fill_null(0).to_numpy().astype(np.int8)
        for c in ("hand_left_state", "hand_left_confidence",
                  "hand_right_state", "hand_right_confidence")
    ], axis=1)[rows] if n else np.zeros((0, 4), np.int8)
    return Take(
        path=Path(path), metadata=metadata, status="complete",
        timestamps=timestamps, wall_time_ns=wall_f, floor=floor,
        row_frame=frame[rows], tracking_id=tids,
        joints=joints.reshape(-1, N_JOINTS, 3), states=states.reshape(-1, N_JOINTS),
        hands=hands, sidecar=sidecar,
    )


def _fixed_to_numpy(column, width: int, dtype, fill=0) -> np.ndarray:
    """A fixed-size-list column as an (N, width) array; null entries become `fill`."""
    out = np.full((len(column), width), fill, dtype)
    offset = 0
    for chunk in column.chunks:
        m = len(chunk)
        if m:
            values = chunk.values.to_numpy(zero_copy_only=False).reshape(-1, width)
            # FixedSizeList children hold a slot for null parents too.
            values = values[chunk.offset: chunk.offset + m]
            nulls = chunk.is_null().to_numpy(zero_copy_only=False)
            block = values.astype(dtype, copy=True)
            if nulls.any():
                block[nulls] = fill
            out[offset: offset + m] = block
        offset += m
    return out
