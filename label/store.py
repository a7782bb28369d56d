"""The label store: SESSION/labels.csv (the current label of every take),
SESSION/labels.log.jsonl (every change ever made, old and new row, so no label is lost) and
SESSION/labels.json (which version of the columns the CSV holds).

The CSV is the readable, diffable state, a plain spreadsheet; it is rewritten atomically on
every change, after the change has been appended (and synced) to the log. A take without a row
is unlabeled. Frame numbers index the take's recorded frames; goals are camera space, metres.
Each label carries a `version`, bumped by every change, so an editor can say which version its
change is based on and have a stale one refused (compare-and-set); files written before
versions read as 0.

The column set is versioned (COLUMNS_VERSION, recorded in labels.json and in every log record);
`upgrade_row` is the one place a row of an older version becomes a row of the current columns.
A session written before labels.json is version 1. A file of a newer version than this reach
knows is refused, never read as if it were the current one.
"""

from __future__ import annotations

import csv
import io
import logging
import numbers
import os
import re
import stat
import threading
import unicodedata
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from reach.capture.session import normalise_take_id, now_iso
from reach.core.checks import MAX_POSITION_M, ValueRangeError, finite_number, position
from reach.core.errors import InputFormatError, ReachError
from reach.core.fileio import (
    append_line,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    check_inside,
    open_regular,
    parse_json_strict,
    read_json_object,
    to_json,
)
from reach.core.locking import locked
from reach.core.skeleton import HANDS

log = logging.getLogger(__name__)

