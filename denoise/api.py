"""The Python API of `reach denoise`.

    from reach.denoise.api import denoise
    result = denoise("RUN", "S1", out="S1-clean")            # the model, every labelled take
    result = denoise("RUN", "S1", out="S1-bw", method="butterworth", params={"cutoff_hz": 5})
    result = denoise("RUN", "S1", check_truth=True).truth    # figures against simulated truth

Each take is read, checked and denoised on its own: a take that cannot be used (no label,
damaged, rejected) is skipped with its reason and nothing is written for it; the others go
on. result.outcome is COMPLETE when every take was denoised, PARTIAL when some were skipped,
NOTHING when none was (the command maps it to its exit status, as build-dataset's). Skipped
takes and goals outside the model's range are also logged as warnings as they happen.
"""

from __future__ import annotations

import importlib
import logging
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from reach.capture.clean import UnusableTake
from reach.capture.session import Session, normalise_take_id
from reach.capture.takefile import read_take
from reach.capture.truth import read_truth
from reach.core.errors import InputFormatError, ReachError, SessionError, TakeDamagedError
from reach.core.fileio import sha256_file
from reach.core.outcome import Outcome
from reach.core.progress import NULL_PROGRESS, Progress
from reach.core.skeleton import JOINT_NAMES, PARENTS
from reach.denoise import filters
from reach.denoise.fit import FitParams, fit, params_dict
from reach.denoise.inpaint import AssembleParams, assemble
from reach.denoise.observe import Observation, observe
from reach.denoise.truth import GAP_LENGTHS, Tally, gap_rows
from reach.denoise.writer import open_output, write_take
from reach.label.store import Label, LabelStore

log = logging.getLogger(__name__)

METHODS = ("model", "holt", "butterworth", "savgol")
DEFAULT_FRAMES = 32      # the segment resolution when no model is loaded (filters alone)
GOAL_MARGIN_M = 0.10     # a goal this far outside the model's training range gets a warning


@dataclass
class DenoiseResult:
    outcome: Outcome = Outcome.COMPLETE
    written: list[str] = field(default_factory=list)
    skipped: list[dict] = field(default_factory=list)
    truth: dict | None = None


def load_checked_model(run):
    """The run's model, refused (one line) when it was trained on another skeleton."""

    path = Path(run)
    model_path = path / "model.pt" if path.is_dir() else path
    if not model_path.is_file():
        raise ReachError(f"{run}: no model file (expected a run folder holding model.pt, or the file)")
    from reach.model.generate import load_model  # torch: only once a model is opened
    model = load_model(model_path)
    if tuple(model.joint_names) != JOINT_NAMES or tuple(model.parents) != PARENTS:
        raise InputFormatError(model_path, "skeleton", "the model was trained on another skeleton "
                               f"({len(model.joint_names)} joints), not the Kinect v2's 25")
    if model.frames < 8 or model.frames % 8:
        raise InputFormatError(model_path, "frames", f"the model's frame count {model.frames} "
                               "is not a positive multiple of 8")
    model.file_sha256 = sha256_file(model_path)
    return model


def _select(session: Session, takes) -> list[Path]:
    if not takes:
        return session.take_paths()
    paths = []
    for t in takes:
        paths.append(session.take_path(normalise_take_id(t, where="TAKES")))
    return paths


def _observations(session, paths, frames, mask, skip, note, model):
    labels = LabelStore(session.root).load()
    rejected = session.info.get("takes_rejected", {})
    out = []
    for path in paths:
        tid = path.stem
        try:
            take = read_take(path)
        except TakeDamagedError as exc:
            skip(tid, f"damaged ({str(exc).split(': ', 1)[-1]})")
            continue
        if tid in rejected:
            skip(tid, f"rejected at capture: {rejected[tid]}")
            continue
        label = labels.get(tid, Label(tid))
        if label.status == "rejected":
            skip(tid, f"label rejected: {label.reason or 'no reason given'}")
            continue
        try:
            obs = observe(take, label, frames, mask=mask)
        except UnusableTake as exc:
            skip(tid, str(exc))
            continue
        obs.goal_warnings = []
        if model is not None:
            obs.goal_warnings = model.out_of_range(np.concatenate([obs.pick, obs.place]), margin=GOAL_MARGIN_M)
            for w in obs.goal_warnings:
                note(f"take {tid}: {w}; the model can only guess out there")
        out.append(obs)
    return out


