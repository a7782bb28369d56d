"""Colour video beside the skeleton: `takes/NNNN.colour.arrows` and its sidecar.

A colour stream is an Arrow IPC stream, one row per stored frame: the colour camera's own
timestamp (100-ns ticks), the host time it arrived, the frame as JPEG, and what a marker
detector found on the full-resolution frame (JSON text, null without a detector). It keeps
the skeleton stream's guarantees: batches are written and flushed at most `flush_interval_s`
apart (0.25 s, so a kill -9 loses at most about half a second), the stream format keeps every
complete batch readable when the file is cut short, and `NNNN.colour.json` (frames, drops,
sha256) is written only when the take ends, so a stream without it reads back as recovered.

Colour must never delay the skeleton: `ColourWriter.submit` only appends the frame to a
bounded deque and wakes the worker; detection, downscaling, JPEG encoding and writing happen
in the writer's own thread (OpenCV releases the GIL while it works). A frame that finds the
deque full is dropped and counted, never waited for (a deque, not queue.Queue, whose refused put
costs most of a skeleton frame's budget: docs/decisions/0004-colour-stream.md).

The camera model (`colour_camera`) travels with the take, in the skeleton stream's metadata
and in the colour stream's: image size, pinhole intrinsics, OpenCV's five distortion
coefficients, and the 4x4 transform from colour camera coordinates (OpenCV's: +X right, +Y
down, +Z forward) to the skeleton's camera space (metres).
"""

from __future__ import annotations

import collections
import contextlib
import hashlib
import math
import os
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa

from reach import __version__
from reach.capture import arrowbuf
from reach.capture.session import SESSION_FILE, now_iso
from reach.capture.takefile import _HashingFile  # the skeleton stream's: hashes what is written, no re-read
from reach.core.errors import InputFormatError, ReachError, TakeDamagedError
from reach.core.fileio import (
    atomic_write_json,
    check_inside,
    open_regular,
    parse_json_strict,
    read_json_object,
    to_json,
)
from reach.core.frames import TICKS_PER_SECOND, ColourImage
from reach.core.locking import LockTimeout, exclusive, lock_path, locked

FORMAT_VERSION = 1
META_KEY = b"reach.colour"
SUFFIX = ".colour.arrows"
SIDECAR_SUFFIX = ".colour.json"
DEFAULT_SIZE = (1280, 720)
DEFAULT_QUALITY = 90
# Frames waiting to be encoded: 4 at 30 Hz is 0.13 s, which with the 0.25 s flush interval
# keeps what a kill -9 loses under half a second.
QUEUE_FRAMES = 4

SCHEMA_FIELDS = [
    pa.field("device_timestamp", pa.int64(), nullable=False),  # colour camera clock, 100-ns ticks
    pa.field("host_time_ns", pa.int64(), nullable=False),
    pa.field("jpeg", pa.binary(), nullable=False),
    pa.field("detections", pa.utf8()),  # JSON from the detector on the full frame, or null
]


class ColourError(ReachError):
    """A colour stream, frame or camera model that cannot be used (one line, names the file)."""


# --- the camera model ----------------------------------------------------------------------

