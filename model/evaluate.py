"""`reach evaluate`: measure a trained model against the held-out takes of its dataset.

The model is sampled at the goals of the held-out (val) takes, each goal pair in turn, and for
diversity K times at each of M held-out goal pairs. Every figure is computed by
reach.model.measures; this module gathers the data, runs the measures and writes the report
(report.json, report.md, PNG charts from reach.model.charts, a strip of samples beside real takes).

Anything that samples: `model.sample(pick (n, 3), place (n, 3), n, seed) -> (n, T, 25, 3)`
metres, body frame, plus `.fps` and `.frames`; reach.model.generate.load_model gives one, and
tests pass fakes with the same interface.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputFormatError, ReachError
from ..fileio import atomic_write_json, atomic_write_text, read_json_object
from . import measures as M
from .charts import (GENERATED_BGR, REAL_BGR, TRUTH_BGR, bar_chart, fmt, headroom, histogram_chart, scatter_chart,
                     write_png)

SAMPLES_PER_GOAL = 4

SIMULATED_NOTE = ("simulated: every figure here is measured against a simulator this project "
                  "wrote (reach.capture.sim), not against people; it shows the pipeline works "
                  "on data whose truth is known, not how well real human motion is modelled")
REAL_NOTE = "real: the takes were recorded from people by a sensor"
MIXED_NOTE = "mixed: some takes are simulated by reach's own actor, some were recorded from people"
UNKNOWN_NOTE = ("unknown: the dataset's input sessions were not found, so it cannot say "
                "whether its takes were simulated or recorded")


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
    success_m: float = M.SUCCESS_M
    strip_goals: int = 4         # goal pairs in the samples-beside-real strip

    def validate(self) -> "EvalConfig":
        if self.samples is not None and self.samples < 2:
            raise ReachError("evaluate: --samples must be at least 2")
        if self.diversity_k < 2 or self.diversity_goals < 1:
            raise ReachError("evaluate: diversity needs K >= 2 samples at M >= 1 goal pairs")
        return self


# --- data ----------------------------------------------------------------------------------
@dataclass
class Split:
    """One split's takes as arrays (retargeted positions, body frame)."""

    take_ids: list[str]
    sessions: list[str]
    positions: np.ndarray   # (N, T, 25, 3)
    pick: np.ndarray        # (N, 3)
    place: np.ndarray       # (N, 3)
    fps: np.ndarray         # (N,) the clip's own rate: frames / action duration
    floor_y: np.ndarray     # (N,)
    mirrored: np.ndarray    # (N,) bool
    duration_s: np.ndarray  # (N,)
    pick_frame: np.ndarray  # (N,) labelled frames, resampled
    place_frame: np.ndarray

    def __len__(self) -> int:
        return len(self.take_ids)

    @property
    def goals(self) -> np.ndarray:
        return np.concatenate([self.pick, self.place], axis=1)


@dataclass
class EvalData:
    path: Path
    manifest: dict
    train: Split
    val: Split
    kind: str = "unknown"           # simulated | real | mixed | unknown
    truth: np.ndarray | None = None  # (n, T, 25, 3) noise-free val takes, resampled alike
    truth_fps: np.ndarray | None = None
    truth_ids: list[str] = field(default_factory=list)

    @property
    def frames(self) -> int:
        return int(self.manifest["frames"])

    @property
    def bone_lengths(self) -> np.ndarray:
        return np.asarray(self.manifest["bone_lengths"], np.float64)


_COLUMNS = ("take_id", "session", "split", "mirrored", "pick", "place", "floor_y",
            "duration_s", "pick_frame", "place_frame", "positions")


def _flat(column) -> np.ndarray:
    return np.concatenate([c.flatten().to_numpy(zero_copy_only=False) for c in column.chunks]
                          or [np.zeros(0)])