def run_method(method: str, obs: list[Observation], model=None, params=None,
               fit_params: FitParams = FitParams(), progress: Progress = NULL_PROGRESS):
    """Denoised tracks (F, 25, 3) and filled masks (F, 25) for the observations, and the fits
    (model) or None per take; `progress` advances by one per take."""
    if method == "model":
        fits = fit(model, obs, fit_params, progress=progress)
        done = [assemble(o, f.positions) for o, f in zip(obs, fits)]
        return [d[0] for d in done], [d[1] for d in done], fits
    params = params if params is not None else filters.make_params(method)
    tracks = []
    for o in obs:
        tracks.append(filters.apply(method, o.raw, o.valid, o.times, params, inferred=o.inferred))
        progress.advance(1)
    return tracks, [~o.valid for o in obs], [None] * len(obs)


def provenance(session: Session, obs: Observation, method: str, params: dict, fit_result, model, run) -> dict:
    out = {
        "source": {"session": session.name, "session_path": str(session.root.resolve()),
                   "take": obs.take.path.stem, "sha256": obs.take.sha256 or sha256_file(obs.take.path)},
        "method": method,
        "parameters": params,
        "created_by": "reach denoise",
    }
    if method == "model":
        out["model"] = {"path": str(Path(run).resolve()), "sha256": model.file_sha256, "frames": model.frames}
        out["fit"] = {"residual_cm": fit_result.residual_cm, "goal_correction_cm": fit_result.goal_correction_cm,
                      "timing_shift": fit_result.timing_shift, "timing_stretch": fit_result.timing_stretch,
                      "goals_body_m": [round(float(v), 5) for v in fit_result.goals]}
        out["goal_out_of_range"] = list(getattr(obs, "goal_warnings", []))
    return out


def denoise(run, session, out=None, takes=(), method: str = "model", params: dict | None = None,
            fit_params: FitParams = FitParams(), mask: tuple[int, int] | None = None, check_truth: bool = False,
            progress: Progress = NULL_PROGRESS) -> DenoiseResult:
    """Denoise the takes (all when none named) of `session` with `method`, writing them to the
    new session `out` (nothing written when None) and, with check_truth, measuring every
    method against the simulated truth. `progress` follows the work."""
    if method not in METHODS:
        raise ReachError(f"unknown method {method!r} (one of {', '.join(METHODS)})")
    result = DenoiseResult()
    note = log.warning

    def skip(tid, reason):
        result.skipped.append({"take": tid, "reason": reason})
        note(f"skipped take {tid}: {reason}")

    source = Session.open(session)
    output = None
    if out is not None:
        output = open_output(out, source)
    filter_params = filters.make_params(method, params) if method != "model" else None
    if method == "model" and params:
        known = params_dict(fit_params)
        unknown = sorted(set(params) - set(known))
        if unknown:
            raise ReachError(f"model has no parameter {', '.join(unknown)} (its parameters: {', '.join(known)})")
        fit_params = FitParams(**{**known, **params})
    model = load_checked_model(run) if (method == "model" or check_truth) else None
    frames = model.frames if model is not None else DEFAULT_FRAMES
    paths = _select(source, takes)
    obs = _observations(source, paths, frames, mask, skip, note, model)
    if check_truth:
        obs_truth = [o for o in obs if source.truth_path(o.take.path.stem).is_file()]
        if not obs_truth:
            raise SessionError(f"{source.root}: --check-truth needs simulated takes (takes/NNNN.truth.npz); none found")
    passes = (1 if output is not None else 0) + (len(METHODS) * (1 + len(GAP_LENGTHS)) if check_truth else 0)
    total = max(len(obs) * passes, 1)
    progress.start(total, "Denoising", "takes")
    if output is not None:
        tracks, filled, fits = run_method(method, obs, model, filter_params, fit_params, progress=progress)
        used = params_dict(fit_params) if method == "model" else asdict(filter_params)
        if method == "model":
            used = {"fit": used, "assemble": asdict(AssembleParams()), "smoothing": asdict(filters.ButterworthParams())}
        for o, track, fl, fr in zip(obs, tracks, filled, fits):
            tid = o.take.path.stem
            try:
                write_take(output, o, track, fl, provenance(source, o, method, used, fr, model, run))
                result.written.append(tid)
            except ReachError as exc:
                skip(tid, str(exc))
    if check_truth:
        result.truth = measure_truth(source, obs_truth, model, fit_params, progress, mask=mask)
    progress.done()
    if obs == [] or (output is not None and not result.written):
        result.outcome = Outcome.NOTHING
    elif result.skipped:
        result.outcome = Outcome.PARTIAL
    return result


