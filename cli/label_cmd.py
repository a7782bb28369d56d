"""`reach label`: propose, correct, review, list and show take labels (SESSION/labels.csv)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from ..capture.skeleton import HANDS
from ..errors import ReachError



def _session(path):
    from ..capture.session import Session
    return Session.open(path)


def _vec3(text: str, name: str):
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) != 3:
        raise click.BadParameter(f"expected X,Y,Z in metres, got {text!r}", param_hint=name)
    from ..capture.protocol import check_goal
    check_goal(vals, name, text)
    return tuple(vals)


def _segment(text: str | None):
    if text is None:
        return None
    try:
        a, b = (int(v) for v in text.split(":"))
    except ValueError:
        raise click.BadParameter(f"expected START:END frames, got {text!r}", param_hint="--segment") from None
    return a, b


def _fmt_vec(v) -> str:
    return "-" if v is None else "(" + ", ".join(f"{x:+.3f}" for x in v) + ")"


def _describe(label) -> str:
    frames = ("-" if label.pick_frame is None
              else f"pick {label.pick_frame} place {label.place_frame}")
    seg = "-" if label.segment is None else f"{label.segment[0]}:{label.segment[1]}"
    conf = "" if label.confidence is None else f" confidence {label.confidence:.2f}"
    review = " REVIEW" if label.review else ""
    return (f"{label.take} {label.status}{review}: frames {frames}, segment {seg}, "
            f"hands {label.hands or '-'}, pick {_fmt_vec(label.pick)} place "
            f"{_fmt_vec(label.place)} m{conf}" + (f" [{label.reason}]" if label.reason else ""))


@click.group("label")
def label():
    """Propose, review, correct and show take labels (SESSION/labels.csv).

    Every change is appended to SESSION/labels.log.jsonl with the old and the new row.
    Automatic proposals never replace a confirmed or rejected label.
    """


@label.command("auto")
@click.argument("session", type=click.Path(file_okay=False))
@click.option("--check-truth", is_flag=True,
              help="Measure the labels against simulated truth (takes/NNNN.truth.npz).")
@click.option("--redo", is_flag=True, help="Re-propose automatic labels too (never confirmed or rejected ones).")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON on stdout.")
def auto(session, check_truth, redo, as_json):
    """Propose labels for the unlabeled takes from the hand kinematics."""
    from ..dataset.autolabel import label_session, session_truth_errors
    from ..dataset.labels import LabelStore

    s = _session(session)
    store = LabelStore(s.root)
    n = len(s.take_paths())
    with click.progressbar(length=n, label="Labelling", file=sys.stderr) as bar:
        summary = label_session(s, store, redo=redo, progress=bar.update)
    result = {"session": s.name, **summary}
    if check_truth:
        truth = session_truth_errors(s, store)
        if not truth.get("takes"):
            raise ReachError(f"{s.root}: no takes with both a label and simulated truth "
                             "(takes/NNNN.truth.npz) to check against")
        result["check_truth"] = truth
    if as_json:
        click.echo(json.dumps(result, indent=2))
        return
    click.echo(f"{s.name}: {summary['proposed']} proposed ({summary['review']} marked for "
               f"review), {summary['no_proposal']} without a proposal (marked for review), "
               f"{summary['kept']} kept as they were, {summary['damaged']} damaged, "
               f"{summary['rejected_at_capture']} rejected at capture")
    if check_truth:
        t = result["check_truth"]
        verdict = "PASS" if t["passes"] else "FAIL"
        click.echo(f"against truth on {t['takes']} takes: median goal error "
                   f"{t['median_goal_error_cm']:.2f} cm (limit 3), 95th percentile "
                   f"{t['p95_goal_error_cm']:.2f} cm (limit 8), max {t['max_goal_error_cm']:.2f} cm: "
                   f"{verdict}")
        click.echo(f"  pick median {t['median_pick_error_cm']:.2f} cm, place median "
                   f"{t['median_place_error_cm']:.2f} cm, median frame error "
                   f"{t['median_frame_error']:.1f}, hands right {t['hands_correct']:.1%}, "
                   f"{t['flagged_for_review']} flagged for review")
        if "median_segment_error_frames" in t:
            a, b = t["median_segment_error_frames"]
            click.echo(f"  segment: median onset error {a:.1f} frames, settle error {b:.1f} frames")


@label.command("set")
@click.argument("session", type=click.Path(file_okay=False))
@click.argument("take")
@click.option("--pick-frame", type=int, help="Frame of the grasp (index into the take's frames).")
@click.option("--place-frame", type=int, help="Frame of the release.")
@click.option("--pick", "pick_xyz", help="Pick goal X,Y,Z (metres, camera space).")
@click.option("--place", "place_xyz", help="Place goal X,Y,Z (metres, camera space).")
@click.option("--segment", "segment_text", help="Action segment START:END (frames).")
@click.option("--hands", type=click.Choice(HANDS), help="The hand(s) that carried the object.")
@click.option("--confirm", is_flag=True, help="Confirm the label (the current proposal if nothing else is given).")
@click.option("--reject", "reject_reason", metavar="REASON", help="Reject the take, with the reason.")
@click.option("--note", help="Add a note to the label.")
@click.option("--by", "by", help="Who is labelling (a pseudonym; default $REACH_LABELLER or the login name).")
def set_cmd(session, take, pick_frame, place_frame, pick_xyz, place_xyz, segment_text, hands,
            confirm, reject_reason, note, by):
    """Set, confirm or reject one take's label.

    Frames or goals set here are a person's decision: the label becomes confirmed. From
    frames the goals are measured from the hands; from goals the frames are where the hands
    came nearest them.
    """
    from ..dataset.labels import LabelStore, check_frames, labeller_name, with_changes
    from ..capture.session import normalise_take_id, now_iso

    s = _session(session)
    tid = normalise_take_id(take)
    s.take_path(tid)
    if (pick_frame is None) != (place_frame is None):
        raise click.UsageError("give both --pick-frame and --place-frame")
    if (pick_xyz is None) != (place_xyz is None):
        raise click.UsageError("give both --pick and --place")
    if confirm and reject_reason:
        raise click.UsageError("--confirm and --reject exclude each other")
    store = LabelStore(s.root)
    old = store.get(tid)
    new = old
    by = labeller_name(by)
    segment = _segment(segment_text)
    relabelled = pick_frame is not None or pick_xyz is not None or bool(hands) or bool(segment)
    if relabelled:
        new = _relabel(s, tid, old, pick_frame, place_frame, pick_xyz, place_xyz, segment, hands)
    if reject_reason:
        new = with_changes(new, status="rejected", reason=reject_reason, review=False)
    elif confirm or relabelled:
        if new.pick_frame is None:
            raise ReachError(f"take {tid}: nothing to confirm, give --pick-frame/--place-frame "
                             "or --pick/--place")
        new = with_changes(new, status="confirmed", review=False, reason="")
    if note:
        new = with_changes(new, notes="; ".join(n for n in (new.notes, note) if n))
    if new == old:
        click.echo(f"unchanged: {_describe(old)}")
        return
    new = with_changes(new, labelled_by=by, labelled_at=now_iso())
    if new.status in ("auto", "confirmed"):
        take_ = s.read_take(tid)
        check_frames(new, take_.n_frames)
    store.apply([new], "set", by)
    click.echo(_describe(new))


def _relabel(s, tid, old, pick_frame, place_frame, pick_xyz, place_xyz, segment, hands):
    """The label with a person's frames, goals, segment or hands, the rest measured."""
    from ..dataset.autolabel import frames_from_goals, label_from_frames
    from ..dataset.labels import check_frames, with_changes

    take = s.read_take(tid)
    pick = _vec3(pick_xyz, "--pick") if pick_xyz else None
    place = _vec3(place_xyz, "--place") if place_xyz else None
    hands = hands or old.hands
    if pick_frame is None and pick is not None:
        pick_frame, place_frame, hands = frames_from_goals(take, pick, place, hands)
    if pick_frame is None:
        pick_frame, place_frame = old.pick_frame, old.place_frame
    if pick_frame is None:
        raise ReachError(f"take {tid}: has no frames yet; give --pick-frame/--place-frame or --pick/--place")
    probe = with_changes(old, pick_frame=pick_frame, place_frame=place_frame, segment=segment)
    check_frames(probe, take.n_frames)
    p = label_from_frames(take, pick_frame, place_frame, hands, segment)
    return with_changes(
        old, pick_frame=p.pick_frame, place_frame=p.place_frame,
        pick=pick or tuple(float(v) for v in p.pick),
        place=place or tuple(float(v) for v in p.place),
        segment=p.segment, hands=p.hands, confidence=None)


