"""Benchmarks of the capture path: recorder cost per frame, replay speed and the simulator's
time per take."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from reach.capture.colour import nominal_kinect2_camera
from reach.capture.protocol import make_protocol
from reach.capture.recorder import record_take
from reach.capture.replay import ReplaySource
from reach.capture.session import Session
from reach.capture.sim.actor import SimSource
from reach.core.frames import TICKS_PER_FRAME, Body, ColourImage, SensorFrame, TakePlan


class _MemorySource:
    """Pre-built frames, so that only the recorder's own work is timed. `paced`: delivered at
    their own timestamps (a sensor's 30 Hz) rather than as fast as possible."""

    kind = "bench"

    def __init__(self, frames, paced: bool = False):
        self._frames = frames
        self.paced = paced

    def frames(self, plan):
        return iter(self._frames)

    def stop(self):
        pass

    def take_metadata(self):
        return {}

    def colour_camera(self):
        return nominal_kinect2_camera()


def _frames(n: int, seed: int = 0) -> list[SensorFrame]:
    rng = np.random.default_rng(seed)
    joints = rng.normal(size=(n, 25, 3)).astype(np.float32)
    states = np.full(25, 2, np.int8)
    return [SensorFrame(i * TICKS_PER_FRAME, [Body(72057594037931101, joints[i], states, 3, 1, 2, 1)],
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


def _with_colour(frames: list[SensorFrame], seed: int = 0) -> list[SensorFrame]:
    """The same frames, each carrying a 1920x1080 colour frame (one image shared by all: a
    sensor hands over a new buffer each time, which costs the recorder nothing more). The
    image is a synthetic scene, shaded walls and floor with sensor-like noise (sd 4 levels),
    so JPEG works on it about as hard as on a camera's view, not on pure noise."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:1080, 0:1920].astype(np.float32)
    scene = np.stack([90 + 60 * x / 1920, 110 + 50 * y / 1080, 140 - 40 * (y > 700)], axis=-1)
    scene[300:800, 800:1000] = (40, 60, 160)  # a figure-sized block
    image = np.clip(scene + rng.normal(0, 4, scene.shape), 0, 255).astype(np.uint8)
    return [SensorFrame(f.timestamp, f.bodies, f.floor, ColourImage(f.timestamp, 0, image)) for f in frames]


def bench_colour(frames: int = 30_000, paced_s: float = 5.0, workdir=None) -> dict:
    """recorder_colour_ms_per_frame: the skeleton write path's cost per frame with a colour
    writer attached and every frame carrying 1920x1080 colour (frames delivered as fast as
    the loop takes them; the colour worker drops what it cannot keep up with, as it must),
    beside the same loop timed without colour (recorder_loop_ms_per_frame_without_colour);
    colour_written_per_s against colour_delivered_per_s: 1920x1080 frames delivered at 30 Hz
    for `paced_s` seconds, stored at 1280x720."""
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        session = Session.create_or_open(Path(tmp) / "bench", consent_video="benchmark, no person")
        plain = _frames(frames)
        data = _with_colour(plain)
        marks = {}

        def loop_s(frames_, colour):
            # Up to the last frame written: closing waits for the colour worker's last frames,
            # which is not the skeleton path's cost. Timed alike with colour off, for comparison.
            t0 = time.perf_counter()
            record_take(session, _MemorySource(frames_), TakePlan(1), speed=None, colour=colour,
                        on_frame=lambda n, f: marks.__setitem__("last", time.perf_counter()))
            return marks["last"] - t0

        without_s = loop_s(plain, False)
        with_s = loop_s(data, True)
        n_paced = int(round(paced_s * 30))
        paced = _with_colour(_frames(n_paced, seed=1), seed=1)
        result = record_take(session, _MemorySource(paced, paced=True), TakePlan(2), speed=1.0, colour=True)
        span_s = (paced[-1].timestamp - paced[0].timestamp) / 1e7
    written = result.colour["frames"]
    return {
        "recorder_colour_ms_per_frame": with_s / frames * 1000.0,
        "recorder_loop_ms_per_frame_without_colour": without_s / frames * 1000.0,
        "colour_delivered_per_s": round(n_paced / span_s, 2),
        "colour_written_per_s": round(written / span_s, 2),
        "colour_written_fraction": round(written / n_paced, 4),
        "colour_dropped": result.colour["drops"],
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
    """`reach bench`'s capture section: the recorder and replay figures, the same recorder
    with colour on, then the simulator's."""
    return {**bench_capture(workdir=workdir), **bench_colour(workdir=workdir), **bench_sim()}
