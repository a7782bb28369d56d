"""`reach label`: propose, correct, review, list and show take labels (SESSION/labels.csv)."""

from __future__ import annotations

from pathlib import Path

import click

from reach.capture.session import Session, normalise_take_id
from reach.cli.exits import exit_code
from reach.cli.progress import StderrProgress, collect_warnings
from reach.core.errors import ReachError, TakeDamagedError
from reach.core.fileio import to_json
from reach.core.outcome import Outcome
from reach.core.skeleton import HANDS
from reach.label.decide import BadChange, Change, decide
from reach.label.propose import propose_labels
from reach.label.review import check_not_input, label_rows, review_queue, session_inputs
from reach.label.store import LabelStore, StaleLabel, labeller_name
from reach.label.truth import session_marker_truth_errors, session_truth_errors
from reach.viz.preview import draw_take, show_take


def _session(path):
    return Session.open(path)


def _vec3(text: str | None, name: str):
    if text is None:
        return None
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) != 3:
        raise click.BadParameter(f"expected X,Y,Z in metres, got {text!r}", param_hint=name)
    return tuple(vals)


# The option of `label set` that gives each field of a label change, for its refusals.
SET_OPTIONS = {"status": "--confirm/--reject", "reason": "--reject", "pick_frame": "--pick-frame",
               "place_frame": "--place-frame", "pick": "--pick", "place": "--place",
               "segment": "--segment", "hands": "--hands", "add_note": "--note"}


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
@click.option("--goals", type=click.Choice(("markers", "hands", "both")),
              help="Where goals come from: the hands, the object's markers in the colour "
                   "stream, or both (hand goals kept, markers as the check; default both "
                   "when the session has colour, else hands).")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON on stdout.")
@click.pass_context
def auto(ctx, session, check_truth, redo, goals, as_json):
    """Propose labels for the unlabeled takes from the hand kinematics (and the markers).

    The labels keep the hand goals the dataset uses; markers seen on the object add its
    measured resting places (marker_goals), and a take where the two disagree by more than
    the box's half-diagonal plus 3 cm, or whose object was not seen at rest, is marked for
    review. A take without usable colour keeps its hand goals, with a warning.

    Exit 0 when every take could be read, 3 when some were damaged: they are left
    unlabelled, with the reason in `reach label list`.
    """

    s = _session(session)
    with StderrProgress() as bar, collect_warnings() as warnings:
        result = propose_labels(s, goals=goals, redo=redo, progress=bar)
    result["warnings"] = warnings  # shown on stderr as they arose; listed again in the --json summary
    summary = result
    store = LabelStore(s.root)
    if check_truth:
        truth = session_truth_errors(s, store)
        if not truth.get("takes"):
            raise ReachError(f"{s.root}: no takes with both a label and simulated truth "
                             "(takes/NNNN.truth.npz) to check against")
        result["check_truth"] = truth
        # Marker goals are checked only where some label holds them: a skeleton-only session has
        # none to find, and "found in 0 %" would read as a failure of the markers.
        measured = any(lab.marker_pick is not None for lab in store.load().values())
        markers = session_marker_truth_errors(s, store) if measured else {}
        if markers.get("takes"):
            result["check_truth_markers"] = markers
    # A damaged take is left out, not fatal: the others are labelled, and the exit status
    # says some were left out, as build-dataset's does.
    code = exit_code(Outcome.PARTIAL if summary["damaged"] else Outcome.COMPLETE)
    if summary["damaged"]:
        click.echo(f"left out: {summary['damaged']} damaged take(s), unlabelled; the reasons are "
                   f"in `reach label list {s.root}`", err=True)
    if as_json:
        click.echo(to_json(result, indent=2, what="label auto summary"))
        ctx.exit(code)
    click.echo(f"{s.name}: {summary['proposed']} proposed ({summary['review']} marked for "
               f"review), {summary['no_proposal']} without a proposal (marked for review), "
               f"{summary['kept']} kept as they were, {summary['damaged']} damaged, "
               f"{summary['rejected_at_capture']} rejected at capture")
    if check_truth:
        t = result["check_truth"]
        verdict = "PASS" if t["passes"] else "FAIL"
        click.echo(f"against truth on {t['takes']} takes: median goal error "
                   f"{t['median_goal_error_cm']:.2f} cm (limit {t['limits_cm']['median']:g}), 95th percentile "
                   f"{t['p95_goal_error_cm']:.2f} cm (limit {t['limits_cm']['p95']:g}), "
                   f"max {t['max_goal_error_cm']:.2f} cm: "
                   f"{verdict}")
        click.echo(f"  pick median {t['median_pick_error_cm']:.2f} cm, place median "
                   f"{t['median_place_error_cm']:.2f} cm, median frame error "
                   f"{t['median_frame_error']:.1f}, hands right {t['hands_correct']:.1%}, "
                   f"{t['flagged_for_review']} flagged for review")
        if "median_segment_error_frames" in t:
            a, b = t["median_segment_error_frames"]
            click.echo(f"  segment: median onset error {a:.1f} frames, settle error {b:.1f} frames")
        m = result.get("check_truth_markers")
        if m:
            verdict = "PASS" if m.get("passes") else "FAIL"
            figures = (f"median {m['median_cm']:.2f} cm (limit 1), 95th percentile "
                       f"{m['p95_cm']:.2f} cm (limit 2.5), " if "median_cm" in m else "")
            click.echo(f"markers against the object's true resting places (object_pick, "
                       f"object_place) on {m['takes']} takes: {figures}found in "
                       f"{m['found_fraction']:.1%} (limit 98 %): {verdict}")
    ctx.exit(code)