def check_camera(camera, where: str) -> dict:
    """A camera model checked and normalised (plain floats and ints): width and height
    positive, focal lengths positive, every number finite, five distortion coefficients, and
    a rigid 4x4 colour-to-camera transform. `where` names the file or device it came from."""
    if not isinstance(camera, dict):
        raise ColourError(f"{where}: colour camera model missing or not an object")

    def number(key, positive=False):
        v = camera.get(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ColourError(f"{where}: colour camera {key}: expected a finite number, got {v!r}")
        if positive and v <= 0:
            raise ColourError(f"{where}: colour camera {key}: must be positive, got {v!r}")
        return v

    width, height = number("width", True), number("height", True)
    if int(width) != width or int(height) != height:
        raise ColourError(f"{where}: colour camera width and height must be whole pixels")
    out = {"width": int(width), "height": int(height)}
    for key in ("fx", "fy"):
        out[key] = float(number(key, True))
    for key in ("cx", "cy"):
        out[key] = float(number(key))
    dist = camera.get("distortion")
    try:
        d = np.asarray(dist, dtype=np.float64)
    except (TypeError, ValueError):
        d = np.zeros(0)
    if d.shape != (5,) or not np.isfinite(d).all():
        raise ColourError(f"{where}: colour camera distortion: expected five finite numbers "
                          f"[k1, k2, p1, p2, k3], got {dist!r}")
    out["distortion"] = [float(v) for v in d]
    m = camera.get("colour_to_camera")
    try:
        t = np.asarray(m, dtype=np.float64)
    except (TypeError, ValueError):
        t = np.zeros(0)
    if t.shape != (4, 4) or not np.isfinite(t).all():
        raise ColourError(f"{where}: colour camera colour_to_camera: expected a 4x4 matrix of "
                          "finite numbers")
    r = t[:3, :3]
    if (not np.allclose(t[3], [0, 0, 0, 1], atol=1e-9)
            or not np.allclose(r @ r.T, np.eye(3), atol=1e-4) or abs(abs(np.linalg.det(r)) - 1) > 1e-4):
        raise ColourError(f"{where}: colour camera colour_to_camera: not a rigid transform "
                          "(rotation and translation, last row 0 0 0 1)")
    if np.linalg.norm(t[:3, 3]) > 1.0:
        raise ColourError(f"{where}: colour camera colour_to_camera: the colour camera sits "
                          f"{np.linalg.norm(t[:3, 3]):.2f} m from the skeleton's origin; expected "
                          "centimetres (is the translation in millimetres?)")
    out["colour_to_camera"] = [[float(v) for v in row] for row in t]
    return out


# Kinect v2 camera space has +X to the sensor's left and +Y up; OpenCV camera coordinates
# have +X right in the image and +Y down: the axes flip in X and Y, Z stays.
CV_TO_KINECT = np.diag([-1.0, -1.0, 1.0])


def nominal_kinect2_camera() -> dict:
    """The Kinect v2 colour camera as published, for the simulator: 1920x1080, about 84
    degrees across (fx = 960 / tan(42 deg) = 1066 px), no distortion, sitting about 5 cm to
    the sensor's right of the depth camera (the skeleton's origin) and looking the same way."""
    t = np.eye(4)
    t[:3, :3] = CV_TO_KINECT
    t[:3, 3] = (-0.052, 0.0, 0.0)
    f = 960.0 / math.tan(math.radians(42.0))
    return check_camera({"width": 1920, "height": 1080, "fx": f, "fy": f, "cx": 959.5,
                         "cy": 539.5, "distortion": [0.0] * 5,
                         "colour_to_camera": t.tolist()}, "nominal Kinect v2 colour camera")


# --- paths ---------------------------------------------------------------------------------

def colour_path(take_path) -> Path:
    """`takes/NNNN.colour.arrows` beside `takes/NNNN.arrows`."""
    p = Path(take_path)
    return p.with_name(p.name[: -len(".arrows")] + SUFFIX)


def colour_sidecar_path(stream_path) -> Path:
    p = Path(stream_path)
    return p.with_name(p.name[: -len(SUFFIX)] + SIDECAR_SUFFIX)


# --- writing -------------------------------------------------------------------------------

def _var_array(values: list, arrow_type) -> pa.Array:
    """A binary or utf8 array from bytes (None for null), built from its buffers: pa.array
    would import pandas, a quarter second the capture path need not pay."""
    valid = np.array([v is not None for v in values], bool)
    lengths = np.array([0 if v is None else len(v) for v in values], np.int64)
    offsets = np.zeros(len(values) + 1, np.int64)
    np.cumsum(lengths, out=offsets[1:])
    if offsets[-1] >= 2**31:
        raise ColourError("colour batch over 2 GiB")
    data = b"".join(v for v in values if v is not None)
    bitmap, nulls = None, 0
    if not valid.all():
        bitmap = pa.py_buffer(np.packbits(valid.astype(np.uint8), bitorder="little"))
        nulls = int((~valid).sum())
    return pa.Array.from_buffers(arrow_type, len(values),
                                 [bitmap, pa.py_buffer(offsets.astype(np.int32)), pa.py_buffer(data)],
                                 null_count=nulls)


def _int64(values: list) -> pa.Array:
    return pa.Array.from_buffers(pa.int64(), len(values), [None, pa.py_buffer(np.array(values, np.int64))])


class ColourWriter:
    """Stores one take's colour frames. `submit(image)` from the recording loop (never
    blocks), `close()` or `abandon()` when the take ends.

    `camera`: the take's colour camera model (check_camera); `size`: (width, height) frames
    are stored at; `quality`: JPEG quality; `detector(image_bgr) -> dict`: run on each
    full-resolution frame before it is downscaled, its JSON-able result stored with the frame.
    """

    def __init__(self, path, camera: dict, size=DEFAULT_SIZE, quality: int = DEFAULT_QUALITY,
                 detector: Callable[[np.ndarray], dict] | None = None, *,
                 take_id: str | None = None, flush_interval_s: float = 0.25,
                 queue_frames: int = QUEUE_FRAMES):
        import cv2  # only a take with colour pays for OpenCV

        self._cv2 = cv2
        self.path = Path(path)
        self.camera = check_camera(camera, str(self.path))
        self.size = (int(size[0]), int(size[1]))
        if min(self.size) < 16:
            raise ColourError(f"colour size {self.size[0]}x{self.size[1]} is too small")
        self.quality = int(quality)
        self.detector = detector
        self.take_id = take_id
        self.flush_interval_s = flush_interval_s
        self.frames = 0
        self.drops = 0
        self.detector_errors = 0
        self.first_timestamp: int | None = None
        self.last_timestamp: int | None = None
        self.error: BaseException | None = None
        self.closed = False
        meta = {"format_version": FORMAT_VERSION, "reach_version": __version__, "take_id": take_id,
                "colour_camera": self.camera, "stored_size": list(self.size), "jpeg_quality": self.quality,
                "detector": None if detector is None else getattr(detector, "name",
                                                                  getattr(detector, "__name__", "detector"))}
        fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self._file = os.fdopen(fd, "wb", buffering=0)
        self._hashing = _HashingFile(self._file)
        self._schema = pa.schema(SCHEMA_FIELDS, metadata={META_KEY: to_json(meta, what="colour metadata").encode()})
        self._writer = pa.ipc.new_stream(pa.PythonFile(self._hashing, mode="w"), self._schema)
        self._pending: collections.deque = collections.deque()
        self._max_pending = max(1, int(queue_frames))
        self._wake = threading.Event()
        self._stopping = False
        self._reset()
        self._thread = threading.Thread(target=self._run, name=f"colour {self.path.name}", daemon=True)
        self._thread.start()

    def submit(self, colour: ColourImage) -> bool:
        """Hand a frame to the worker; False (and counted as a drop) when it is behind.
        Called from one thread (the recording loop): only it counts drops."""
        if self.closed or self.error is not None or len(self._pending) >= self._max_pending:
            self.drops += 1
            return False
        self._pending.append(colour)
        if not self._wake.is_set():
            self._wake.set()
        return True

    # -- the worker
    def _reset(self):
        self._ts, self._host, self._jpeg, self._det = [], [], [], []

    def _run(self):
        last_flush = time.monotonic()
        try:
            while True:
                # Woken by a frame, or at half the flush interval so a lull still flushes.
                self._wake.wait(self.flush_interval_s / 2)
                self._wake.clear()
                stopping = self._stopping
                while self._pending:
                    self._encode(self._pending.popleft())
                    now = time.monotonic()
                    if now - last_flush >= self.flush_interval_s:
                        self._flush()
                        last_flush = now
                now = time.monotonic()
                if self._ts and now - last_flush >= self.flush_interval_s:
                    self._flush()
                    last_flush = now
                if stopping:
                    break
            self._flush()
        except BaseException as exc:  # reported by close(); later frames are refused as drops
            self.error = exc
            self._pending.clear()

    def _encode(self, colour: ColourImage):
        cv2 = self._cv2
        image = colour.image
        if not (isinstance(image, np.ndarray) and image.ndim == 3 and image.shape[2] == 3
                and image.dtype == np.uint8):
            raise ColourError(f"{self.path}: colour frame at {colour.device_timestamp} is not an "
                              "(H, W, 3) uint8 BGR image")
        ts = int(colour.device_timestamp)
        if colour.jpeg is not None and (image.shape[1], image.shape[0]) == self.size:
            # Replayed: stored again byte for byte, with the detections made when it was recorded
            # on the full frame (running the detector on the stored size would be less accurate).
            det = None if colour.detections is None else to_json(colour.detections, what="marker detections").encode()
            self._append(ts, colour.host_time_ns, bytes(colour.jpeg), det)
            return
        detections = None
        if self.detector is not None:
            try:
                detections = to_json(self.detector(image), what="marker detections").encode()
            except Exception:  # a detector failure loses the detections, never the frame
                self.detector_errors += 1
        if (image.shape[1], image.shape[0]) != self.size:
            # Bilinear, not INTER_AREA: measured 4x faster at 1920x1080 -> 1280x720 (13 vs 57 ms
            # on a loaded 2-core machine); at a 1.5x reduction its aliasing is slight, and
            # markers are detected on the full frame anyway.
            image = cv2.resize(image, self.size, interpolation=cv2.INTER_LINEAR)
        ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        if not ok:
            raise ColourError(f"{self.path}: JPEG encoding failed at {colour.device_timestamp}")
        self._append(ts, colour.host_time_ns, jpeg.tobytes(), detections)

    def _append(self, ts: int, host_time_ns: int, jpeg: bytes, detections: bytes | None):
        self._ts.append(ts)
        self._host.append(int(host_time_ns))
        self._jpeg.append(jpeg)
        self._det.append(detections)
        if self.first_timestamp is None:
            self.first_timestamp = ts
        self.last_timestamp = ts

    def _flush(self):
        if not self._ts:
            return
        batch = pa.RecordBatch.from_arrays(
            [_int64(self._ts), _int64(self._host), _var_array(self._jpeg, pa.binary()),
             _var_array(self._det, pa.utf8())], schema=self._schema)
        self._writer.write_batch(batch)
        self.frames += len(self._ts)
        self._reset()

    # -- ending
    def _finish(self, sync: bool):
        self.closed = True
        self._stopping = True  # read by the worker after it wakes: what is pending is still stored
        self._wake.set()
        self._thread.join()
        try:
            self._writer.close()
        except (pa.ArrowException, OSError) as exc:
            self.error = self.error or exc
        self._file.flush()
        if sync:
            os.fsync(self._file.fileno())
        self._file.close()

    def close(self, status: str = "complete") -> dict:
        """Encode what is queued, close the stream, sync it, then write the sidecar."""
        if self.closed:
            raise RuntimeError("colour stream already closed")
        self._finish(sync=True)
        if self.error is not None:
            raise ColourError(f"{self.path}: colour recording failed ({self.error}); the frames "
                              "stored before it are kept (the stream reads back as recovered)")
        sidecar = self.summary(status)
        atomic_write_json(colour_sidecar_path(self.path), sidecar, sync=False)
        return sidecar

    def abandon(self) -> None:
        """Store what is queued and close the stream without a sidecar: read back as recovered."""
        if not self.closed:
            self._finish(sync=False)

    def summary(self, status: str) -> dict:
        return {"take_id": self.take_id, "status": status, "frames": self.frames, "drops": self.drops,
                "detector_errors": self.detector_errors,
                "first_timestamp": self.first_timestamp, "last_timestamp": self.last_timestamp,
                "stored_size": list(self.size), "sha256": self._hashing.sha.hexdigest()}


# --- reading -------------------------------------------------------------------------------

@dataclass
class ColourStream:
    """A colour stream read back: per-frame timestamps and detections as arrays and lists,
    frames as JPEG bytes decoded on demand (`frame(i)`)."""

    path: Path
    metadata: dict
    status: str  # complete, recovered
    device_timestamps: np.ndarray  # (F,) int64 ticks
    host_time_ns: np.ndarray  # (F,) int64
    jpeg: pa.ChunkedArray
    detections_json: pa.ChunkedArray
    sidecar: dict | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def n_frames(self) -> int:
        return len(self.device_timestamps)

    @property
    def camera(self) -> dict:
        return check_camera(self.metadata.get("colour_camera"), str(self.path))

    @property
    def drops(self) -> int | None:
        return None if self.sidecar is None else self.sidecar.get("drops")

    @property
    def times_s(self) -> np.ndarray:
        if not self.n_frames:
            return np.zeros(0)
        return (self.device_timestamps - self.device_timestamps[0]) / TICKS_PER_SECOND

    def jpeg_bytes(self, i: int) -> bytes:
        return self.jpeg[self._index(i)].as_py()

    def frame(self, i: int) -> np.ndarray:
        """Frame i decoded (H, W, 3) uint8 BGR; a JPEG that does not decode is a ColourError.

        Before decoding, the size the JPEG declares (its SOF header) is checked against the
        stream's camera model: a stored frame is the camera's frame or a smaller copy of it, so
        a few hundred bytes declaring 30000x30000 (gigabytes once decoded) is refused, as is
        anything that is not a JPEG (cv2 would decode other formats too)."""
        import cv2

        raw = self.jpeg_bytes(i)
        declared = jpeg_size(raw)
        if declared is None:
            raise ColourError(f"{self.path}: colour frame {i}: not a decodable JPEG "
                              f"({len(raw)} bytes, no readable frame size in its header)")
        limit = self._frame_limit()
        if declared[0] > limit[0] or declared[1] > limit[1] or declared[0] * declared[1] > MAX_FRAME_PIXELS:
            raise ColourError(f"{self.path}: colour frame {i}: the JPEG declares {declared[0]}x{declared[1]}, "
                              f"larger than the camera's {limit[0]}x{limit[1]}; refused without decoding")
        data = np.frombuffer(raw, np.uint8)
        image = cv2.imdecode(data, cv2.IMREAD_COLOR) if len(data) else None
        if image is not None and (image.shape[1], image.shape[0]) != declared:
            image = None
        if image is None:
            raise ColourError(f"{self.path}: colour frame {i}: not a decodable JPEG "
                              f"({len(data)} bytes)")
        return image

    def _frame_limit(self) -> tuple[int, int]:
        """The largest (width, height) a stored frame may have: the camera model's, or
        MAX_FRAME_SIDE square where the stream holds no usable one (and MAX_FRAME_PIXELS in
        all, whatever the model says)."""
        try:
            cam = check_camera(self.metadata.get("colour_camera"), str(self.path))
        except ColourError:
            return MAX_FRAME_SIDE, MAX_FRAME_SIDE
        return min(cam["width"], MAX_FRAME_SIDE), min(cam["height"], MAX_FRAME_SIDE)

    def detections(self, i: int) -> dict | None:
        """What the detector found on frame i (None where no detector ran or it failed)."""
        raw = self.detections_json[self._index(i)].as_py()
        if raw is None:
            return None
        try:
            out = parse_json_strict(raw)
        except ValueError as exc:
            raise ColourError(f"{self.path}: colour frame {i}: detections are not JSON ({exc})") from None
        if not isinstance(out, dict):
            raise ColourError(f"{self.path}: colour frame {i}: detections are not a JSON object")
        return out

    def _index(self, i: int) -> int:
        i = int(i)
        if not 0 <= i < self.n_frames:
            raise ColourError(f"{self.path}: no colour frame {i} (the stream holds {self.n_frames})")
        return i


# A stored frame is never larger than this, whatever its camera model says (the largest
# colour camera reach reads, Azure Kinect, gives 4096x3072).
MAX_FRAME_SIDE = 8192
MAX_FRAME_PIXELS = 4096 * 4096

# JPEG start-of-frame markers (baseline, extended, progressive, lossless; Huffman or arithmetic).
_SOF_MARKERS = frozenset({0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF})


def jpeg_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) a JPEG declares in its start-of-frame header, read by walking its
    marker segments (nothing is decoded); None when `data` is not a JPEG, or has no SOF
    before its scan, or declares a zero side."""
    if len(data) < 4 or data[0] != 0xFF or data[1] != 0xD8:
        return None
    at, n = 2, len(data)
    while at + 4 <= n:
        if data[at] != 0xFF:
            return None
        marker = data[at + 1]
        if marker == 0xFF:  # fill byte
            at += 1
            continue
        if marker == 0x01 or 0xD0 <= marker <= 0xD7:  # no length field
            at += 2
            continue
        if marker in (0xD9, 0xDA):  # end of image, start of scan: no SOF came first
            return None
        length = (data[at + 2] << 8) | data[at + 3]
        if length < 2:
            return None
        if marker in _SOF_MARKERS:
            if length < 7 or at + 9 > n:
                return None
            height = (data[at + 5] << 8) | data[at + 6]
            width = (data[at + 7] << 8) | data[at + 8]
            return (width, height) if width and height else None
        at += 2 + length
    return None


def _check_schema(path: Path, schema: pa.Schema) -> dict:
    names = [f.name for f in schema]
    expected = [f.name for f in SCHEMA_FIELDS]
    if names != expected or not all(g.type.equals(w.type) for g, w in zip(schema, SCHEMA_FIELDS)):
        raise TakeDamagedError(f"{path}: damaged colour stream, not a reach colour stream "
                               f"(columns {', '.join(names)})")
    raw = (schema.metadata or {}).get(META_KEY)
    try:
        meta = parse_json_strict(raw.decode("utf-8")) if raw else None
    except (ValueError, UnicodeDecodeError):
        meta = None
    if not isinstance(meta, dict):
        raise TakeDamagedError(f"{path}: damaged colour stream, its metadata is missing or not JSON")
    return meta


def read_colour_metadata(path) -> dict:
    """A colour stream's metadata from its header alone (TakeDamagedError if it has none)."""
    path = Path(path)
    try:
        with open_regular(path, "colour stream") as raw, pa.PythonFile(raw, mode="r") as f:
            return _check_schema(path, pa.ipc.open_stream(f).schema)
    except InputFormatError as exc:
        raise TakeDamagedError(f"{path}: damaged colour stream, {exc.message}") from None
    except (pa.ArrowInvalid, OSError, ValueError):
        raise TakeDamagedError(f"{path}: damaged colour stream, no readable header") from None


