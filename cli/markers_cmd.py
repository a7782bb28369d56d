"""`reach markers`: the printable marker sheet for a session's object."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from reach.capture.session import Session, normalise_take_id
from reach.cli.progress import Progress
from reach.core.box import ObjectDescription, session_object
from reach.core.errors import ReachError
from reach.core.fileio import atomic_write_bytes
from reach.core.skeleton import KINECT_FPS
from reach.label.marker_goals import open_colour
from reach.label.review import check_not_input, session_inputs
from reach.label.store import LabelStore
from reach.viz.overlay import VIDEO_CODECS, take_overlay_frames, write_video
from reach.viz.preview import take_positions
from reach.viz.sheet import sheet_pdf, sheet_png


@click.group("markers")
def markers():
    """The object's ArUco markers (DICT_4X4_50): print them at true size."""


@markers.command("sheet")
@click.option("--out", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="sheet.png (every marker on one picture) or sheet.pdf (a page per marker).")
@click.option("--session", "session_dir", type=click.Path(file_okay=False),
              help="Use this session's object description (session.json `object`); default: "
                   "the 20 cm box with 15 cm markers.")
@click.option("--dpi", type=click.IntRange(72, 1200), default=300, show_default=True,
              help="Printer resolution the pixels are laid out for (stated on the sheet).")
def sheet(out, session_dir, dpi):
    """Print the markers at true size, with a 10 cm ruler to check the printer's scale.

    Print at 100 % ("actual size", never "fit to page"), measure the ruler, cut along the
    grey line and stick each marker centred on the face the sheet names, its top edge the
    way the sheet says.
    """

    ext = out.suffix.lower()
    if ext not in (".png", ".pdf"):
        raise ReachError(f"{out}: a marker sheet is .png or .pdf, not {ext or 'no extension'!r}")
    obj = ObjectDescription()
    if session_dir is not None:

        s = Session.open(session_dir)
        check_not_input(out, [s.root / "session.json"], "--out file")
        obj = session_object(s)
    data = sheet_png(obj, dpi) if ext == ".png" else sheet_pdf(obj, dpi)
    atomic_write_bytes(out, data)
    click.echo(f"wrote {out}: {len(obj.markers)} marker(s), {obj.marker_size * 100:g} cm, "
               f"{dpi} DPI; print at 100 % and check the ruler measures 10 cm")


@click.command("export-video")
@click.argument("session", type=click.Path(file_okay=False))
@click.argument("take")
@click.option("--out", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="F.mp4 (or .avi): the take's colour video with the overlay.")
def export_video(session, take, out):
    """Write a take's colour video with the skeleton, the detected box and the goals drawn
    over it (pick magenta, place cyan; discs the hand goals, squares the markers')."""

    if out.suffix.lower() not in VIDEO_CODECS:
        raise ReachError(f"{out}: a video is {' or '.join(VIDEO_CODECS)}, not {out.suffix or 'no extension'!r}")
    s = Session.open(session)
    tid = normalise_take_id(take)
    path = s.take_path(tid)
    check_not_input(out, session_inputs(s, tid), "--out file")
    stream = open_colour(tid, path)
    check_not_input(out, [stream.path], "--out file")
    take_ = s.read_take(tid)
    positions, _ = take_positions(take_)
    label = LabelStore(s.root).get(tid)
    steps = np.diff(stream.times_s) if stream.n_frames > 1 else np.zeros(0)
    fps = 1.0 / float(np.median(steps)) if len(steps) and np.median(steps) > 0 else KINECT_FPS
    frames = take_overlay_frames(stream, positions, take_.timestamps, label, session_object(s),
                                 f"take {tid} colour", warn=lambda line: click.echo(f"warning: {line}", err=True))
    with Progress(stream.n_frames, "Exporting", "frames") as bar:
        def counted():
            for frame in frames:
                yield frame
                bar.update(1)
        n = write_video(out, counted(), fps)
    click.echo(f"wrote {out}: {n} colour frames at {fps:.1f} fps")