LABELS_FILE = "labels.csv"
LOG_FILE = "labels.log.jsonl"
# Log lines that could not be read back (torn, damaged, not UTF-8), moved out of the log once,
# each kept whole (its bytes in hex) beside what was wrong with it.
QUARANTINE_FILE = "labels.log.quarantine.jsonl"
FORMAT_FILE = "labels.json"
# The version of labels.csv's columns: bumped on every change to the column set or to what a
# column holds, with the step from the previous version added to `upgrade_row`.
COLUMNS_VERSION = 1
STATUSES = ("unlabeled", "auto", "confirmed", "rejected")
COLUMNS = [
    "take", "status", "pick_frame", "place_frame", "pick_x", "pick_y", "pick_z",
    "place_x", "place_y", "place_z", "segment_start", "segment_end", "hands",
    "labelled_by", "labelled_at", "review", "confidence", "reason", "notes", "version",
    # Where the object itself was measured (its markers) beside the hand goals above; files
    # written before these columns read as without them.
    "marker_pick_x", "marker_pick_y", "marker_pick_z",
    "marker_place_x", "marker_place_y", "marker_place_z", "goal_source",
]
# Where a label's goals were checked from: the object's markers, the hands alone, or a person.
GOAL_SOURCES = ("markers", "hands", "manual")
# Labels an automatic pass must leave alone: a person decided them.
HUMAN_STATUSES = ("confirmed", "rejected")
# The free-text columns: a cell starting with one of FORMULA_START is written behind an
# apostrophe, so a spreadsheet shows it as text instead of running it as a formula, and read
# back without it (number columns are never touched: -0.25 stays a number).
TEXT_COLUMNS = ("reason", "notes", "labelled_by", "labelled_at")
FORMULA_START = "=+-@"

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Label:
    take: str
    status: str = "unlabeled"
    pick_frame: int | None = None
    place_frame: int | None = None
    pick: Vec3 | None = None
    place: Vec3 | None = None
    segment: tuple[int, int] | None = None
    hands: str | None = None
    labelled_by: str = ""
    labelled_at: str = ""
    review: bool = False
    confidence: float | None = None
    reason: str = ""
    notes: str = ""
    version: int = 0
    marker_pick: Vec3 | None = None
    marker_place: Vec3 | None = None
    goal_source: str = ""

    @property
    def usable(self) -> bool:
        """Whether the dataset builder takes it: a proposal or a confirmed label, with frames."""
        return (self.status in ("auto", "confirmed") and self.pick_frame is not None
                and self.place_frame is not None)

    def to_row(self) -> dict[str, str]:
        def num(v, fmt):
            return "" if v is None else format(v, fmt)

        pick = self.pick or (None, None, None)
        place = self.place or (None, None, None)
        seg = self.segment or (None, None)
        mpick = self.marker_pick or (None, None, None)
        mplace = self.marker_place or (None, None, None)
        return {
            "take": self.take, "status": self.status,
            "pick_frame": num(self.pick_frame, "d"), "place_frame": num(self.place_frame, "d"),
            "pick_x": num(pick[0], ".5f"), "pick_y": num(pick[1], ".5f"), "pick_z": num(pick[2], ".5f"),
            "place_x": num(place[0], ".5f"), "place_y": num(place[1], ".5f"),
            "place_z": num(place[2], ".5f"),
            "segment_start": num(seg[0], "d"), "segment_end": num(seg[1], "d"),
            "hands": self.hands or "", "labelled_by": self.labelled_by,
            "labelled_at": self.labelled_at, "review": "true" if self.review else "false",
            "confidence": num(self.confidence, ".3f"), "reason": self.reason, "notes": self.notes,
            "version": str(self.version),
            **{f"marker_pick_{a}": num(v, ".5f") for a, v in zip("xyz", mpick, strict=True)},
            **{f"marker_place_{a}": num(v, ".5f") for a, v in zip("xyz", mplace, strict=True)},
            "goal_source": self.goal_source,
        }

    def to_json(self) -> dict:
        """The label as `reach label list --json` prints it."""
        d = asdict(self)
        d["pick"] = list(self.pick) if self.pick else None
        d["place"] = list(self.place) if self.place else None
        d["segment"] = list(self.segment) if self.segment else None
        d.pop("marker_pick")
        d.pop("marker_place")
        d["marker_goals"] = ({"pick": list(self.marker_pick) if self.marker_pick else None,
                              "place": list(self.marker_place) if self.marker_place else None}
                             if self.marker_pick or self.marker_place else None)
        d["goal_source"] = self.goal_source or ("manual" if self.status == "confirmed" else "hands")
        return d

    @classmethod
    def from_row(cls, row: dict[str, str], path, where: str) -> Label:
        """The label of a row in the current columns (`upgrade_row` makes one of an older
        row)."""
        def text(key):
            return row[key].strip()

        def integer(key):
            v = text(key)
            if not v:
                return None
            try:
                return int(v)
            except ValueError:
                raise InputFormatError(path, where, f"{key} must be a whole number, not {v!r}") from None

        def real(key, **bounds):
            v = text(key)
            if not v:
                return None
            try:
                return finite_number(v, key, **bounds)
            except ValueRangeError as exc:
                raise InputFormatError(path, where, str(exc)) from None

        def vec(prefix):
            # Each coordinate finite and within MAX_POSITION_M of the camera (checks.position's
            # bound, checked per cell: this runs for every label of every load).
            vals = [real(f"{prefix}_{a}", low=-MAX_POSITION_M, high=MAX_POSITION_M) for a in "xyz"]
            if all(v is None for v in vals):
                return None
            if any(v is None for v in vals):
                raise InputFormatError(path, where, f"{prefix} needs all of x, y and z")
            return tuple(vals)

        take = text("take")
        if not take.isdigit():
            raise InputFormatError(path, where, f"take must be a take id like 0001, not {take!r}")
        status = text("status") or "unlabeled"
        if status not in STATUSES:
            raise InputFormatError(path, where, f"status must be one of {', '.join(STATUSES)}, not {status!r}")
        hands = text("hands") or None
        if hands not in (None, *HANDS):
            raise InputFormatError(path, where, f"hands must be left, right or both, not {hands!r}")
        review = text("review").lower()
        if review not in ("", "true", "false", "1", "0", "yes", "no"):
            raise InputFormatError(path, where, f"review must be true or false, not {review!r}")
        version = integer("version") or 0
        if version < 0:
            raise InputFormatError(path, where, f"version must be 0 or more, not {version}")
        goal_source = text("goal_source")
        if goal_source not in ("", *GOAL_SOURCES):
            raise InputFormatError(path, where, f"goal_source must be one of {', '.join(GOAL_SOURCES)}, "
                                   f"not {goal_source!r}")
        start, end = integer("segment_start"), integer("segment_end")
        if (start is None) != (end is None):
            raise InputFormatError(path, where, "segment needs both segment_start and segment_end")
        return cls(
            take=normalise_take_id(take), status=status,
            pick_frame=integer("pick_frame"), place_frame=integer("place_frame"),
            pick=vec("pick"), place=vec("place"),
            segment=None if start is None else (start, end), hands=hands,
            labelled_by=text("labelled_by"), labelled_at=text("labelled_at"),
            review=review in ("true", "1", "yes"), confidence=real("confidence", low=0.0, high=1.0),
            reason=text("reason"), notes=text("notes"), version=version,
            marker_pick=vec("marker_pick"), marker_place=vec("marker_place"), goal_source=goal_source,
        )


def upgrade_row(row: dict, version: int, path, where: str) -> dict[str, str]:
    """A row of labels.csv (or of the log) written with the columns of `version`, as a row of
    the current columns: the one place an older layout maps to the new.

    Version 1 is the column set of COLUMNS. Files written before labels.json existed are
    version 1 too, and their rows may lack the columns added during it (version, the marker
    goals, goal_source), which read as empty; columns this reach does not know are left out of
    the label (and kept in labels.csv: `LabelStore._write` writes them back, see
    `_added_columns`). A later version adds its step here, applied to the rows of every older one."""
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise InputFormatError(path, where, f"columns version must be a whole number 1 or more, not {version!r}")
    if version > COLUMNS_VERSION:
        raise InputFormatError(path, where, f"written with labels columns version {version}, newer than "
                               f"this reach reads (up to {COLUMNS_VERSION}); use a newer reach")
    return {c: "" if row.get(c) is None else str(row[c]) for c in COLUMNS}


