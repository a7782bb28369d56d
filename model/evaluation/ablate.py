"""`reach ablate`: the paper's ablations trained side by side and measured.

Variants, all with the same iterations (generator steps), each trained with --seeds training
seeds (default 3) so that every figure is a mean with its spread over seeds:
- default: the full model with reach's default (fast) training preset;
- paper: the full model with `--preset paper`, the paper preset (what the paper states, its open
  choices filled as model/config.py says);
- no-coord, absolute-root, absolute-positions: the paper's three ablations (Fig. Ablation),
  each on the base preset (the default unless told otherwise), so that each differs from
  `default` in the one thing the paper took away.

On the fast preset the losses that target the judged measures are switched off for every
variant (JUDGED_LOSSES_OFF: the jerk moment loss and the foot-sliding loss), so that no verdict
on jitter, high-frequency share or foot skating is confounded by a loss aimed at it; the
report says so. A verdict is given only where the difference of the means exceeds the spread
(the two standard deviations over seeds added); otherwise "no clear difference".

The paper judged its ablations only by eye. Each of its observations becomes a measure here,
compared with the full model of the same preset:
- no coordinate code: "from-the-book low-pass artefacts ... the feet are sliding over the
  ground ... temporally-smooth underwater motion" -> lower jitter, a smaller share of
  high-frequency energy, more foot skating;
- absolute root: "the entire skeleton drifts" -> a longer horizontal root path;
- absolute positions: "the distance along bones is free to change" -> bone-length error.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from reach.core.errors import ReachError
from reach.core.fileio import atomic_write_json, atomic_write_text
from reach.core.progress import NULL_PROGRESS, Progress
from reach.model.config import resolve
from reach.model.evaluation.evaluate import (
    EvalConfig,
    EvalData,
    add_simulated_truth,
    data_note,
    evaluate,
    goal_pairs_for_diversity,
    read_dataset,
    write_report,
)
from reach.model.evaluation.fresh import fresh_source
from reach.model.generate import load_model
from reach.model.train import train
from reach.viz.charts import fmt
from reach.viz.render import render_strip

log = logging.getLogger(__name__)

ABLATIONS = ("no-coord", "absolute-root", "absolute-positions")
JUDGED_LOSSES_OFF = {"smooth_weight": 0.0, "foot_weight": 0.0}
DEFAULT_SEEDS = 3
MARGIN = 0.10   # a difference under 10 % of the full model's figure is called no clear difference


@dataclass(frozen=True)
class Variant:
    name: str
    preset: str
    ablation: str


VARIANT_NAMES = ("default", "paper") + ABLATIONS


def variants(base_preset: str = "fast", names=None) -> list[Variant]:
    """The study's variants, all of them or those named (in the study's order). `default` is
    always among them: every claim is judged against it."""
    every = ([Variant("default", "fast", "none"), Variant("paper", "paper", "none")]
             + [Variant(a, base_preset, a) for a in ABLATIONS])
    if names is None:
        return every
    unknown = sorted(set(names) - set(VARIANT_NAMES))
    if unknown:
        raise ReachError(f"ablate: unknown variant {', '.join(unknown)} (known: {', '.join(VARIANT_NAMES)})")
    if "default" not in names:
        raise ReachError("ablate: the variants must include default: every claim is judged against it")
    return [v for v in every if v.name in names]


@dataclass(frozen=True)
class Claim:
    """One observation of the paper's and the measure that tests it."""

    variant: str
    saw: str                 # what the paper saw, in its words
    measure: str             # dotted path into the report
    label: str
    direction: int           # +1: the ablation should be higher than the full model, -1 lower


CLAIMS = (
    Claim("no-coord", "temporally smooth, low-passed ('underwater') motion",
          "jitter.generated", "jitter (m/s^3)", -1),
    Claim("no-coord", "no high-frequency information: low-pass artefacts",
          "extra.high_frequency_energy.generated", "high-frequency energy share", -1),
    Claim("no-coord", "the feet are sliding over the ground",
          "foot_skating_ratio", "foot skating ratio", +1),
    Claim("absolute-root", "the entire skeleton drifts",
          "extra.root_drift_m.generated", "root drift, horizontal path (m)", +1),
    Claim("absolute-positions", "bone lengths are not kept: the figure is non-rigid",
          "bone_length_error", "bone-length error", +1),
)

