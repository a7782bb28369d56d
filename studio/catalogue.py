"""What the studio shows: the takes of the open sessions, each under a key unique across them,
and a take's frames packed compactly for the page.

A take key is `SESSION/NNNN` (the session folder's name, made unique with `~2`, `~3` when two
open sessions share a name). Keys are looked up in the catalogue, never turned into paths: no
request reaches the file system except through a take the catalogue already knows.

Frames go to the page as one binary message (little-endian):

    b"RCHF"  uint32 header length  header (UTF-8 JSON, space-padded to a multiple of 4)
    float32 times_s[F]             seconds since the take's first frame
    float32 joints[F, B, 25, 3]    camera space, metres; NaN where a body is absent
    uint8   states[F, B, 25]       0 not tracked, 1 inferred, 2 tracked, 255 body absent

B bodies, the actor first (capture.actor.select_actor), then the others by tracking id. The
header holds F, B, the first frame index (for the live tail: `?start=N`), the tracking ids,
the floor plane, the label and the take's status.
"""

from __future__ import annotations

import hashlib
import json
import struct
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reach.capture.clean import select_actor
from reach.capture.quality import take_quality
from reach.capture.session import TAKE_RE, Session
from reach.capture.takefile import read_take, sidecar_path
from reach.core.bodyframe import floor_plane
from reach.core.errors import InputFormatError, ReachError, TakeDamagedError
from reach.core.fileio import read_json_object
from reach.core.locking import LockTimeout, exclusive, lock_path
from reach.core.skeleton import N_JOINTS, NOT_TRACKED
from reach.label.store import Label, LabelStore

MAGIC = b"RCHF"
ABSENT = 255


class UnknownTake(ReachError):
    """A take key that names no take of the open sessions."""


@dataclass
class OpenSession:
    key: str
    session: Session


def _quality_summary(take) -> dict:

    q = take_quality(take)
    jit = [v for v in q["jitter_mm"].values() if v is not None]
    return {
        "inferred_fraction": q["inferred_fraction"],
        "jitter_mm": round(float(np.mean(jit)), 2) if jit else None,
        "gaps_over_50ms": q["gaps_over_50ms"],
    }


