"""Label edits from the page: the JSON body parsed into a label change and handed to the one
label decision (label.decide), as `reach label set` does.

An edit names the label `version` it was made on. The decision applies it only if that is still
the current version (compare-and-set under the session's label lock), so an edit made on a
label that changed since (another tab, another person, the command line) is refused with the
current label and nothing is overwritten.
"""

from __future__ import annotations

from reach.core.errors import ReachError
from reach.label.decide import Change, decide
from reach.label.store import LabelStore, StaleLabel
from reach.studio.catalogue import is_recording

# The fields the page may send: the version it edited, and the parts of a label it edits.
FIELDS = {"version", "status", "reason", "pick_frame", "place_frame", "notes", "hands"}


class EditRefused(ReachError):
    """An edit the store would not apply; `status` is the HTTP status to answer with."""

    def __init__(self, message: str, status: int, current: dict | None = None):
        super().__init__(message)
        self.status, self.current = status, current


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
    change = Change(**{k: v for k, v in fields.items() if k != "version"})
    try:
        return decide(LabelStore(session.root), take_id, change, by, version, action="studio").label
    except StaleLabel as exc:
        raise EditRefused(f"take {take_id} changed since (version {version}, now {exc.current.version})",
                          409, current=exc.current.to_json()) from None
