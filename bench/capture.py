"""Benchmarks of the capture path: recorder cost per frame, replay speed and the simulator's
time per take."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from ..capture.frames import Body, BodyFrame, TakePlan
from ..capture.protocol import make_protocol
from ..capture.recorder import record_take
from ..capture.replay import ReplaySource
from ..capture.session import Session
from ..capture.sim import SimSource


class _MemorySource:
    """Pre-built frames, so that only the recorder's own work is timed."""

    kind = "bench"
    paced = False

    def __init__(self, frames):
        self._frames = frames

    def frames(self, plan):
        return iter(self._frames)

    def stop(self):
        pass

    def take_metadata(self):
        return {}


def _frames(n: int, seed: int = 0) -> list[BodyFrame]:
    rng = np.random.default_rng(seed)
    joints = rng.normal(size=(n, 25, 3)).astype(np.float32)
    states = np.full(25, 2, np.int8)
    return [BodyFrame(i * 333_333, [Body(72057594037931101, joints[i], states, 3, 1, 2, 1)],
                      (0.0, 1.0, 0.0, 0.8)) for i in range(n)]


def bench_capture(frames: int = 30_000, workdir=None) -> dict:
    """recorder_ms_per_frame: record_take's cost per frame with the source's own work excluded;
    replay_frames_per_s: a recorded take replayed at --speed max through the same path."""
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        session = Session.create_or_open(Path(tmp) / "bench")
        data = _frames(frames)
        t0 = time.perf_counter()
        result = record_take(session, _MemorySource(data), TakePlan(1), speed=None)
        recorder_s = time.perf_counter() - t0
        source = ReplaySource(result.path)
        t0 = time.perf_counter()
        replayed = record_take(session, source, source.plans()[0], speed=None)
        replay_s = time.perf_counter() - t0
        if replayed.frames != frames:
            raise RuntimeError(f"replay gave {replayed.frames} of {frames} frames: the figure "
                               "would time the wrong work")
    return {
        "recorder_ms_per_frame": recorder_s / frames * 1000.0,
        "replay_frames_per_s": frames / replay_s,
        "frames": frames,
    }


def bench_sim(n_takes: int = 20, seed: int = 0) -> dict:
    """How long simulating one take takes: the median and worst of `n_takes` protocol takes,
    wall clock and CPU, after one warm-up take."""
    source = SimSource(seed=seed)
    plans = make_protocol(n_takes, seed=seed)
    source.simulate(plans[0])  # warm caches
    wall, cpu, frames = [], [], 0
    for plan in plans:
        t0, c0 = time.perf_counter(), time.process_time()
        take = source.simulate(plan)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        frames += len(take.frames)
    ms = np.array(wall) * 1000
    return {"sim_takes": n_takes, "sim_median_ms": round(float(np.median(ms)), 2),
            "sim_max_ms": round(float(ms.max()), 2),
            "sim_median_cpu_ms": round(float(np.median(cpu)) * 1000, 2),
            "sim_frames_per_take": round(frames / n_takes, 1)}


def bench_capture_section(workdir) -> dict:
    """`reach bench`'s capture section: the recorder and replay figures, then the simulator's."""
    return {**bench_capture(workdir=workdir), **bench_sim()}
