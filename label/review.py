"""Labelling a session's takes by hand: the rows `reach label list` shows, the queue `reach
label review` works through, and the files a label command reads (which its outputs must not
replace). What a person's change makes of a label is decided in label/decide.py.
"""

from __future__ import annotations

from pathlib import Path

from reach.capture.takefile import read_metadata, sidecar_path
from reach.core.errors import TakeDamagedError
from reach.core.outputs import refuse_overlap
from reach.label.store import HUMAN_STATUSES, Label, LabelStore


def label_rows(session, store: LabelStore | None = None) -> list[dict]:
    """Every take of the session with its label (version included), its source and any
    rejection at capture, as `reach label list --json` prints them."""

    store = store or LabelStore(session.root)
    labels = store.load()
    rejected = session.info.get("takes_rejected", {})
    rows = []
    for path in session.take_paths():
        tid = path.stem
        try:
            source = read_metadata(path).get("source", "?")
        except TakeDamagedError:
            source = "?"
        row = labels.get(tid, Label(tid)).to_json()
        row["source"] = source
        row["rejected_at_capture"] = rejected.get(tid)
        rows.append(row)
    return rows


def review_queue(session, labels: dict[str, Label], everything: bool = False) -> list[str]:
    """The takes a review works through, in order: those marked for review or unlabeled (with
    `everything`, every take not yet decided). A person's decision (confirmed, rejected) and
    a rejection at capture are done, so a later review resumes where the last stopped."""
    rejected = session.info.get("takes_rejected", {})
    todo = []
    for path in session.take_paths():
        label = labels.get(path.stem, Label(path.stem))
        if path.stem in rejected or label.status in HUMAN_STATUSES:
            continue
        if everything or label.review or label.status == "unlabeled":
            todo.append(path.stem)
    return todo


def session_inputs(session, take_id: str | None = None) -> list[Path]:
    """The files a label command reads: the session file, the labels, their log and their
    columns version, and the take's stream and sidecar (or every take's, without an id)."""

    store = LabelStore(session.root)
    takes = ([session.take_path(take_id)] if take_id is not None else session.take_paths())
    return [session.root / "session.json", store.path, store.log_path, store.format_path,
            *takes, *(sidecar_path(t) for t in takes)]


def check_not_input(out, inputs, what: str = "output") -> Path:
    """`out`, unless it is (links followed, hard links too) one of `inputs`: an output never
    replaces what the command reads (overlap.refuse_overlap)."""

    refuse_overlap([(what, Path(out))], [("one of the inputs", Path(p)) for p in inputs])
    return Path(out)