def read_colour(path, verify: bool = True) -> ColourStream:
    """A colour stream read as far as it is whole. A stream cut short, or without its sidecar,
    reads back as recovered with every complete batch (a note says which); with `verify`, a
    complete stream whose bytes no longer hash to its sidecar's sha256 is damage."""
    path = Path(path)
    if not path.exists() and not path.is_symlink():
        raise ColourError(f"{path}: no colour stream (the take was recorded without colour)")
    notes: list[str] = []
    sidecar = None
    sp = colour_sidecar_path(path)
    if sp.exists() or sp.is_symlink():
        try:
            sidecar = read_json_object(sp)
        except InputFormatError as exc:
            notes.append(f"colour sidecar ignored: {exc.message}")
    try:
        with open_regular(path, "colour stream") as f:
            data = f.read()
    except InputFormatError as exc:
        raise TakeDamagedError(f"{path}: damaged colour stream, {exc.message}") from None
    except OSError as exc:
        raise TakeDamagedError(f"{path}: damaged colour stream, cannot read ({exc.strerror or exc})") from None
    complete = sidecar is not None and sidecar.get("status") == "complete"
    if verify and complete:
        digest = hashlib.sha256(data).hexdigest()
        if sidecar.get("sha256") != digest:
            raise TakeDamagedError(f"{path}: damaged colour stream, its bytes no longer match the "
                                   f"sha256 in {sp.name}: changed on disk since it was recorded")
    schema, batches, cut = arrowbuf.read_whole_batches(data, path, "colour stream")
    meta = _check_schema(path, schema)
    table = pa.Table.from_batches(batches, schema=schema)
    stream = ColourStream(
        path=path, metadata=meta, status="complete" if complete and not cut else "recovered",
        device_timestamps=arrowbuf.values(table.column("device_timestamp"), np.int64).copy(),
        host_time_ns=arrowbuf.values(table.column("host_time_ns"), np.int64).copy(),
        jpeg=table.column("jpeg"), detections_json=table.column("detections"),
        sidecar=sidecar, notes=notes)
    if cut:
        notes.append(f"colour stream cut short: read the first {stream.n_frames} frames")
    elif sidecar is None:
        notes.append("colour stream has no sidecar (recording did not end normally)")
    if complete and sidecar.get("frames") != stream.n_frames:
        stream.status = "recovered"
        notes.append(f"colour sidecar says {sidecar.get('frames')} frames, stream holds {stream.n_frames}")
    return stream


