"""`reach ablate`: the paper's ablations trained side by side and measured.

Variants, all with the same iterations (generator steps) and seed:
- default: the full model with reach's default (fast) training preset;
- paper: the full model with `--preset paper`, the paper's method exactly;
- no-coord, absolute-root, absolute-positions: the paper's three ablations (Fig. Ablation),
  each on the base preset (the default unless told otherwise), so that each differs from
  `default` in the one thing the paper took away.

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
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import ReachError
from ..fileio import atomic_write_json, atomic_write_text
from .evaluate import (EvalConfig, EvalData, add_simulated_truth, data_note, evaluate, goal_pairs_for_diversity,
                       read_dataset, write_report)
from .charts import fmt

ABLATIONS = ("no-coord", "absolute-root", "absolute-positions")
MARGIN = 0.10   # a difference under 10 % of the full model's figure is called no clear difference


@dataclass(frozen=True)
class Variant:
    name: str
    preset: str
    ablation: str


def variants(base_preset: str = "fast") -> list[Variant]:
    return ([Variant("default", "fast", "none"), Variant("paper", "paper", "none")]
            + [Variant(a, base_preset, a) for a in ABLATIONS])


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


def verdict(claim: Claim, full: float | None, ablated: float | None) -> tuple[str, str]:
    """('bears out' | 'does not bear out' | 'no clear difference' | 'not measured', sentence)."""
    if full is None or ablated is None:
        return "not measured", f"{claim.label}: not measured"
    scale = max(abs(full), 1e-12)
    change = (ablated - full) / scale
    said = "higher" if claim.direction > 0 else "lower"
    figures = f"{claim.label} {fmt(ablated)} against {fmt(full)} for the full model"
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
    rows: dict                     # variant -> report
    claims: list[dict]
    files: list[Path] = field(default_factory=list)


def _train_default(dataset, run_dir: Path, variant: Variant, iterations: int | None, seed: int,
                   on_step, settings: dict | None = None) -> float:
    """Train one variant with reach.model.train; seconds spent. `settings` are training
    settings shared by every variant (e.g. a smaller batch); the variant's own win."""
    from .config import resolve
    from .train import train

    overrides = {**(settings or {}), "preset": variant.preset, "ablation": variant.ablation,
                 "seed": seed, "iterations": iterations}
    started = time.perf_counter()
    train(dataset, run_dir, resolve(overrides=overrides), on_step=on_step)
    return time.perf_counter() - started


def _load_default(run_dir: Path):
    from .generate import load_model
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
                 progress: Callable[[str], None] | None = None, on_step=None,
                 train_fn=_train_default, load_fn=_load_default, search=(),
                 settings: dict | None = None) -> AblationResult:
    """Train, evaluate and compare every variant; write table.md/json, strips and report.md.

    A variant whose run already lies finished in OUT/runs/NAME with the same settings is
    evaluated again, not retrained, so an interrupted study continues where it stopped.
    """
    out = Path(out)
    say = progress or (lambda message: None)
    eval_config = replace(eval_config or EvalConfig(), seed=seed)
    data = read_dataset(dataset, search)
    add_simulated_truth(data, search)
    rows, timings = {}, {}
    strip_goals = goal_pairs_for_diversity(len(data.val), 3)
    strips = {}
    for k, variant in enumerate(variants(base_preset), start=1):
        run_dir = out / "runs" / variant.name
        if _finished(run_dir, variant, iterations, seed):
            say(f"[{k}/5] {variant.name}: already trained in {run_dir}")
            timings[variant.name] = _recorded_time(run_dir)
        else:
            if run_dir.exists() and any(run_dir.iterdir()):
                raise ReachError(f"{run_dir} holds a run with other settings (or an unfinished one); "
                                 "remove it or choose another --out")
            say(f"[{k}/5] {variant.name}: training (preset {variant.preset}, ablation {variant.ablation})")
            step = (lambda i, n, losses, v=variant.name: on_step(v, i, n, losses)) if on_step else None
            seconds = (train_fn(dataset, run_dir, variant, iterations, seed, step, settings) if settings
                       else train_fn(dataset, run_dir, variant, iterations, seed, step))
            timings[variant.name] = seconds
            atomic_write_json(run_dir / "ablate.json", {"training_s": seconds})
        say(f"[{k}/5] {variant.name}: evaluating")
        model = load_fn(run_dir)
        result = evaluate(model, data, eval_config)
        result.report["run"], result.report["dataset"] = str(run_dir), str(dataset)
        result.report["variant"] = {"name": variant.name, "preset": variant.preset,
                                    "ablation": variant.ablation, "iterations": iterations, "seed": seed}
        result.report["training_s"] = timings[variant.name]
        write_report(result, data, run_dir / "evaluation")
        rows[variant.name] = result.report
        picks, places = data.val.pick[strip_goals], data.val.place[strip_goals]
        strips[variant.name] = np.asarray(model.sample(picks, places, n=len(strip_goals), seed=seed))

    claims = []
    full = rows["default"]
    for c in CLAIMS:
        if c.variant not in rows:
            continue
        f, a = lookup(full, c.measure), lookup(rows[c.variant], c.measure)
        word, sentence = verdict(c, f, a)
        claims.append({"variant": c.variant, "paper_saw": c.saw, "measure": c.measure,
                       "full": f, "ablation": a, "verdict": word, "sentence": sentence})
    result = AblationResult(out, rows, claims)
    result.files = _write_outputs(result, data, strips, strip_goals, iterations, seed, base_preset)
    return result


