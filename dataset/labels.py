"""The label store: SESSION/labels.csv (the current label of every take) and
SESSION/labels.log.jsonl (every change ever made, old and new row, so no label is lost).

The CSV is the readable, diffable state; it is rewritten atomically on every change, after the
change has been appended (and synced) to the log. A take without a row is unlabeled. Frame
numbers index the take's recorded frames; goals are camera space, metres.
"""

from __future__ import annotations

import csv
import io
import json
import os
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from ..errors import InputFormatError, ReachError
from ..fileio import atomic_write_text
from ..capture.session import normalise_take_id, now_iso
from ..capture.skeleton import HANDS

LABELS_FILE = "labels.csv"
LOG_FILE = "labels.log.jsonl"
STATUSES = ("unlabeled", "auto", "confirmed", "rejected")
COLUMNS = [
    "take", "status", "pick_frame", "place_frame", "pick_x", "pick_y", "pick_z",
    "place_x", "place_y", "place_z", "segment_start", "segment_end", "hands",
    "labelled_by", "labelled_at", "review", "confidence", "reason", "notes",
]
# Labels an automatic pass must leave alone: a person decided them.
HUMAN_STATUSES = ("confirmed", "rejected")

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
        }

    def to_json(self) -> dict:
        """The label as `reach label list --json` prints it."""
        d = asdict(self)
        d["pick"] = list(self.pick) if self.pick else None
        d["place"] = list(self.place) if self.place else None
        d["segment"] = list(self.segment) if self.segment else None
        return d

    @classmethod
    def from_row(cls, row: dict[str, str], path, where: str) -> "Label":
        def text(key):
            return (row.get(key) or "").strip()

        def integer(key):
            v = text(key)
            if not v:
                return None
            try:
                return int(v)
            except ValueError:
                raise InputFormatError(path, where, f"{key} must be a whole number, not {v!r}") from None

        def real(key):
            v = text(key)
            if not v:
                return None
            try:
                return float(v)
            except ValueError:
                raise InputFormatError(path, where, f"{key} must be a number, not {v!r}") from None

        def vec(prefix):
            vals = [real(f"{prefix}_{a}") for a in "xyz"]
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
        start, end = integer("segment_start"), integer("segment_end")
        if (start is None) != (end is None):
            raise InputFormatError(path, where, "segment needs both segment_start and segment_end")
        return cls(
            take=normalise_take_id(take), status=status,
            pick_frame=integer("pick_frame"), place_frame=integer("place_frame"),
            pick=vec("pick"), place=vec("place"),
            segment=None if start is None else (start, end), hands=hands,
            labelled_by=text("labelled_by"), labelled_at=text("labelled_at"),
            review=review in ("true", "1", "yes"), confidence=real("confidence"),
            reason=text("reason"), notes=text("notes"),
        )


class LabelStore:
    """A session's labels. Every write goes through `apply`, which logs before it rewrites."""

    def __init__(self, session_root):
        self.root = Path(session_root)
        self.path = self.root / LABELS_FILE
        self.log_path = self.root / LOG_FILE

    def load(self) -> dict[str, Label]:
        if not self.path.exists():
            return {}
        try:
            text = self.path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise InputFormatError(self.path, None, f"cannot read labels ({exc})") from None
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
            label = Label.from_row(row, self.path, where)
            if label.take in labels:
                raise InputFormatError(self.path, where, f"take {label.take} appears twice")
            labels[label.take] = label
        return labels

    def get(self, take_id) -> Label:
        tid = normalise_take_id(take_id)
        return self.load().get(tid, Label(tid))

    def apply(self, changes: list[Label], action: str, by: str = "") -> list[Label]:
        """Store the given labels (replacing each take's row); returns those that changed."""
        labels = self.load()
        changed = []
        records = []
        at = now_iso()
        for new in changes:
            old = labels.get(new.take)
            if old == new:
                continue
            records.append({"at": at, "action": action, "by": by, "take": new.take,
                            "old": None if old is None else old.to_row(), "new": new.to_row()})
            labels[new.take] = new
            changed.append(new)
        if not records:
            return []
        # The log first: if the rewrite below fails, the change is still on record.
        with open(self.log_path, "a", encoding="utf-8") as f:
            for rec in records:
                f.write(json.dumps(rec, sort_keys=True) + "\n")
            f.flush()
            os.fsync(f.fileno())
        self._write(labels)
        return changed

    def _write(self, labels: dict[str, Label]) -> None:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
        w.writeheader()
        for tid in sorted(labels, key=int):
            w.writerow(labels[tid].to_row())
        atomic_write_text(self.path, buf.getvalue())
        os.chmod(self.path, 0o644)  # readable like any other session file (mkstemp made it private)

    def propose(self, proposals: list[Label], by: str = "auto") -> list[Label]:
        """Store automatic proposals, never over a label a person confirmed or rejected."""
        current = self.load()
        allowed = [p for p in proposals
                   if current.get(p.take, Label(p.take)).status not in HUMAN_STATUSES]
        return self.apply(allowed, "auto", by)

    def history(self, take_id=None) -> list[dict]:
        if not self.log_path.exists():
            return []
        out = []
        for n, line in enumerate(self.log_path.read_text(encoding="utf-8").splitlines(), 1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError as exc:
                raise InputFormatError(self.log_path, f"line {n}", f"not JSON ({exc})") from None
            if take_id is None or rec.get("take") == normalise_take_id(take_id):
                out.append(rec)
        return out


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
