"""Commands that measure models: evaluate, ablate. The work is in reach.model.evaluation.evaluate/ablate."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from reach.cli.progress import StderrProgress
from reach.core.outputs import refuse_overlap
from reach.model.checkpoint import CONFIG_FILE, RUN_FILES
from reach.model.evaluation.ablate import run_ablation
from reach.model.evaluation.evaluate import EvalConfig, evaluate_run, run_dataset
from reach.viz.charts import fmt

_SESSIONS_HELP = ("A folder holding the dataset's input sessions (or a session itself); needed "
                  "only when they lie neither beside the dataset nor in the current folder. Repeatable.")


def _headline(r: dict) -> list[str]:

    f = r["frechet"]
    jit = r["jitter"]
    learned = r["learned"]
    return [
        f"learned: {'yes' if learned['verdict'] else 'no'} ({learned['rule']}; "
        + ", ".join(f"{k} {'pass' if v else 'fail'}" for k, v in learned["checks"].items()) + ")",
        f"data: {r['data']['kind']}, split: {r['split']}" + (f" ({r['split_note']})" if r.get("split_note") else "")
        + (f"; each sample the best of {r['config']['candidates']} draws by the goals (--candidates)"
           if r.get("config", {}).get("candidates", 1) > 1 else ""),
        f"strict success at 10 cm (one effector): pick {r['success_10cm_strict']['pick']:.0%}, "
        f"place {r['success_10cm_strict']['place']:.0%}, both {r['success_10cm_strict']['both']:.0%}",
        f"goal error (median): pick {fmt(r['goal_error_cm']['pick'])} cm, place {fmt(r['goal_error_cm']['place'])} cm",
        f"lenient success at 10 cm: pick {r['success_10cm']['pick']:.0%}, place {r['success_10cm']['place']:.0%}, "
        f"both {r['success_10cm']['both']:.0%}",
        f"bone-length error {fmt(r['bone_length_error'])}, foot skating ratio {fmt(r['foot_skating_ratio'])}",
        "jitter (m/s^3): generated " + fmt(jit["generated"]) + ", real " + fmt(jit["real"])
        + (f", truth {fmt(jit['truth'])}" if "truth" in jit else ""),
        f"APD (m): generated {fmt(r['apd']['generated'])}, real {fmt(r['apd']['real'])}",
        f"Frechet {fmt(f['value'])} ({fmt(f['low'])} to {fmt(f['high'])}), floor {fmt(f['floor'])}",
        f"precision {fmt(r['precision'])}, recall {fmt(r['recall'])}",
    ]


@click.command()
@click.argument("run", type=click.Path(file_okay=False, path_type=Path))
@click.option("--dataset", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Dataset to measure against (default: the one RUN was trained on, from RUN/config.json).")
@click.option("--samples", type=click.IntRange(min=2), default=None,
              help="Generated motions for the per-sample measures, cycling over the held-out "
                   "goal pairs (default: 4 per held-out take).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of every random draw.")
@click.option("--seeds", type=click.IntRange(min=1), default=1, show_default=True,
              help="Sampling seeds: with more than one, report.json's spread gives each figure's mean and "
                   "standard deviation over them.")
@click.option("--candidates", type=click.IntRange(min=1), default=1, show_default=True,
              help="Goal-checked sampling (as reach sample --candidates): each generated motion is the "
                   "best of this many draws by the strict goal rule; the baselines are never selected.")
@click.option("--split", type=click.Choice(["test", "val"]), default="test", show_default=True,
              help="Held-out split to report on (a dataset without a test split is reported on val, and "
                   "the report says so).")
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON alone on stdout.")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Folder for report.json, report.md and the PNG plots (default: RUN/evaluation).")
@click.option("--sessions", "search", multiple=True, type=click.Path(file_okay=False, path_type=Path),
              help=_SESSIONS_HELP)
def evaluate(run, dataset, samples, seed, seeds, candidates, split, as_json, out, search):
    """Measure RUN's model against the held-out (test) takes of its dataset, beside three baselines
    that learn nothing, and say whether it learned.

    Samples the model at the goals of the held-out takes (and K times at each of M of them for
    diversity) and reports goal error and success, bone-length error, foot skating, jitter
    (against the real takes, and their noise-free truth on simulated data), diversity,
    Frechet distance with its floor, and precision/recall. Deterministic for a seed.
    """

    out = out or run / "evaluation"
    # The report folder must be neither the dataset (nor inside it) nor one of the run's files.
    measured = dataset if dataset is not None else run_dataset(run) if (run / CONFIG_FILE).exists() else None
    refuse_overlap([("--out", out)], [("the dataset", measured),
                                      *((f"the run's {name}", run / name) for name in RUN_FILES)])
    config = EvalConfig(samples=samples, seed=seed, seeds=seeds, candidates=candidates)
    result = evaluate_run(run, dataset, out, config, search=search, split=split)
    if as_json:
        click.echo(json.dumps(result.report, indent=2))
    else:
        for line in _headline(result.report):
            click.echo(line)
        click.echo(f"report: {out / 'report.md'}")


@click.command()
@click.argument("dataset", type=click.Path(file_okay=False, path_type=Path))
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Study folder: runs/NAME per variant, table.md, table.json, strips/, report.md.")
@click.option("--iterations", type=click.IntRange(min=1), default=None,
              help="Generator steps for every variant (default: the training default).")
@click.option("--seed", type=int, default=0, show_default=True,
              help="First training seed of every variant (and the evaluation's seed).")
@click.option("--seeds", type=click.IntRange(min=1), default=3, show_default=True,
              help="Training seeds per variant (seed, seed + 1, ...): figures are means with their spread, "
                   "and a verdict is given only where a difference exceeds the spread.")
@click.option("--base-preset", type=click.Choice(["fast", "paper"]), default="fast", show_default=True,
              help="Preset the three ablations are trained with.")
@click.option("--variants", "names", default=None, metavar="NAME,...",
              help="Only these variants, comma-separated, default among them (default: all of "
                   "default, paper, no-coord, absolute-root, absolute-positions). Leaving out paper "
                   "saves most of a CPU study's time: its 5 critic steps per iteration cost about 2.5x.")
@click.option("--sessions", "search", multiple=True, type=click.Path(file_okay=False, path_type=Path),
              help=_SESSIONS_HELP)
def ablate(dataset, out, iterations, seed, seeds, base_preset, names, search):
    """Train the full model (default and --preset paper) and the paper's three ablations with
    the same budget and seeds, evaluate each on the test split, and say measure by measure
    whether the paper's by-eye observations hold. On the fast preset the jerk and foot-sliding
    losses are off for every variant, since they target the judged measures."""

    # One bar per variant's training; the study's own lines go beneath it.
    with StderrProgress() as bar:
        result = run_ablation(dataset, out, iterations, seed, base_preset, progress=bar, search=search, seeds=seeds,
                              names=None if names is None else [n.strip() for n in names.split(",") if n.strip()])
    click.echo((out / "table.md").read_text(), nl=False)
    for c in result.claims:
        click.echo(f"{c['variant']}: {c['verdict']} - {c['sentence']}")
    click.echo(f"report: {out / 'report.md'}")
    sys.stdout.flush()