def read_dataset(path, search=()) -> EvalData:
    """The dataset's manifest and both splits, checked against the format contract.

    `search`: folders where the input sessions may be (see find_sessions)."""
    import pyarrow.parquet as pq

    path = Path(path)
    manifest_path, takes_path = path / "manifest.json", path / "takes.parquet"
    for p in (manifest_path, takes_path):
        if not p.exists():
            raise InputFormatError(p, None, "no such file (not a dataset folder?)")
    try:
        manifest = json.loads(manifest_path.read_text())
    except json.JSONDecodeError as exc:
        raise InputFormatError(manifest_path, f"line {exc.lineno}", f"not valid JSON: {exc.msg}") from None
    for key in ("frames", "bone_lengths", "mean_duration_s"):
        if key not in manifest:
            raise InputFormatError(manifest_path, key, "missing")
    frames = int(manifest["frames"])
    try:
        table = pq.read_table(takes_path, columns=list(_COLUMNS))
    except Exception as exc:  # pyarrow raises several types for missing columns or bad files
        raise InputFormatError(takes_path, None, f"cannot read the columns {', '.join(_COLUMNS)}: {exc}") from None
    n = table.num_rows
    positions = _flat(table.column("positions")).astype(np.float64)
    if positions.size != n * frames * 75:
        raise InputFormatError(takes_path, "column positions",
                               f"expected {frames} x 25 x 3 values per take (manifest frames {frames})")
    positions = positions.reshape(n, frames, 25, 3)
    pick = _flat(table.column("pick")).astype(np.float64).reshape(n, 3)
    place = _flat(table.column("place")).astype(np.float64).reshape(n, 3)
    duration = table.column("duration_s").to_numpy().astype(np.float64)
    ids = table.column("take_id").to_pylist()
    bad = np.flatnonzero(~(duration > 0))
    if len(bad):
        raise InputFormatError(takes_path, f"row {bad[0]} (take {ids[bad[0]]})", "duration_s must be positive")
    split = np.array(table.column("split").to_pylist())
    sessions = table.column("session").to_pylist()
    floor_y = table.column("floor_y").to_numpy().astype(np.float64)
    mirrored = np.asarray(table.column("mirrored").to_pylist(), bool)
    pick_frame = table.column("pick_frame").to_numpy().astype(int)
    place_frame = table.column("place_frame").to_numpy().astype(int)

    def part(name: str) -> Split:
        rows = np.flatnonzero(split == name)
        return Split([ids[i] for i in rows], [sessions[i] for i in rows], positions[rows],
                     pick[rows], place[rows], frames / duration[rows], floor_y[rows],
                     mirrored[rows], duration[rows], pick_frame[rows], place_frame[rows])

    train, val = part("train"), part("val")
    if len(val) < 4 or len(train) < 4:
        raise InputFormatError(takes_path, "column split",
                               f"evaluation needs at least 4 train and 4 val takes, found "
                               f"{len(train)} and {len(val)}")
    data = EvalData(path, manifest, train, val)
    data.kind = data_kind(manifest, find_sessions(manifest, path, search))
    return data


