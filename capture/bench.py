"""Benchmarks of the capture path: recorder cost per frame and replay speed."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from .frames import Body, BodyFrame, TakePlan
from .recorder import record_take
from .replay import ReplaySource
from .session import Session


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
        assert replayed.frames == frames
    return {
        "recorder_ms_per_frame": recorder_s / frames * 1000.0,
        "replay_frames_per_s": frames / replay_s,
        "frames": frames,
    }
