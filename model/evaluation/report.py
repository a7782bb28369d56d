"""The evaluation's report: report.json, report.md, one PNG chart per measure
(reach.viz.charts) and a strip of generated samples beside the held-out takes at the same
goals (reach.viz.render). Each file is written whole or not at all."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from reach.core.fileio import atomic_write_json, atomic_write_text
from reach.model.evaluation.data import EvalData, goal_pairs_for_diversity
from reach.viz.charts import (
    GENERATED_BGR,
    REAL_BGR,
    TRUTH_BGR,
    bar_chart,
    fmt,
    headroom,
    histogram_chart,
    scatter_chart,
    write_png,
)
from reach.viz.render import render_strip

if TYPE_CHECKING:
    from reach.model.evaluation.evaluate import Evaluation  # evaluate imports this module to write its report


def write_report(result: Evaluation, data: EvalData, out) -> list[Path]:
    """report.json, report.md and the PNGs into `out`; each file written whole or not at all."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    charts = draw_charts(result)
    written = []
    for name, image in charts.items():
        written.append(out / f"{name}.png")
        write_png(written[-1], image)
    written.append(out / "samples.png")
    draw_strip(result, data, written[-1], result.report["config"]["strip_goals"])
    atomic_write_json(out / "report.json", result.report)
    atomic_write_text(out / "report.md", report_markdown(result.report, [p.name for p in written]))
    return [out / "report.json", out / "report.md", *written]


def report_markdown(r: dict, images: list[str]) -> str:
    real = r["extra"]["real_takes"]
    jit, hf = r["jitter"], r["extra"]["high_frequency_energy"]
    f = r["frechet"]
    sizes = r["extra"]["sizes"]
    rows = [
        ("Goal error at pick, median (cm)", r["goal_error_cm"]["pick"], real["goal_error_cm"]["pick"], None),
        ("Goal error at place, median (cm)", r["goal_error_cm"]["place"], real["goal_error_cm"]["place"], None),
        ("Success at 10 cm: pick", r["success_10cm"]["pick"], real["success_10cm"]["pick"], None),
        ("Success at 10 cm: place", r["success_10cm"]["place"], real["success_10cm"]["place"], None),
        ("Success at 10 cm: both in one sample", r["success_10cm"]["both"], real["success_10cm"]["both"], None),
        ("Strict success (one effector): both", r["success_10cm_strict"]["both"],
         real["success_10cm_strict"]["both"], None),
        ("Bone-length error (fraction)", r["bone_length_error"], real["bone_length_error"], None),
        ("Foot skating ratio", r["foot_skating_ratio"], real["foot_skating_ratio"], None),
        ("Jitter (m/s^3)", jit["generated"], jit["real"], jit.get("truth")),
        ("High-frequency energy share", hf["generated"], hf["real"], hf.get("truth")),
        ("Root drift, horizontal path (m)", r["extra"]["root_drift_m"]["generated"],
         r["extra"]["root_drift_m"]["real"], None),
        ("Diversity APD at fixed goals (m)", r["apd"]["generated"], r["apd"]["real"], None),
    ]
    learned = r["learned"]
    lines = [
        "# Evaluation report", "",
        f"**learned: {'yes' if learned['verdict'] else 'no'}** ({learned['rule']}; checks: "
        + ", ".join(f"{k} {'pass' if v else 'fail'}" for k, v in learned["checks"].items()) + ").", "",
        f"**Data: {r['data']['statement']}.** Reported on the **{r['split']}** split"
        + (f" ({r['split_note']})" if r.get("split_note") else "") + ".", "",
        f"Run `{r.get('run', '?')}`, dataset `{r.get('dataset', '?')}`: {sizes['generated']} generated "
        f"motions at the goals of {sizes['held_out']} held-out takes; diversity from "
        f"{sizes['diversity_k']} samples at each of {sizes['diversity_goal_pairs']} goal pairs; "
        f"seeds {r['seeds']}."
        + (f" Goal-checked sampling: each generated motion is the best of {r['config']['candidates']} draws by "
           "the strict goal rule (the baselines and fresh data are not selected)."
           if r.get("config", {}).get("candidates", 1) > 1 else ""), "",
        "| Measure | Generated | Held-out real takes | Noise-free truth |",
        "|---|---|---|---|",
    ]
    for name, g, rv, t in rows:
        lines.append(f"| {name} | {fmt(g)} | {fmt(rv)} | {fmt(t)} |")
    lines += [
        f"| Frechet distance (95 % interval) | {fmt(f['value'])} ({fmt(f['low'])} to {fmt(f['high'])}) "
        f"| floor (train vs held-out): {fmt(f['floor'])} | |",
        f"| Precision / recall | {fmt(r['precision'])} / {fmt(r['recall'])} | | |",
        "",
        "## References at the same goals", "",
        "| Set | Strict success, both | Frechet (95 % interval) | APD (m) | Foot skating | Jitter |",
        "|---|---|---|---|---|---|",
    ]
    sets = [("model", _flat(r))] + ([("fresh data", r["fresh"])] if r.get("fresh") else []) \
        + [(f"baseline: {name}", b) for name, b in r["baselines"].items()]
    for name, m in sets:
        fr = m["frechet"]
        lines.append(f"| {name} | {fmt(m['success_10cm_strict']['both'])} | {fmt(fr['value'])} "
                     f"({fmt(fr['low'])} to {fmt(fr['high'])}) | {fmt(m['apd'])} | "
                     f"{fmt(m['foot_skating_ratio'])} | {fmt(m['jitter'])} |")
    lines += [
        "", f"Frechet floor at matched goals (fresh vs held-out): {fmt(f['floor_matched'])}.", "",
        "Real takes' own goal error is the check that the dataset's goals are where its "
        "(retargeted) hands were; it should be near 0. The APD of real takes is over the takes "
        "with the nearest goal pairs, so it also holds their goals' spread.", "",
        "## Definitions", "",
    ]
    lines += [f"- **{k}**: {v}." for k, v in r["definitions"].items()]
    if images:
        lines += ["", "## Figures", ""] + [f"![{name}]({name})" for name in images]
    return "\n".join(lines) + "\n"