@label.command("list")
@click.argument("session", type=click.Path(file_okay=False))
@click.option("--status", "status", type=click.Choice(("unlabeled", "auto", "confirmed", "rejected", "review")),
              help="Only takes with this status ('review': marked for review).")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON list on stdout.")
def list_cmd(session, status, as_json):
    """List every take's label."""
    rows = label_rows(session)
    if status == "review":
        rows = [r for r in rows if r["review"] and r["status"] not in ("confirmed", "rejected")]
    elif status:
        rows = [r for r in rows if r["status"] == status]
    if as_json:
        click.echo(json.dumps(rows, indent=2))
        return
    click.echo(f"{'take':6} {'status':9} {'review':6} {'pick':>5} {'place':>5} {'segment':>9} "
               f"{'hands':5} {'conf':>5} {'source':7} pick / place (m)")
    for r in rows:
        seg = "-" if r["segment"] is None else f"{r['segment'][0]}:{r['segment'][1]}"
        conf = "-" if r["confidence"] is None else f"{r['confidence']:.2f}"
        click.echo(f"{r['take']:6} {r['status']:9} {'yes' if r['review'] else '':6} "
                   f"{r['pick_frame'] if r['pick_frame'] is not None else '-':>5} "
                   f"{r['place_frame'] if r['place_frame'] is not None else '-':>5} {seg:>9} "
                   f"{r['hands'] or '-':5} {conf:>5} {r['source']:7} "
                   f"{_fmt_vec(r['pick'])} / {_fmt_vec(r['place'])}"
                   + (f"  [{r['reason']}]" if r["reason"] else ""))


