"""Labelling a session's takes by hand: a person's frames or goals turned into a full label,
the rows `reach label list` shows, and the queue `reach label review` works through.

The command line (cli/label_cmd.py) only parses, prompts and prints; what a label becomes is
decided here, so the browser studio can share it.
"""

from __future__ import annotations

from pathlib import Path

from reach.capture.takefile import read_metadata, sidecar_path
from reach.core.errors import ReachError, TakeDamagedError
from reach.core.outputs import refuse_overlap
from reach.label.propose import frames_from_goals, label_from_frames
from reach.label.store import HUMAN_STATUSES, Label, LabelStore, check_frames, with_changes


def relabel(session, take_id: str, old: Label, pick_frame: int | None = None,
            place_frame: int | None = None, pick=None, place=None,
            segment: tuple[int, int] | None = None, hands: str | None = None, take=None) -> Label:
    """`old` with a person's frames, goals, segment or hands, the rest measured from the take:
    from frames the goals are the hands' positions there, from goals the frames are where the
    hands came nearest them. Raises ReachError when the frames do not fit the take."""

    take = take if take is not None else session.read_take(take_id)
    hands = hands or old.hands
    if pick_frame is None and pick is not None:
        pick_frame, place_frame, hands = frames_from_goals(take, pick, place, hands)
    if pick_frame is None:
        pick_frame, place_frame = old.pick_frame, old.place_frame
    if pick_frame is None:
        raise ReachError(f"take {take_id}: has no frames yet; give --pick-frame/--place-frame "
                         "or --pick/--place")
    check_frames(with_changes(old, pick_frame=pick_frame, place_frame=place_frame,
                              segment=segment), take.n_frames)
    measured = label_from_frames(take, pick_frame, place_frame, hands, segment)
    return with_changes(
        old, pick_frame=measured.pick_frame, place_frame=measured.place_frame,
        pick=tuple(pick) if pick is not None else tuple(float(v) for v in measured.pick),
        place=tuple(place) if place is not None else tuple(float(v) for v in measured.place),
        segment=measured.segment, hands=measured.hands, confidence=None, goal_source="manual")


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
    """The files a label command reads: the session file, the labels and their log, and the
    take's stream and sidecar (or every take's, without an id)."""

    store = LabelStore(session.root)
    takes = ([session.take_path(take_id)] if take_id is not None else session.take_paths())
    return [session.root / "session.json", store.path, store.log_path,
            *takes, *(sidecar_path(t) for t in takes)]


def check_not_input(out, inputs, what: str = "output") -> Path:
    """`out`, unless it is (links followed, hard links too) one of `inputs`: an output never
    replaces what the command reads (overlap.refuse_overlap)."""

    refuse_overlap([(what, Path(out))], [("one of the inputs", Path(p)) for p in inputs])
    return Path(out)