# Table rows: (label, dotted path into the report).
TABLE = (
    ("goal error pick, median cm", "goal_error_cm.pick"),
    ("goal error place, median cm", "goal_error_cm.place"),
    ("success 10 cm pick", "success_10cm.pick"),
    ("success 10 cm place", "success_10cm.place"),
    ("success 10 cm both", "success_10cm.both"),
    ("bone-length error", "bone_length_error"),
    ("foot skating ratio", "foot_skating_ratio"),
    ("jitter generated (m/s^3)", "jitter.generated"),
    ("jitter real (m/s^3)", "jitter.real"),
    ("jitter truth (m/s^3)", "jitter.truth"),
    ("high-frequency energy share", "extra.high_frequency_energy.generated"),
    ("root drift (m)", "extra.root_drift_m.generated"),
    ("APD generated (m)", "apd.generated"),
    ("APD real (m)", "apd.real"),
    ("Frechet", "frechet.value"),
    ("Frechet low", "frechet.low"),
    ("Frechet high", "frechet.high"),
    ("Frechet floor", "frechet.floor"),
    ("precision", "precision"),
    ("recall", "recall"),
    ("training time (s)", "training_s"),
)


def lookup(report: dict, dotted: str):
    node = report
    for key in dotted.split("."):
        if not isinstance(node, dict) or key not in node:
            return None
        node = node[key]
    return node


def verdict(claim: Claim, full: float | None, ablated: float | None, spread: float = 0.0) -> tuple[str, str]:
    """('bears out' | 'does not bear out' | 'no clear difference' | 'not measured', sentence).

    `full` and `ablated` are means over seeds, `spread` the sum of their standard deviations:
    a difference within it is no clear difference, whatever its sign."""
    if full is None or ablated is None:
        return "not measured", f"{claim.label}: not measured"
    scale = max(abs(full), 1e-12)
    change = (ablated - full) / scale
    said = "higher" if claim.direction > 0 else "lower"
    figures = f"{claim.label} {fmt(ablated)} against {fmt(full)} for the full model"
    if spread > 0 and abs(ablated - full) <= spread:
        return "no clear difference", (f"{figures}: the difference is within the spread over seeds "
                                       f"({fmt(spread)}), so the measure does not show the ablation {said}")
    if full == 0 and ablated == 0:
        return "no clear difference", f"{figures}: both zero, so the measure cannot tell them apart"
    if abs(change) < MARGIN and not (full == 0 and ablated != 0):
        return "no clear difference", (f"{figures} ({change:+.0%}): within {MARGIN:.0%}, so the "
                                       f"measure does not show the ablation {said}")
    if np.sign(ablated - full) == claim.direction:
        rel = " (the full model's is zero to float precision)" if abs(full) < 1e-6 else f" ({change:+.0%})"
        return "bears out", f"{figures}{rel}: {said}, as the paper saw"
    return "does not bear out", (f"{figures} ({change:+.0%}): the ablation is "
                                 f"{'lower' if said == 'higher' else 'higher'}, the opposite of "
                                 "what the paper saw")


@dataclass
class AblationResult:
    out: Path
    rows: dict                     # variant -> the first seed's report
    claims: list[dict]
    spread: dict = field(default_factory=dict)  # variant -> {table label: {mean, std, values}}
    files: list[Path] = field(default_factory=list)


def _train_default(dataset, run_dir: Path, variant: Variant, iterations: int | None, seed: int,
                   progress: Progress, settings: dict | None = None) -> float:
    """Train one variant with reach.model.train, its steps counted by `progress`; seconds
    spent. `settings` are training settings shared by every variant (e.g. a smaller batch);
    the variant's own win."""

    overrides = {**(settings or {}), "preset": variant.preset, "ablation": variant.ablation,
                 "seed": seed, "iterations": iterations}
    started = time.perf_counter()
    train(dataset, run_dir, resolve(overrides=overrides), progress=progress)
    return time.perf_counter() - started


def _load_default(run_dir: Path):
    return load_model(run_dir / "model.pt")