def label_rows(session) -> list[dict]:
    """Every take of the session with its label, as `label list --json` prints them."""
    from ..errors import TakeDamagedError
    from ..capture.takefile import read_metadata
    from ..dataset.labels import Label, LabelStore

    s = _session(session)
    labels = LabelStore(s.root).load()
    rejected = s.info.get("takes_rejected", {})
    rows = []
    for path in s.take_paths():
        tid = path.stem
        try:
            source = read_metadata(path).get("source", "?")
        except TakeDamagedError:
            source = "?"
        d = labels.get(tid, Label(tid)).to_json()
        d["source"] = source
        d["rejected_at_capture"] = rejected.get(tid)
        rows.append(d)
    return rows


@label.command("review")
@click.argument("session", type=click.Path(file_okay=False))
@click.option("--all", "all_", is_flag=True, help="Every unconfirmed take, not only those marked for review.")
@click.option("--previews", type=click.Path(file_okay=False),
              help="Folder for the preview pictures (default SESSION/previews).")
@click.option("--by", "by", help="Who is reviewing (a pseudonym).")
def review(session, all_, previews, by):
    """Work through the takes marked for review: confirm, reject or correct each.

    At the prompt: c (confirm), r (reject, then the reason), P,Q (the right pick and place
    frames; confirms), s (skip), q (quit). Confirmed and rejected takes are done, so a later
    review resumes where this one stopped.
    """
    from ..errors import TakeDamagedError
    from ..capture.session import now_iso
    from ..dataset.labels import Label, LabelStore, labeller_name, with_changes

    s = _session(session)
    store = LabelStore(s.root)
    by = labeller_name(by)
    previews = Path(previews) if previews else s.root / "previews"
    rejected = s.info.get("takes_rejected", {})
    labels = store.load()
    todo = []
    for path in s.take_paths():
        lab = labels.get(path.stem, Label(path.stem))
        if path.stem in rejected or lab.status in ("confirmed", "rejected"):
            continue
        if all_ or lab.review or lab.status == "unlabeled":
            todo.append(path.stem)
    if not todo:
        click.echo("nothing to review")
        return
    done = 0
    for i, tid in enumerate(todo, 1):
        lab = store.get(tid)
        try:
            take = s.read_take(tid)
        except TakeDamagedError as exc:
            click.echo(f"[{i}/{len(todo)}] {tid}: damaged, skipped ({exc})")
            continue
        preview = previews / f"{tid}.png"
        show_take(s, tid, preview, take=take, label=lab)
        click.echo(f"[{i}/{len(todo)}] {_describe(lab)}")
        click.echo(f"  {take.n_frames} frames; preview {preview}")
        while True:
            answer = click.prompt("  c=confirm, r=reject, P,Q=pick and place frames, s=skip, q=quit",
                                  prompt_suffix="> ", default="s", show_default=False).strip().lower()
            if answer in ("q", "quit"):
                click.echo(f"stopped: {done} done, {len(todo) - i + 1} left")
                return
            if answer in ("s", "skip", ""):
                break
            if answer in ("c", "confirm"):
                if lab.pick_frame is None:
                    click.echo("  no proposal to confirm: type the frames as P,Q")
                    continue
                new = with_changes(lab, status="confirmed", review=False, labelled_by=by,
                                   labelled_at=now_iso())
            elif answer in ("r", "reject"):
                reason = click.prompt("  reason").strip()
                if not reason:
                    click.echo("  a rejection needs a reason")
                    continue
                new = with_changes(lab, status="rejected", reason=reason, review=False,
                                   labelled_by=by, labelled_at=now_iso())
            else:
                try:
                    pf, qf = (int(v) for v in answer.replace(" ", "").split(","))
                    new = _relabel(s, tid, lab, pf, qf, None, None, None, None)
                except (ValueError, ReachError) as exc:
                    msg = str(exc) if isinstance(exc, ReachError) else f"not understood: {answer!r}"
                    click.echo(f"  {msg}")
                    continue
                new = with_changes(new, status="confirmed", review=False, reason="",
                                   labelled_by=by, labelled_at=now_iso())
            store.apply([new], "review", by)
            click.echo(f"  -> {_describe(new)}")
            done += 1
            break
    click.echo(f"review finished: {done} decided")


