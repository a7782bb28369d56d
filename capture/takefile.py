"""Take files: an Arrow IPC stream written while the take is recorded, plus a sidecar.

A take is `takes/NNNN.arrows`. Each row is one body in one frame (a frame with no body is one
row whose tracking_id is null), so every frame keeps its timestamp. Record batches are written
and flushed at most `flush_interval_s` apart, so a crash loses at most that much; the stream
format keeps every complete batch readable when the file is cut short. When a take ends
normally `takes/NNNN.json` (status, frames, duration, sha256) is written atomically; a take
without it is read back as far as it is whole and reported as recovered.
"""

from __future__ import annotations

import hashlib
import os
import time
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import pyarrow as pa

from reach import __version__
from reach.capture import arrowbuf
from reach.core.errors import InputFormatError, ReachError, TakeDamagedError
from reach.core.fileio import atomic_write_json, open_regular, parse_json_strict, read_json_object, to_json
from reach.core.frames import TICKS_PER_SECOND, Body, SensorFrame
from reach.core.skeleton import N_JOINTS, NOT_TRACKED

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
    return pa.schema(SCHEMA_FIELDS, metadata={META_KEY: to_json(meta, what="take metadata").encode()})


def _validity(valid: np.ndarray | None):
    """An Arrow validity bitmap from a boolean array (None when every value is valid)."""
    if valid is None or valid.all():
        return None, 0
    return pa.py_buffer(np.packbits(valid.astype(np.uint8), bitorder="little")), int((~valid).sum())


def _prim(values: np.ndarray, arrow_type, valid: np.ndarray | None = None) -> pa.Array:
    # from_buffers rather than pa.array: pa.array makes pyarrow import pandas (0.2-0.3 s),
    # which every capture and import would pay for.
    bitmap, nulls = _validity(valid)
    values = np.ascontiguousarray(values)
    return pa.Array.from_buffers(arrow_type, len(values), [bitmap, pa.py_buffer(values)], null_count=nulls)


def _fixed(values: np.ndarray, arrow_type, valid: np.ndarray | None = None) -> pa.Array:
    n = values.shape[0]
    child = _prim(values.reshape(-1), arrow_type.value_type)
    bitmap, nulls = _validity(valid)
    return pa.Array.from_buffers(arrow_type, n, [bitmap], null_count=nulls, children=[child])


class _HashingFile:
    """A write-only file that hashes what passes through, so closing needs no re-read."""

    def __init__(self, raw):
        self.raw, self.sha = raw, hashlib.sha256()
        self.closed = False

    def write(self, data):
        self.sha.update(data)
        return self.raw.write(data)

    def flush(self):
        self.raw.flush()

    def writable(self):
        return True

    def tell(self):
        return self.raw.tell()

    def close(self):
        self.closed = True