def find_sessions(manifest: dict, dataset_path: Path, search=()) -> dict[str, Path]:
    """The dataset's input sessions that can be found, by name -> folder.

    The manifest names sessions by folder name only, so they are looked for in `search` (a
    session folder or a folder holding sessions), beside the dataset and in the working
    directory; a candidate counts only if its take files hash as the manifest recorded.
    """
    from ..fileio import sha256_file

    wanted: dict[str, list[dict]] = {}
    for entry in manifest.get("inputs", []):
        wanted.setdefault(str(entry.get("session", "")), []).append(entry)
    places = [Path(p) for p in search] + [dataset_path.parent, Path.cwd()]
    found = {}
    for name, entries in wanted.items():
        for place in places:
            for candidate in (place, place / name):
                if candidate.name != name or not (candidate / "session.json").exists():
                    continue
                probes = [entries[0], entries[len(entries) // 2], entries[-1]]
                takes = [candidate / "takes" / f"{p.get('take')}.arrows" for p in probes]
                if all(t.exists() and sha256_file(t) == p.get("sha256") for t, p in zip(takes, probes)):
                    found[name] = candidate
                    break
            if name in found:
                break
    return found


def data_kind(manifest: dict, sessions: dict[str, Path]) -> str:
    """simulated | real | mixed | unknown, from the sources of the dataset's input takes.

    A take's own metadata decides (a replayed take counts as what it replays); a session that
    cannot be found falls back on the sensor kind its summary in the manifest records.
    """
    from ..capture.takefile import read_metadata

    sensor = {s.get("name"): ((s.get("sensor") or {}).get("kind")) for s in manifest.get("sessions", [])}
    sources = set()
    for entry in manifest.get("inputs", []):
        if not entry.get("used", True):
            continue
        name = str(entry.get("session", ""))
        source = None
        if name in sessions:
            try:
                meta = read_metadata(sessions[name] / "takes" / f"{entry.get('take')}.arrows")
                source = meta.get("original_source") if meta.get("source") == "replay" else meta.get("source")
            except Exception:
                source = None
        if source is None:
            source = {"sim": "sim", "replay": None, None: None}.get(sensor.get(name), "sensor")
        sources.add(source)
    if not sources or None in sources:
        return "unknown"
    if sources == {"sim"}:
        return "simulated"
    return "mixed" if "sim" in sources else "real"


# --- the evaluation ------------------------------------------------------------------------
@dataclass
class Evaluation:
    """The report (plain JSON types) and the arrays the charts and strips are drawn from."""

    report: dict
    generated: np.ndarray        # (n, T, 25, 3) at the held-out goals, goal pair i % n_val
    goal_index: np.ndarray       # (n,) the held-out take each generated sample answers
    errors: M.GoalErrors
    real_errors: M.GoalErrors
    features: dict               # name -> (n, d) features: generated, val, train


def goal_pairs_for_diversity(n_val: int, m: int) -> np.ndarray:
    """M held-out takes spread evenly over the split (its order is the builder's, seeded)."""
    return np.unique(np.linspace(0, n_val - 1, min(m, n_val)).round().astype(int))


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
    errors = M.goal_errors(generated, val.pick[goal_index], val.place[goal_index])
    real_errors = M.goal_errors(val.positions, val.pick, val.place)
    report = M.goal_summary(errors, config.success_m)

    report["bone_length_error"] = M.bone_length_error(generated, data.bone_lengths)
    floor = M.estimate_floor(val.positions)
    report["foot_skating_ratio"] = M.foot_skating_ratio(generated, floor, fps)
    report["jitter"] = {"generated": M.jitter(generated, fps), "real": M.jitter(val.positions, val.fps)}
    if data.truth is not None:
        report["jitter"]["truth"] = M.jitter(data.truth, data.truth_fps)

    # Diversity: K samples at each of M held-out goal pairs, against the K real takes (either
    # split) whose goals lie nearest each pair.
    pairs = goal_pairs_for_diversity(n_val, config.diversity_goals)
    k = config.diversity_k
    rep = np.repeat(pairs, k)
    fixed = _sample(model, val.pick[rep], val.place[rep], seeds["diversity"])
    fixed = fixed.reshape(len(pairs), k, *fixed.shape[1:])
    pool_goals = np.concatenate([train.goals, val.goals])
    pool = np.concatenate([train.positions, val.positions])
    groups = M.nearest_goal_groups(val.goals[pairs], pool_goals, k)
    report["apd"] = {"generated": float(np.mean([M.apd(s) for s in fixed])),
                     "real": float(np.mean([M.apd(pool[g]) for g in groups]))}

    # Distributions: one sample per held-out goal pair against the held-out takes, equal sizes.
    space = M.FeatureSpace.fit(train.positions, min(config.n_features, 16))
    size = min(n, n_val)
    f_gen = space.transform(generated[:size])
    f_val = space.transform(val.positions[:size])
    f_train = space.transform(train.positions)
    low, high = M.bootstrap_frechet(f_gen, f_val, config.bootstrap, seeds["bootstrap"])
    floor_rng = np.random.default_rng(seeds["floor"])
    if len(train) >= size:
        floors = [M.frechet_distance(f_train[floor_rng.choice(len(train), size, replace=False)], f_val)
                  for _ in range(config.floor_draws)]
    else:  # a training split smaller than the held-out one: the sizes stay equal from below
        floors = [M.frechet_distance(f_train, f_val[floor_rng.choice(size, len(train), replace=False)])
                  for _ in range(config.floor_draws)]
    report["frechet"] = {"value": M.frechet_distance(f_gen, f_val), "low": low, "high": high,
                         "floor": float(np.mean(floors))}
    precision, recall = M.precision_recall(f_gen, f_val, config.pr_k)
    report["precision"], report["recall"] = precision, recall

    report["data"] = {"kind": data.kind, "statement": data_note(data.kind)}
    real_summary = M.goal_summary(real_errors, config.success_m)
    report["extra"] = {
        "real_takes": {
            "goal_error_cm": real_summary["goal_error_cm"],
            "success_10cm": real_summary["success_10cm"],
            "bone_length_error": M.bone_length_error(val.positions, data.bone_lengths),
            "foot_skating_ratio": M.foot_skating_ratio(val.positions, floor, val.fps),
        },
        "root_drift_m": {"generated": M.root_drift(generated), "real": M.root_drift(val.positions)},
        "high_frequency_energy": {"generated": M.high_frequency_energy(generated),
                                  "real": M.high_frequency_energy(val.positions)},
        "floor_y_m": {"feet_rest": floor, "dataset_floor_y_median": float(np.median(val.floor_y))},
        "frechet_floor_draws": [float(f) for f in floors],
        "sizes": {"generated": int(n), "held_out": n_val, "train": len(train),
                  "distribution_sets": int(size), "diversity_goal_pairs": int(len(pairs)),
                  "diversity_k": int(k), "truth_takes": len(data.truth_ids)},
        "generated_fps": fps,
    }
    if data.truth is not None:
        report["extra"]["high_frequency_energy"]["truth"] = M.high_frequency_energy(data.truth)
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


def data_note(kind: str) -> str:
    return {"simulated": SIMULATED_NOTE, "real": REAL_NOTE, "mixed": MIXED_NOTE}.get(kind, UNKNOWN_NOTE)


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
    load_truth(data, search)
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


def run_dataset(run_dir: Path) -> Path:
    """The dataset a run was trained on, from RUN/config.json's "dataset"."""
    config_path = run_dir / "config.json"
    config = read_json_object(config_path, "no such file; pass --dataset")
    if not config.get("dataset"):
        raise InputFormatError(config_path, "dataset", "missing; pass --dataset")
    recorded = Path(config["dataset"])
    # A relative path was relative to wherever training ran: try there, then beside the run.
    for path in (recorded, run_dir / recorded, run_dir.parent / recorded.name):
        if (path / "manifest.json").exists():
            return path
    raise InputFormatError(config_path, "dataset", f"{recorded} is not a dataset folder seen from "
                           "here; pass --dataset")


# --- simulated truth -----------------------------------------------------------------------
def load_truth(data: EvalData, search=()) -> None:
    """On simulated data: the held-out takes' noise-free truth, resampled as the builder
    resampled the takes (reach.dataset.build.prepare_take: the labelled segment, widened to
    hold the pick and place frames, linearly interpolated on the timestamps) and set to the
    dataset's shape as its positions are. Mirror images are left out (they repeat a take).
    The floor levelling is not applied: it is a rotation, which neither jitter nor the
    spectral measures see.

    A take whose truth file is missing, or whose label no longer gives the duration the
    dataset recorded (relabelled since the build), is skipped; report.json counts the takes
    used.
    """
    if data.kind != "simulated":
        return
    from ..dataset.build import resample
    from ..dataset.labels import LabelStore
    from ..dataset.representation import retarget

    sessions = find_sessions(data.manifest, data.path, search)
    rotations = np.asarray(data.manifest["reference_rotations"], np.float64)
    labels: dict[str, dict] = {}
    motions, fps, ids = [], [], []
    val = data.val
    for i, take_id in enumerate(val.take_ids):
        name = val.sessions[i]
        if val.mirrored[i] or name not in sessions:
            continue
        take = take_id.split("/", 1)[1]
        truth_path = sessions[name] / "takes" / f"{take}.truth.npz"
        if not truth_path.exists():
            continue
        if name not in labels:
            labels[name] = LabelStore(sessions[name]).load()
        label = labels[name].get(take)
        if label is None or label.pick_frame is None or label.place_frame is None:
            continue
        with np.load(truth_path) as z:
            positions = z["positions"].astype(np.float64)
            times = (z["timestamps"] - z["timestamps"][0]) / 1e7
        n = len(times)
        pf, qf = label.pick_frame, label.place_frame
        start, end = label.segment if label.segment else (0, n - 1)
        start, end = max(0, min(start, pf)), min(n - 1, max(end, qf))
        span = times[end] - times[start]
        if abs(span - val.duration_s[i]) > 1e-3:
            continue
        resampled = resample(times, positions, np.linspace(times[start], times[end], data.frames))
        motions.append(retarget(resampled - resampled[0, 0], data.bone_lengths, rotations))
        fps.append(data.frames / span)
        ids.append(take_id)
    if motions:
        data.truth, data.truth_fps, data.truth_ids = np.stack(motions), np.array(fps), ids


# --- the report ----------------------------------------------------------------------------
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
        ("Bone-length error (fraction)", r["bone_length_error"], real["bone_length_error"], None),
        ("Foot skating ratio", r["foot_skating_ratio"], real["foot_skating_ratio"], None),
        ("Jitter (m/s^3)", jit["generated"], jit["real"], jit.get("truth")),
        ("High-frequency energy share", hf["generated"], hf["real"], hf.get("truth")),
        ("Root drift, horizontal path (m)", r["extra"]["root_drift_m"]["generated"],
         r["extra"]["root_drift_m"]["real"], None),
        ("Diversity APD at fixed goals (m)", r["apd"]["generated"], r["apd"]["real"], None),
    ]
    lines = [
        "# Evaluation report", "",
        f"**Data: {r['data']['statement']}.**", "",
        f"Run `{r.get('run', '?')}`, dataset `{r.get('dataset', '?')}`: {sizes['generated']} generated "
        f"motions at the goals of {sizes['held_out']} held-out takes; diversity from "
        f"{sizes['diversity_k']} samples at each of {sizes['diversity_goal_pairs']} goal pairs; "
        f"seeds {r['seeds']}.", "",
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
        "Real takes' own goal error is the check that the dataset's goals are where its "
        "(retargeted) hands were; it should be near 0. The APD of real takes is over the takes "
        "with the nearest goal pairs, so it also holds their goals' spread.", "",
        "## Definitions", "",
    ]
    lines += [f"- **{k}**: {v}." for k, v in r["definitions"].items()]
    if images:
        lines += ["", "## Figures", ""] + [f"![{name}]({name})" for name in images]
    return "\n".join(lines) + "\n"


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
            f"Goal success at {threshold_cm:g} cm (generated)", ["pick", "place", "both in one sample"],
            [r["success_10cm"][k] for k in ("pick", "place", "both")], [g, g, g], "fraction", ymax=1.0),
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
    """Held-out takes, each above a generated sample at the same goals (reach.dataset.render)."""
    from ..dataset.render import render_strip

    val = data.val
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
