"""The whole path end to end on a simulated lab session: what `reach demo` runs.

Each stage reads the previous stage's files, as the commands do, and a stage whose output is
already complete in the folder is not redone: a demo stopped part-way continues where it was.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

from reach.capture.operator import Operator, RecordOptions
from reach.capture.protocol import make_protocol, write_protocol
from reach.capture.session import Session
from reach.capture.sim.actor import SimSource
from reach.core.errors import ReachError
from reach.core.fileio import atomic_write_json
from reach.core.outcome import Outcome
from reach.core.progress import NULL_PROGRESS, Progress
from reach.dataset.build import BuildOptions, build_dataset
from reach.label.propose import label_session
from reach.label.store import LabelStore
from reach.label.truth import session_truth_errors
from reach.model.config import resolve
from reach.model.evaluation.evaluate import EvalConfig, evaluate_run
from reach.model.export import export_samples, sample_pairs
from reach.model.generate import load_model
from reach.model.train import train

log = logging.getLogger(__name__)


@dataclass
class DemoOptions:
    takes: int = 600          # the paper's size
    # Training budget, a cap for slower machines: on 2 cores the fast preset's 3000
    # iterations take about 7 minutes, and the other stages about 15 s; the target is 15.
    minutes: float | None = 11.0
    seed: int = 0
    samples_per_pair: int = 4
    sample_pairs: int = 3


def capture_stage(session_dir: Path, options: DemoOptions, progress: Progress = NULL_PROGRESS) -> dict:

    session = Session.create_or_open(session_dir, subject=f"sim-actor-{options.seed}", operator="reach demo",
                                     consent=False, sensor_kind="sim", protocol="protocol.csv")
    plans = make_protocol(options.takes, seed=options.seed)
    write_protocol(session_dir / "protocol.csv", plans)
    done = {e.metadata.get("plan_index") for e in session.entries() if e.status == "complete"}
    source = SimSource(seed=options.seed)
    todo = [p for p in plans if p.index not in done]
    Operator(session, source, todo, RecordOptions(speed=None), progress=progress, announce=False).run()
    return {"takes": options.takes, "recorded_now": len(todo)}


def label_stage(session_dir: Path) -> dict:

    session = Session.open(session_dir)
    store = LabelStore(session.root)
    summary = label_session(session, store)
    check = session_truth_errors(session, store)
    return {"summary": summary, "truth_check": {k: v for k, v in check.items() if not isinstance(v, list)}}


def build_stage(session_dir: Path, dataset_dir: Path, seed: int) -> dict:

    result = build_dataset([session_dir], dataset_dir, BuildOptions(seed=seed))
    if result.outcome is Outcome.NOTHING:
        raise ReachError(f"{dataset_dir}: nothing usable to build a dataset from")
    return {"used": len(result.used), "left_out": len(result.left_out), "outcome": result.outcome.value}


def train_stage(dataset_dir: Path, run_dir: Path, options: DemoOptions, progress: Progress = NULL_PROGRESS) -> dict:

    overrides = {"seed": options.seed}
    if options.minutes is not None:
        overrides["time_limit_s"] = options.minutes * 60.0
    config = resolve(overrides=overrides)
    resume = (run_dir / "checkpoint.pt").exists() and not (run_dir / "model.pt").exists()
    result = train(dataset_dir, run_dir, None if resume else config, resume=resume, progress=progress)
    if result.interrupted:
        raise ReachError("training was interrupted; run `reach demo` again to continue it")
    return {"iterations": result.iteration, "seconds": round(result.seconds, 1)}


def evaluate_stage(run_dir: Path, dataset_dir: Path, eval_dir: Path, seed: int) -> dict:

    result = evaluate_run(run_dir, dataset_dir, eval_dir, EvalConfig(seed=seed))
    return result.report


def samples_stage(run_dir: Path, dataset_dir: Path, samples_dir: Path, options: DemoOptions) -> list[str]:
    """Samples for a few held-out goal pairs, as a picture and an animation each."""
    import numpy as np
    import pandas as pd


    model = load_model(run_dir / "model.pt")
    takes = pd.read_parquet(dataset_dir / "takes.parquet", columns=["split", "pick", "place"])
    # The samples are drawn at the goals the figures are reported on: test, else val.
    val = takes[takes["split"] == "test"]
    if not len(val):
        val = takes[takes["split"] == "val"]
    if not len(val):
        val = takes
    rows = val.iloc[np.linspace(0, len(val) - 1, min(options.sample_pairs, len(val))).astype(int)]
    written = []
    for k, (_, row) in enumerate(rows.iterrows(), 1):
        pair = np.concatenate([np.asarray(row["pick"], float), np.asarray(row["place"], float)])
        samples = sample_pairs(model, pair, options.samples_per_pair, seed=options.seed + k)
        for ext in (".png", ".gif"):
            path = samples_dir / f"pair{k}{ext}"
            export_samples(path, samples, model)
            written.append(str(path))
    return written


def run_demo(out, options: DemoOptions | None = None, progress: Progress = NULL_PROGRESS) -> dict:
    """Capture, label, build, train, evaluate and render into `out`. Returns the summary.

    A line per stage goes to this module's logger (the library never prints); `progress`
    follows the capture (takes) and the training (iterations), which `reach demo` draws as
    progress bars.
    """
    options = options or DemoOptions()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"session": out / "session", "dataset": out / "dataset", "run": out / "run",
             "evaluation": out / "evaluation", "samples": out / "samples"}
    stages: dict = {}
    started = time.perf_counter()

    def timed(name, fn):
        t0 = time.perf_counter()
        result = fn()
        stages[name] = {"seconds": round(time.perf_counter() - t0, 1), **(result if isinstance(result, dict) else {})}
        log.info(f"[{name}] done in {stages[name]['seconds']} s")
        return result

    log.info(f"[capture] simulating {options.takes} takes into {paths['session']}")
    timed("capture", lambda: capture_stage(paths["session"], options, progress))
    log.info("[label] proposing labels from the motion")
    label = timed("label", lambda: label_stage(paths["session"]))
    check = label.get("truth_check") or {}
    if check.get("takes"):
        log.info(f"[label] against the simulator's truth: median goal error {check['median_goal_error_cm']:.2f} cm, "
            f"95th percentile {check['p95_goal_error_cm']:.2f} cm over {check['takes']} takes")
    if not (paths["dataset"] / "manifest.json").exists():
        log.info(f"[dataset] building {paths['dataset']}")
        timed("dataset", lambda: build_stage(paths["session"], paths["dataset"], options.seed))
    if not (paths["run"] / "model.pt").exists():
        log.info(f"[train] training the fast preset into {paths['run']}")
        timed("train", lambda: train_stage(paths["dataset"], paths["run"], options, progress))
    log.info(f"[evaluate] measuring against held-out takes into {paths['evaluation']}")
    report = timed("evaluate", lambda: evaluate_stage(paths["run"], paths["dataset"], paths["evaluation"],
                                                      options.seed))
    sample_files = samples_stage(paths["run"], paths["dataset"], paths["samples"], options)
    summary = {
        "out": str(out), "paths": {k: str(v) for k, v in paths.items()},
        "report": str(paths["evaluation"] / "report.json"), "samples": sample_files,
        "stages": stages, "seconds": round(time.perf_counter() - started, 1),
        "headline": headline(report),
    }
    atomic_write_json(out / "demo.json", summary)
    return summary


def headline(report: dict) -> dict:
    s, g, f, a = report["success_10cm"], report["goal_error_cm"], report["frechet"], report["apd"]
    strict, learned = report["success_10cm_strict"], report["learned"]
    return {
        "learned": learned["verdict"], "learned_checks": learned["checks"], "split": report["split"],
        "success_strict_both_10cm": strict["both"],
        "success_both_10cm": s["both"], "success_pick_10cm": s["pick"], "success_place_10cm": s["place"],
        "goal_error_pick_cm": g["pick"], "goal_error_place_cm": g["place"],
        "frechet": f["value"], "frechet_floor": f["floor"],
        # What the verdict compares with (null on real data): fresh takes at the same goals.
        "frechet_fresh": f.get("floor_matched"),
        "apd_generated": a["generated"], "apd_real": a["real"],
        "apd_fresh": (report.get("fresh") or {}).get("apd"),
        "bone_length_error": report["bone_length_error"], "data": report.get("data"),
    }


def format_headline(h: dict) -> str:
    return json.dumps(h)
