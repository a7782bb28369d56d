"""Commands that make and use models: train, sample. The work is in reach.model.*."""

from __future__ import annotations

import logging
from pathlib import Path

import click

from reach.cli.progress import StderrProgress
from reach.core.checks import ValueRangeError, finite_number, position
from reach.core.fileio import to_json
from reach.core.goals import GoalPair, Goals
from reach.core.outputs import refuse_overlap
from reach.model.checkpoint import MODEL_FILE, RUN_FILES
from reach.model.config import ABLATIONS, DEVICES, FLOAT_BOUNDS, LATENTS, PRESETS, check_setting, load_toml, resolve
from reach.model.distributed import is_main_process, resolve_device
from reach.model.export import FORMATS, MAX_PICTURED, bvh_paths, export_samples, interpolate_pair, sample_pairs
from reach.model.generate import load_model
from reach.model.goals_file import read_goals_csv
from reach.model.train import train as run_training


def _err(message: str) -> None:
    click.echo(message, err=True)


def _setting(name: str):
    """A click callback refusing a non-finite value of setting `name`, or one outside its
    practical bound (model/config.FLOAT_BOUNDS), where the option enters."""
    def callback(ctx, param, value):
        if value is None:
            return None
        try:
            return check_setting(name, value)
        except ValueRangeError as exc:
            raise click.BadParameter(str(exc)) from None
    return callback


def _minutes(ctx, param, value):
    if value is None:
        return None
    try:
        return finite_number(value, "--minutes", low=0.0, low_open=True, high=FLOAT_BOUNDS["time_limit_s"][1] / 60)
    except ValueRangeError as exc:
        raise click.BadParameter(str(exc)) from None


@click.command()
@click.argument("dataset", type=click.Path(file_okay=False, path_type=Path))
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Run folder: config.json, metrics.jsonl, checkpoint.pt, model.pt.")
@click.option("--preset", type=click.Choice(PRESETS), default=None,
              help="fast (default): the paper's networks, one convolution per generator level, plus "
                   "switchable additions that learn in minutes on a CPU. paper: what the paper states "
                   "(Wasserstein loss, Tables 1 and 2, goals scaled to [-1, 1] into the dense layer only) "
                   "and, where it leaves settings open, WGAN-GP's: gradient penalty 10 (not clipping), "
                   "Adam 1e-4 betas (0, 0.9), batch 64, 5 critic steps, a constant rate, --iterations "
                   "as given (the paper gives none); latent N(0, 1) unless --latent paper.")
@click.option("--latent", type=click.Choice(tuple(LATENTS)), default=None,
              help="The latent draw: standard N(0, 1) (both presets' default); paper: the paper's text, "
                   "N(1, 100^2), literally; uniform: U[-1, 1].")
@click.option("--ablation", type=click.Choice(ABLATIONS), default=None, help="The paper's ablations (default none).")
@click.option("--iterations", type=click.IntRange(min=1), default=None, help="Generator steps.")
@click.option("--batch-size", type=click.IntRange(min=2), default=None)
@click.option("--n-critic", type=click.IntRange(min=1), default=None, help="Critic steps per generator step.")
@click.option("--lr", type=float, default=None, callback=_setting("lr"),
              help=f"Adam learning rate, in (0, {FLOAT_BOUNDS['lr'][1]:g}].")
@click.option("--goal-weight", type=float, default=None, callback=_setting("goal_weight"),
              help=f"Weight of the auxiliary goal-reaching loss, 0 (off) to {FLOAT_BOUNDS['goal_weight'][1]:g}.")
@click.option("--ema-decay", type=float, default=None, callback=_setting("ema_decay"),
              help="Decay of the moving average of the generator's weights that model.pt holds "
                   "(fast preset 0.995; 0: off, the last step's weights, as the paper preset).")
@click.option("--seed", type=int, default=None)
@click.option("--device", type=click.Choice(DEVICES), default=None, help="auto: CUDA when there is one.")
@click.option("--checkpoint-every", type=click.IntRange(min=1), default=None)
@click.option("--threads", type=click.IntRange(min=0), default=None,
              help="CPU threads (default 0: every core this process may use, shared among torchrun's local ranks).")