class TakeWriter:
    """Records one take. Call `write(frame)` per frame (or `write_block` for many) and
    `close()` when the take ends."""

    def __init__(self, path, metadata: dict, flush_interval_s: float = 0.25):
        self.path = Path(path)
        self.metadata = dict(metadata)
        self.flush_interval_s = flush_interval_s
        # O_EXCL: a take file is never overwritten, even by a second capture racing this one.
        fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self._file = os.fdopen(fd, "wb", buffering=0)
        self._hashing = _HashingFile(self._file)
        self._sink = pa.PythonFile(self._hashing, mode="w")
        self._schema = take_schema(self.metadata)
        self._writer = pa.ipc.new_stream(self._sink, self._schema)
        self._reset_buffer()
        self.frames = 0
        self.first_timestamp: int | None = None
        self.last_timestamp: int | None = None
        self._last_flush = time.monotonic()
        self.closed = False

    def _reset_buffer(self):
        self._frame, self._ts, self._wall, self._tid = [], [], [], []
        self._joints, self._states, self._hands, self._floor = [], [], [], []

    def write(self, frame: SensorFrame, wall_time_ns: int | None = None) -> None:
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

    def write_block(self, timestamps, row_frame, tracking_id, joints, states, hands,
                    floor=None, wall_time_ns=None) -> None:
        """Many frames at once, as arrays (importers): timestamps (F,), per body row its frame
        0..F-1 (sorted), tracking id, joints (N, 25, 3), states (N, 25), hands (N, 4); floor
        (F, 4) with NaN rows where absent; wall_time_ns (F,) or None for 0."""
        self.flush()
        timestamps = np.asarray(timestamps, np.int64)
        f = len(timestamps)
        if f == 0:
            return
        row_frame = np.asarray(row_frame, np.int64)
        # Frames without a body get one null row, so every frame keeps its timestamp.
        counts = np.bincount(row_frame, minlength=f)
        empty = np.flatnonzero(counts == 0)
        frame_all = np.concatenate([row_frame, empty])
        order = np.argsort(frame_all, kind="stable")
        frame_all = frame_all[order]
        present = np.concatenate([np.ones(len(row_frame), bool), np.zeros(len(empty), bool)])[order]
        n = len(frame_all)

        def spread(values, shape, dtype):
            out = np.zeros((n, *shape), dtype)
            out[present] = np.asarray(values, dtype).reshape(-1, *shape)[order[present]]
            return out

        wall = np.zeros(f, np.int64) if wall_time_ns is None else np.asarray(wall_time_ns, np.int64)
        fl = np.full((f, 4), np.nan, np.float32) if floor is None else np.asarray(floor, np.float32)
        has_floor = ~np.isnan(fl[:, 0])
        batch = self._batch(
            frame=(frame_all + self.frames).astype(np.int32), ts=timestamps[frame_all],
            wall=wall[frame_all], tid=spread(tracking_id, (), np.int64), present=present,
            joints=spread(joints, (N_JOINTS * 3,), np.float32),
            states=spread(states, (N_JOINTS,), np.int8), hands=spread(hands, (4,), np.int8),
            floor=np.nan_to_num(fl[frame_all]), has_floor=has_floor[frame_all])
        self._writer.write_batch(batch)
        if self.first_timestamp is None:
            self.first_timestamp = int(timestamps[0])
        self.last_timestamp = int(timestamps[-1])
        self.frames += f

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
        tid = np.zeros(n, np.int64)
        if present.any():
            idx = np.flatnonzero(present)
            joints[idx] = np.stack([self._joints[i] for i in idx]).reshape(len(idx), -1)
            states[idx] = np.stack([self._states[i] for i in idx])
            hands[idx] = np.array([self._hands[i] for i in idx], np.int8)
            tid[idx] = [self._tid[i] for i in idx]
        has_floor = np.array([f is not None for f in self._floor])
        floor = np.zeros((n, 4), np.float32)
        if has_floor.any():
            idx = np.flatnonzero(has_floor)
            floor[idx] = np.array([self._floor[i] for i in idx], np.float32)
        return self._batch(
            frame=np.array(self._frame, np.int32), ts=np.array(self._ts, np.int64),
            wall=np.array(self._wall, np.int64), tid=tid, present=present, joints=joints,
            states=states, hands=hands, floor=floor, has_floor=has_floor)

    def _batch(self, *, frame, ts, wall, tid, present, joints, states, hands, floor, has_floor):
        fields = {f.name: f.type for f in SCHEMA_FIELDS}
        columns = [
            _prim(frame, pa.int32()),
            _prim(ts, pa.int64()),
            _prim(wall, pa.int64()),
            _prim(tid, pa.int64(), present),
            _fixed(joints, fields["joints"], present),
            _fixed(states, fields["states"], present),
            *[_prim(np.ascontiguousarray(hands[:, k]), pa.int8(), present) for k in range(4)],
            _fixed(floor, fields["floor"], has_floor),
        ]
        return pa.RecordBatch.from_arrays(columns, schema=self._schema)

    def close(self, status: str = "complete", extra: dict | None = None, sync: bool = True) -> dict:
        """Flush, close the stream and write the sidecar. Returns the sidecar's contents.

        The stream is synced before the sidecar is written, so a sidecar saying "complete"
        never outlives its stream on power loss. The sidecar itself is not synced: losing it
        only makes the take read back as recovered, with every frame. `sync=False` (imports,
        whose source files remain) skips the stream's sync too."""
        if self.closed:
            raise RuntimeError("take already closed")
        self.flush()
        self._writer.close()
        self._file.flush()
        if sync:
            os.fsync(self._file.fileno())
        self._file.close()
        self.closed = True
        sidecar = {
            "take_id": self.metadata.get("take_id"),
            "status": status,
            "frames": self.frames,
            "duration_s": self.duration_s,
            "sha256": self._hashing.sha.hexdigest(),
            **(extra or {}),
        }
        atomic_write_json(sidecar_path(self.path), sidecar, sync=False)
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
    sha256: str | None = None  # of the bytes read, when read with verify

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

    @cached_property
    def fps(self) -> float:
        """The take's frame rate (Hz), measured once from its timestamps: one over the median
        step between consecutive frames whose time increases. ReachError, naming the take, when
        it has fewer than two frames or its clock never moves forward."""
        steps = np.diff(self.times_s)
        steps = steps[steps > 0]
        if not len(steps):
            why = {0: "no frames recorded", 1: "only one frame recorded"}.get(
                self.n_frames, "its timestamps never increase")
            raise ReachError(f"take {self.take_id} ({self.path}): no frame rate: {why}")
        return 1.0 / float(np.median(steps))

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
            yield SensorFrame(int(self.timestamps[f]), bodies, floor)