@label.command("set")
@click.argument("session", type=click.Path(file_okay=False))
@click.argument("take")
@click.option("--pick-frame", type=int, help="Frame of the grasp (index into the take's frames).")
@click.option("--place-frame", type=int, help="Frame of the release.")
@click.option("--pick", "pick_xyz", help="Pick goal X,Y,Z (metres, camera space).")
@click.option("--place", "place_xyz", help="Place goal X,Y,Z (metres, camera space).")
@click.option("--segment", "segment_text", help="Action segment START:END (frames).")
@click.option("--hands", metavar="|".join(HANDS), help="The hand(s) that carried the object: left, right or both.")
@click.option("--confirm", is_flag=True, help="Confirm the label (the current proposal if nothing else is given).")
@click.option("--reject", "reject_reason", metavar="REASON", help="Reject the take, with the reason (one line).")
@click.option("--note", help="Add a note to the label (one line).")
@click.option("--by", "by", help="Who is labelling (a pseudonym; default $REACH_LABELLER or the login name).")
@click.option("--expect-version", type=click.IntRange(min=0),
              help="Refuse the change unless the label is still at this version (as `label list "
                   "--json` showed it): nobody changed it meanwhile.")
def set_cmd(session, take, pick_frame, place_frame, pick_xyz, place_xyz, segment_text, hands,
            confirm, reject_reason, note, by, expect_version):
    """Set, confirm or reject one take's label.

    Frames or goals set here are a person's decision: the label becomes confirmed. From
    frames the goals are measured from the hands; from goals the frames are where the hands
    came nearest them. The change is refused, not merged, when someone else changed the label
    since it was read here (or since --expect-version).
    """

    s = _session(session)
    tid = normalise_take_id(take)
    s.take_path(tid)
    if confirm and reject_reason is not None:
        raise click.UsageError("--confirm and --reject exclude each other")
    change = Change(status="rejected" if reject_reason is not None else ("confirmed" if confirm else None),
                    reason=reject_reason, pick_frame=pick_frame, place_frame=place_frame,
                    pick=_vec3(pick_xyz, "--pick"), place=_vec3(place_xyz, "--place"),
                    segment=_segment(segment_text), hands=hands, add_note=note)
    store = LabelStore(s.root)
    try:
        decided = decide(store, tid, change, labeller_name(by), expect_version, action="set")
    except BadChange as exc:
        raise ReachError(f"{SET_OPTIONS[exc.field]}: {exc}" if exc.field in SET_OPTIONS else str(exc)) from None
    click.echo(_describe(decided.label) if decided.changed else f"unchanged: {_describe(decided.label)}")


@label.command("list")
@click.argument("session", type=click.Path(file_okay=False))
@click.option("--status", "status", type=click.Choice(("unlabeled", "auto", "confirmed", "rejected", "review")),
              help="Only takes with this status ('review': marked for review).")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON list on stdout.")
def list_cmd(session, status, as_json):
    """List every take's label (with its version, which `label set --expect-version` takes)."""

    s = _session(session)
    store = LabelStore(s.root)
    rows = label_rows(s, store)
    if status == "review":
        rows = [r for r in rows if r["review"] and r["status"] not in ("confirmed", "rejected")]
    elif status:
        rows = [r for r in rows if r["status"] == status]
    if as_json:
        click.echo(to_json(rows, indent=2, what="label list"))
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

    s = _session(session)
    store = LabelStore(s.root)
    by = labeller_name(by)
    previews = Path(previews) if previews else s.root / "previews"
    inputs = session_inputs(s)
    todo = review_queue(s, store.load(), everything=all_)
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
        preview = check_not_input(previews / f"{tid}.png", inputs, "--previews folder")
        draw_take(take, lab, preview, f"{s.name} take {tid}: {lab.status}")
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
                change = Change(status="confirmed")
            elif answer in ("r", "reject"):
                change = Change(status="rejected", reason=click.prompt("  reason"))
            else:
                try:
                    pf, qf = (int(v) for v in answer.replace(" ", "").split(","))
                except ValueError:
                    click.echo(f"  not understood: {answer!r}")
                    continue
                change = Change(pick_frame=pf, place_frame=qf)
            try:
                decided = decide(store, tid, change, by, lab.version, action="review")
            except StaleLabel as exc:
                click.echo(f"  not saved: {exc}")
                break
            except ReachError as exc:
                click.echo(f"  {exc}")
                continue
            click.echo(f"  -> {_describe(decided.label)}")
            done += 1
            break
    click.echo(f"review finished: {done} decided")


@label.command("show")
@click.argument("session", type=click.Path(file_okay=False))
@click.argument("take")
@click.option("--out", required=True, type=click.Path(dir_okay=False),
              help="FILE.png (frames over time) or .gif/.webp/.mp4/.webm (animation).")
def show(session, take, out):
    """Draw a take as the paper's figures do: front and side views, goals and labelled frames;
    a picture of a take with colour gains the colour frames at the pick and place below, with
    the skeleton, the detected box and the goals drawn over them."""

    path, with_colour = show_take(_session(session), take, out)
    click.echo(f"wrote {path}" + (" (with the colour frames at the pick and place)" if with_colour else ""))