@click.option("--eval-every", type=click.IntRange(min=1), default=None, help="Iterations between metrics lines.")
@click.option("--minutes", type=float, default=None, callback=_minutes,
              help="Wall-clock budget: stop at this many minutes or --iterations, whichever comes "
                   "first (the learning-rate schedule follows the budget), and write model.pt.")
@click.option("--config", "config_file", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="TOML file of settings (top level or a [train] table); command-line options win.")
@click.option("--resume", is_flag=True, help="Continue RUN from its checkpoint with its saved configuration.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary alone on stdout.")
def train(
    dataset,
    out,
    preset,
    latent,
    ablation,
    iterations,
    batch_size,
    n_critic,
    lr,
    goal_weight,
    ema_decay,
    seed,
    device,
    checkpoint_every,
    threads,
    eval_every,
    minutes,
    config_file,
    resume,
    as_json,
):
    """Train the goal-conditioned WGAN on DATASET (a folder from `reach build-dataset`).

    Progress goes to stderr, a metrics line per --eval-every iterations to RUN/metrics.jsonl
    (losses, the critic's score on held-out takes, goal error of generated samples at held-out
    goals). Ctrl-C writes RUN/checkpoint.pt and stops (exit 130); --resume continues it and ends
    with the weights an uninterrupted run would have. Works under torchrun (DDP).

    RUN is locked while it trains: a second train or --resume on it fails at once. The
    dataset's files are checked against the sha256 its manifest lists. A loss that goes
    non-finite stops training (exit 1) and keeps the last good checkpoint.
    """

    if config_file is not None:
        refuse_overlap([(f"run file {name}", out / name) for name in RUN_FILES], [("--config", config_file)])

    overrides = dict(preset=preset, ablation=ablation, iterations=iterations, batch_size=batch_size,
                     n_critic=n_critic, lr=lr, goal_weight=goal_weight, ema_decay=ema_decay, seed=seed, device=device,
                     checkpoint_every=checkpoint_every, eval_every=eval_every, threads=threads,
                     time_limit_s=None if minutes is None else minutes * 60.0)
    config = None
    if resume:
        given = [k.replace("_", "-") for k, v in overrides.items() if v is not None] + (["latent"] if latent else [])
        if given or config_file:
            _err(f"warning: --resume continues with the run's saved configuration; ignoring "
                 f"{', '.join('--' + g for g in given + (['config'] if config_file else []))}")
    else:
        config = resolve(load_toml(config_file) if config_file else {}, {**overrides, **LATENTS.get(latent, {})})

    if not is_main_process():  # the other ranks under torchrun: rank 0 reports
        logging.getLogger("reach").setLevel(logging.ERROR)
    with StderrProgress() as bar:
        result = run_training(dataset, out, config, resume=resume, progress=bar)
    if not result.main:  # the other ranks under torchrun: rank 0 reports
        if result.interrupted:
            raise click.exceptions.Exit(130)
        return
    summary = {"run": str(result.run), "iteration": result.iteration, "interrupted": result.interrupted,
               "seconds": round(result.seconds, 3), "model": None if result.interrupted else str(result.model_path),
               "checkpoint": str(result.run / "checkpoint.pt"), "metrics": result.last_metrics}
    if as_json:
        click.echo(to_json(summary, indent=2, what="summary"))
    elif not result.interrupted:
        click.echo(f"model: {result.model_path}")
    if result.interrupted:
        raise click.exceptions.Exit(130)


def _xyz(ctx, param, value):
    """X,Y,Z in metres, each finite and within MAX_POSITION_M, or a usage error (exit 2)."""
    if value is None:
        return None
    try:
        parts = [float(v) for v in value.split(",")]
    except ValueError:
        parts = []
    if len(parts) != 3:
        raise click.BadParameter(f"expected X,Y,Z in metres, got {value!r}")
    try:
        return position(parts, "goal").tolist()
    except ValueRangeError as exc:
        raise click.BadParameter(str(exc)) from None


@click.command()
@click.argument("run", type=click.Path(path_type=Path))
@click.option("--pick", callback=_xyz, default=None, metavar="X,Y,Z", help="Pick goal, metres, body frame.")
@click.option("--place", callback=_xyz, default=None, metavar="X,Y,Z", help="Place goal, metres, body frame.")
@click.option("--goals", "goals_file", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="CSV of goal pairs instead of --pick/--place: columns body_pick_x, body_pick_y, body_pick_z, "
                   "body_place_x, body_place_y, body_place_z, metres in the body frame (not a capture "
                   "protocol's camera-space pick_x...; files with bare pick_x ... place_z columns are read "
                   "as body-frame goals, as before).")
