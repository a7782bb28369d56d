"""`reach evaluate`: measure a trained model against the held-out takes of its dataset.

The model is sampled at the goals of the held-out (val) takes, each goal pair in turn, and for
diversity K times at each of M held-out goal pairs. Every figure is computed by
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

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..errors import InputFormatError, ReachError
from . import measures
from .eval_data import EvalData, Split, goal_pairs_for_diversity, read_dataset, run_dataset
from .eval_provenance import data_kind, data_note, find_sessions
from .eval_report import draw_charts, draw_strip, report_markdown, write_report
from .eval_truth import add_simulated_truth

SAMPLES_PER_GOAL = 4


@dataclass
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

    def validate(self) -> "EvalConfig":
        if self.samples is not None and self.samples < 2:
            raise ReachError("evaluate: --samples must be at least 2")
        if self.diversity_k < 2 or self.diversity_goals < 1:
            raise ReachError("evaluate: diversity needs K >= 2 samples at M >= 1 goal pairs")
        return self


# --- the evaluation ------------------------------------------------------------------------
@dataclass
class Evaluation:
    """The report (plain JSON types) and the arrays the charts and strips are drawn from."""

    report: dict
    generated: np.ndarray        # (n, T, 25, 3) at the held-out goals, goal pair i % n_val
    goal_index: np.ndarray       # (n,) the held-out take each generated sample answers
    errors: measures.GoalErrors
    real_errors: measures.GoalErrors
    features: dict               # name -> (n, d) features: generated, val, train


def evaluate(model, data: EvalData, config: EvalConfig = EvalConfig()) -> Evaluation:
    """Every measure of `model` against `data`'s held-out takes. Deterministic for config.seed."""
    config.validate()
    val, train = data.val, data.train
    n_val = len(val)
    n = config.samples or SAMPLES_PER_GOAL * n_val
    seeds = {"samples": config.seed, "diversity": config.seed + 1,
             "bootstrap": config.seed + 2, "floor": config.seed + 3}
    fps = float(model.fps)
    if int(model.frames) != data.frames:
        raise ReachError(f"the model makes {model.frames} frames, the dataset holds {data.frames}")

    goal_index = np.arange(n) % n_val
    generated = _sample(model, val.pick[goal_index], val.place[goal_index], seeds["samples"])
    errors = measures.goal_errors(generated, val.pick[goal_index], val.place[goal_index])
    real_errors = measures.goal_errors(val.positions, val.pick, val.place)
    report = measures.goal_summary(errors, config.success_m)

    report["bone_length_error"] = measures.bone_length_error(generated, data.bone_lengths)
    floor = measures.estimate_floor(val.positions)
    report["foot_skating_ratio"] = measures.foot_skating_ratio(generated, floor, fps)
    report["jitter"] = {"generated": measures.jitter(generated, fps),
                        "real": measures.jitter(val.positions, val.fps)}
    if data.truth is not None:
        report["jitter"]["truth"] = measures.jitter(data.truth, data.truth_fps)

    # Diversity: K samples at each of M held-out goal pairs, against the K real takes (either
    # split) whose goals lie nearest each pair.
    pairs = goal_pairs_for_diversity(n_val, config.diversity_goals)
    k = config.diversity_k
    rep = np.repeat(pairs, k)
    fixed = _sample(model, val.pick[rep], val.place[rep], seeds["diversity"])
    fixed = fixed.reshape(len(pairs), k, *fixed.shape[1:])
    pool_goals = np.concatenate([train.goals, val.goals])
    pool = np.concatenate([train.positions, val.positions])
    groups = measures.nearest_goal_groups(val.goals[pairs], pool_goals, k)
    report["apd"] = {"generated": float(np.mean([measures.apd(s) for s in fixed])),
                     "real": float(np.mean([measures.apd(pool[g]) for g in groups]))}

    # Distributions: one sample per held-out goal pair against the held-out takes, equal sizes.
    space = measures.FeatureSpace.fit(train.positions, min(config.n_features, 16))
    size = min(n, n_val)
    f_gen = space.transform(generated[:size])
    f_val = space.transform(val.positions[:size])
    f_train = space.transform(train.positions)
    low, high = measures.bootstrap_frechet(f_gen, f_val, config.bootstrap, seeds["bootstrap"])
    floor_rng = np.random.default_rng(seeds["floor"])
    if len(train) >= size:
        floors = [measures.frechet_distance(f_train[floor_rng.choice(len(train), size, replace=False)], f_val)
                  for _ in range(config.floor_draws)]
    else:  # a training split smaller than the held-out one: the sizes stay equal from below
        floors = [measures.frechet_distance(f_train, f_val[floor_rng.choice(size, len(train), replace=False)])
                  for _ in range(config.floor_draws)]
    report["frechet"] = {"value": measures.frechet_distance(f_gen, f_val), "low": low, "high": high,
                         "floor": float(np.mean(floors))}
    precision, recall = measures.precision_recall(f_gen, f_val, config.pr_k)
    report["precision"], report["recall"] = precision, recall

    report["data"] = {"kind": data.kind, "statement": data_note(data.kind)}
    real_summary = measures.goal_summary(real_errors, config.success_m)
    report["extra"] = {
        "real_takes": {
            "goal_error_cm": real_summary["goal_error_cm"],
            "success_10cm": real_summary["success_10cm"],
            "bone_length_error": measures.bone_length_error(val.positions, data.bone_lengths),
            "foot_skating_ratio": measures.foot_skating_ratio(val.positions, floor, val.fps),
        },
        "root_drift_m": {"generated": measures.root_drift(generated),
                         "real": measures.root_drift(val.positions)},
        "high_frequency_energy": {"generated": measures.high_frequency_energy(generated),
                                  "real": measures.high_frequency_energy(val.positions)},
        "floor_y_m": {"feet_rest": floor, "dataset_floor_y_median": float(np.median(val.floor_y))},
        "frechet_floor_draws": [float(f) for f in floors],
        "sizes": {"generated": int(n), "held_out": n_val, "train": len(train),
                  "distribution_sets": int(size), "diversity_goal_pairs": int(len(pairs)),
                  "diversity_k": int(k), "truth_takes": len(data.truth_ids)},
        "generated_fps": fps,
    }
    if data.truth is not None:
        report["extra"]["high_frequency_energy"]["truth"] = measures.high_frequency_energy(data.truth)
    report["config"] = asdict(config) | {"samples": int(n)}
    report["seeds"] = seeds
    report["definitions"] = DEFINITIONS
    return Evaluation(report, generated, goal_index, errors, real_errors,
                      {"generated": f_gen, "val": f_val, "train": f_train})


