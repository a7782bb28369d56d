"""Commands of the capture stage: protocol, capture, import, info."""

from __future__ import annotations

import math
import sys
import threading
from pathlib import Path

import click

from reach.capture.colour import colour_quality
from reach.capture.importer import import_parsed, parse_files
from reach.capture.operator import Operator, RecordOptions
from reach.capture.protocol import WORKSPACE, check_colour_view, make_protocol, read_protocol, write_protocol
from reach.capture.quality import public, session_quality, take_quality
from reach.capture.replay import replay_inside
from reach.capture.session import Session, verify_failures
from reach.capture.sources import KINDS as SOURCE_KINDS
from reach.capture.sources import LIVE_KINDS, ColourConsentError, colour_wanted, make_source
from reach.capture.takefile import read_take
from reach.capture.truth import truth_goals
from reach.cli.progress import StderrProgress
from reach.core.box import session_object
from reach.core.errors import ReachError
from reach.core.fileio import to_json
from reach.core.frames import TakePlan
from reach.markers.detect import detect_markers


def _err(msg: str) -> None:
    click.echo(msg, err=True)


def _parse_grid(value):
    if value is None:
        return None
    try:
        parts = tuple(int(v) for v in value.split(","))
    except ValueError:
        raise click.BadParameter("expected NX,NY,NZ, e.g. 3,2,2") from None
    if len(parts) != 3 or min(parts) < 1:
        raise click.BadParameter("expected three positive counts NX,NY,NZ")
    return parts


@click.group()
def protocol():
    """Make protocols: CSV files of planned pick and place goals (camera space, metres)."""


