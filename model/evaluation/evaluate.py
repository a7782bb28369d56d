"""`reach evaluate`: measure a trained model against the held-out takes of its dataset.

The held-out takes are the test split (never trained or tuned on), or val where the dataset
has none (the report's `split` says which). The model is sampled at their goals, each goal
pair in turn, and for diversity K times at each of M held-out goal pairs. The same measures
are taken of fresh data at the same goals (simulated data) and of three baselines that learn
nothing (eval_baselines), and eval_verdict says whether the model learned. Every figure is computed by
reach.model.measures. The work is split along its seams: eval_data (the dataset's splits as
arrays, through reach.dataset.reader), eval_provenance (simulated or recorded), eval_truth
(a simulated take's noise-free truth, resampled like the takes), this module (sampling and
measuring) and eval_report (report.json, report.md, charts and the strip of samples). The
names the command line, the ablation study and the demo use are all importable from here.

Anything that samples: `model.sample(pick (n, 3), place (n, 3), n, seed) -> (n, T, 25, 3)`
metres, body frame, plus `.fps` and `.frames`; reach.model.generate.load_model gives one, and
tests pass fakes with the same interface.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from reach.core.errors import InputFormatError, ReachError
from reach.model import measures
from reach.model.evaluation.baselines import baselines
from reach.model.evaluation.data import EvalData, Split, goal_pairs_for_diversity, read_dataset, run_dataset
from reach.model.evaluation.fresh import fresh_source
from reach.model.evaluation.provenance import data_kind, data_note, find_sessions
from reach.model.evaluation.report import draw_charts, draw_strip, report_markdown, write_report
from reach.model.evaluation.truth import add_simulated_truth
from reach.model.evaluation.verdict import verdict
from reach.model.generate import load_model

log = logging.getLogger(__name__)

SAMPLES_PER_GOAL = 4


@dataclass(frozen=True)
class EvalConfig:
    samples: int | None = None   # generated motions for the per-sample measures
                                 # (None: SAMPLES_PER_GOAL per held-out take)
    seed: int = 0
    diversity_goals: int = 16    # M: held-out goal pairs sampled K times each
    diversity_k: int = 10        # K
    n_features: int = 16         # Frechet / precision-recall feature space size
    bootstrap: int = 200         # resamples for the Frechet interval
    floor_draws: int = 10        # training subsets averaged for the Frechet floor
    pr_k: int = 3                # k of the k-NN manifolds
    success_m: float = measures.SUCCESS_M
    strip_goals: int = 4         # goal pairs in the samples-beside-real strip
    seeds: int = 1               # sampling seeds; every figure's mean and spread when > 1
    fresh_k: int = 10            # fresh takes per held-out take (simulated data): as many as
                                 # diversity_k, so that fresh APD at a pair has as many takes as the model's
    candidates: int = 1          # goal-checked sampling: each motion the best of C draws
                                 # (generate.select_by_goals); baselines are never selected

    def validate(self) -> EvalConfig:
        if self.samples is not None and self.samples < 2:
            raise ReachError("evaluate: --samples must be at least 2")
        if self.diversity_k < 2 or self.diversity_goals < 1:
            raise ReachError("evaluate: diversity needs K >= 2 samples at M >= 1 goal pairs")
        if self.seeds < 1:
            raise ReachError("evaluate: --seeds must be at least 1")
        if self.fresh_k < 2:
            raise ReachError("evaluate: the fresh set needs at least 2 takes per held-out take")
        if self.candidates < 1:
            raise ReachError("evaluate: --candidates must be at least 1")
        return self


# The one rule for every time-based measure (jitter, foot skating; the high-frequency share is
# relative to Nyquist): every set's clips are `frames` frames over the action, real takes
# resampled so by segment_and_resample, and all are measured at one rate, the dataset's frames
# over its training split's mean action duration, the rate generated clips play at.
MEASURE_RATE_RULE = ("every set at one frame rate: the dataset's frames over the training split's mean "
                     "action duration (real takes resampled to those frames by segment_and_resample)")


# --- the evaluation ------------------------------------------------------------------------
@dataclass
class Evaluation:
    """The report (plain JSON types) and the arrays the charts and strips are drawn from."""

    report: dict
    generated: np.ndarray        # (n, T, 25, 3) at the held-out goals, goal pair i % n_held_out
    goal_index: np.ndarray       # (n,) the held-out take each generated sample answers
    errors: measures.GoalErrors
    real_errors: measures.GoalErrors
    features: dict               # name -> (n, d) features: generated, val (the held-out set), train


@dataclass
class _Context:
    """What every set is measured against: the held-out takes, in one feature space, at one rate."""

    data: EvalData
    config: EvalConfig
    rate: float
    floor: float
    space: measures.FeatureSpace
    f_held: np.ndarray           # (size, d) the held-out takes' features
    pairs: np.ndarray            # diversity goal pairs (held-out indices)
    f_fresh: np.ndarray | None = None  # features of the whole fresh set


def measure_set(motions: np.ndarray, fixed: np.ndarray, ctx: _Context, seed: int,
                against_fresh: bool = True) -> dict:
    """Every measure of one set: `motions` (n, T, 25, 3) at held-out goal pair i % n_held_out,
    `fixed` (M, K, T, 25, 3) K motions at each diversity goal pair. The same keys for the
    model, fresh data and every baseline (the fresh set itself is not compared with itself)."""
    held, c = ctx.data.held_out, ctx.config
    index = np.arange(len(motions)) % len(held)
    pick, place = held.pick[index], held.place[index]
    out = measures.goal_summary(measures.goal_errors(motions, pick, place), c.success_m)
    out["success_10cm_strict"] = measures.strict_success(motions, pick, place, c.success_m)
    out["bone_length_error"] = measures.bone_length_error(motions, ctx.data.bone_lengths)
    out["foot_skating_ratio"] = measures.foot_skating_ratio(motions, ctx.floor, ctx.rate)
    out["jitter"] = measures.jitter(motions, ctx.rate)
    out["high_frequency_energy"] = measures.high_frequency_energy(motions)
    out["root_drift_m"] = measures.root_drift(motions)
    out["apd"] = float(np.mean([measures.apd(s) for s in fixed]))
    size = len(ctx.f_held)
    features = ctx.space.transform(motions)
    # Every whole draw of `size` motions (one per held-out take) against the held-out takes, and
    # the mean: as the matched floor averages its fresh draws, so that both are one estimator.
    draws = features[:len(features) // size * size].reshape(-1, size, features.shape[1])
    low, high = measures.bootstrap_frechet(draws, ctx.f_held, c.bootstrap, seed)
    out["frechet"] = {"value": measures.mean_frechet(draws, ctx.f_held), "low": low, "high": high,
                      "draws": int(len(draws))}
    if ctx.f_fresh is not None and against_fresh:
        low, high = measures.bootstrap_frechet(features, ctx.f_fresh, c.bootstrap, seed, paired=False)
        out["frechet_fresh"] = {"value": measures.frechet_distance(features, ctx.f_fresh), "low": low, "high": high}
    out["precision"], out["recall"] = measures.precision_recall(features[:size], ctx.f_held, c.pr_k)
    out["_features"] = features
    return out


def _sample_set(model, ctx: _Context, n: int, seed: int, c: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """`model`'s n motions at the held-out goals and K at each diversity pair, each the best
    of c draws by the goals when c > 1."""
    held, k = ctx.data.held_out, ctx.config.diversity_k
    index = np.arange(n) % len(held)
    motions = _sample(model, held.pick[index], held.place[index], seed, c)
    rep = np.repeat(ctx.pairs, k)
    fixed = _sample(model, held.pick[rep], held.place[rep], seed + 1, c)
    return motions, fixed.reshape(len(ctx.pairs), k, *fixed.shape[1:])


def _public(measured: dict) -> dict:
    return {k: v for k, v in measured.items() if not k.startswith("_")}


def evaluate(model, data: EvalData, config: EvalConfig = EvalConfig(), fresh=None) -> Evaluation:
    """Every measure of `model` against `data`'s held-out takes (data.split), beside fresh data
    and the baselines (eval_baselines), and the verdict (eval_verdict). Deterministic for
    config.seed.

    `fresh`: None (real data), or a callable (held-out Split, K, seed) -> (n, K, T, 25, 3)
    giving K fresh takes at each held-out take's goals, never trained on (simulated data).
    """
    config.validate()
    held, train = data.held_out, data.train
    n_held = len(held)
    n = config.samples or SAMPLES_PER_GOAL * n_held
    seeds = {"samples": config.seed, "diversity": config.seed + 1,
             "bootstrap": config.seed + 2, "floor": config.seed + 3, "fresh": config.seed + 4}
    if int(model.frames) != data.frames:
        raise ReachError(f"the model makes {model.frames} frames, the dataset holds {data.frames}")
    rate = data.fps
    pairs = goal_pairs_for_diversity(n_held, config.diversity_goals)
    space = measures.FeatureSpace.fit(train.positions, min(config.n_features, 16))
    size = min(n, n_held)
    f_held = space.transform(held.positions[:size])
    ctx = _Context(data, config, rate, measures.estimate_floor(held.positions), space, f_held, pairs)

    fresh_set = None
    if fresh is not None:
        fresh_set = np.asarray(fresh(held, config.fresh_k, seeds["fresh"]), np.float64)
        if fresh_set.shape[:2] != (n_held, config.fresh_k) or fresh_set.shape[3:] != (25, 3):
            raise ReachError(f"the fresh set is shaped {fresh_set.shape}, expected "
                             f"({n_held}, {config.fresh_k}, T, 25, 3)")
        ctx.f_fresh = space.transform(fresh_set.reshape(-1, *fresh_set.shape[2:]))

    generated, fixed = _sample_set(model, ctx, n, seeds["samples"], config.candidates)
    gen = measure_set(generated, fixed, ctx, seeds["bootstrap"])
    errors = measures.goal_errors(generated, held.pick[np.arange(n) % n_held], held.place[np.arange(n) % n_held])
    real_errors = measures.goal_errors(held.positions, held.pick, held.place)

    report = {key: gen[key] for key in ("goal_error_cm", "success_10cm", "success_10cm_strict",
                                        "bone_length_error", "foot_skating_ratio")}
    report["split"] = data.split
    if data.split_note:
        report["split_note"] = data.split_note
    report["jitter"] = {"generated": gen["jitter"], "real": measures.jitter(held.positions, rate)}
    if data.truth is not None:
        report["jitter"]["truth"] = measures.jitter(data.truth, rate)

    # Diversity of real takes: the K takes (either split) whose goals lie nearest each pair.
    k = config.diversity_k
    pool_goals = np.concatenate([train.goals, held.goals])
    pool = np.concatenate([train.positions, held.positions])
    groups = measures.nearest_goal_groups(held.goals[pairs], pool_goals, k)
    report["apd"] = {"generated": gen["apd"], "real": float(np.mean([measures.apd(pool[g]) for g in groups]))}

    f_train = space.transform(train.positions)
    floor_rng = np.random.default_rng(seeds["floor"])
    if len(train) >= size:
        floors = [measures.frechet_distance(f_train[floor_rng.choice(len(train), size, replace=False)], f_held)
                  for _ in range(config.floor_draws)]
    else:  # a training split smaller than the held-out one: the sizes stay equal from below
        floors = [measures.frechet_distance(f_train, f_held[floor_rng.choice(size, len(train), replace=False)])
                  for _ in range(config.floor_draws)]
    report["frechet"] = dict(gen["frechet"], floor=float(np.mean(floors)), floor_matched=None)
    if "frechet_fresh" in gen:
        report["frechet"]["vs_fresh"] = gen["frechet_fresh"]
    report["precision"], report["recall"] = gen["precision"], gen["recall"]

    # The references at the same goals: fresh data, and the baselines, measured like the model.
    report["fresh"] = None
    fresh_measured = None
    if fresh_set is not None:
        fixed_fresh = fresh_set[pairs][:, :min(k, config.fresh_k)]
        flat = fresh_set.transpose(1, 0, 2, 3, 4).reshape(-1, *fresh_set.shape[2:])  # take i at i % n_held
        fresh_measured = _public(measure_set(flat[:n], fixed_fresh, ctx, seeds["bootstrap"], against_fresh=False))
        matched = [measures.frechet_distance(space.transform(fresh_set[:size, j]), f_held)
                   for j in range(config.fresh_k)]
        report["frechet"]["floor_matched"] = float(np.mean(matched))
        fresh_measured["frechet_matched_draws"] = [float(v) for v in matched]
        report["fresh"] = fresh_measured
    baseline_sets = {}
    for name, baseline in baselines(train, rate).items():
        motions, b_fixed = _sample_set(baseline, ctx, n, seeds["samples"])
        baseline_sets[name] = _public(measure_set(motions, b_fixed, ctx, seeds["bootstrap"]))
    report["baselines"] = baseline_sets
    held_skating = measures.foot_skating_ratio(held.positions, ctx.floor, rate)
    flat_model = _public(gen)
    report["comparison"] = _comparison(flat_model, baseline_sets, fresh_measured)
    report["learned"] = verdict(flat_model, baseline_sets, fresh_measured, report["frechet"]["floor_matched"],
                                held_skating)
    report["spread"] = _spread(model, ctx, n, config, flat_model) if config.seeds > 1 else None

    report["data"] = {"kind": data.kind, "statement": data_note(data.kind)}
    real_summary = measures.goal_summary(real_errors, config.success_m)
    report["extra"] = {
        "real_takes": {
            "goal_error_cm": real_summary["goal_error_cm"],
            "success_10cm": real_summary["success_10cm"],
            "success_10cm_strict": measures.strict_success(held.positions, held.pick, held.place, config.success_m),
            "bone_length_error": measures.bone_length_error(held.positions, data.bone_lengths),
            "foot_skating_ratio": held_skating,
        },
        "root_drift_m": {"generated": gen["root_drift_m"], "real": measures.root_drift(held.positions)},
        "high_frequency_energy": {"generated": gen["high_frequency_energy"],
                                  "real": measures.high_frequency_energy(held.positions)},
        "floor_y_m": {"feet_rest": ctx.floor, "dataset_floor_y_median": float(np.median(held.floor_y))},
        "frechet_floor_draws": [float(f) for f in floors],
        "sizes": {"generated": int(n), "held_out": n_held, "train": len(train),
                  "distribution_sets": int(size), "diversity_goal_pairs": int(len(pairs)),
                  "diversity_k": int(k), "truth_takes": len(data.truth_ids),
                  "fresh": 0 if fresh_set is None else int(n_held * config.fresh_k)},
        "generated_fps": float(model.fps),
        "measure_fps": rate,
    }
    if data.truth is not None:
        report["extra"]["high_frequency_energy"]["truth"] = measures.high_frequency_energy(data.truth)
    report["config"] = asdict(config) | {"samples": int(n)}
    report["seeds"] = seeds
    report["definitions"] = DEFINITIONS
    return Evaluation(report, generated, np.arange(n) % n_held, errors, real_errors,
                      {"generated": gen["_features"][:size], "val": f_held, "train": f_train})


# Scalar figures of a measured set, by report name: what --seeds spreads and what the
# comparison states measure by measure.
FIGURES = {
    "success_10cm_strict.both": lambda m: m["success_10cm_strict"]["both"],
    "success_10cm.both": lambda m: m["success_10cm"]["both"],
    "goal_error_cm.pick": lambda m: m["goal_error_cm"]["pick"],
    "goal_error_cm.place": lambda m: m["goal_error_cm"]["place"],
    "bone_length_error": lambda m: m["bone_length_error"],
    "foot_skating_ratio": lambda m: m["foot_skating_ratio"],
    "jitter": lambda m: m["jitter"],
    "high_frequency_energy": lambda m: m["high_frequency_energy"],
    "apd": lambda m: m["apd"],
    "frechet": lambda m: m["frechet"]["value"],
    "precision": lambda m: m["precision"],
    "recall": lambda m: m["recall"],
}


def _spread(model, ctx: _Context, n: int, config: EvalConfig, first: dict) -> dict:
    """{figure: {mean, std, values}} of the model over config.seeds sampling seeds (the first is
    the report's own); the seeds are 1000 apart so that no stream repeats another's."""
    runs = [first]
    for i in range(1, config.seeds):
        seed = config.seed + 1000 * i
        motions, fixed = _sample_set(model, ctx, n, seed, config.candidates)
        runs.append(_public(measure_set(motions, fixed, ctx, seed + 2)))
    out = {}
    for name, get in FIGURES.items():
        values = np.array([get(r) for r in runs], np.float64)
        out[name] = {"mean": float(values.mean()), "std": float(values.std(ddof=1)), "values": values.tolist()}
    return out


# Which way is better, per figure: +1 higher, -1 lower; None: closer to fresh data is better.
_BETTER = {"success_10cm_strict.both": 1, "success_10cm.both": 1, "goal_error_cm.pick": -1,
           "goal_error_cm.place": -1, "bone_length_error": -1, "foot_skating_ratio": -1, "frechet": -1,
           "precision": 1, "recall": 1, "jitter": None, "high_frequency_energy": None, "apd": None}


def _comparison(model: dict, baselines_: dict, fresh: dict | None) -> dict:
    """Measure by measure: whether the model beats each baseline, and how far it is from fresh
    data (model minus fresh). Figures where nearer fresh data is better (jitter, the
    high-frequency share, APD) are judged by distance to fresh data, or to the held-out
    takes' when there is none (then left out)."""
    out = {}
    for name, get in FIGURES.items():
        mine, sign = get(model), _BETTER[name]
        row = {"model": mine, "fresh_minus": None if fresh is None else mine - get(fresh)}
        for b, measured in baselines_.items():
            theirs = get(measured)
            if sign is not None:
                row[f"beats_{b}"] = bool(sign * (mine - theirs) > 0)
            elif fresh is not None:
                row[f"beats_{b}"] = bool(abs(mine - get(fresh)) < abs(theirs - get(fresh)))
        out[name] = row
    return out


def _sample(model, pick: np.ndarray, place: np.ndarray, seed: int, candidates: int = 1) -> np.ndarray:
    extra = {"candidates": candidates} if candidates > 1 else {}
    out = np.asarray(model.sample(pick, place, n=len(pick), seed=seed, **extra), np.float64)
    if out.shape[0] != len(pick) or out.shape[2:] != (25, 3):
        raise ReachError(f"the model returned samples shaped {out.shape}, expected ({len(pick)}, T, 25, 3)")
    if not np.isfinite(out).all():
        raise ReachError("the model returned non-finite positions")
    return out


DEFINITIONS = {
    "goal_error_cm": "median over generated samples of the smallest distance from HandLeft, "
                     "HandRight or their midpoint to the pick goal over all frames (place: over "
                     "the frames after the pick frame), cm",
    "success_10cm": "lenient: fraction of samples within 10 cm of the pick goal, of the place goal, and of both, "
                    "by any effector each",
    "success_10cm_strict": "the headline: fraction of samples in which one and the same effector (HandLeft, "
                           "HandRight or their midpoint) comes within 10 cm of the pick goal and later of the "
                           "place goal (pick, place after its own closest pick, both)",
    "split": "the held-out split measured: test (default) or val",
    "bone_length_error": "mean |L - L_ref| / L_ref over the 24 bones and all frames, L_ref the dataset's shape",
    "foot_skating_ratio": "frames in which a foot under 5 cm above the floor (two consecutive frames) "
                          "moves faster than 0.5 m/s horizontally, also after a 5-frame moving "
                          "average, over T - 1; floor: 5th percentile of held-out real foot heights",
    "jitter": "mean over joints and frames of |third difference of position| x fps^3, m/s^3, "
              + MEASURE_RATE_RULE,
    "high_frequency_energy": "share of joint-velocity spectral energy above half the Nyquist frequency, "
                             + MEASURE_RATE_RULE,
    "apd": "mean pairwise L2 distance over all joints and frames of K samples at fixed goals, m; "
           "real: the K takes with the nearest goal pairs",
    "frechet": "Frechet distance between generated and held-out real motions in a PCA (16 axes, "
               "fitted on the training split) of per-dimension whitened positions, equal sizes: the mean "
               "over every whole draw of one motion per held-out take (frechet.draws), 95 % bootstrap "
               "interval of that mean; floor: training against held-out real takes, same sizes",
    "precision_recall": "k-NN manifolds (Kynkaanniemi et al. 2019, k = 3) in the same feature space",
    "frechet.floor_matched": "fresh simulated takes at the held-out takes' own goals against the held-out "
                             "takes, equal sizes, mean over the K fresh draws; null on real data",
    "frechet.vs_fresh": "every generated sample against the whole fresh set (K per held-out take), "
                        "unpaired bootstrap interval",
    "fresh": "the same measures of fresh simulated takes at the held-out takes' planned goals (null on real data)",
    "baselines": "lookup: nearest-goal training take; knn: random one of the 5 nearest; shift: the nearest "
                 "take offset from its pick offset to its place offset over time",
    "learned": "yes when every check of reach.model.evaluation.verdict holds (thresholds in its docstring)",
    "spread": "mean and standard deviation of each figure over --seeds sampling seeds (null for one seed)",
}


def evaluate_run(run_dir, dataset=None, out=None, config: EvalConfig = EvalConfig(),
                 search=(), split: str = "test") -> Evaluation:
    """Load RUN/model.pt and its dataset, evaluate on `split`, and write the report into `out`.

    On simulated data fresh takes are re-simulated at the held-out goals (eval_fresh); on
    real data the report's fresh set is null and the verdict uses the baselines alone. Each
    step (reading, loading, measuring, writing) is announced to this module's logger."""
    run_dir = Path(run_dir)
    model_path = run_dir / "model.pt"
    if not model_path.exists():
        raise InputFormatError(model_path, None, "no such file (has the run finished training?)")
    dataset = Path(dataset) if dataset is not None else run_dataset(run_dir)
    log.info(f"reading {dataset}")
    data = read_dataset(dataset, search, split)
    if data.split_note:
        log.info(data.split_note)
    add_simulated_truth(data, search)

    log.info(f"loading {model_path}")
    model = load_model(model_path)
    log.info(f"sampling and measuring ({data.kind} data, {len(data.held_out)} {data.split} takes)")
    fresh = fresh_source(data, search)
    if fresh is not None:
        log.info(f"simulating {config.fresh_k} fresh takes at each held-out take's goals")
    result = evaluate(model, data, config, fresh)
    result.report["run"] = str(run_dir)
    result.report["dataset"] = str(dataset)
    if out is not None:
        write_report(result, data, out)
        log.info(f"report written to {out}")
    return result


__all__ = ["EvalConfig", "Evaluation", "evaluate", "evaluate_run", "measure_set", "DEFINITIONS", "SAMPLES_PER_GOAL",
           "MEASURE_RATE_RULE", "FIGURES",
           "EvalData", "Split", "read_dataset", "run_dataset", "goal_pairs_for_diversity",
           "find_sessions", "data_kind", "data_note", "add_simulated_truth",
           "write_report", "report_markdown", "draw_charts", "draw_strip"]