def _sample(model, pick: np.ndarray, place: np.ndarray, seed: int) -> np.ndarray:
    out = np.asarray(model.sample(pick, place, n=len(pick), seed=seed), np.float64)
    if out.shape[0] != len(pick) or out.shape[2:] != (25, 3):
        raise ReachError(f"the model returned samples shaped {out.shape}, expected ({len(pick)}, T, 25, 3)")
    if not np.isfinite(out).all():
        raise ReachError("the model returned non-finite positions")
    return out


DEFINITIONS = {
    "goal_error_cm": "median over generated samples of the smallest distance from HandLeft, "
                     "HandRight or their midpoint to the pick goal over all frames (place: over "
                     "the frames after the pick frame), cm",
    "success_10cm": "fraction of samples within 10 cm of the pick goal, of the place goal, and of both",
    "bone_length_error": "mean |L - L_ref| / L_ref over the 24 bones and all frames, L_ref the dataset's shape",
    "foot_skating_ratio": "frames in which a foot under 5 cm above the floor (two consecutive frames) "
                          "moves faster than 0.5 m/s horizontally, also after a 5-frame moving "
                          "average, over T - 1; floor: 5th percentile of held-out real foot heights",
    "jitter": "mean over joints and frames of |third difference of position| x fps^3, m/s^3, "
              "with each clip's own frame rate (frames / action duration)",
    "apd": "mean pairwise L2 distance over all joints and frames of K samples at fixed goals, m; "
           "real: the K takes with the nearest goal pairs",
    "frechet": "Frechet distance between generated and held-out real motions in a PCA (16 axes, "
               "fitted on the training split) of per-dimension whitened positions, equal sizes, "
               "95 % bootstrap interval; floor: training against held-out real takes, same sizes",
    "precision_recall": "k-NN manifolds (Kynkaanniemi et al. 2019, k = 3) in the same feature space",
}


def evaluate_run(run_dir, dataset=None, out=None, config: EvalConfig = EvalConfig(),
                 progress=None, search=()) -> Evaluation:
    """Load RUN/model.pt and its dataset, evaluate, and write the report into `out`."""
    run_dir = Path(run_dir)
    model_path = run_dir / "model.pt"
    if not model_path.exists():
        raise InputFormatError(model_path, None, "no such file (has the run finished training?)")
    dataset = Path(dataset) if dataset is not None else run_dataset(run_dir)
    _note(progress, f"reading {dataset}")
    data = read_dataset(dataset, search)
    add_simulated_truth(data, search)
    from .generate import load_model

    _note(progress, f"loading {model_path}")
    model = load_model(model_path)
    _note(progress, f"sampling and measuring ({data.kind} data, {len(data.val)} held-out takes)")
    result = evaluate(model, data, config)
    result.report["run"] = str(run_dir)
    result.report["dataset"] = str(dataset)
    if out is not None:
        write_report(result, data, out)
        _note(progress, f"report written to {out}")
    return result


def _note(progress, message: str) -> None:
    if progress is not None:
        progress(message)


__all__ = ["EvalConfig", "Evaluation", "evaluate", "evaluate_run", "DEFINITIONS", "SAMPLES_PER_GOAL",
           "EvalData", "Split", "read_dataset", "run_dataset", "goal_pairs_for_diversity",
           "find_sessions", "data_kind", "data_note", "add_simulated_truth",
           "write_report", "report_markdown", "draw_charts", "draw_strip"]