@click.option("--n", type=click.IntRange(min=1), default=None,
              help="Samples per goal pair (default 8 for one pair, 1 per pair with --goals; steps with --interpolate).")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--candidates", type=click.IntRange(min=1), default=1, show_default=True,
              help="Goal-checked sampling: draw this many motions for each sample and keep the one whose "
                   "hand comes closest to both goals by the strict rule (one hand carries from pick to "
                   "place). Uses only the goals asked for; 1 is the plain generator.")
@click.option("--interpolate", is_flag=True, help="Walk the latent space from --seed to --seed-b in --n steps.")
@click.option("--seed-b", type=int, default=None, help="The other end of --interpolate (default seed + 1).")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="Output file; the format follows the extension: .npz .csv .parquet .bvh .mp4 .gif .webm .png")
@click.option("--device", type=click.Choice(DEVICES), default="cpu", show_default=True)
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary alone on stdout.")
def sample(run, pick, place, goals_file, n, seed, candidates, interpolate, seed_b, out, device, as_json):
    """Generate motions from RUN (a run folder or its model.pt) for goal pairs and export them.

    Goals are in metres in the dataset's body frame (root at the origin at frame 0, Y up,
    facing -Z), finite and within 10 m. --out may not be one of the inputs (the goals file,
    the run's files). BVH: one file per sample, numbered when there are several, in centimetres;
    a BVH joint has one rotation for all its children, so the six second children of the
    joints with several (hips, shoulders, thumbs) carry position channels, and with
    --ablation absolute-positions (bones free to stretch) every joint does.
    """


    if out.suffix.lower() not in FORMATS:
        raise click.BadParameter(f"unknown format {out.suffix or '(none)'!r}; use one of {', '.join(FORMATS)}",
                                 param_hint="--out")
    if goals_file is not None and (pick is not None or place is not None):
        raise click.UsageError("give either --goals or --pick and --place, not both")
    if goals_file is None and (pick is None or place is None):
        raise click.UsageError("give --pick and --place (or --goals FILE.csv)")
    if interpolate and goals_file is not None:
        raise click.UsageError("--interpolate walks between two seeds for one goal pair: use --pick and --place")
    if interpolate and candidates > 1:
        raise click.UsageError("--interpolate walks between two latent codes: --candidates does not apply")
    folder = run if run.is_dir() else run.parent
    inputs = [("--goals", goals_file), ("the model", run if not run.is_dir() else run / MODEL_FILE),
              *((f"the run's {name}", folder / name) for name in RUN_FILES)]
    refuse_overlap([("--out", out)], inputs)
    model = load_model(run, device=resolve_device(device))
    if goals_file is not None:
        pairs = read_goals_csv(goals_file)
        per_pair = n or 1
    else:
        pairs = Goals.of([GoalPair(pick, place, "body")])
        per_pair = n or 8
    for message in model.out_of_range(pairs.as_array()):
        _err(f"warning: {message}")
    if out.suffix.lower() == ".bvh":  # one file per sample: none of them may be an input either
        count = max(per_pair, 2) if interpolate else len(pairs) * per_pair
        refuse_overlap([("--out", p) for p in bvh_paths(out, count)], inputs)
    if interpolate:
        seed_b = seed + 1 if seed_b is None else seed_b
        samples = interpolate_pair(model, pairs[0], seed, seed_b, max(per_pair, 2))
    else:
        samples = sample_pairs(model, pairs, per_pair, seed=seed, candidates=candidates)
    positions = samples.positions
    if out.suffix.lower() in (".mp4", ".gif", ".webm", ".png") and len(positions) > MAX_PICTURED:
        _err(f"warning: drawing the first {MAX_PICTURED} of {len(positions)} samples")
    files = export_samples(out, samples, model)
    summary = {"files": [str(f) for f in files], "samples": int(len(positions)), "frames": model.frames,
               "fps": model.fps}
    if as_json:
        click.echo(to_json(summary, indent=2, what="summary"))
    else:
        for f in files:
            click.echo(str(f))