def _recorded_time(run_dir: Path):
    try:
        return json.loads((run_dir / "ablate.json").read_text())["training_s"]
    except (FileNotFoundError, KeyError, json.JSONDecodeError):
        return None


def _write_outputs(result: AblationResult, data: EvalData, strips: dict, strip_goals,
                   iterations, seed, base_preset) -> list[Path]:
    from ..dataset.render import render_strip

    out = result.out
    names = list(result.rows)
    table = {"variants": {n: {label: lookup(r, path) for label, path in TABLE} for n, r in result.rows.items()},
             "settings": {"iterations": iterations, "seed": seed, "base_preset": base_preset,
                          "dataset": str(data.path), "data": data.kind},
             "full_model_learned": _learned(result.rows["default"]),
             "claims": result.claims}
    atomic_write_json(out / "table.json", table)
    md = ["| measure | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for label, path in TABLE:
        md.append(f"| {label} | " + " | ".join(fmt(lookup(result.rows[n], path)) for n in names) + " |")
    atomic_write_text(out / "table.md", "\n".join(md) + "\n")
    files = [out / "table.json", out / "table.md"]
    (out / "strips").mkdir(parents=True, exist_ok=True)
    for name, motions in strips.items():
        path = out / "strips" / f"{name}.png"
        goals = [(data.val.pick[i], data.val.place[i]) for i in strip_goals]
        titles = [f"{name}: sample at the goals of held-out {data.val.take_ids[i]}" for i in strip_goals]
        render_strip(list(motions), goals, None, path, titles=titles,
                     floor_y=[float(data.val.floor_y[i]) for i in strip_goals])
        files.append(path)
    atomic_write_text(out / "report.md", _report(result, data, iterations, seed, base_preset, md))
    files.append(out / "report.md")
    return files


def _report(result: AblationResult, data: EvalData, iterations, seed, base_preset, table_md) -> str:
    statement = data_note(data.kind)
    lines = [
        "# Ablation study", "",
        f"**Data: {statement}.**", "",
        f"Every variant trained for {iterations if iterations is not None else 'the default number of'} "
        f"iterations with seed {seed}; the ablations use the `{base_preset}` preset, as `default` "
        "does, so each differs from it in one thing. One training run per variant: a difference "
        "smaller than the spread between seeds would not show here, so read small differences "
        f"as no difference (under {MARGIN:.0%} is reported as such).", "",
    ]
    full = result.rows.get("default")
    if full and not _learned(full):
        lines += [
            f"**The full model has not learned the task at this budget** (goal success at 10 cm "
            f"at both goals {full['success_10cm']['both']:.0%}, Frechet {fmt(full['frechet']['value'])} "
            f"against a floor of {fmt(full['frechet']['floor'])}): every comparison below is "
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
    """The issue's quality bar for a trained model: most samples reach both goals and the
    distribution sits within twice its floor."""
    return report["success_10cm"]["both"] >= 0.8 and report["frechet"]["value"] <= 2 * report["frechet"]["floor"]


def _versus(default: dict | None, paper: dict | None) -> str:
    if not default or not paper:
        return "not run."
    return (f"goal success at 10 cm (both) {fmt(paper['success_10cm']['both'])} against "
            f"{fmt(default['success_10cm']['both'])}, Frechet {fmt(paper['frechet']['value'])} "
            f"against {fmt(default['frechet']['value'])} (floor {fmt(default['frechet']['floor'])}), "
            f"APD {fmt(paper['apd']['generated'])} against {fmt(default['apd']['generated'])}.")


__all__ = ["Variant", "variants", "Claim", "CLAIMS", "verdict", "run_ablation", "AblationResult", "lookup"]