@protocol.command("make")
@click.argument("out", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--takes", "n", type=click.IntRange(min=1), required=True, help="Number of goal pairs.")
@click.option("--grid", default=None, metavar="NX,NY,NZ",
              help="Draw pick and place cells from a 3-D grid over the workspace, every pair of "
                   "cells in turn (default: a Latin hypercube over the 6-D space of pairs).")
@click.option("--seed", default=0, show_default=True, type=int)
def make_cmd(out, n, grid, seed):
    """Write a protocol of N planned goal pairs sampling the 2x3-D pick/place space."""

    plans = make_protocol(n, seed=seed, grid=_parse_grid(grid))
    write_protocol(out, plans)
    ws = ", ".join(f"{a} {lo:+.2f}..{hi:+.2f}" for a, (lo, hi) in WORKSPACE.items())
    _err(f"Wrote {len(plans)} goal pairs to {out} (workspace, camera space metres: {ws})")


def _parse_speed(value: str):
    """The playback rate, None for 'max'. NaN is refused here: it would reach the pacing's
    sleep as a bare ValueError after the session was already created."""
    if value == "max":
        return None
    try:
        speed = float(value)
    except ValueError:
        raise click.BadParameter("expected a number or 'max'", param_hint="--speed") from None
    if not math.isfinite(speed):
        raise click.BadParameter(f"must be a finite number (or 'max'), not {value!r}", param_hint="--speed")
    if speed <= 0:
        raise click.BadParameter("must be positive", param_hint="--speed")
    return speed


@click.command()
@click.argument("session_dir", metavar="SESSION", type=click.Path(file_okay=False, path_type=Path))
@click.option("--source", "kind", type=click.Choice(SOURCE_KINDS), required=True)
@click.option("--protocol", "protocol_file", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="Planned goal pairs (reach protocol make).")
@click.option("--takes", "n_takes", type=click.IntRange(min=1),
              help="Number of takes (default: the whole protocol or replay, else 10).")
@click.option("--from", "from_spec", help="Replay source: a take file, a session, or SESSION/TAKE.")
@click.option("--speed", default="1", show_default=True,
              help="Playback rate for sim and replay: 1 is real time, 'max' as fast as possible.")
@click.option("--seed", default=0, show_default=True, type=int, help="Seed of the simulated actor.")
@click.option("--subject", default=None, help="Subject pseudonym (new sessions).")
@click.option("--operator", default=None, help="Operator name (new sessions).")
@click.option("--consent/--no-consent", default=None,
              help="Whether the subject's consent is recorded (new sessions).")
@click.option("--consent-ref", default=None, help="Reference of the signed consent form.")
@click.option("--duration", type=click.FloatRange(min=0.1), default=None,
              help="Stop each take after this many seconds (else Enter stops it; sim and replay end by themselves).")
@click.option("--yes", is_flag=True, help="No prompts: record every take in turn (sim and replay).")
@click.option("--colour/--no-colour", default=None,
              help="Store colour video beside the skeleton (default: on for kinect2 and azure, and "
                   "for replayed takes that have it; off for sim, whose drawing costs milliseconds a frame).")
@click.option("--colour-size", default=None, metavar="WxH",
              help="Size colour frames are stored at (default 1280x720; markers are detected on the full frame).")
@click.option("--video-consent", default=None, metavar="REF",
              help="Reference of the subject's signed consent to colour video (recorded in session.json).")
def capture(session_dir, kind, protocol_file, n_takes, from_spec, speed, seed, subject, operator,
            consent, consent_ref, duration, yes, colour, colour_size, video_consent):
    """Record takes into SESSION, guided take by take through the planned goals.

    Each take is streamed to disk while it is recorded, so a crash loses at most the last
    quarter second. Ctrl-C ends the current take cleanly; a second Ctrl-C aborts.

    Colour video shows the subject, so it needs their video consent (--video-consent, once
    per session). Asked for with --colour, it is refused without one; on by default (a live
    sensor, a replay of takes with colour), the takes are recorded without colour and a line
    says so.
    """

    # Every option is checked before anything touches the disk: a refused option mix
    # leaves no new session behind.
    speed_v = _parse_speed(speed)
    if yes and kind in LIVE_KINDS and duration is None:
        raise click.UsageError("--yes with a live sensor needs --duration to end each take")
    if kind == "replay" and not from_spec:
        raise click.UsageError("--source replay needs --from TAKE_OR_SESSION")
    if kind != "replay" and from_spec:
        raise click.UsageError(f"--from applies to --source replay only, not --source {kind}")
    if kind == "replay" and protocol_file is not None:
        raise click.UsageError("--protocol does not apply to replay: the replayed takes carry their goals")
    size = _parse_size(colour_size)
    try:
        record_colour = colour_wanted(session_dir, kind, colour, video_consent)
    except ColourConsentError as exc:
        raise click.UsageError(str(exc)) from None
    plans = read_protocol(protocol_file) if protocol_file is not None else None
    source = make_source(kind, seed, from_spec, colour=record_colour)
    # Markers are found on the full-resolution frame while recording (in the colour worker,
    # off the skeleton path), so that goals from markers keep the accuracy they need.
    detector = detect_markers if record_colour else None
    if kind == "replay":
        inside = replay_inside(source.paths, session_dir)
        if inside is not None:
            raise click.UsageError(f"--from {inside} lies inside {session_dir}: replay into another session")
        plans = source.plans()
    session = Session.create_or_open(
        session_dir, subject=subject, operator=operator, consent=bool(consent),
        consent_reference=consent_ref, consent_video=video_consent, sensor_kind=kind,
        protocol=str(protocol_file) if protocol_file else None)
    if video_consent is not None:
        session.record_video_consent(video_consent)
    if plans is None:
        start = int(session.next_take_id())
        plans = [TakePlan(start + i) for i in range(n_takes or 10)]
    elif n_takes is not None:
        plans = plans[:n_takes]
    if record_colour and protocol_file is not None:
        _warn_unseen_goals(plans, source, session, protocol_file)

    operator = Operator(session, source, plans,
                        RecordOptions(speed=speed_v, duration_s=duration, colour=record_colour,
                                      colour_size=size, detector=detector),
                        prompt=None if yes else TerminalPrompt(), progress=StderrProgress(),
                        live=kind in LIVE_KINDS)
    with operator.sigint():
        run = operator.run()
    if run.aborted:
        raise click.exceptions.Exit(130)
    _err(f"Recorded {len(run.recorded)} take(s) into {session_dir} ({run.complete} complete).")


class TerminalPrompt:
    """The operator's answers from the terminal (stdin, prompts on stderr)."""

    def ask(self, question: str) -> str:
        return click.prompt(question, default="", show_default=False, err=True)

    def watch_stop(self, stop) -> None:
        def wait():
            try:
                sys.stdin.readline()
            finally:
                stop.stop.set()
        threading.Thread(target=wait, daemon=True).start()


def _parse_size(value):
    """--colour-size WxH as (width, height), or None for the default."""
    if value is None:
        return None
    try:
        w, h = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter("expected WIDTHxHEIGHT, e.g. 1280x720", param_hint="--colour-size") from None
    if not (16 <= w <= 7680 and 16 <= h <= 4320):
        raise click.BadParameter("width and height must be 16-7680 and 16-4320 pixels", param_hint="--colour-size")
    return w, h


def _warn_unseen_goals(plans, source, session, protocol_file) -> None:
    """A warning line per planned goal where the held box would not lie wholly in the colour
    camera's frame: markers cannot measure it, and the take keeps its hand goals."""

    camera = source.colour_camera() if hasattr(source, "colour_camera") else None
    if camera is None:
        return
    try:
        obj = session_object(session)
    except ReachError as exc:
        _err(f"warning: planned goals not checked against the colour camera's view: {exc}")
        return
    check_colour_view(plans, camera, obj, protocol_file)


@click.command("import")
@click.argument("session_dir", metavar="SESSION", type=click.Path(file_okay=False, path_type=Path))
@click.argument("files", nargs=-1, required=True, type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--format", "fmt", type=click.Choice(["ntu", "kinectreader"]), required=True)
@click.option("--subject", default=None, help="Subject pseudonym (new sessions).")
@click.option("--json", "as_json", is_flag=True, help="Print the imported takes as JSON on stdout.")
def import_cmd(session_dir, files, fmt, subject, as_json):
    """Import NTU RGB+D .skeleton or KinectReader CSV recordings into SESSION, one take each.

    Every file is checked first: if any is malformed, nothing is imported.
    """

    # Every file is read and checked before the session is created: a refused import leaves
    # no new, empty session behind.
    parsed = parse_files([Path(f) for f in files], fmt, session_dir)
    session = Session.create_or_open(session_dir, subject=subject, sensor_kind=f"import:{fmt}")
    results = import_parsed(session, parsed, fmt)
    if as_json:
        click.echo(to_json(results, what="import results"))
    else:
        for r in results:
            _err(f"  {r['file']} -> take {r['take']}: {r['frames']} frames, {r['bodies']} bodies")
        _err(f"Imported {len(results)} file(s) into {session_dir}.")


@click.command()
@click.argument("session_dir", metavar="SESSION", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output on stdout.")
@click.option("--quality", is_flag=True, help="Tracking quality of each take and of the session.")
@click.option("--verify", is_flag=True,
              help="Exit 3 if any take fails its check (unreadable, or bytes that no longer "
                   "match the sha256 its sidecar recorded), naming each on stderr.")
def info(session_dir, as_json, quality, verify):
    """List SESSION's takes: frames, duration, bodies, status, source.

    Every take is read whole and hashed as it is listed, so a damaged or changed take
    shows as damaged with its reason; --verify turns any such take into exit status 3.
    """

    session = Session.open(session_dir)
    entries = session.entries(verify=True)
    failed = verify_failures(entries)
    if quality:
        _info_quality(session, entries, as_json)
        return _verify_exit(verify, entries, failed)
    takes = []
    for e in entries:
        takes.append({
            "id": e.take_id, "frames": e.frames, "duration_s": e.duration_s, "bodies": e.bodies,
            "status": e.status, "source": e.source, "planned": e.metadata.get("planned"),
            "truth": truth_goals(session.truth_path(e.take_id)),
            **({"error": e.error} if e.error else {}),
            **({"notes": e.notes} if e.notes else {}),
        })
    if as_json:
        doc = {"session": session.name, "takes": takes}
        if verify:
            doc["verify"] = {"checked": len(entries), "failed": [e.take_id for e in failed]}
        click.echo(to_json(doc, what="info"))
        return _verify_exit(verify, entries, failed)
    meta = session.info
    click.echo(f"session {session.name}: subject {meta.get('subject')}, "
               f"created {meta.get('created')}, {len(takes)} take(s)")
    for t in takes:
        line = (f"{t['id']}  {t['frames']:5d} frames  {t['duration_s']:6.2f} s  "
                f"{t['bodies']} bod{'y' if t['bodies'] == 1 else 'ies'}  {t['status']:<9}  {t['source']}")
        if t.get("error"):
            line += f"  ({t['error']})"
        if t.get("notes"):
            line += "  [" + "; ".join(t["notes"]) + "]"
        click.echo(line)
    return _verify_exit(verify, entries, failed)


def _verify_exit(verify, entries, failed):
    """With --verify: one stderr line per failed take and a summary; exit 3 if any failed."""
    if not verify:
        return None
    for e in failed:
        _err(f"verify: take {e.take_id} failed: {e.error}")
    unchecked = sum(1 for e in entries if e.status == "recovered" and e not in failed)
    _err(f"verify: {len(entries) - len(failed) - unchecked} of {len(entries)} take(s) intact"
         + (f", {unchecked} recovered without a sidecar (nothing to check against)" if unchecked else ""))
    if failed:
        raise click.exceptions.Exit(3)
    return None


def _info_quality(session, entries, as_json):

    per_take = []
    for e in entries:
        if e.status == "damaged":
            continue
        take = read_take(e.path)
        q = take_quality(take)
        q["status"] = e.status
        q["colour"] = colour_quality(take)
        per_take.append(q)
    summary = session_quality(per_take)
    coloured = [q["colour"] for q in per_take if q["colour"] and "frames" in q["colour"]]
    summary["colour"] = {"takes": len(coloured), "frames": sum(c["frames"] for c in coloured),
                         "drops": sum(c["drops"] or 0 for c in coloured)}
    if as_json:
        click.echo(to_json({"session": {"name": session.name, **summary},
                            "takes": [public(q) for q in per_take]}, what="quality"))
        return
    groups = list(summary["jitter_mm"])
    click.echo("take   frames  " + "  ".join(f"{g:>10}" for g in groups)
               + "  inferred  gaps>50ms  bodies>1  implausible")
    for q in per_take + [dict(summary, id="session")]:
        jit = "  ".join(f"{q['jitter_mm'][g]:10.2f}" if q["jitter_mm"][g] is not None else f"{'-':>10}"
                        for g in groups)
        click.echo(f"{q['id']:<7}{q['frames']:6d}  {jit}  {q['inferred_fraction']*100:7.2f}%"
                   f"  {q['gaps_over_50ms']:9d}  {q['multi_body_frames']:8d}  {q['implausible_samples']:11d}")
    click.echo("jitter in mm (RMS distance from a centred 5-frame moving average, median over each group's joints)")
    click.echo("implausible: joint samples reported where no body can be (behind the sensor, beyond 10 m), "
               "left out like missing ones")
    cv = summary["bone_length_cv"]
    if cv:
        worst = sorted(cv.items(), key=lambda kv: -kv[1])[:3]
        click.echo("bone-length variation (CV), largest: " + ", ".join(f"{b} {v*100:.1f}%" for b, v in worst))
    _echo_colour_quality(per_take, summary["colour"])


def _echo_colour_quality(per_take, total):
    """Colour lines of `info --quality`: per take with colour, then the session's total."""
    if not any(q["colour"] for q in per_take):
        click.echo("colour: no take has colour video")
        return
    for q in per_take:
        c = q["colour"]
        if not c:
            continue
        if "error" in c:
            click.echo(f"colour {q['id']}: damaged ({c['error']})")
            continue
        drops = "unknown (no sidecar)" if c["drops"] is None else str(c["drops"])
        offset = "-" if c["offset_s"] is None else f"{c['offset_s'] * 1000:+.1f} ms"
        click.echo(f"colour {q['id']}: {c['frames']} frames, {drops} dropped, {c['status']}, "
                   f"colour - skeleton timestamp offset {offset}")
    click.echo(f"colour: {total['frames']} frames in {total['takes']} take(s), {total['drops']} dropped")
