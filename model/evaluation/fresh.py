"""Fresh data at the held-out takes' goals, for simulated sessions: the true floor of every
measure.

For each held-out take, K new takes are simulated by the session's own simulator settings and
subject (the take file's metadata `sim`: seed, height, noise, SimParams as `sim.params`) at
the take's planned goals, with the hands its protocol planned if any (fresh_plan), under plan
indices the session never used (new seeds, never trained on). Each goes through the build's
labelling-free path: the sensor frames are written to a take file and read back, cleaned,
trimmed to the simulator's truth segment with its truth pick and place frames as the label (no
labeller involved), resampled, levelled to the body frame (dataset.build.prepare_take) and
retargeted to the dataset's shape as the build does. A mirrored held-out take gets mirrored
fresh takes.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from reach.capture.clean import CleanConfig
from reach.capture.session import Session
from reach.capture.sim.actor import SimSource
from reach.capture.sim.params import ActorParams, SimParams, StyleParams, TimelineParams
from reach.capture.takefile import TakeWriter, read_metadata, read_take
from reach.capture.truth import SimTruth
from reach.core.errors import ReachError
from reach.core.frames import TakePlan
from reach.dataset.build import BuildOptions, mirrored, prepare_take, to_relative
from reach.dataset.representation import r_to_a
from reach.label.store import Label
from reach.model.evaluation.data import EvalData, Split
from reach.model.evaluation.provenance import find_sessions

FRESH_INDEX_BASE = 1_000_000  # plan indices above every recorded take's: draws never seen
                              # (index = base x (1 + seed mod 1000) + held-out take x K + j)


def _sim_params(d: dict):

    def ranges(cls, values):
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})

    return SimParams(ranges(ActorParams, d["actor"]), ranges(StyleParams, d["style"]),
                     ranges(TimelineParams, d["timeline"]))


def session_source(sim: dict):
    """The simulator of a recorded session, rebuilt from a take's metadata `sim`: the same
    subject (seed, height, proportions, stance, handedness, cadence) and settings."""

    return SimSource(sim["seed"], height_m=sim["height_m"], noise=sim["noise"],
                     second_body_probability=sim["second_body_probability"], params=_sim_params(sim["params"]))


def fresh_source(data: EvalData, search=()):
    """A callable (held-out Split, K, seed) -> (n, K, T, 25, 3) for evaluate(fresh=...), or
    None where the data is not simulated."""
    if data.kind != "simulated":
        return None
    sessions = find_sessions(data.manifest, data.path, search)
    made: dict = {}  # (take ids, K, seed) -> the set: a study evaluating many runs simulates once

    def fresh(held: Split, k: int, seed: int) -> np.ndarray:
        key = (tuple(held.take_ids), k, seed)
        if key not in made:
            made[key] = _fresh_set(data, sessions, held, k, seed)
        return made[key]

    return fresh


def _fresh_set(data: EvalData, sessions: dict, held: Split, k: int, seed: int) -> np.ndarray:
    """(n, K, T, 25, 3): a take and its mirror image share one simulation, mirrored."""

    reference, rotations = data.manifest.reference_directions, data.manifest.reference_rotations
    simulated: dict = {}  # (session, take) -> K PreparedTakes
    out = []
    for i, take_id in enumerate(held.take_ids):
        name, take_name = held.sessions[i], take_id.split("/", 1)[1]
        if held.mirrored[i]:
            take_name = take_name.removesuffix("-mirror")  # the builder's id for a take's mirror image
        if (name, take_name) not in simulated:
            simulated[name, take_name] = _simulate(data, sessions, name, take_name, k, seed, i)
        prepared = [mirrored(p) if held.mirrored[i] else p for p in simulated[name, take_name]]
        raw = np.stack([p.positions_raw for p in prepared])
        out.append(r_to_a(to_relative(raw, rotations, reference), data.bone_lengths, rotations))
    return np.stack(out)


def fresh_plan(meta: dict, index: int):
    """The plan of a fresh take like the recorded take with metadata `meta`: its planned goals
    and the hands its protocol planned, if any. Where the protocol left the hands open the
    simulator chooses them afresh, as it did for the recorded take (by the goal's side, the
    subject's handedness and chance); the hands the take was seen to use are not passed on: the
    model is given the goals alone, and so must be its floor."""

    planned = meta["planned"]
    return TakePlan(index, tuple(planned["pick"]), tuple(planned["place"]), meta.get("hands_planned"))


def _simulate(data: EvalData, sessions: dict, name: str, take_name: str, k: int, seed: int, i: int) -> list:
    """K fresh takes like `take_name` of session `name`, each through the build's path."""

    if name not in sessions:
        raise ReachError(f"fresh data: session {name} of take {take_name} not found (pass --sessions)")
    session = Session.open(sessions[name])
    meta = read_metadata(session.take_path(take_name))
    sim, planned = meta.get("sim"), meta.get("planned")
    if not sim or "params" not in sim or not planned:
        raise ReachError(f"fresh data: take {name}/{take_name} records no simulator settings (sim.params)")
    source = session_source(sim)
    build = BuildOptions(frames=data.frames, clean=CleanConfig(**data.manifest.options.get("clean", {})))
    prepared = []
    with tempfile.TemporaryDirectory(prefix="reach-fresh-") as tmp:
        for j in range(k):
            index = FRESH_INDEX_BASE * (1 + seed % 1000) + i * k + j
            simulated = source.simulate(fresh_plan(meta, index))
            path = Path(tmp) / f"fresh{j}.take"
            writer = TakeWriter(path, {**meta, "plan_index": index})
            for frame in simulated.frames:
                writer.write(frame)
            writer.close("complete", sync=False)
            truth = SimTruth.from_arrays(simulated.truth, f"fresh take {j} like {name}/{take_name}")
            label = Label(take=take_name, status="auto", pick_frame=truth.pick_frame,
                          place_frame=truth.place_frame, segment=truth.segment, hands=truth.hands)
            prepared.append(prepare_take(read_take(path), label, name, build))
    return prepared


__all__ = ["fresh_source", "session_source", "fresh_plan", "FRESH_INDEX_BASE"]