def timestamp_offset_s(body_timestamps, body_host_ns, colour: ColourStream) -> float | None:
    """How far the colour clock sits from the skeleton clock, in seconds: the median over
    colour frames of (colour device time - skeleton device time) for the skeleton frame that
    arrived nearest in host time. None when either stream is empty."""
    body_ts = np.asarray(body_timestamps, np.int64)
    body_host = np.asarray(body_host_ns, np.int64)
    if not len(body_ts) or not colour.n_frames:
        return None
    order = np.argsort(body_host, kind="stable")
    host, ts = body_host[order], body_ts[order]
    if len(host) == 1:
        nearest = np.full(colour.n_frames, ts[0])
    else:
        j = np.clip(np.searchsorted(host, colour.host_time_ns), 1, len(host) - 1)
        left_closer = (colour.host_time_ns - host[j - 1]) <= (host[j] - colour.host_time_ns)
        nearest = ts[np.where(left_closer, j - 1, j)]
    return float(np.median(colour.device_timestamps - nearest)) / TICKS_PER_SECOND


def colour_quality(take) -> dict | None:
    """`reach info --quality`'s colour figures of a take (a takefile.Take): frames stored,
    frames dropped under load (None when the stream has no sidecar to say), the stream's
    status, and the skeleton-colour timestamp offset (s). None for a take without colour; a
    damaged stream gives its one-line reason instead."""
    path = colour_path(take.path)
    if not path.exists() and not path.is_symlink():
        return None
    try:
        stream = read_colour(path)
    except ReachError as exc:
        return {"status": "damaged", "error": str(exc)}
    offset = timestamp_offset_s(take.timestamps, take.wall_time_ns, stream)
    return {"status": stream.status, "frames": stream.n_frames, "drops": stream.drops,
            "offset_s": None if offset is None else round(offset, 4)}