def read_metadata(path) -> dict:
    """The take-level metadata from a stream's schema, without reading its batches."""
    path = Path(path)
    try:
        with _open_take_file(path) as raw:
            with pa.PythonFile(raw, mode="r") as f:
                reader = pa.ipc.open_stream(f)
                return _schema_metadata(path, reader.schema)
    except (pa.ArrowInvalid, OSError, ValueError) as exc:
        raise TakeDamagedError(f"{path}: damaged take, no readable header ({exc})") from None


def _open_take_file(path: Path):
    """The take file opened for reading, only if it is a regular file (a FIFO, a device or a
    folder named like a take is damage, not something to wait on or read forever)."""
    try:
        return open_regular(path, "take file")
    except InputFormatError as exc:
        raise TakeDamagedError(f"{path}: damaged take, {exc.message}") from None


def _schema_metadata(path: Path, schema: pa.Schema) -> dict:
    """The take metadata in a stream's schema; a schema that is not a take's is damage."""
    names = [f.name for f in schema]
    expected = [f.name for f in SCHEMA_FIELDS]
    if names != expected:
        raise TakeDamagedError(f"{path}: damaged take, not a reach take stream (columns "
                               f"{', '.join(names[:4])}{', ...' if len(names) > 4 else ''}; "
                               f"expected {', '.join(expected[:4])}, ...)")
    for got, want in zip(schema, SCHEMA_FIELDS):
        if not got.type.equals(want.type):
            raise TakeDamagedError(f"{path}: damaged take, column {got.name} is {got.type}, "
                                   f"expected {want.type}")
    raw = (schema.metadata or {}).get(META_KEY)
    if not raw:
        return {}
    try:
        meta = parse_json_strict(raw.decode("utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise TakeDamagedError(f"{path}: damaged take, its metadata is not JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise TakeDamagedError(f"{path}: damaged take, its metadata is not a JSON object")
    return meta


def _read_sidecar(path: Path, notes: list[str]) -> dict | None:
    """The sidecar, or None (with a note) when it is missing or not a JSON object: the
    stream alone then decides, and the take reads back as recovered."""
    sp = sidecar_path(path)
    if not sp.exists() and not sp.is_symlink():
        return None
    try:
        return read_json_object(sp)
    except InputFormatError as exc:
        notes.append(f"sidecar ignored: {exc.message}")
        return None


def read_take(path, verify: bool = True) -> Take:
    """Read a take, as far as it is whole. Raises TakeDamagedError when nothing is readable,
    when the stream is not a take's, and (with `verify`) when a complete take's bytes no
    longer hash to its sidecar's sha256: bit rot or an edit, which must not reach a dataset.

    The file is read once: the same bytes are hashed and parsed, so verifying costs one
    pass over the file, and `take.sha256` holds the digest for whoever records it."""
    path = Path(path)
    notes: list[str] = []
    sidecar = _read_sidecar(path, notes)
    with _open_take_file(path) as f:
        try:
            data = f.read()
        except OSError as exc:
            raise TakeDamagedError(f"{path}: damaged take, cannot read ({exc.strerror or exc})") from None
    digest = hashlib.sha256(data).hexdigest() if verify else None
    complete = sidecar is not None and sidecar.get("status") == "complete"
    if verify and complete and isinstance(sidecar.get("sha256"), str) and sidecar["sha256"] != digest:
        raise TakeDamagedError(
            f"{path}: damaged take, its bytes no longer match the sha256 in "
            f"{sidecar_path(path).name} ({digest[:12]}... vs {sidecar['sha256'][:12]}...): "
            f"changed on disk since it was recorded")
    schema, batches, cut = arrowbuf.read_whole_batches(data, path, "take")
    metadata = _schema_metadata(path, schema)
    try:
        table = pa.Table.from_batches(batches, schema=schema)
        take = _take_from_table(path, metadata, table, sidecar)
    except (pa.ArrowInvalid, ValueError, IndexError, KeyError, TypeError) as exc:
        raise TakeDamagedError(f"{path}: damaged take, unreadable columns ({exc})") from None
    take.sha256 = digest
    take.notes.extend(notes)
    if not complete or cut:
        take.status = "recovered"
    if take.n_frames == 0:
        raise TakeDamagedError(f"{path}: damaged take, no complete frames recorded")
    if sidecar is not None and take.status == "complete" and sidecar.get("frames") != take.n_frames:
        take.status = "recovered"
        take.notes.append(f"sidecar says {sidecar.get('frames')} frames, stream holds {take.n_frames}")
    back = np.flatnonzero(np.diff(take.timestamps) < 0)
    if len(back):
        take.notes.append(f"timestamps run backwards at frame {int(back[0]) + 1} "
                          f"({len(back)} time(s) in all)")
    return take


def _check_frame_column(path: Path, frame: np.ndarray) -> None:
    """Rows are written frame by frame: the frame column starts at 0 and steps by 0 or 1.
    Anything else is not a stream this writer made, and reading it would misplace bodies."""
    if not len(frame):
        return
    steps = np.diff(frame)
    bad = np.flatnonzero((steps != 0) & (steps != 1))
    if frame[0] != 0 or len(bad):
        row = 0 if frame[0] != 0 else int(bad[0]) + 1
        raise TakeDamagedError(f"{path}: damaged take, frame column out of order at row {row} "
                               f"(frame {int(frame[row])})")


def _column(table: pa.Table, name: str, dtype) -> tuple[np.ndarray, np.ndarray]:
    """(values, valid) of a primitive column over all its chunks."""
    column = table.column(name)
    return arrowbuf.values(column, dtype), arrowbuf.valid(column)


def _take_from_table(path, metadata, table: pa.Table, sidecar) -> Take:
    frame = _column(table, "frame", np.int32)[0]
    _check_frame_column(Path(path), frame)
    ts = _column(table, "timestamp", np.int64)[0]
    wall = _column(table, "wall_time_ns", np.int64)[0]
    tid, valid = _column(table, "tracking_id", np.int64)
    # A frame's rows are always written in one batch, so a cut stream ends on a whole frame.
    n_frames = int(frame.max()) + 1 if len(frame) else 0
    first = np.searchsorted(frame, np.arange(n_frames))
    floor = _fixed_to_numpy(table.column("floor"), 4, np.float32, fill=np.nan)[first]
    rows = np.flatnonzero(valid)
    joints = _fixed_to_numpy(table.column("joints"), N_JOINTS * 3, np.float32)[rows]
    states = _fixed_to_numpy(table.column("states"), N_JOINTS, np.int8)[rows]
    hands = np.stack([_column(table, c, np.int8)[0] for c in (
        "hand_left_state", "hand_left_confidence", "hand_right_state", "hand_right_confidence")],
        axis=1)[rows] if len(frame) else np.zeros((0, 4), np.int8)
    return Take(
        path=Path(path), metadata=metadata, status="complete",
        timestamps=ts[first].astype(np.int64), wall_time_ns=wall[first].astype(np.int64), floor=floor,
        row_frame=frame[rows].astype(np.int32), tracking_id=tid[rows].astype(np.int64),
        joints=joints.reshape(-1, N_JOINTS, 3), states=states.reshape(-1, N_JOINTS),
        hands=hands.astype(np.int8), sidecar=sidecar,
    )


def _fixed_to_numpy(column, width: int, dtype, fill=0) -> np.ndarray:
    """A fixed-size-list column as an (N, width) array; null entries become `fill`."""
    out = np.full((len(column), width), fill, dtype)
    offset = 0
    for chunk in column.chunks:
        m = len(chunk)
        if m:
            child = chunk.values  # holds a slot for null parents too
            values = arrowbuf.values(child, dtype).reshape(-1, width)[chunk.offset: chunk.offset + m]
            block = values.copy()
            nulls = ~arrowbuf.valid(chunk)
            if nulls.any():
                block[nulls] = fill
            out[offset: offset + m] = block
        offset += m
    return out
