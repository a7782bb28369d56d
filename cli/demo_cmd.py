"""`reach demo`: the main job, end to end, on the bundled default (a simulated lab session)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from reach.cli.progress import StderrProgress
from reach.demo import DemoOptions, run_demo


@click.command()
@click.option("--out", "out", type=click.Path(file_okay=False, path_type=Path), default=Path("reach-demo"),
              show_default=True, help="Folder for the session, dataset, run, evaluation and samples.")
@click.option("--takes", type=click.IntRange(min=20), default=600, show_default=True,
              help="Simulated takes to capture (the paper captured 600).")
@click.option("--minutes", type=click.FloatRange(min=0.05), default=11.0, show_default=True,
              help="Training time budget in minutes (training also ends at the fast preset's "
                   "iterations, 7 to 10 minutes on 2 cores); the other stages add about 15 s.")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON alone on stdout.")
def demo(out, takes, minutes, seed, as_json):
    """Capture a simulated lab session, label it automatically, build the dataset, train the
    fast preset, evaluate it and render samples, printing where each result is.

    A demo stopped part-way continues where it was when run again with the same --out.
    Every figure is measured on data from reach's own simulated actor, not on people.
    """

    with StderrProgress() as bars:
        summary = run_demo(out, DemoOptions(takes=takes, minutes=minutes, seed=seed), progress=bars)
    h = summary["headline"]
    lines = [
        "",
        f"reach demo finished in {summary['seconds'] / 60:.1f} min (simulated data: reach's own actor, not people)",
        f"  session     {summary['paths']['session']}",
        f"  dataset     {summary['paths']['dataset']}",
        f"  model       {summary['paths']['run']}/model.pt",
        f"  evaluation  {summary['report']} (and report.md, plots)",
        f"  samples     {', '.join(summary['samples'])}",
        f"  learned: {'yes' if h['learned'] else 'no'} ("
        + ", ".join(f"{k} {'pass' if v else 'fail'}" for k, v in h["learned_checks"].items())
        + f"; {h['split']} split)",
        f"  strict success at 10 cm (one effector, pick then place): {h['success_strict_both_10cm']:.0%}",
        f"  lenient goal success at 10 cm: both {h['success_both_10cm']:.0%} (pick {h['success_pick_10cm']:.0%}, "
        f"place {h['success_place_10cm']:.0%}); median error pick {h['goal_error_pick_cm']:.1f} cm, "
        f"place {h['goal_error_place_cm']:.1f} cm",
        _distribution_line(h),
    ]
    click.echo("\n".join(lines), err=True)
    if as_json:
        click.echo(json.dumps(summary))


def _distribution_line(h: dict) -> str:
    """Frechet distance and diversity beside what the verdict compares them with: fresh takes at
    the same goals where there are some (simulated data), else the training takes."""
    if h.get("frechet_fresh") is not None:
        return (f"  Frechet distance {h['frechet']:.3g} (fresh takes at the same goals {h['frechet_fresh']:.3g}); "
                f"diversity APD {h['apd_generated']:.3g} m (fresh {h['apd_fresh']:.3g} m)")
    return (f"  Frechet distance {h['frechet']:.3g} (training takes {h['frechet_floor']:.3g}); diversity APD "
            f"{h['apd_generated']:.3g} m (nearest-goal takes {h['apd_real']:.3g} m)")