# --- removing colour from a session -----------------------------------------------------------

# What `reach export-video` and `reach label show` make from the colour: listed, never removed.
PICTURE_SUFFIXES = frozenset({".mp4", ".avi", ".mov", ".mkv", ".webm", ".png", ".jpg", ".jpeg", ".gif"})


def strip_colour(session) -> dict:
    """Remove a session's colour streams and their sidecars, before it is shared.

    Only files proven to be colour streams of this session's takes are removed: a regular
    file (not a link) named NNNN.colour.arrows whose header is a reach colour stream of take
    NNNN, beside that take's own stream; its sidecar only if it is a regular file naming the
    same take. Anything else is kept and reported (`kept`), and so are the other files that may
    hold colour: named like a colour stream or its copy (`*.colour.*` in takes/), videos and
    pictures anywhere in the session (export-video, label show). labels.csv, and the marker
    goals measured into it, are never touched. A take being recorded is skipped.

    What is removed is recorded in session.json (`colour_stripped`) before it is removed, one
    take at a time: a run killed part way leaves an entry with `"complete": false` naming
    every take whose colour is gone (and at most one whose removal was cut)."""
    removed, kept = [], []
    takes_dir = own_takes_dir(session)
    names = sorted(p.name for p in takes_dir.iterdir()) if takes_dir.is_dir() else []
    record = _StripRecord(session)
    for name in names:
        m = re.fullmatch(r"([0-9]{4,})\.colour\.arrows", name)
        if not m:
            continue
        take_id, path = m.group(1), takes_dir / name
        reason = _not_provably_colour(path, take_id, takes_dir / f"{take_id}.arrows")
        if reason:
            kept.append({"file": name, "reason": reason})
            continue
        take_path = takes_dir / f"{take_id}.arrows"
        try:
            with exclusive(take_path, "being recorded"):
                record.removing(take_id)
                sidecar = colour_sidecar_path(path)
                if sidecar.exists() or sidecar.is_symlink():
                    why = _not_our_sidecar(sidecar, take_id)
                    if why:
                        kept.append({"file": sidecar.name, "reason": why})
                    else:
                        os.unlink(sidecar)
                os.unlink(path)
        except LockTimeout:
            kept.append({"file": name, "reason": "its take is being recorded"})
            continue
        with contextlib.suppress(OSError):  # the lock file this took, as the recorder does
            os.unlink(lock_path(take_path))
        removed.append(take_id)
    record.finish(removed)
    listed = {k["file"] for k in kept}
    kept.extend({"file": f, "reason": why} for f, why in _colour_left(session, takes_dir) if f not in listed)
    return {"removed": removed, "kept": kept}


