"""Label edits from the page, through the same label store as `reach label set`.

An edit names the label `version` it was made on. The store applies it only if that is still
the current version (compare-and-set under the session's label lock), so an edit made on a
label that changed since (another tab, another person, the command line) is refused with the
current label and nothing is overwritten.
"""

from __future__ import annotations

from ..errors import ReachError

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
    from .catalogue import is_recording
    from ..dataset.labels import LabelStore, VersionConflict
    from ..dataset.review import relabel_from_frames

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

    def change(old):
        new = old
        if pick_frame is not None or hands is not None:
            new = relabel_from_frames(session, take_id, old,
                                      pick_frame if pick_frame is not None else old.pick_frame,
                                      place_frame if place_frame is not None else old.place_frame,
                                      hands=hands)
            if status is None:  # frames a person set are a decision, as with `reach label set`
                new = new.replace(status="confirmed", review=False, reason="")
        if status is not None:
            new = new.replace(status=status,
                              reason=reason if reason is not None else ("" if status != "rejected" else new.reason),
                              review=False if status in ("confirmed", "rejected") else new.review)
            if status == "confirmed" and new.pick_frame is None:
                raise ReachError(f"take {take_id}: nothing to confirm yet: set the pick and place frames")
        elif reason is not None:
            new = new.replace(reason=reason)
        if notes is not None:
            new = new.replace(notes=notes)
        return new

    try:
        return store.update(take_id, change, expected_version=version, action="studio", by=by)
    except VersionConflict as exc:
        raise EditRefused(f"take {take_id} changed since (version {version}, now {exc.current.version})",
                          409, current=exc.current.to_json()) from None
