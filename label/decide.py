"""The one label decision: what a person's change (confirm, reject, relabel, a note) makes of a
take's label, and its compare-and-set into the label store.

`reach label set`, `reach label review` and the studio's label edits all call `decide`; they
only parse what the person typed or sent, and show what comes back. The rules:
- every field of the change is checked before anything is read or written (types, allowed
  values, bounds, one line of valid UTF-8 text); a bad one raises BadChange naming it;
- frames, goals, a segment or the hands given are a relabel: the rest is measured from the take
  (from frames the goals are the hands' positions there, from goals the frames are where the
  hands came nearest them), and the label becomes confirmed unless the change names a status;
- a confirmed label needs pick and place frames; a rejection needs a one-line reason (one of
  only spaces or invisible characters is none); a confirmed or rejected label is no longer
  marked for review; any status but rejected clears the reason;
- `notes` replaces the notes, `add_note` appends one ("; " between);
- a change that changes nothing writes nothing; one that does is stamped with who and when,
  its frames checked against the take, and stored only if the label is still at the version
  it was based on (StaleLabel otherwise, nothing written).
"""

from __future__ import annotations

import unicodedata
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from reach.capture.protocol import check_goal
from reach.capture.session import Session, normalise_take_id, now_iso
from reach.capture.takefile import Take
from reach.core.checks import position
from reach.core.errors import ReachError
from reach.core.skeleton import HANDS
from reach.label.propose import frames_from_goals, label_from_frames
from reach.label.store import (
    HUMAN_STATUSES,
    STATUSES,
    Label,
    LabelStore,
    StaleLabel,
    check_frames,
    check_text,
)

MAX_TEXT = 2000  # characters of a reason, a note or the notes a change sets
MAX_NOTES = 5 * MAX_TEXT  # the notes a label may gather through appended notes
MAX_NAME = 200  # characters of who labels


class BadChange(ReachError):
    """A label change refused before anything was read or written. `field` names the field of
    the Change it is about (None: the change as a whole)."""

    def __init__(self, take: str, field: str | None, problem: str):
        self.take, self.field, self.problem = take, field, problem
        super().__init__(f"take {take}: {problem}")


@dataclass(frozen=True)
class Change:
    """What a person asks of a take's label; None leaves a field as it is. The types are what
    `decide` accepts: it checks every field, whatever a caller put in."""

    status: Any = None  # one of store.STATUSES
    reason: Any = None  # one line of text; needed with status "rejected"
    pick_frame: Any = None  # frame indices into the take, given together
    place_frame: Any = None
    pick: Any = None  # goals X, Y, Z in metres, camera space, given together
    place: Any = None
    segment: Any = None  # (start, end) frames
    hands: Any = None  # one of skeleton.HANDS
    notes: Any = None  # one line of text, replacing the notes
    add_note: Any = None  # one line of text, appended to the notes

    @property
    def relabels(self) -> bool:
        """Whether it sets frames, goals, a segment or the hands (a new measurement)."""
        return any(v is not None for v in (self.pick_frame, self.pick, self.segment, self.hands))


@dataclass(frozen=True)
class Decision:
    """What `decide` did: the label as it now stands, and whether the change changed it."""

    label: Label
    changed: bool


def shows_something(text: str | None) -> bool:
    """Whether `text` holds a character that shows: not only spaces and invisible format
    characters (a zero-width space, a byte-order mark, a direction mark), which would make a
    rejection's reason look given while saying nothing."""
    return bool(text) and any(not c.isspace() and unicodedata.category(c) != "Cf" for c in text)


def _kind(value) -> str:
    return "nothing" if value is None else type(value).__name__