class Catalogue:
    """The open sessions and their takes. Safe to use from the server's threads."""

    def __init__(self, session_dirs):
        self.sessions: dict[str, OpenSession] = {}
        for d in session_dirs:
            s = Session.open(d)
            base = s.root.resolve().name
            key, n = base, 1
            while key in self.sessions:
                n += 1
                key = f"{base}~{n}"
            self.sessions[key] = OpenSession(key, s)
        self._lock = threading.Lock()
        self._quality: dict[tuple, dict] = {}
        self._states: dict[Path, tuple] = {}

    # --- lookup --------------------------------------------------------------------------
    def resolve(self, take_key: str) -> tuple[Session, str, Path]:
        """(session, take id, take path) for a key, or UnknownTake. The take id must be one of
        the session's own take files, found by listing its folder."""
        session_key, sep, take_id = str(take_key).rpartition("/")
        opened = self.sessions.get(session_key) if sep else None
        if opened is None or not TAKE_RE.match(f"{take_id}.arrows"):
            raise UnknownTake(f"no take {take_key!r} in the open sessions")
        for path in opened.session.take_paths():
            if path.stem == take_id:
                return opened.session, take_id, path
        raise UnknownTake(f"no take {take_key!r} in the open sessions")

    # --- listing -------------------------------------------------------------------------
    def takes(self, with_quality: bool = True) -> list[dict]:
        """Every take of every open session with its label, take status and quality."""

        out = []
        for skey, opened in self.sessions.items():
            s = opened.session
            labels = LabelStore(s.root).load()
            rejected = s.info.get("takes_rejected", {})
            for path in s.take_paths():
                tid = path.stem
                out.append(self._row(skey, s, tid, path, labels.get(tid, Label(tid)), rejected.get(tid),
                                     with_quality))
        return out

    def take(self, take_key: str) -> dict:

        s, tid, path = self.resolve(take_key)
        skey = take_key.rpartition("/")[0]
        label = LabelStore(s.root).load().get(tid, Label(tid))
        return self._row(skey, s, tid, path, label, s.info.get("takes_rejected", {}).get(tid), True)

    def _state(self, path: Path) -> dict:
        """take_state, cached until the take file, its sidecar or its recording lock changes
        (the page asks for the list every second or two)."""

        def stamp(p):
            try:
                st = p.stat()
                return st.st_size, st.st_mtime_ns
            except OSError:
                return None
        signature = (stamp(path), stamp(sidecar_path(path)), lock_path(path).exists())
        with self._lock:
            cached = self._states.get(path)
        if cached is not None and cached[0] == signature and not signature[2]:
            return cached[1]
        state = take_state(path)
        with self._lock:
            self._states[path] = (signature, state)
        return state

    def _row(self, skey, session, tid, path, label, rejected_reason, with_quality) -> dict:
        state = self._state(path)
        label_json = label.to_json()
        row = {
            "id": f"{skey}/{tid}",
            "session": skey,
            "take": tid,
            "take_status": state["status"],
            "label_status": label_json.get("status", "unlabeled"),
            "frames": state["frames"],
            "duration_s": state["duration_s"],
            "error": state.get("error"),
            "rejected_at_capture": rejected_reason,
            "review": bool(label_json.get("review")),
            "version": int(label_json.get("version", 0) or 0),
            "label": label_json,
            "quality": None,
        }
        # What the list shows first: a take that is being recorded, damaged or recovered says
        # so; otherwise its label's status.
        row["status"] = (state["status"] if state["status"] in ("recording", "damaged", "recovered")
                         else "rejected" if rejected_reason else row["label_status"])
        if with_quality and state["status"] in ("complete", "recovered"):
            row["quality"] = self.quality(path)
        return row

    def quality(self, path: Path) -> dict | None:
        """Tracking quality of a take, cached by file size and modification time."""

        try:
            st = path.stat()
        except OSError:
            return None
        key = (str(path), st.st_size, st.st_mtime_ns)
        with self._lock:
            if key in self._quality:
                return self._quality[key]
        try:
            q = _quality_summary(read_take(path))
        except (TakeDamagedError, ReachError):
            q = None
        with self._lock:
            self._quality[key] = q
        return q

    # --- frames --------------------------------------------------------------------------
    def frames(self, take_key: str, start: int = 0) -> bytes:
        s, tid, path = self.resolve(take_key)

        status = take_state(path)["status"]
        label = LabelStore(s.root).load().get(tid)
        extra = {"id": take_key, "status": status, "label": label.to_json() if label is not None else None}
        try:
            take = read_take(path)
        except TakeDamagedError:
            if status != "recording":
                raise
            # Claimed but with no whole batch written yet: nothing to show so far.
            return encode_arrays(np.zeros(0), np.zeros((0, 0, N_JOINTS, 3)), None,
                                 {"start": 0, "total_frames": 0, "tracking_ids": [], "floor": None, **extra})
        return encode_frames(take, start=start, extra=extra)


def take_state(path: Path) -> dict:
    """status (complete, recovered, damaged, recording), frames and duration of a take file,
    from its sidecar where it has one (cheap), else by reading the stream."""

    side = sidecar_path(path)
    if is_recording(path):
        try:
            take = read_take(path)
            return {"status": "recording", "frames": take.n_frames, "duration_s": round(take.duration_s, 3)}
        except (TakeDamagedError, ReachError):
            return {"status": "recording", "frames": 0, "duration_s": 0.0}
    if side.exists() or side.is_symlink():
        try:
            meta = _sidecar_summary(side)
        except InputFormatError as exc:
            return {"status": "damaged", "frames": 0, "duration_s": 0.0, "error": str(exc)}
        if meta["status"] == "complete" and meta["sha256"] is not None:
            digest = _file_sha256(path)
            if digest != meta["sha256"]:
                return {"status": "damaged", "frames": 0, "duration_s": 0.0,
                        "error": f"{path}: damaged take, its bytes no longer match the sha256 in {side.name} "
                                 f"({'unreadable' if digest is None else digest[:12] + '...'} vs "
                                 f"{meta['sha256'][:12]}...): changed on disk since it was recorded"}
        return {"status": meta["status"], "frames": meta["frames"], "duration_s": meta["duration_s"]}
    try:
        take = read_take(path)
    except (TakeDamagedError, ReachError) as exc:
        return {"status": "damaged", "frames": 0, "duration_s": 0.0, "error": str(exc)}
    return {"status": take.status, "frames": take.n_frames, "duration_s": round(take.duration_s, 3)}


