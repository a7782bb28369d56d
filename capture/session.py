"""A session folder: session.json, takes/ (one stream and sidecar per take), labels.csv later.

Take ids are 4-digit numbers, never reused: a new take gets one more than the largest id any
file in takes/ carries, whatever state that take is in. An id is claimed by creating its take
file exclusively (O_EXCL), under the session's id lock, and a claim another process won is
retried with the next id, so captures and imports running side by side never share an id or
replace each other's files. Nothing is rewritten in place except session.json, which is read,
changed and replaced atomically under its lock.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from reach import __version__
from reach.capture.takefile import Take, TakeWriter, read_metadata, read_take, sidecar_path
from reach.core.errors import InputFormatError, SessionError, TakeDamagedError
from reach.core.fileio import atomic_write_json, check_inside, read_json_object
from reach.core.locking import lock_path, locked

SESSION_FILE = "session.json"
# ASCII digits only: str.isdigit() and \d also accept other scripts' digits and superscripts.
TAKE_RE = re.compile(r"^([0-9]{4,})\.arrows$")
ID_PREFIX_RE = re.compile(r"^([0-9]{4,})\.")
# The lock that take-id claims are made under (a hidden file in the session folder).
IDS_LOCK = "takes"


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
    notes: list[str] = field(default_factory=list)


class Session:
    def __init__(self, root):
        self.root = Path(root)
        self.takes_dir = self.root / "takes"
        self._last_claimed: int | None = None

    # --- creation -----------------------------------------------------------------------
    @classmethod
    def create_or_open(cls, root, **fields) -> Session:
        """Open an existing session (fields are ignored) or create a new one with them.

        Creation happens under the session file's lock, so two commands creating the same
        new session together both end up in it, and neither replaces the other's file."""
        s = cls(root)
        if (s.root / SESSION_FILE).exists():
            _ = s.info  # read and checked
            return s
        if s.root.exists() and not s.root.is_dir():
            raise SessionError(f"{s.root}: exists and is not a folder")
        if s.root.exists() and s._foreign_entries():
            raise SessionError(f"{s.root}: folder exists and is not a reach session (no {SESSION_FILE})")
        s.root.mkdir(parents=True, exist_ok=True)
        with locked(s.root / SESSION_FILE):
            if (s.root / SESSION_FILE).exists():  # another process created it meanwhile
                _ = s.info  # read and checked
                return s
            if s._foreign_entries():
                raise SessionError(f"{s.root}: folder exists and is not a reach session (no {SESSION_FILE})")
            s.takes_dir.mkdir(exist_ok=True)
            info = {
                "subject": fields.get("subject") or "anonymous",
                "consent": {"recorded": bool(fields.get("consent", False)),
                            "form_reference": fields.get("consent_reference"),
                            "consent_video": fields.get("consent_video")},
                "operator": fields.get("operator"),
                "sensor": {"kind": fields.get("sensor_kind"), "serial": fields.get("sensor_serial")},
                "created": now_iso(),
                "protocol": fields.get("protocol"),
                "reach_version": __version__,
                "takes_rejected": {},
            }
            atomic_write_json(s.root / SESSION_FILE, info)
        return s

    def _foreign_entries(self) -> list[str]:
        """What a folder holds besides this session's own lock files and an empty takes/."""
        ours = {lock_path(self.root / SESSION_FILE).name, lock_path(self.root / IDS_LOCK).name}
        out = []
        for p in self.root.iterdir():
            if p.name in ours or (p == self.takes_dir and p.is_dir() and not any(p.iterdir())):
                continue
            out.append(p.name)
        return out

    @classmethod
    def open(cls, root) -> Session:
        s = cls(root)
        if not (s.root / SESSION_FILE).exists():
            raise SessionError(f"{s.root}: not a reach session (no {SESSION_FILE})")
        _ = s.info  # read and checked
        return s

    @property
    def info(self) -> dict:
        """session.json, checked: a JSON object in UTF-8, every number finite, and
        takes_rejected a map of take ids to reasons. Errors name the file and the field."""
        path = self.root / SESSION_FILE
        try:
            info = read_json_object(path)
        except InputFormatError as exc:
            raise SessionError(f"{exc}") from None
        _check_finite(info, path, "")
        rejected = info.get("takes_rejected", {})
        if not isinstance(rejected, dict) or not all(isinstance(v, str) for v in rejected.values()):
            raise SessionError(f"{path}: takes_rejected: expected an object of take id -> reason")
        for key in rejected:
            normalise_take_id(key, where=f"{path}: takes_rejected")
        return info

    @property
    def name(self) -> str:
        return self.root.name

    def update_info(self, **changes) -> None:
        with locked(self.root / SESSION_FILE):
            info = self.info
            info.update(changes)
            atomic_write_json(self.root / SESSION_FILE, info)

    # --- video consent --------------------------------------------------------------------
    def video_consent(self) -> str | None:
        """The reference of the subject's consent to colour video, or None: colour shows the
        person, so nothing records it without one (sessions made before colour have none)."""
        consent = self.info.get("consent")
        ref = consent.get("consent_video") if isinstance(consent, dict) else None
        if ref is not None and (not isinstance(ref, str) or not ref.strip()):
            raise SessionError(f"{self.root / SESSION_FILE}: consent.consent_video: expected the "
                               f"consent form's reference (text), got {ref!r}")
        return ref

    def record_video_consent(self, reference: str) -> None:
        """Record the video consent reference; one already recorded is never replaced by a
        different one (that would rewrite what the subject agreed to)."""
        if not isinstance(reference, str) or not reference.strip():
            raise SessionError("--video-consent needs the consent form's reference")
        with locked(self.root / SESSION_FILE):
            info = self.info
            consent = info.get("consent") if isinstance(info.get("consent"), dict) else {}
            held = consent.get("consent_video")
            if held == reference:
                return
            if held is not None:
                raise SessionError(f"{self.root / SESSION_FILE}: video consent {held!r} is already "
                                   f"recorded; refusing to replace it with {reference!r}")
            info["consent"] = {**consent, "consent_video": reference}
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
                if (m := ID_PREFIX_RE.match(p.name))]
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

    def open_new_take(self, metadata: dict, flush_interval_s: float = 0.25) -> tuple[str, TakeWriter]:
        """Claim the next free take id and open its writer: the take file is created
        exclusively, under the id lock, and an id another process took first is skipped
        (retried with the next one), never shared. `metadata` gets the claimed take_id."""

        # takes/ linked to another place would put the session's takes outside it.
        check_inside(self.takes_dir, self.root)
        with locked(self.root / IDS_LOCK, what="take ids are being claimed"):
            while True:
                take_id, path = self.new_take_path()
                try:
                    return take_id, TakeWriter(path, {**metadata, "take_id": take_id},
                                               flush_interval_s=flush_interval_s)
                except FileExistsError:  # claimed by a writer that does not take the lock
                    continue

    def take_path(self, take_id) -> Path:
        take_id = normalise_take_id(take_id)
        path = self.takes_dir / f"{take_id}.arrows"
        if not path.exists():
            raise SessionError(f"{self.root}: no take {take_id}")
        return path

    def read_take(self, take_id) -> Take:
        return read_take(self.take_path(take_id))

    def reject_take(self, take_id, reason: str) -> None:
        take_id = normalise_take_id(take_id)
        with locked(self.root / SESSION_FILE):
            info = self.info
            info.setdefault("takes_rejected", {})[take_id] = reason
            atomic_write_json(self.root / SESSION_FILE, info)

    def entries(self, verify: bool = True) -> list[TakeEntry]:
        """Every take as an entry. A take that cannot be read (cut before its first frame,
        not a take stream, a folder or pipe named like one, bytes that no longer match its
        sidecar's hash) is a damaged entry with its reason: one bad take never stops the
        listing of the others."""
        rejected = self.info.get("takes_rejected", {})
        out = []
        for path in self.take_paths():
            tid = path.stem
            try:
                if tid != normalise_take_id(tid):
                    raise TakeDamagedError(f"{path}: damaged take, its name is not a take id "
                                           f"(expected {normalise_take_id(tid)}.arrows)")
                take = read_take(path, verify=verify)
            except TakeDamagedError as exc:
                meta = {}
                try:
                    meta = read_metadata(path)
                except TakeDamagedError:
                    pass
                out.append(TakeEntry(tid, path, "damaged", 0, 0.0, 0, str(meta.get("source", "?")),
                                     meta, error=str(exc)))
                continue
            status = "rejected" if tid in rejected else take.status
            out.append(TakeEntry(tid, path, status, take.n_frames, round(take.duration_s, 3),
                                 len(take.body_ids()), str(take.metadata.get("source", "?")),
                                 take.metadata, notes=list(take.notes)))
        return out

    def colour_path(self, take_id) -> Path:
        """Where a take's colour stream lives (it may not exist: a take without colour)."""
        return self.takes_dir / f"{normalise_take_id(take_id)}.colour.arrows"

    def truth_path(self, take_id) -> Path:
        return self.takes_dir / f"{normalise_take_id(take_id)}.truth.npz"