class _StripRecord:
    """strip_colour's entry in session.json, written before each take's colour is removed."""

    def __init__(self, session):
        self.session, self.index, self.entry = session, None, None

    def _write(self) -> None:
        with locked(self.session.root / SESSION_FILE):  # re-entrant: update_info takes it again
            entries = list(self.session.info.get("colour_stripped", []))
            if self.index is None:
                self.index = len(entries)
                entries.append(self.entry)
            else:
                entries[self.index] = self.entry
            self.session.update_info(colour_stripped=entries)

    def removing(self, take_id: str) -> None:
        if self.entry is None:
            self.entry = {"at": now_iso(), "takes": [], "complete": False, "reach_version": __version__}
        self.entry = {**self.entry, "takes": [*self.entry["takes"], take_id]}
        self._write()

    def finish(self, removed: list[str]) -> None:
        if self.entry is not None:
            self.entry = {**self.entry, "takes": list(removed), "complete": True}
            self._write()


def _colour_left(session, takes_dir: Path) -> list[tuple[str, str]]:
    """Files strip_colour leaves that may still hold colour: in takes/, names with `.colour.`
    it did not match to a take's stream; anywhere in the session, videos and pictures.
    Relative paths (POSIX), sorted; links are not followed."""
    out = []
    for p in sorted(takes_dir.iterdir()) if takes_dir.is_dir() else []:
        if ".colour." in p.name and p.exists() and not re.fullmatch(r"[0-9]{4,}\.colour\.(arrows|json)", p.name):
            out.append((p.name, "named like a colour stream or its copy; not matched to a take"))
    for folder, dirs, files in os.walk(session.root):
        dirs[:] = sorted(d for d in dirs if not os.path.islink(os.path.join(folder, d)))
        for f in sorted(files):
            if Path(f).suffix.lower() in PICTURE_SUFFIXES:
                rel = Path(os.path.relpath(os.path.join(folder, f), session.root)).as_posix()
                out.append((rel, "a video or picture, perhaps made from the colour (export-video, label show)"))
    return out