def show_take(s, tid, out, take=None, label=None) -> Path:
    """Draw a take's actor with its label: a strip picture, or an animation by extension."""
    import numpy as np

    from ..dataset.clean import UnusableTake, clean_track, select_actor
    from ..dataset.labels import LabelStore
    from ..dataset.render import ANIMATED, STILL, VIDEO_CODECS, render_animation, render_strip

    take = take if take is not None else s.read_take(tid)
    label = label if label is not None else LabelStore(s.root).get(tid)
    try:
        track = clean_track(take)
        positions, inferred = track.positions, track.inferred
    except UnusableTake:
        joints, states, _, _ = take.track(select_actor(take))
        positions, inferred = joints, states == 1
    goals = (label.pick, label.place)
    highlight = (label.pick_frame, label.place_frame)
    floor = take.floor[np.isfinite(take.floor).all(axis=1)]
    floor_y = None
    if len(floor):
        nx, ny, nz, w = np.median(floor, axis=0)
        root = np.nanmedian(positions[:, 0], axis=0)
        floor_y = float(-(w + nx * root[0] + nz * root[2]) / ny)
    title = f"{s.name} take {tid}: {label.status}"
    out = Path(out)
    ext = out.suffix.lower()
    if ext not in ANIMATED + tuple(VIDEO_CODECS) + STILL:
        raise ReachError(f"{out}: unknown picture format {ext!r} (use "
                         f"{', '.join(STILL + ANIMATED + tuple(VIDEO_CODECS))})")
    if ext in ANIMATED or ext in VIDEO_CODECS:
        fps = 1.0 / float(np.median(np.diff(take.times_s))) if take.n_frames > 1 else 30.0
        render_animation([positions], [goals], out, fps=fps, highlight=[highlight],
                         inferred=[inferred], titles=[title], floor_y=[floor_y])
    else:
        render_strip([positions], [goals], highlight=[highlight], out_png=out,
                     inferred=[inferred], titles=[title], floor_y=[floor_y], columns=10)
    return out


@label.command("show")
@click.argument("session", type=click.Path(file_okay=False))
@click.argument("take")
@click.option("--out", required=True, type=click.Path(dir_okay=False),
              help="FILE.png (frames over time) or .gif/.webp/.mp4/.webm (animation).")
def show(session, take, out):
    """Draw a take as the paper's figures do: front and side views, goals and labelled frames."""
    from ..capture.session import normalise_take_id

    s = _session(session)
    path = show_take(s, normalise_take_id(take), out)
    click.echo(f"wrote {path}")