def _finished(run_dir: Path, variant: Variant, iterations: int | None, seed: int) -> bool:
    """A variant's run from an earlier, interrupted study with the same settings."""
    try:
        cfg = json.loads((run_dir / "config.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return False
    same = (cfg.get("preset") == variant.preset and cfg.get("ablation") == variant.ablation
            and cfg.get("seed") == seed and (iterations is None or cfg.get("iterations") == iterations))
    return same and (run_dir / "model.pt").exists()


def run_ablation(dataset, out, iterations: int | None = None, seed: int = 0,
                 base_preset: str = "fast", eval_config: EvalConfig | None = None,
                 progress: Progress = NULL_PROGRESS,
                 train_fn=_train_default, load_fn=_load_default, search=(),
                 settings: dict | None = None, seeds: int = DEFAULT_SEEDS, names=None) -> AblationResult:
    """Train every variant with `seeds` training seeds (seed, seed + 1, ...), evaluate each
    run on the test split, compare the means with their spread; write table.md/json, strips
    and report.md. Runs lie in OUT/runs/NAME/seed-S.

    A run that already lies finished with the same settings is evaluated again, not retrained,
    so an interrupted study continues where it stopped. `names` keeps only those variants
    (`default` among them), e.g. to leave out the paper preset where it cannot learn in the time.
    `progress` counts each variant's training steps; a line per run goes to this module's logger.
    """
    if seeds < 1:
        raise ReachError("ablate: --seeds must be at least 1")
    chosen = variants(base_preset, names)
    out = Path(out)
    settings = {**(JUDGED_LOSSES_OFF if base_preset == "fast" else {}), **(settings or {})}
    eval_config = replace(eval_config or EvalConfig(), seed=seed)
    data = read_dataset(dataset, search)
    add_simulated_truth(data, search)
    fresh = fresh_source(data, search)  # simulated once, then reused by every run's evaluation
    held = data.held_out
    per_seed = {}
    strip_goals = goal_pairs_for_diversity(len(held), 3)
    strips = {}
    runs = [(v, seed + i) for v in chosen for i in range(seeds)]
    for k, (variant, run_seed) in enumerate(runs, start=1):
        run_dir = out / "runs" / variant.name / f"seed-{run_seed}"
        tag = f"[{k}/{len(runs)}] {variant.name}, seed {run_seed}"
        if _finished(run_dir, variant, iterations, run_seed):
            log.info(f"{tag}: already trained in {run_dir}")
            seconds = _recorded_time(run_dir)
        else:
            if run_dir.exists() and any(run_dir.iterdir()):
                raise ReachError(f"{run_dir} holds a run with other settings (or an unfinished one); "
                                 "remove it or choose another --out")
            log.info(f"{tag}: training (preset {variant.preset}, ablation {variant.ablation})")
            seconds = train_fn(dataset, run_dir, variant, iterations, run_seed, progress, settings)
            atomic_write_json(run_dir / "ablate.json", {"training_s": seconds})
        log.info(f"{tag}: evaluating")
        model = load_fn(run_dir)
        result = evaluate(model, data, eval_config, fresh)
        result.report["run"], result.report["dataset"] = str(run_dir), str(dataset)
        result.report["variant"] = {"name": variant.name, "preset": variant.preset, "ablation": variant.ablation,
                                    "iterations": iterations, "seed": run_seed, "settings": settings}
        result.report["training_s"] = seconds
        write_report(result, data, run_dir / "evaluation")
        per_seed.setdefault(variant.name, []).append(result.report)
        if variant.name not in strips:
            picks, places = held.pick[strip_goals], held.place[strip_goals]
            strips[variant.name] = np.asarray(model.sample(picks, places, n=len(strip_goals), seed=seed))

    spread = {name: {label: _mean_std([lookup(r, path) for r in reports]) for label, path in TABLE}
              for name, reports in per_seed.items()}
    claims = []
    for c in CLAIMS:
        if c.variant not in per_seed:
            continue
        f = _mean_std([lookup(r, c.measure) for r in per_seed["default"]])
        a = _mean_std([lookup(r, c.measure) for r in per_seed[c.variant]])
        if f is None or a is None:
            word, sentence = verdict(c, None, None)
        else:
            word, sentence = verdict(c, f["mean"], a["mean"], f["std"] + a["std"])
        claims.append({"variant": c.variant, "paper_saw": c.saw, "measure": c.measure,
                       "full": None if f is None else f["mean"], "ablation": None if a is None else a["mean"],
                       "full_std": None if f is None else f["std"], "ablation_std": None if a is None else a["std"],
                       "verdict": word, "sentence": sentence})
    result = AblationResult(out, {name: reports[0] for name, reports in per_seed.items()}, claims, spread)
    result.files = _write_outputs(result, data, strips, strip_goals, iterations, seed, base_preset, seeds, settings)
    return result


def _mean_std(values) -> dict | None:
    """{mean, std (over seeds, 0 for one), values}, or None where any seed did not measure it."""
    if not values or any(v is None or isinstance(v, (dict, list)) for v in values):
        return None
    a = np.asarray(values, np.float64)
    return {"mean": float(a.mean()), "std": float(a.std(ddof=1)) if len(a) > 1 else 0.0,
            "values": a.tolist()}


def _recorded_time(run_dir: Path):
    try:
        return json.loads((run_dir / "ablate.json").read_text())["training_s"]
    except (FileNotFoundError, KeyError, json.JSONDecodeError):
        return None


def _write_outputs(result: AblationResult, data: EvalData, strips: dict, strip_goals,
                   iterations, seed, base_preset, seeds, settings) -> list[Path]:

    out = result.out
    names = list(result.rows)
    def mean(name, label):
        m = result.spread[name][label]
        return None if m is None else m["mean"]

    def cell(name, label):
        m = result.spread[name][label]
        return "-" if m is None else fmt(m["mean"]) + (f" ± {fmt(m['std'])}" if seeds > 1 else "")

    table = {"variants": {n: {label: mean(n, label) for label, _ in TABLE} for n in names},
             "spread": result.spread,
             "settings": {"iterations": iterations, "seed": seed, "seeds": seeds, "base_preset": base_preset,
                          "training_overrides": settings, "split": data.split,
                          "dataset": str(data.path), "data": data.kind},
             "full_model_learned": _learned(result.rows["default"]),
             "claims": result.claims}
    atomic_write_json(out / "table.json", table)
    md = ["| measure | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for label, _ in TABLE:
        md.append(f"| {label} | " + " | ".join(cell(n, label) for n in names) + " |")
    atomic_write_text(out / "table.md", "\n".join(md) + "\n")
    files = [out / "table.json", out / "table.md"]
    (out / "strips").mkdir(parents=True, exist_ok=True)
    for name, motions in strips.items():
        path = out / "strips" / f"{name}.png"
        held = data.held_out
        goals = [(held.pick[i], held.place[i]) for i in strip_goals]
        titles = [f"{name}: sample at the goals of held-out {held.take_ids[i]}" for i in strip_goals]
        render_strip(list(motions), goals, None, path, titles=titles,
                     floor_y=[float(held.floor_y[i]) for i in strip_goals])
        files.append(path)
    atomic_write_text(out / "report.md", _report(result, data, iterations, seed, base_preset, md, seeds, settings))
    files.append(out / "report.md")
    return files


def _report(result: AblationResult, data: EvalData, iterations, seed, base_preset, table_md, seeds,
            settings) -> str:
    statement = data_note(data.kind)
    off = ", ".join(f"{k} = {v:g}" for k, v in settings.items()) or "none"
    lines = [
        "# Ablation study", "",
        f"**Data: {statement}.** Measured on the {data.split} split.", "",
        f"Every variant trained for {iterations if iterations is not None else 'the default number of'} "
        f"iterations with {seeds} training seed(s) from {seed}; the ablations use the `{base_preset}` "
        "preset, as `default` does, so each differs from it in one thing. Figures are means over "
        "seeds (± the standard deviation); a verdict is given only where the difference of the means "
        "exceeds the two spreads added, and differences under "
        f"{MARGIN:.0%} are no clear difference either.", "",
        f"Training settings shared by every variant: {off}"
        + (" (the fast preset's jerk and foot-sliding losses are switched off, since they target the "
           "very measures that judge the ablations)." if base_preset == "fast" else "."), "",
    ]
    full = result.rows.get("default")
    if full and not _learned(full):
        lines += [
            f"**The full model has not learned the task at this budget** (learned: no; strict success at "
            f"both goals {full['success_10cm_strict']['both']:.0%}, Frechet {fmt(full['frechet']['value'])}; "
            f"checks {full['learned']['checks']}): every comparison below is "
            "between unfinished models and says little about the paper's claims. Train longer "
            "(--iterations).", ""]
    lines += [
        "## What the paper saw, measure by measure", "",
        "| ablation | the paper saw | measure | full model | ablation | verdict |",
        "|---|---|---|---|---|---|",
    ]
    for c in result.claims:
        lines.append(f"| {c['variant']} | {c['paper_saw']} | {c['measure']} | {fmt(c['full'])} | "
                     f"{fmt(c['ablation'])} | **{c['verdict']}** |")
    lines += [""]
    for c in result.claims:
        lines.append(f"- **{c['variant']}** ({c['paper_saw']}): {c['sentence']}.")
    lines += ["", "The paper's own preset (`paper`) against the default: "
              + _versus(result.rows.get("default"), result.rows.get("paper")), "",
              "## Every measure per variant", ""] + table_md + [
              "", "Samples of each variant at the same held-out goals: strips/NAME.png; each "
              "variant's full evaluation: runs/NAME/evaluation/report.md.", ""]
    return "\n".join(lines)


def _learned(report: dict) -> bool:
    """The evaluation's verdict (reach.model.evaluation.verdict) on the full model."""
    return bool(report["learned"]["verdict"])


def _versus(default: dict | None, paper: dict | None) -> str:
    if not default or not paper:
        return "not run in this study (left out with --variants)."
    return (f"goal success at 10 cm (both) {fmt(paper['success_10cm']['both'])} against "
            f"{fmt(default['success_10cm']['both'])}, Frechet {fmt(paper['frechet']['value'])} "
            f"against {fmt(default['frechet']['value'])} (floor {fmt(default['frechet']['floor'])}), "
            f"APD {fmt(paper['apd']['generated'])} against {fmt(default['apd']['generated'])}.")


__all__ = [
    "Variant",
    "variants",
    "VARIANT_NAMES",
    "Claim",
    "CLAIMS",
    "verdict",
    "run_ablation",
    "AblationResult",
    "lookup",
]