def _sidecar_summary(side: Path) -> dict:
    """status, frames, duration_s and sha256 of a take's sidecar, read as `reach info` reads it
    (capture.takefile: strict JSON, NaN and 1e999 refused), each field checked: InputFormatError
    naming the sidecar and the field otherwise, so that one bad sidecar is one damaged take."""

    meta = read_json_object(side)
    status = meta.get("status", "complete")
    if not isinstance(status, str) or not status:
        raise InputFormatError(side, "status", f"expected a status word, got {status!r:.60}")
    frames = meta.get("frames")
    if isinstance(frames, bool) or not isinstance(frames, int) or frames < 0:
        raise InputFormatError(side, "frames", f"expected a whole number of frames, got {frames!r:.60}")
    duration = meta.get("duration_s", 0.0)
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not 0 <= duration < 1e9:
        raise InputFormatError(side, "duration_s", f"expected a duration in seconds, got {duration!r:.60}")
    sha = meta.get("sha256")
    if sha is not None and not isinstance(sha, str):
        raise InputFormatError(side, "sha256", f"expected a hex digest, got {sha!r:.60}")
    return {"status": status, "frames": frames, "duration_s": round(float(duration), 3), "sha256": sha}


def _file_sha256(path: Path) -> str | None:
    """The take file's sha256 (None when it cannot be read): a complete take's bytes must still
    be the ones its sidecar recorded."""

    sha = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                sha.update(chunk)
    except OSError:
        return None
    return sha.hexdigest()


def is_recording(path: Path) -> bool:
    """Whether a capture process is writing this take now: the recorder holds the take's lock
    (reach.core.locking.exclusive) from the first frame to the sidecar."""

    if not lock_path(path).exists():
        return False
    try:
        with exclusive(path, "recording"):
            return False
    except LockTimeout:
        return True


def _actor_first(take) -> list[int]:

    ids = take.body_ids()
    if not ids:
        return []
    try:
        actor = select_actor(take)
    except ReachError:
        actor = ids[0]
    return [actor] + sorted(i for i in ids if i != actor)


def encode_frames(take, start: int = 0, extra: dict | None = None) -> bytes:
    """The take's frames from `start` on, packed as the module docstring describes."""

    n = take.n_frames
    start = max(0, min(int(start), n))
    ids = _actor_first(take)
    f, b = n - start, len(ids)
    joints = np.full((f, b, N_JOINTS, 3), np.nan, np.float32)
    states = np.full((f, b, N_JOINTS), ABSENT, np.uint8)
    for k, tracking_id in enumerate(ids):
        rows = np.flatnonzero((take.tracking_id == tracking_id) & (take.row_frame >= start))
        frames = take.row_frame[rows] - start
        joints[frames, k] = take.joints[rows]
        states[frames, k] = np.clip(take.states[rows], NOT_TRACKED, 2).astype(np.uint8)
    plane = floor_plane(take.floor)
    return encode_arrays(take.times_s[start:], joints, states, {
        "start": start, "total_frames": n, "tracking_ids": [str(i) for i in ids],
        "floor": None if plane is None else [float(x) for x in plane], **(extra or {})})


def encode_arrays(times, joints, states=None, header: dict | None = None) -> bytes:
    """Pack times (F,), joints (F, B, 25, 3) and states (F, B, 25) (all tracked if None)."""
    joints = np.ascontiguousarray(joints, np.float32)
    f, b = joints.shape[:2]
    if states is None:
        states = np.where(np.isnan(joints[..., 0]), ABSENT, 2).astype(np.uint8)
    head = json.dumps({"frames": f, "bodies": b, "joints": N_JOINTS, **(header or {})},
                      allow_nan=False).encode("utf-8")
    head += b" " * (-len(head) % 4)
    return b"".join([MAGIC, struct.pack("<I", len(head)), head,
                     np.ascontiguousarray(times, np.float32).tobytes(), joints.tobytes(),
                     np.ascontiguousarray(states, np.uint8).tobytes()])


def decode_frames(data: bytes) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray]:
    """The inverse of encode_frames: (header, times (F,), joints (F, B, 25, 3), states (F, B, 25))."""
    if data[:4] != MAGIC:
        raise ValueError("not a reach frames message")
    (hlen,) = struct.unpack("<I", data[4:8])
    header = json.loads(data[8:8 + hlen].decode("utf-8"))
    f, b = header["frames"], header["bodies"]
    at = 8 + hlen
    times = np.frombuffer(data, np.float32, f, at)
    at += 4 * f
    joints = np.frombuffer(data, np.float32, f * b * N_JOINTS * 3, at).reshape(f, b, N_JOINTS, 3)
    at += 4 * f * b * N_JOINTS * 3
    states = np.frombuffer(data, np.uint8, f * b * N_JOINTS, at).reshape(f, b, N_JOINTS)
    return header, times, joints, states


__all__ = ["Catalogue", "UnknownTake", "encode_frames", "encode_arrays", "decode_frames", "take_state", "is_recording"]
