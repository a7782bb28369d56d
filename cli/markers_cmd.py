"""`reach markers`: the printable marker sheet for a session's object."""

from __future__ import annotations

from pathlib import Path

import click

from reach.capture.session import Session
from reach.cli.progress import StderrProgress
from reach.core.box import ObjectDescription, session_object
from reach.core.errors import ReachError
from reach.core.fileio import atomic_write_bytes
from reach.label.review import check_not_input
from reach.viz.preview import export_take_video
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

    n, fps = export_take_video(Session.open(session), take, out, StderrProgress())
    click.echo(f"wrote {out}: {n} colour frames at {fps:.1f} fps")