# Labels a process has read, by labels.csv path: (signature of both files, labels, whether the
# log ends in a torn line). Labels are frozen, so sharing them is safe.
_LOAD_CACHE: dict[str, tuple] = {}
_CACHE_GUARD = threading.Lock()


class _NewerRecord(InputFormatError):
    """A log record of a newer columns version than this reach reads."""


class StaleLabel(ReachError):
    """A compare-and-set change was based on a label version that is no longer current:
    someone else changed the take meanwhile. Carries the current label; nothing was written."""

    def __init__(self, take: str, expected: int, current: Label):
        self.take, self.expected, self.current = take, expected, current
        super().__init__(f"take {take}: label is at version {current.version}, not {expected} "
                         f"(changed meanwhile by {current.labelled_by or 'someone'} at "
                         f"{current.labelled_at or '?'}); nothing written, look again and retry")


class LabelStore:
    """A session's labels. Every write goes through `apply`, which logs before it rewrites.

    Every read-modify-write holds `locking.locked(labels.csv)`, which excludes other processes
    and other threads, so two people labelling different takes at once both keep their work.
    The log is the truth: a change the CSV lacks (a crash between the append and the rewrite)
    is replayed into it by the next load, and a torn last line (a full disk) is skipped with a
    warning. Each warning goes to this module's logger once per store, when the files are read:
    a load that reuses what this process read of the same files (reach.label.store's cache)
    does not repeat it.
    """

    def __init__(self, session_root):
        self.root = Path(session_root)
        self.path = self.root / LABELS_FILE
        self.log_path = self.root / LOG_FILE
        self.format_path = self.root / FORMAT_FILE
        self._warned: set[str] = set()
        self._log_ends_open = False  # the log's last line lacks its newline (a torn append)
        # Lines of the log the last read found bad: (line number, its bytes, what is wrong, the
        # line to keep in its place or None), for _repair_log.
        self._repairs: list[tuple[int, bytes, str, str | None]] = []

    def _warn(self, text: str) -> None:
        if text not in self._warned:
            self._warned.add(text)
            log.warning(text)

    def _lock(self):
        return locked(self.path, what="labels being changed")

    # --- reading ------------------------------------------------------------------------
    def columns_version(self) -> int:
        """The version of the columns labels.csv holds: labels.json's, or 1 for a session
        written before labels.json. A damaged labels.json, or one of a newer version than
        this reach knows, is an InputFormatError."""
        if not self.format_path.exists() and not self.format_path.is_symlink():
            return 1
        check_inside(self.format_path, self.root)
        info = read_json_object(self.format_path)
        version = info.get("columns_version")
        if not isinstance(version, int) or isinstance(version, bool) or version < 1:
            raise InputFormatError(self.format_path, "columns_version",
                                   f"must be a whole number 1 or more, not {version!r}")
        if version > COLUMNS_VERSION:
            raise InputFormatError(self.format_path, "columns_version",
                                   f"{version}: the labels were written by a newer reach (this one reads "
                                   f"columns up to version {COLUMNS_VERSION}); use a newer reach")
        return version

    def _read_csv(self) -> dict[str, Label]:
        if not self.path.exists() and not self.path.is_symlink():
            return {}
        check_inside(self.path, self.root)
        version = self.columns_version()
        try:
            with open_regular(self.path, "labels file") as f:
                # A spreadsheet saving "CSV UTF-8" starts the file with a byte-order mark.
                text = f.read().decode("utf-8").removeprefix("\ufeff")
        except OSError as exc:
            raise InputFormatError(self.path, None, f"cannot read labels ({exc})") from None
        except UnicodeDecodeError:
            raise InputFormatError(self.path, None, self._rebuild_hint(
                "not a UTF-8 text file (saved by a spreadsheet? save it again as \"CSV UTF-8\" "
                "to keep the edits made there)")) from None
        try:
            return self._parse_csv(text, version)
        except InputFormatError as exc:
            cut = "" if text.endswith("\n") else " (the file ends part way through a line: cut short?)"
            raise InputFormatError(self.path, exc.where, self._rebuild_hint(exc.message + cut)) from None

    def _rebuild_hint(self, problem: str) -> str:
        """`problem` with how to rebuild labels.csv from the log, when the log holds records."""
        try:
            logged = self.log_path.stat().st_size > 0
        except OSError:
            logged = False
        if not logged:
            return problem
        return (f"{problem}; every change is also in {LOG_FILE}: to rebuild {LABELS_FILE} from it, "
                f"move {LABELS_FILE} aside (e.g. mv {LABELS_FILE} {LABELS_FILE}.damaged) and run "
                "any label command")

    def _parse_csv(self, text: str, version: int) -> dict[str, Label]:
        reader = csv.DictReader(io.StringIO(text))
        header = reader.fieldnames or []
        missing = [c for c in ("take", "status") if c not in header]
        if missing:
            raise InputFormatError(self.path, "line 1", f"missing column(s) {', '.join(missing)}")
        labels: dict[str, Label] = {}
        for row in reader:
            where = f"line {reader.line_num}"
            if None in row:
                raise InputFormatError(self.path, where, "more fields than the header has")
            if not any((v or "").strip() for v in row.values()):
                continue
            row = upgrade_row(row, version, self.path, where)
            for c in TEXT_COLUMNS:
                row[c] = _unshield(row[c].strip())
            label = Label.from_row(row, self.path, where)
            if label.take in labels:
                raise InputFormatError(self.path, where, f"take {label.take} appears twice")
            labels[label.take] = label
        return labels

    def _read_log(self) -> list[dict]:
        """The log's records, oldest first. A line that is not a whole JSON record (an append
        cut short by a full disk or a crash) is skipped; a record whose text is not valid
        UTF-8 (a byte that is not, or an escaped lone surrogate) is kept with U+FFFD in place
        of the bad text. Each such line is left in `self._repairs` for `_repair_log`."""
        self._log_ends_open = False
        self._repairs = []
        if not self.log_path.exists() and not self.log_path.is_symlink():
            return []
        check_inside(self.log_path, self.root)
        with open_regular(self.log_path, "label log") as f:
            raw = f.read()
        self._log_ends_open = bool(raw) and not raw.endswith(b"\n")
        records = []
        for n, line in enumerate(raw.split(b"\n"), 1):
            if not line.strip():
                continue
            problem = None
            try:
                text = line.decode("utf-8")
            except UnicodeDecodeError:
                text, problem = line.decode("utf-8", "replace"), "holds bytes that are not UTF-8"
            try:
                rec = parse_json_strict(text)
                if not isinstance(rec, dict) or not isinstance(rec.get("new"), dict):
                    raise ValueError("not a label record")
                newer = rec.get("columns_version")
                if _whole(newer) and newer > COLUMNS_VERSION:
                    # A newer reach's record: refused whole, never moved out of its log.
                    raise _NewerRecord(self.log_path, f"line {n}", f"written with labels columns version "
                                       f"{newer}, newer than this reach reads (up to {COLUMNS_VERSION}); "
                                       "use a newer reach")
                clean = _without_surrogates(rec) if _ESCAPED_SURROGATE.search(text) else rec
                if clean != rec:
                    problem, rec = problem or "holds a lone surrogate (text that is not UTF-8)", clean
                label = self._logged(rec, n)
            except _NewerRecord:
                raise
            except (ValueError, ReachError) as exc:
                self._repairs.append((n, line, "skipped, not a whole label record (a torn or damaged "
                                               f"line: {str(exc)[:80]})", None))
                continue
            if problem:
                self._repairs.append((n, line, f"{problem}; kept the record with U+FFFD in place of "
                                               "the bad text", to_json(rec, sort_keys=True)))
            rec["_line"], rec["_label"] = n, label
            records.append(rec)
        return records

    def _repair_log(self) -> None:
        """Move the lines `_read_log` found bad out of the log, once: each is appended whole to
        labels.log.quarantine.jsonl (its bytes in hex, what was wrong), then the log is
        rewritten (atomically) without it, a record kept with its text replaced standing in
        its place. Runs under the lock, on what `_read_log` just read under it. Warns once per
        line; where the files cannot be written (a read-only session) it only warns."""
        repairs = self._repairs
        if not repairs:
            return
        quarantine = self.root / QUARANTINE_FILE
        try:
            if self.log_path.is_symlink():  # appends refuse it too; never replace a link
                raise ReachError(f"{self.log_path} is a symbolic link")
            with open_regular(self.log_path, "label log") as f:
                lines = f.read().split(b"\n")
            at = now_iso()
            entries = [to_json({"at": at, "log_line": n, "problem": problem, "bytes_hex": line.hex(),
                                "text": line.decode("utf-8", "replace")}, sort_keys=True)
                       for n, line, problem, _ in repairs]
            check_inside(quarantine, self.root)
            self._own_file(quarantine, "quarantine file")
            append_line(quarantine, "\n".join(entries), root=self.root)
            fixed = {n: keep for n, _, _, keep in repairs}
            kept = []
            for n, line in enumerate(lines, 1):
                if n in fixed:
                    if fixed[n] is not None:
                        kept.append(fixed[n])
                elif line.strip():
                    kept.append(line.decode("utf-8"))
            atomic_write_text(self.log_path, "".join(k + "\n" for k in kept))
        except (OSError, ReachError) as exc:
            for n, _, problem, _ in repairs:
                self._warn(f"{self.log_path}: line {n}: {problem}; could not move it to {QUARANTINE_FILE} "
                           f"({getattr(exc, 'strerror', None) or exc})")
            return
        for n, _, problem, _ in repairs:
            self._warn(f"{self.log_path}: line {n}: {problem}; moved the line to {QUARANTINE_FILE} "
                       "and compacted the log")
        self._repairs = []
        self._log_ends_open = False

    def _logged(self, rec: dict, line: int) -> Label:
        """The label a log record stored (its row in the columns version the record names;
        records written before versions are version 1)."""
        where = f"line {line}"
        row = upgrade_row(rec["new"], rec.get("columns_version", 1), self.log_path, where)
        return Label.from_row(row, self.log_path, where)

    def _replayed(self, labels: dict[str, Label], records: list[dict]) -> tuple[list[Label], int]:
        """The labels the log holds that the CSV lacks: each take's last logged label where
        its version is newer than the CSV's (or, for logs from before versions, differs); and
        how many logged changes that is (every record of such a take newer than the CSV's
        label; one per take for logs from before versions)."""
        last: dict[str, dict] = {}
        for rec in records:
            last[rec["_label"].take] = rec
        missing, count = [], 0
        for tid, rec in last.items():
            logged = rec["_label"]
            have = labels.get(tid)
            if have is None or logged.version > have.version or (
                    logged.version == have.version == 0 and logged != have):
                missing.append(logged)
                if logged.version == 0:
                    count += 1
                else:
                    base = 0 if have is None else have.version
                    count += sum(1 for r in records
                                 if r["_label"].take == tid and r["_label"].version > base) or 1
        return missing, count

    def load(self) -> dict[str, Label]:
        """Every take's current label. Changes the log holds and the CSV lacks are replayed
        into the CSV first, and lines of the log that cannot be read back moved out of it
        (each with a warning, once)."""
        # Reading needs no lock (the CSV is only ever replaced whole, by a rename), so a
        # read-only session can be listed and built from; only a replay or a repair writes. A
        # process that loads again (the studio, every second or two) reuses what it read
        # while neither file has changed.
        signature = self._signature()
        with _CACHE_GUARD:
            cached = _LOAD_CACHE.get(str(self.path.resolve()))
        if cached is not None and cached[0] == signature:
            _, labels, self._log_ends_open = cached
            return dict(labels)
        labels = self._read_csv()
        missing, _ = self._replayed(labels, self._read_log())
        if not missing and not self._repairs:
            with _CACHE_GUARD:
                _LOAD_CACHE[str(self.path.resolve())] = (signature, dict(labels), self._log_ends_open)
            return labels
        try:
            with self._lock():
                labels = self._read_csv()
                self._read_log()
                self._repair_log()
                missing, count = self._replayed(labels, self._read_log())
                for label in missing:
                    labels[label.take] = label
                if missing:
                    self._write(labels)
                    self._warn(f"{self.path}: lacked {count} change(s) to {len(missing)} take(s) "
                               f"recorded in {self.log_path.name} (takes "
                               f"{', '.join(lab.take for lab in missing)}); replayed them from the log")
        except OSError as exc:  # a read-only session: replay in memory only, repair nothing
            self._read_log()
            for n, _, problem, _ in self._repairs:
                self._warn(f"{self.log_path}: line {n}: {problem}; could not move it to "
                           f"{QUARANTINE_FILE} ({exc.strerror or exc})")
            missing, count = self._replayed(labels, self._read_log())
            for label in missing:
                labels[label.take] = label
            if missing:
                self._warn(f"{self.path}: lacks {count} change(s) to {len(missing)} take(s) recorded in "
                           f"{self.log_path.name}; used them from the log but could not rewrite it "
                           f"({exc.strerror or exc})")
        return labels

    def _signature(self) -> tuple:
        """What identifies the two files' contents: a rewrite renames a new file into place
        (new inode), an append grows the log."""
        def stamp(p: Path):
            try:
                st = p.stat()
            except OSError:
                return None
            return st.st_ino, st.st_size, st.st_mtime_ns
        return stamp(self.path), stamp(self.log_path), stamp(self.format_path)

    def get(self, take_id) -> Label:
        tid = normalise_take_id(take_id)
        return self.load().get(tid, Label(tid))

    # --- writing ------------------------------------------------------------------------
    def apply(self, changes: list[Label], action: str, by: str = "",
              expected_version: int | dict[str, int] | None = None) -> list[Label]:
        """Store the given labels (replacing each take's row, the version bumped); returns
        those that changed, as stored.

        `expected_version` makes it a compare-and-set: an int for a single change, or a
        {take: version} mapping; when a take's current version differs, StaleLabel is raised
        and nothing at all is written (a stale edit is refused, never merged).
        """
        if isinstance(expected_version, int) and len(changes) != 1:
            raise ValueError("an int expected_version needs exactly one change")
        for new in changes:
            check_label(new)
        with self._lock():
            labels = self.load()
            changed, records = [], []
            at = now_iso()
            for new in changes:
                tid = new.take
                old = labels.get(tid)
                current = old or Label(tid)
                want = (expected_version if isinstance(expected_version, int)
                        else (expected_version or {}).get(tid))
                if want is not None and want != current.version:
                    raise StaleLabel(tid, want, current)
                if replace(new, version=current.version) == current and old is not None:
                    continue
                new = replace(new, version=current.version + 1)
                records.append({"at": at, "action": action, "by": by, "take": tid,
                                "columns_version": COLUMNS_VERSION,
                                "old": None if old is None else old.to_row(), "new": new.to_row()})
                labels[tid] = new
                changed.append(new)
            if not records:
                return []
            # The log first (one write, synced), then the CSV; the two are one transaction.
            # A crash between them leaves the change on record and the next load replays it
            # (saying so). A write that fails, of the log (part way: a full disk) or of the
            # CSV, sets the log back to its length before the append, under the lock, so
            # nothing else appended meanwhile: the caller is told the change was not stored,
            # and no later load applies it. After a torn line the new records start on a
            # line of their own.
            text = "\n".join(to_json(r, what=str(self.log_path), sort_keys=True) for r in records)
            self._own_file(self.log_path, "label log")
            before = self._log_size()
            try:
                append_line(self.log_path, ("\n" if self._log_ends_open else "") + text, root=self.root)
            except ReachError as exc:
                self._undo_append(before, exc)
                raise ReachError(f"{exc}; the change was not stored (nothing changed)") from None
            self._log_ends_open = False
            try:
                self._write(labels)
            except (OSError, ReachError) as exc:
                why = f"{self.path}: cannot write the labels ({getattr(exc, 'strerror', None) or exc})"
                if self._csv_holds(changed):  # the new file landed; only what followed failed
                    log.warning("%s; the change was stored all the same", why)
                    return changed
                self._undo_append(before, why)
                raise ReachError(f"{why}; the change was not stored (nothing changed)") from None
            return changed

    def _own_file(self, path: Path, what: str) -> None:
        """Give `path` a file of its own when it has other hard links: a session copied with
        `cp -al` or `rsync --link-dest` shares its log's bytes with the original, and an append
        would add this session's change to the other's log (whose next load would replay it
        there). The file is rewritten whole (atomically) as a new file, leaving the other
        link as it was; a ReachError, nothing changed, when it cannot be."""
        try:
            st = os.lstat(path)
        except FileNotFoundError:
            return
        except OSError as exc:
            raise ReachError(f"{path}: cannot read ({exc.strerror or exc}); the change was not stored "
                             "(nothing changed)") from None
        if st.st_nlink <= 1 or not stat.S_ISREG(st.st_mode):
            return
        try:
            with open_regular(path, what) as f:
                data = f.read()
            check_inside(path, self.root)
            atomic_write_bytes(path, data)
        except OSError as exc:
            raise ReachError(f"{path}: is shared with another folder (a hard link) and could not be "
                             f"given a file of its own ({exc.strerror or exc}); the change was not "
                             "stored (nothing changed)") from None

    def _log_size(self) -> int:
        try:
            return self.log_path.stat().st_size
        except FileNotFoundError:
            return 0

    def _undo_append(self, size: int, why) -> None:
        """Cut the log back to `size` bytes: what this process just appended (under the lock)
        goes, nothing else. Where that fails, the change stays on record: say so."""
        try:
            fd = os.open(self.log_path, os.O_WRONLY | getattr(os, "O_NOFOLLOW", 0))
            try:
                if os.fstat(fd).st_size > size:
                    os.ftruncate(fd, size)
                    os.fsync(fd)
            finally:
                os.close(fd)
        except FileNotFoundError:
            return
        except OSError as exc:
            raise ReachError(f"{why}; the change is in {LOG_FILE} but not in {LABELS_FILE}, and the log "
                             f"could not be set back ({exc.strerror or exc}): the next label command "
                             "will apply it") from None
        self._log_ends_open = size > 0 and not self._log_ends_with_newline()

    def _log_ends_with_newline(self) -> bool:
        with open(self.log_path, "rb") as f:
            f.seek(-1, os.SEEK_END)
            return f.read(1) == b"\n"

    def _csv_holds(self, changed: list[Label]) -> bool:
        """Whether labels.csv holds every label of `changed` at its new version (unique to
        this change: it was made under the lock)."""
        try:
            now = self._read_csv()
        except ReachError:
            return False
        return all(now.get(lab.take) is not None and now[lab.take].version == lab.version for lab in changed)

    def _added_columns(self) -> tuple[list[str], dict[str, dict[str, str]]]:
        """The columns of the current labels.csv that are not label columns (one a person
        added in a spreadsheet: "checked_by"), and each take's cells in them, as the file
        holds them. They are no part of a label (nor of the log), but the file is theirs too:
        every rewrite keeps them. Runs under the lock, on a file a load just read whole."""
        if not self.path.exists() and not self.path.is_symlink():
            return [], {}
        check_inside(self.path, self.root)
        with open_regular(self.path, "labels file") as f:
            text = f.read().decode("utf-8").removeprefix("\ufeff")
        reader = csv.DictReader(io.StringIO(text))
        added = [c for c in reader.fieldnames or [] if c not in COLUMNS]
        if not added:
            return [], {}
        cells: dict[str, dict[str, str]] = {}
        for row in reader:
            take = (row.get("take") or "").strip()
            if take.isdigit():
                cells[normalise_take_id(take)] = {c: row.get(c) or "" for c in added}
        return added, cells

    def _write(self, labels: dict[str, Label]) -> None:
        """labels.csv rewritten in the current columns (and the columns a person added, with
        their cells), labels.json first saying so."""
        added, cells = self._added_columns()
        self._write_format()
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=COLUMNS + added, lineterminator="\n")
        w.writeheader()
        for tid in sorted(labels, key=int):
            row = labels[tid].to_row()
            w.writerow({**row, **{c: _shield(row[c]) for c in TEXT_COLUMNS}, **cells.get(tid, {})})
        check_inside(self.path, self.root)
        atomic_write_text(self.path, buf.getvalue())

    def _write_format(self) -> None:
        """labels.json saying the CSV holds the current columns (written only when it says
        otherwise; one that is damaged or of a newer version is refused, not replaced)."""
        info = {"format": "reach labels", "columns_version": COLUMNS_VERSION, "columns": COLUMNS}
        if self.format_path.exists() or self.format_path.is_symlink():
            self.columns_version()
            if read_json_object(self.format_path) == info:
                return
        check_inside(self.format_path, self.root)
        atomic_write_json(self.format_path, info)

    def propose(self, proposals: list[Label], by: str = "auto",
                based_on: dict[str, int] | None = None) -> list[Label]:
        """Store automatic proposals, never over a label a person confirmed or rejected, nor
        over one changed since the proposal was made (its version differs from `based_on`)."""
        with self._lock():
            current = self.load()
            allowed = []
            for p in proposals:
                now = current.get(p.take, Label(p.take))
                if now.status in HUMAN_STATUSES:
                    continue
                if based_on is not None and based_on.get(p.take, 0) != now.version:
                    self._warn(f"take {p.take}: label changed while it was being proposed; "
                               "kept the change, not the proposal")
                    continue
                allowed.append(p)
            return self.apply(allowed, "auto", by)

    def history(self, take_id=None) -> list[dict]:
        """The logged changes (of one take, given its id), oldest first."""
        tid = None if take_id is None else normalise_take_id(take_id)
        out = []
        for rec in self._read_log():
            rec.pop("_line")
            rec.pop("_label")
            if tid is None or rec.get("take") == tid:
                out.append(rec)
        return out