def measure_truth(source: Session, obs: list[Observation], model, fit_params: FitParams,
                  progress: Progress = NULL_PROGRESS, mask=None) -> dict:
    """Every method and raw on the observations, against their truth (see truth.py)."""
    kept, truths = [], []
    for o in obs:
        path = source.truth_path(o.take.path.stem)
        try:
            truth = read_truth(path).positions.astype(np.float64)
        except InputFormatError as exc:  # a damaged truth file is skipped, named, never read as nulls
            log.warning(f"{exc}; take {o.take.path.stem} left out of --check-truth")
            continue
        if truth.shape != o.raw.shape:
            log.warning(f"{path}: truth of shape {truth.shape} does not match the take's {o.raw.shape}; "
                        f"take {o.take.path.stem} left out of --check-truth")
            continue
        kept.append(o)
        truths.append(truth)
    if not kept:
        raise SessionError(f"{source.root}: --check-truth found no readable truth file matching its take")
    obs = kept
    tallies = {m: Tally() for m in ("raw",) + METHODS}
    timing = {}
    importlib.import_module("scipy.signal")  # loaded before any clock starts: each rate is its method's work alone
    for method in METHODS:
        t0 = time.perf_counter()
        tracks, _, fits = run_method(method, obs, model, None, fit_params, progress=progress)
        timing[method] = len(obs) / max(time.perf_counter() - t0, 1e-9)
        for o, tr, truth in zip(obs, tracks, truths):
            tallies[method].add(tr, truth, o.valid, o.present)
    for o, truth in zip(obs, truths):
        tallies["raw"].add(o.raw, truth, o.valid, o.present)
    # Gaps: one seeded gap per take and length, blanked in the observation.
    rng = np.random.default_rng(fit_params.seed)
    for length in GAP_LENGTHS:
        picks = [gap_rows(o.segment, length, rng) for o in obs]
        masked, truth_m, rows = [], [], []
        for o, truth, g in zip(obs, truths, picks):
            if g is None:
                continue
            masked.append(observe(o.take, o.label, model.frames, mask=g))
            truth_m.append(truth)
            rows.append(slice(g[0], g[1] + 1))
        for method in METHODS:
            tracks, _, _ = run_method(method, masked, model, None, fit_params, progress=progress)
            for tr, truth, r in zip(tracks, truth_m, rows):
                tallies[method].add_gap(length, tr, truth, r)
    floor = fit(model, obs, fit_params, targets=truths)
    floor_err = np.concatenate([np.linalg.norm(f.positions - t[o.segment.rows], axis=-1).ravel()
                                for f, t, o in zip(floor, truths, obs)]) * 100
    figures = {m: t.figures() for m, t in tallies.items()}
    for m in figures:
        figures[m]["takes_per_s"] = round(timing[m], 2) if m in timing else None
    return {"takes": len(obs), "methods": figures,
            "model_floor": {"fit_to_truth_error_mean_cm": round(float(floor_err.mean()), 3),
                            "fit_to_truth_error_p95_cm": round(float(np.percentile(floor_err, 95)), 3)}}


__all__ = ["denoise", "DenoiseResult", "METHODS", "load_checked_model", "run_method", "measure_truth"]