def verify_failures(entries: list[TakeEntry]) -> list[TakeEntry]:
    """The takes a verification fails (`reach info --verify`): damaged ones (a hash mismatch
    among them), and recovered ones that do have a sidecar which could not be read, since a
    broken sidecar would otherwise hide bit rot (nothing to check the bytes against). A take with
    no sidecar at all (a capture cut short) is recovered, not failed: it is unchecked."""
    failed = []
    for e in entries:
        if e.status == "damaged":
            failed.append(e)
        elif e.status == "recovered" and sidecar_path(e.path).exists():
            if not e.error:
                why = "; ".join(e.notes) or "unreadable"
                e.error = f"its sidecar {sidecar_path(e.path).name} holds no hash to check ({why})"
            failed.append(e)
    return failed


def open_session(path) -> Session:
    """An existing session folder, checked (SessionError, one line, where it is none)."""
    return Session.open(path)


def normalise_take_id(take_id, where: str | None = None) -> str:
    """A take id as its file stem (4 digits or more). `where` names the file and field an id
    came from, for the message when it is not one."""
    s = str(take_id)
    if re.fullmatch(r"[0-9]+", s):
        return f"{int(s):04d}"
    place = f"{where}: " if where else ""
    raise SessionError(f"{place}take id must be a number of digits 0-9, got {take_id!r}")


def _check_finite(value, path, field_name: str) -> None:
    """Refuse a non-finite number anywhere in session.json (1e999 parses as infinity)."""
    if isinstance(value, float) and not math.isfinite(value):
        raise SessionError(f"{path}: {field_name or 'value'}: {value} is not a finite number")
    if isinstance(value, dict):
        for k, v in value.items():
            _check_finite(v, path, f"{field_name}.{k}" if field_name else str(k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _check_finite(v, path, f"{field_name}[{i}]")