def own_takes_dir(session) -> Path:
    """The session's takes/ folder, refused (ReachError) when it is a link or resolves outside
    the session: removing through it would delete another session's colour, as capture and
    import refuse to write through it."""
    takes_dir = session.takes_dir
    if takes_dir.is_symlink():
        raise ReachError(f"{takes_dir}: takes/ is a symbolic link (to {takes_dir.resolve()}); "
                         "refusing to remove colour streams through it")
    check_inside(takes_dir, session.root)
    return takes_dir


def _not_provably_colour(path: Path, take_id: str, take_path: Path) -> str | None:
    """Why a file named like a colour stream is not provably this session's, or None."""
    if path.is_symlink() or not path.is_file():
        return "not a regular file"
    if not take_path.is_file() or take_path.is_symlink():
        return f"no take {take_id} beside it"
    try:
        meta = read_colour_metadata(path)
    except TakeDamagedError:
        return "not a readable reach colour stream"
    if str(meta.get("take_id")) != take_id:
        return f"its header names take {meta.get('take_id')!r}, not {take_id}"
    return None


def _not_our_sidecar(path: Path, take_id: str) -> str | None:
    if path.is_symlink() or not path.is_file():
        return "not a regular file"
    try:
        doc = read_json_object(path)
    except InputFormatError:
        return "not a colour sidecar (not a JSON object)"
    if str(doc.get("take_id")) != take_id or "drops" not in doc:
        return f"not the colour sidecar of take {take_id}"
    return None
