"""Label edits from the page, through the same label store as `reach label set`.

An edit names the label `version` it was made on. The store applies it only if that is still
the current version (compare-and-set under the session's label lock), so an edit made on a
label that changed since (another tab, another person, the command line) is refused with the
current label and nothing is overwritten.
"""

from __future__ import annotations

from reach.capture.session import now_iso
from reach.core.errors import ReachError
from reach.label.review import relabel
from reach.label.store import LabelStore, StaleLabel, check_frames, with_changes
from reach.studio.catalogue import is_recording

FIELDS = {"version", "status", "reason", "pick_frame", "place_frame", "notes", "hands"}
STATUSES = ("unlabeled", "auto", "confirmed", "rejected")
MAX_TEXT = 2000


class EditRefused(ReachError):
    """An edit the store would not apply; `status` is the HTTP status to answer with."""

    def __init__(self, message: str, status: int, current: dict | None = None):
        super().__init__(message)
        self.status, self.current = status, current


def _text(fields, key) -> str | None:
    value = fields.get(key)
    if value is None:
        return None
    if not isinstance(value, str):
        raise ReachError(f"{key} must be text")
    if len(value) > MAX_TEXT:
        raise ReachError(f"{key} is longer than {MAX_TEXT} characters")
    if any(c in value for c in "\r\n\x00"):
        raise ReachError(f"{key} must be one line")
    return value


def _frame(fields, key) -> int | None:
    value = fields.get(key)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int):
        raise ReachError(f"{key} must be a whole number")
    return value


def apply_edit(session, take_id: str, take_path, fields: dict, by: str):
    """Apply `fields` to the take's label if `fields["version"]` is current; returns the new
    label. Raises EditRefused (409 stale, 423 recording) or ReachError (400) for bad fields."""

    unknown = sorted(set(fields) - FIELDS)
    if unknown:
        raise ReachError(f"unknown label field(s): {', '.join(unknown)}")
    version = fields.get("version")
    if isinstance(version, bool) or not isinstance(version, int):
        raise ReachError("version (the label version the edit was made on) must be a whole number")
    if is_recording(take_path):
        raise EditRefused(f"take {take_id} is being recorded; edit it when the take has ended", 423)
    status = fields.get("status")
    if status is not None and status not in STATUSES:
        raise ReachError(f"status must be one of {', '.join(STATUSES)}")
    reason, notes = _text(fields, "reason"), _text(fields, "notes")
    pick_frame, place_frame = _frame(fields, "pick_frame"), _frame(fields, "place_frame")
    if (pick_frame is None) != (place_frame is None):
        raise ReachError("give both pick_frame and place_frame")
    hands = fields.get("hands")
    if status == "rejected" and not (reason or "").strip():
        raise ReachError("a rejection needs a reason")

    store = LabelStore(session.root)
    old = store.get(take_id)
    if old.version != version:
        raise EditRefused(f"take {take_id} changed since (version {version}, now {old.version})", 409,
                          current=old.to_json())
    new = old
    take = None
    if pick_frame is not None or hands is not None:
        take = session.read_take(take_id)
        new = relabel(session, take_id, old, pick_frame, place_frame, hands=hands, take=take)
        if status is None:  # frames a person set are a decision, as with `reach label set`
            new = with_changes(new, status="confirmed", review=False, reason="")
    if status is not None:
        if status == "confirmed" and new.pick_frame is None:
            raise ReachError(f"take {take_id}: nothing to confirm yet: set the pick and place frames")
        new = with_changes(new, status=status,
                           reason=reason if status == "rejected" else "",
                           review=False if status in ("confirmed", "rejected") else new.review)
    elif reason is not None:
        new = with_changes(new, reason=reason)
    if notes is not None:
        new = with_changes(new, notes=notes)
    if new == old:
        return old
    new = with_changes(new, labelled_by=by, labelled_at=now_iso())
    if new.status in ("auto", "confirmed"):
        check_frames(new, (take or session.read_take(take_id)).n_frames)
    try:
        stored = store.apply([new], "studio", by, expected_version=version)
    except StaleLabel as exc:
        raise EditRefused(f"take {take_id} changed since (version {version}, now {exc.current.version})",
                          409, current=exc.current.to_json()) from None
    return stored[0] if stored else new