def _flat(r: dict) -> dict:
    """The model's figures under the flat keys of the fresh and baseline sets."""
    return {"success_10cm_strict": r["success_10cm_strict"], "frechet": r["frechet"], "apd": r["apd"]["generated"],
            "foot_skating_ratio": r["foot_skating_ratio"], "jitter": r["jitter"]["generated"]}


def draw_charts(result: Evaluation) -> dict[str, np.ndarray]:
    """One chart per measure, keyed by file stem."""
    r = result.report
    real = r["extra"]["real_takes"]
    g, rc = GENERATED_BGR, REAL_BGR
    threshold_cm = r["config"]["success_m"] * 100
    charts = {
        "goal_error": np.hstack([
            histogram_chart("Pick error of generated samples", result.errors.pick * 100, threshold_cm),
            histogram_chart("Place error of generated samples", result.errors.place * 100, threshold_cm),
        ]),
        "success": bar_chart(
            f"Goal success at {threshold_cm:g} cm (generated)",
            ["pick", "place", "both in one sample", "both, one effector"],
            [r["success_10cm"][k] for k in ("pick", "place", "both")] + [r["success_10cm_strict"]["both"]],
            [g, g, g, g], "fraction", ymax=1.0),
        "bone_length_error": bar_chart(
            "Bone-length error", ["generated", "held-out real"],
            [r["bone_length_error"], real["bone_length_error"]], [g, rc], "mean |L - Lref| / Lref",
            ymax=max(0.01, headroom(r["bone_length_error"], real["bone_length_error"]))),
        "foot_skating": bar_chart(
            "Foot skating ratio", ["generated", "held-out real"],
            [r["foot_skating_ratio"], real["foot_skating_ratio"]], [g, rc], "fraction of frames",
            ymax=max(0.05, headroom(r["foot_skating_ratio"], real["foot_skating_ratio"]))),
        "jitter": bar_chart(
            "Jitter", ["generated", "held-out real", "noise-free truth"],
            [r["jitter"]["generated"], r["jitter"]["real"], r["jitter"].get("truth")],
            [g, rc, TRUTH_BGR], "m/s^3"),
        "apd": bar_chart(
            "Diversity at fixed goals (APD)", ["generated", "real, nearest goals"],
            [r["apd"]["generated"], r["apd"]["real"]], [g, rc], "metres"),
        "frechet": bar_chart(
            "Frechet distance to held-out takes", ["generated", "floor: train vs held-out"],
            [r["frechet"]["value"], r["frechet"]["floor"]], [g, rc], "feature units",
            errors=[(r["frechet"]["low"], r["frechet"]["high"]), None]),
        "precision_recall": bar_chart(
            "Precision and recall (k-NN manifolds)", ["precision", "recall"],
            [r["precision"], r["recall"]], [g, g], "fraction", ymax=1.0),
        "features": scatter_chart("Feature space: first two axes", result.features["generated"],
                                  result.features["val"]),
    }
    return charts


def draw_strip(result: Evaluation, data: EvalData, out_png: Path, n_goals: int = 4) -> np.ndarray:
    """Held-out takes, each above a generated sample at the same goals (reach.viz.render)."""

    val = data.held_out
    rows = goal_pairs_for_diversity(len(val), n_goals)
    motions, goals, highlight, titles, floors, frames = [], [], [], [], [], []
    even = set(np.linspace(0, data.frames - 1, 8).round().astype(int).tolist())
    for i in rows:
        sample = int(np.flatnonzero(result.goal_index == i)[0])
        pick_err, place_err = result.errors.pick[sample], result.errors.place[sample]
        for motion, hl, title in (
            (val.positions[i], (val.pick_frame[i], val.place_frame[i]), f"held-out {val.take_ids[i]}"),
            (result.generated[sample], (result.errors.pick_frame[sample], result.errors.place_frame[sample]),
             f"generated at its goals: pick {pick_err * 100:.1f} cm, place {place_err * 100:.1f} cm off"),
        ):
            motions.append(motion)
            goals.append((val.pick[i], val.place[i]))
            highlight.append(tuple(int(f) for f in hl))
            titles.append(title)
            floors.append(float(val.floor_y[i]))
        # The same frames in both rows of a pair, so they line up column by column.
        shown = sorted(even | set(highlight[-1]) | set(highlight[-2]))
        frames += [shown, shown]
    return render_strip(motions, goals, highlight, out_png, titles=titles, floor_y=floors, frames=frames)


__all__ = ["write_report", "report_markdown", "draw_charts", "draw_strip"]
