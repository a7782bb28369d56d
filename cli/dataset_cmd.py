"""`reach build-dataset`: labelled sessions -> a dataset folder."""

from __future__ import annotations

import click

from reach.cli.exits import exit_code
from reach.cli.progress import StderrProgress, collect_warnings
from reach.core.fileio import to_json
from reach.dataset.build import BuildOptions, check_session_numbers
from reach.dataset.build import build_dataset as build


@click.command("build-dataset")
@click.argument("sessions", nargs=-1, required=True, type=click.Path(file_okay=False))
@click.option("--out", required=True, type=click.Path(file_okay=False),
              help="Dataset folder, outside every input session. An existing one is replaced "
                   "only if it is provably an earlier build (its manifest lists every file in "
                   "it with matching hashes, nothing else is there).")
@click.option("--frames", default=32, show_default=True, type=int,
              help="Frames per take after resampling (a multiple of 8). Lowered, with a "
                   "warning, to what the longest action segment holds (at most 1024).")
@click.option("--val-fraction", default=0.1, show_default=True, type=float,
              help="Fraction of takes held out for validation (split by take).")
@click.option("--test-fraction", default=0.1, show_default=True, type=float,
              help="Fraction of takes held out for the final test figures of `reach evaluate` "
                   "(split by take; never trained or tuned on).")
@click.option("--seed", default=0, show_default=True, type=int, help="Seed of the split.")
@click.option("--strict", is_flag=True, help="Write nothing (exit 1) if any take is left out.")
@click.option("--mirror", is_flag=True, help="Add each take's left-right mirror image.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary on stdout.")
@click.pass_context
def build_dataset(ctx, sessions, out, frames, val_fraction, test_fraction, seed, strict, mirror, as_json):
    """Clean, trim, resample and convert the labelled takes of SESSION... into a dataset.

    Exit 0 when every take was used, 3 when some were left out (listed on stderr), 1 when
    nothing usable remains or --strict is given and any take was left out (nothing written).
    A build killed part-way is mended by the next one, which says what it restored or removed.
    """

    options = BuildOptions(frames=frames, val_fraction=val_fraction, test_fraction=test_fraction,
                           seed=seed, strict=strict, mirror=mirror)
    options.check()
    for p in sessions:  # before Session.open, so the message names the field
        check_session_numbers(p)
    # The bar opens when the takes are read, so an input or --out refused before is the only line.
    with StderrProgress() as bar, collect_warnings() as warnings:
        result = build(sessions, out, options, progress=bar)
    for lo in result.left_out:
        click.echo(f"left out: {lo['session']}/{lo['take']}: {lo['reason']}", err=True)
    code = exit_code(result.outcome)
    summary = {"out": str(result.out) if result.out else None, "exit_code": code,
               "used": len(result.used), "left_out": result.left_out}
    if result.manifest:
        summary["splits"] = result.manifest["splits"]
        summary["sha256"] = result.manifest["outputs"]
    if as_json:
        summary["warnings"] = warnings
        click.echo(to_json(summary, indent=2, what="build-dataset --json summary"))
    elif result.out is None:
        click.echo(f"Error: {result.message}", err=True)
    else:
        m = result.manifest
        click.echo(f"wrote {result.out}: {len(result.used)} takes used "
                   f"(train {m['splits']['train']}, val {m['splits']['val']}, test {m['splits']['test']}"
                   f"{', with mirror images' if mirror else ''}), {len(result.left_out)} left out")
    ctx.exit(code)
