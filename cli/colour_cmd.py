"""`reach strip-colour`: remove a session's colour video before the session is shared."""

from __future__ import annotations

from pathlib import Path

import click

from reach.capture.colour import own_takes_dir, strip_colour
from reach.capture.session import Session
from reach.core.fileio import to_json


@click.command("strip-colour")
@click.argument("session_dir", metavar="SESSION", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--yes", is_flag=True, help="Remove without asking.")
@click.option("--json", "as_json", is_flag=True, help="What was removed and kept, as JSON on stdout.")
@click.option("--force", is_flag=True,
              help="Exit 0 even when files that may hold colour are left (they are still listed, never removed).")
def strip_colour_cmd(session_dir, yes, as_json, force):
    """Remove SESSION's colour streams (takes/NNNN.colour.arrows and their sidecars).

    Only files proven to be colour streams of this session's takes are removed; anything else
    is kept and named: colour streams it cannot match to a take, copies of them, and videos or
    pictures in the session (export-video, label show). Those make the exit status 3 (the
    session may still show the person) unless --force. Skeleton takes, labels.csv and the
    marker goals already measured into it stay; session.json records what is removed, each
    take before its colour is removed.
    """

    session = Session.open(session_dir)
    takes_dir = own_takes_dir(session)  # never through a linked takes/ into another session
    found = sorted(takes_dir.glob("*.colour.arrows")) if takes_dir.is_dir() else []
    if found and not yes:
        click.confirm(f"Remove {len(found)} colour stream(s) from {session_dir}? The video cannot be "
                      "recovered", abort=True, err=True)
    result = strip_colour(session)
    if not found and not result["removed"]:
        click.echo(f"{session_dir}: no colour streams to remove", err=True)
    for k in result["kept"]:
        click.echo(f"  kept {k['file']}: {k['reason']}", err=True)
    if found or result["removed"]:
        click.echo(f"Removed the colour of {len(result['removed'])} take(s) from {session_dir} "
                   f"({len(result['kept'])} file(s) kept); labels and marker goals untouched.", err=True)
    if as_json:
        click.echo(to_json(result, what="strip-colour"))
    if result["kept"] and not force:
        click.echo(f"{len(result['kept'])} file(s) that may hold colour are left in {session_dir} (listed "
                   "above); remove them by hand, or pass --force to accept them", err=True)
        raise SystemExit(3)