def _whole(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _real(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


@dataclass(frozen=True)
class _Checked:
    """A Change whose every field passed, in the types the rules use."""

    status: str | None
    reason: str | None
    pick_frame: int | None
    place_frame: int | None
    pick: tuple[float, float, float] | None
    place: tuple[float, float, float] | None
    segment: tuple[int, int] | None
    hands: str | None
    notes: str | None
    add_note: str | None
    relabels: bool


def check_change(tid: str, change: Change) -> _Checked:
    """Every field of `change` checked (BadChange naming the first bad one); nothing read."""

    def bad(field, problem):
        return BadChange(tid, field, problem)

    if not isinstance(change, Change):
        raise TypeError(f"a label change is a Change, not {_kind(change)}")
    status = change.status
    if status is not None and (not isinstance(status, str) or status not in STATUSES):
        raise bad("status", f"status must be one of {', '.join(STATUSES)}, not {status!r}")

    def text(field):
        value = getattr(change, field)
        if value is None:
            return None
        try:
            return check_text(value, field.replace("_", " "), limit=MAX_TEXT)
        except ValueError as exc:
            raise bad(field, str(exc)) from None

    reason, notes, add_note = text("reason"), text("notes"), text("add_note")
    if status == "rejected" and not shows_something(reason):
        raise bad("reason", "a rejection needs a reason")

    def frame(field):
        value = getattr(change, field)
        if value is None:
            return None
        if not _whole(value):
            raise bad(field, f"{field} must be a whole number, not {_kind(value)} {value!r}")
        if value < 0:
            raise bad(field, f"{field} must be 0 or more, not {value}")
        return int(value)

    pick_frame, place_frame = frame("pick_frame"), frame("place_frame")
    if (pick_frame is None) != (place_frame is None):
        raise bad("pick_frame" if pick_frame is None else "place_frame",
                  "give both pick_frame and place_frame")

    def goal(field):
        value = getattr(change, field)
        if value is None:
            return None
        if not isinstance(value, (list, tuple, np.ndarray)) or len(value) != 3 or not all(map(_real, value)):
            raise bad(field, f"{field} goal must be three numbers X, Y, Z (metres), not {value!r}")
        try:
            position(value, f"{field} goal")
            check_goal([float(v) for v in value], f"{field} goal", None)
        except ReachError as exc:
            raise bad(field, str(exc)) from None
        return tuple(float(v) for v in value)

    pick, place = goal("pick"), goal("place")
    if (pick is None) != (place is None):
        raise bad("pick" if pick is None else "place", "give both the pick and the place goal")

    segment = change.segment
    if segment is not None:
        if not isinstance(segment, (list, tuple)) or len(segment) != 2 or not all(map(_whole, segment)):
            raise bad("segment", f"segment must be two whole numbers START, END (frames), not {segment!r}")
        start, end = (int(v) for v in segment)
        if not 0 <= start <= end:
            raise bad("segment", f"segment must run from a frame 0 or more to one no earlier, "
                                 f"not {start}:{end}")
        segment = (start, end)

    hands = change.hands
    if hands is not None and (not isinstance(hands, str) or hands not in HANDS):
        raise bad("hands", f"hands must be {', '.join(HANDS[:-1])} or {HANDS[-1]}, not {hands!r}")

    return _Checked(status, reason, pick_frame, place_frame, pick, place, segment, hands, notes,
                    add_note, change.relabels)


def relabel(take: Take, old: Label, pick_frame: int | None = None, place_frame: int | None = None,
            pick=None, place=None, segment: tuple[int, int] | None = None,
            hands: str | None = None) -> Label:
    """`old` with a person's frames, goals, segment or hands, the rest measured from the take:
    from frames the goals are the hands' positions there, from goals the frames are where the
    hands came nearest them. Raises ReachError when the frames do not fit the take."""

    tid = old.take
    hands = hands or old.hands
    if pick_frame is None and pick is not None:
        pick_frame, place_frame, hands = frames_from_goals(take, pick, place, hands)
    if pick_frame is None:
        pick_frame, place_frame = old.pick_frame, old.place_frame
    if pick_frame is None:
        raise ReachError(f"take {tid}: has no frames yet; give the pick and place frames or goals")
    check_frames(replace(old, pick_frame=pick_frame, place_frame=place_frame, segment=segment),
                 take.n_frames)
    measured = label_from_frames(take, pick_frame, place_frame, hands, segment)
    return replace(
        old, pick_frame=measured.pick_frame, place_frame=measured.place_frame,
        pick=tuple(pick) if pick is not None else tuple(float(v) for v in measured.pick),
        place=tuple(place) if place is not None else tuple(float(v) for v in measured.place),
        segment=measured.segment, hands=measured.hands, confidence=None, goal_source="manual")


def decide(store: LabelStore, take, change: Change, by: str, expected_version: int | None = None,
           *, action: str = "set") -> Decision:
    """Apply a person's `change` to take `take`'s label (the rules in the module docstring).

    `take` is the take's id; `by` who decides (a pseudonym), `action` what the log calls the
    change (set, review, studio). With `expected_version` the change is refused (StaleLabel,
    nothing written) unless the label is still at that version; without, unless it is still at
    the version read here. Raises BadChange for a bad field before anything is read or
    written (the two rules that need the current label, an empty reason for a rejected one and
    notes grown past MAX_NOTES, after it is read, still before anything is written), and
    ReachError when the take is missing or the frames do not fit it."""

    tid = normalise_take_id(take)
    checked = check_change(tid, change)
    try:
        by = check_text(by, "who labels (by)", limit=MAX_NAME)
    except ValueError as exc:
        raise BadChange(tid, None, str(exc)) from None
    if not by:
        raise BadChange(tid, None, "who labels (by) must not be empty")
    if expected_version is not None and (not _whole(expected_version) or expected_version < 0):
        raise BadChange(tid, None, f"the expected label version must be a whole number 0 or more, "
                                   f"not {expected_version!r}")

    session = Session.open(store.root)
    session.take_path(tid)  # a take the session has
    old = store.get(tid)
    if expected_version is not None and int(expected_version) != old.version:
        raise StaleLabel(tid, int(expected_version), old)

    read: list[Take] = []

    def the_take() -> Take:
        if not read:
            read.append(session.read_take(tid))
        return read[0]

    new = old
    if checked.relabels:
        new = relabel(the_take(), old, checked.pick_frame, checked.place_frame, checked.pick,
                      checked.place, checked.segment, checked.hands)
    status = checked.status or ("confirmed" if checked.relabels else None)
    if status is not None:
        if status == "confirmed" and new.pick_frame is None:
            raise ReachError(f"take {tid}: nothing to confirm: the label has no pick and place frames "
                             "yet; give them (or the goals)")
        new = replace(new, status=status, reason=checked.reason if status == "rejected" else "",
                      review=False if status in HUMAN_STATUSES else new.review)
    elif checked.reason is not None:
        if new.status == "rejected" and not shows_something(checked.reason):
            raise BadChange(tid, "reason", "a rejection needs a reason")
        new = replace(new, reason=checked.reason)
    if checked.notes is not None:
        new = replace(new, notes=checked.notes)
    if checked.add_note:
        new = replace(new, notes="; ".join(n for n in (new.notes, checked.add_note) if n))
    if len(new.notes) > MAX_NOTES:
        raise BadChange(tid, "add_note" if checked.add_note else "notes",
                        f"the notes would be longer than {MAX_NOTES} characters")
    if new == old:
        return Decision(old, False)
    new = replace(new, labelled_by=by, labelled_at=now_iso())
    if new.status in ("auto", "confirmed"):
        check_frames(new, the_take().n_frames)
    stored = store.apply([new], action, by, expected_version=old.version)
    return Decision(stored[0] if stored else new, True)
