"""A session folder: session.json, takes/ (one stream and sidecar per take), labels.csv later.

Take ids are 4-digit numbers, never reused: a new take gets one more than the largest id any
file in takes/ carries, whatever state that take is in. Nothing is rewritten in place except
session.json's `takes_rejected` list, which is replaced atomically.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from .. import __version__
from ..errors import SessionError, TakeDamagedError
from ..fileio import atomic_write_json
from .takefile import Take, read_metadata, read_take, sidecar_path

SESSION_FILE = "session.json"
TAKE_RE = re.compile(r"^(\d{4,})\.arrows$")


def now_iso() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


@dataclass
class TakeEntry:
    """What `reach info` lists for a take, without necessarily reading all of it."""

    take_id: str
    path: Path
    status: str  # complete, recovered, damaged, rejected (a redone take)
    frames: int
    duration_s: float
    bodies: int
    source: str
    metadata: dict
    error: str | None = None


class Session:
    def __init__(self, root):
        self.root = Path(root)
        self.takes_dir = self.root / "takes"
        self._last_claimed: int | None = None

    # --- creation -----------------------------------------------------------------------
    @classmethod
    def create_or_open(cls, root, **fields) -> "Session":
        """Open an existing session (fields are ignored) or create a new one with them."""
        s = cls(root)
        if (s.root / SESSION_FILE).exists():
            s.info  # validates
            return s
        if s.root.exists() and any(s.root.iterdir()):
            raise SessionError(f"{s.root}: folder exists and is not a reach session (no {SESSION_FILE})")
        s.takes_dir.mkdir(parents=True, exist_ok=True)
        info = {
            "subject": fields.get("subject") or "anonymous",
            "consent": {"recorded": bool(fields.get("consent", False)),
                        "form_reference": fields.get("consent_reference")},
            "operator": fields.get("operator"),
            "sensor": {"kind": fields.get("sensor_kind"), "serial": fields.get("sensor_serial")},
            "created": now_iso(),
            "protocol": fields.get("protocol"),
            "reach_version": __version__,
            "takes_rejected": {},
        }
        atomic_write_json(s.root / SESSION_FILE, info)
        return s

    @classmethod
    def open(cls, root) -> "Session":
        s = cls(root)
        if not (s.root / SESSION_FILE).exists():
            raise SessionError(f"{s.root}: not a reach session (no {SESSION_FILE})")
        s.info
        return s

    @property
    def info(self) -> dict:
        path = self.root / SESSION_FILE
        try:
            return json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise SessionError(f"{path}: unreadable session file ({exc})") from None

    @property
    def name(self) -> str:
        return self.root.name

    def update_info(self, **changes) -> None:
        info = self.info
        info.update(changes)
        atomic_write_json(self.root / SESSION_FILE, info)

    # --- takes --------------------------------------------------------------------------
    def take_paths(self) -> list[Path]:
        if not self.takes_dir.exists():
            return []
        found = [(int(m.group(1)), p) for p in self.takes_dir.iterdir()
                 if (m := TAKE_RE.match(p.name))]
        return [p for _, p in sorted(found)]

    def next_take_id(self) -> str:
        used = [int(m.group(1)) for p in (self.takes_dir.iterdir() if self.takes_dir.exists() else [])
                if (m := re.match(r"^(\d{4,})\.", p.name))]
        return f"{max(used, default=0) + 1:04d}"

    def new_take_path(self) -> tuple[str, Path]:
        """The next take id and its path. The folder is listed once per Session object, not
        per take (an import of hundreds of files would be quadratic); the writer's exclusive
        create still refuses an id another process took meanwhile."""
        self.takes_dir.mkdir(parents=True, exist_ok=True)
        if self._last_claimed is None:
            self._last_claimed = int(self.next_take_id()) - 1
        while True:
            self._last_claimed += 1
            take_id = f"{self._last_claimed:04d}"
            path = self.takes_dir / f"{take_id}.arrows"
            if not any(self.takes_dir.glob(f"{take_id}.*")):
                return take_id, path

    def take_path(self, take_id) -> Path:
        take_id = normalise_take_id(take_id)
        path = self.takes_dir / f"{take_id}.arrows"
        if not path.exists():
            raise SessionError(f"{self.root}: no take {take_id}")
        return path

    def read_take(self, take_id) -> Take:
        return read_take(self.take_path(take_id))

    def reject_take(self, take_id, reason: str) -> None:
        info = self.info
        info.setdefault("takes_rejected", {})[normalise_take_id(take_id)] = reason
        atomic_write_json(self.root / SESSION_FILE, info)

    def entries(self, read_frames: bool = True) -> list[TakeEntry]:
        rejected = self.info.get("takes_rejected", {})
        out = []
        for path in self.take_paths():
            tid = path.stem
            try:
                take = read_take(path)
            except TakeDamagedError as exc:
                meta = {}
                try:
                    meta = read_metadata(path)
                except TakeDamagedError:
                    pass
                out.append(TakeEntry(tid, path, "damaged", 0, 0.0, 0, meta.get("source", "?"),
                                     meta, error=str(exc)))
                continue
            status = "rejected" if tid in rejected else take.status
            out.append(TakeEntry(tid, path, status, take.n_frames, round(take.duration_s, 3),
                                 len(take.body_ids()), take.metadata.get("source", "?"),
                                 take.metadata))
        return out

    def truth_path(self, take_id) -> Path:
        return self.takes_dir / f"{normalise_take_id(take_id)}.truth.npz"


def normalise_take_id(take_id) -> str:
    s = str(take_id)
    if s.isdigit():
        return f"{int(s):04d}"
    raise SessionError(f"take id must be a number, got {take_id!r}")


def has_sidecar(path) -> bool:
    return sidecar_path(path).exists()


def ensure_dir(path) -> None:
    os.makedirs(path, exist_ok=True)