def check_text(value, what: str, *, limit: int | None = None) -> str:
    """`value` as one line of text (stripped), or ValueError saying why not: not a string,
    longer than `limit`, a lone surrogate (an undecodable byte smuggled through), a line
    break or another control character."""
    if not isinstance(value, str):
        raise ValueError(f"{what} must be text, not {'nothing' if value is None else type(value).__name__}")
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:
        raise ValueError(f"{what} is not valid UTF-8 text (it holds an undecodable byte or a "
                         "lone surrogate)") from None
    if limit is not None and len(value) > limit:
        raise ValueError(f"{what} is longer than {limit} characters")
    if any(c in "\u2028\u2029" or (unicodedata.category(c) == "Cc" and c != "\t") for c in value):
        raise ValueError(f"{what} must be one line of text (no line breaks or control characters)")
    return value.strip()


def _whole(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def check_label(label: Label) -> None:
    """Refuse (ReachError) a label that could not be stored and read back, whoever built it:
    a take id that is not one, a status, hands or goal source the file does not allow, frames
    or a segment that are not whole numbers 0 or more, a non-finite or far-off goal, a
    confidence outside 0..1, text that is not one line of valid UTF-8."""
    if not isinstance(label, Label):
        raise ReachError(f"a label is a Label, not {type(label).__name__}")
    if not isinstance(label.take, str) or not label.take.isdigit():
        raise ReachError(f"take id {label.take!r} is not a take id like 0001")
    if label.take != normalise_take_id(label.take):
        raise ReachError(f"take id {label.take!r} is not in its normal form "
                         f"({normalise_take_id(label.take)})")
    tid = label.take
    if not isinstance(label.status, str) or label.status not in STATUSES:
        raise ReachError(f"take {tid}: status must be one of {', '.join(STATUSES)}, not {label.status!r}")
    if label.hands is not None and (not isinstance(label.hands, str) or label.hands not in HANDS):
        raise ReachError(f"take {tid}: hands must be left, right or both, not {label.hands!r}")
    if not isinstance(label.goal_source, str) or label.goal_source not in ("", *GOAL_SOURCES):
        raise ReachError(f"take {tid}: goal_source must be one of {', '.join(GOAL_SOURCES)}, "
                         f"not {label.goal_source!r}")
    for name in ("reason", "notes", "labelled_by", "labelled_at"):
        try:
            check_text(getattr(label, name), name)
        except ValueError as exc:
            raise ReachError(f"take {tid}: {exc}") from None
    for name in ("pick_frame", "place_frame"):
        value = getattr(label, name)
        if value is not None and (not _whole(value) or value < 0):
            raise ReachError(f"take {tid}: {name} must be a whole number 0 or more, not {value!r}")
    seg = label.segment
    if seg is not None and (not isinstance(seg, (tuple, list)) or len(seg) != 2
                            or not all(_whole(v) and v >= 0 for v in seg) or seg[0] > seg[1]):
        raise ReachError(f"take {tid}: segment must be two whole numbers START <= END, not {seg!r}")
    if not isinstance(label.review, bool):
        raise ReachError(f"take {tid}: review must be true or false, not {label.review!r}")
    if not _whole(label.version) or label.version < 0:
        raise ReachError(f"take {tid}: version must be a whole number 0 or more, not {label.version!r}")
    for name, goal in (("pick", label.pick), ("place", label.place),
                       ("marker pick", label.marker_pick), ("marker place", label.marker_place)):
        if goal is not None:
            if not isinstance(goal, (tuple, list)) or len(goal) != 3 or not all(map(_real, goal)):
                raise ReachError(f"take {tid}: {name} goal must be three numbers X, Y, Z, not {goal!r}")
            position(goal, f"take {tid}: {name} goal")
    if label.confidence is not None:
        if not _real(label.confidence):
            raise ReachError(f"take {tid}: confidence must be a number, not {label.confidence!r}")
        finite_number(label.confidence, f"take {tid}: confidence", low=0.0, high=1.0)


# A JSON escape of a surrogate (a lone one, or half of a pair: the pair is whole text).
_ESCAPED_SURROGATE = re.compile(r"\\u[dD][89a-fA-F]")


def _without_surrogates(value):
    """`value` (parsed JSON) with every lone surrogate in its text replaced by U+FFFD."""
    if isinstance(value, str):
        return "".join("\ufffd" if "\ud800" <= c <= "\udfff" else c for c in value)
    if isinstance(value, list):
        return [_without_surrogates(v) for v in value]
    if isinstance(value, dict):
        return {_without_surrogates(k): _without_surrogates(v) for k, v in value.items()}
    return value


def _shield(value: str) -> str:
    """A text cell as written to labels.csv: behind an apostrophe when, apostrophes aside, it
    starts like a formula (so `'=x` is written `''=x` and reads back as itself)."""
    return "'" + value if value.lstrip("'")[:1] in tuple(FORMULA_START) else value


def _unshield(value: str) -> str:
    """A text cell of labels.csv as it was before `_shield`."""
    return value[1:] if value.startswith("'") and value.lstrip("'")[:1] in tuple(FORMULA_START) else value


def labeller_name(explicit: str | None = None) -> str:
    """Who is labelling: --by, else $REACH_LABELLER, else the login name (use a pseudonym)."""
    if explicit:
        return explicit
    if os.environ.get("REACH_LABELLER"):
        return os.environ["REACH_LABELLER"]
    try:
        import getpass
        return getpass.getuser()
    except (OSError, KeyError):
        return "unknown"


def check_frames(label: Label, n_frames: int) -> None:
    """Raise ReachError unless the label's frames fit a take of n_frames frames."""
    pf, qf = label.pick_frame, label.place_frame
    if pf is None or qf is None:
        raise ReachError(f"take {label.take}: the label has no pick and place frames")
    if not 0 <= pf < qf < n_frames:
        raise ReachError(f"take {label.take}: need 0 <= pick frame < place frame < {n_frames} "
                         f"(the take's frames), got {pf} and {qf}")
    if label.segment is not None:
        a, b = label.segment
        if not 0 <= a <= pf < qf <= b < n_frames:
            raise ReachError(f"take {label.take}: segment {a}:{b} must hold the pick and place "
                             f"frames ({pf}, {qf}) and lie within the take's {n_frames} frames")


def with_changes(label: Label, **changes) -> Label:
    return replace(label, **changes)
