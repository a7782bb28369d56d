"""The dataset build benchmark: `build_dataset` on 600 simulated, auto-labelled takes, its
time and its peak memory.

The build runs in a fresh interpreter (multiprocessing's spawn), calling the library, so that
its peak memory is its own: interpreter and imports included, nothing the calling process
had allocated. The peak is the process's high-water resident set, VmHWM in
/proc/self/status. resource's ru_maxrss is not used where /proc exists: Linux carries it
across fork and exec, so a child of a large process reports the parent's peak (a child of a
process holding 800 MB reported 789 MB where VmHWM gave 11 MB).
"""

from __future__ import annotations

import multiprocessing
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from reach.capture.session import Session
from reach.capture.sim.actor import SimSource
from reach.capture.takefile import TakeWriter, read_take
from reach.core.frames import TakePlan
from reach.dataset.build import BuildOptions, build_dataset
from reach.label.propose import label_session
from reach.label.store import LabelStore


def make_sim_session(root, n_takes: int, seed: int = 0):
    """A session of `n_takes` simulated takes written through TakeWriter, labelled by
    `reach label auto`'s library path (the benchmark's input)."""

    session = Session.create_or_open(root, subject="bench", operator="bench", sensor_kind="sim")
    sim = SimSource(seed)
    for i in range(1, n_takes + 1):
        take = sim.simulate(TakePlan(i))
        tid, path = session.new_take_path()
        writer = TakeWriter(path, {"take_id": tid, "source": "sim", **sim.take_metadata()})
        for frame in take.frames:
            writer.write(frame, 0)
        writer.close()
    label_session(session, LabelStore(session.root))
    return session


def peak_rss_mb() -> tuple[float, str]:
    """This process's peak resident set in MB, and how it was read."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024, "VmHWM of the build process (/proc/self/status)"
    except OSError:
        pass
    import resource  # no /proc (macOS): ru_maxrss, an upper bound there (bytes on macOS)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (2**20 if sys.platform == "darwin" else 1024), "ru_maxrss of the build process"


def _build_in_fresh_process(session_root: str, out: str) -> dict:
    """Run in the spawned interpreter: the build's imports happen here, untimed."""

    t0 = time.perf_counter()
    result = build_dataset([session_root], out, BuildOptions())
    seconds = time.perf_counter() - t0
    peak_mb, method = peak_rss_mb()
    return {"seconds": seconds, "peak_mb": peak_mb, "method": method, "used": len(result.used),
            "outcome": result.outcome.value}


def bench_build(workdir, n_takes: int = 600, seed: int = 0) -> dict:
    """Time `build_dataset` on `n_takes` simulated, auto-labelled takes of about 100 frames.

    The takes are made and labelled first (not timed). The time excludes the fresh process's
    start and imports; its peak memory includes them. Returns {"build_600_s",
    "build_600_peak_mb", ...} (the names keep 600 as the target is stated for 600 takes).
    """

    workdir = Path(workdir)
    session = make_sim_session(workdir / "bench_session", n_takes, seed)
    frames = sum(read_take(p).n_frames for p in session.take_paths())
    with ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn")) as pool:
        child = pool.submit(_build_in_fresh_process, str(session.root),
                            str(workdir / "bench_dataset")).result()
    return {
        "build_600_s": round(child["seconds"], 3),
        "build_600_peak_mb": round(child["peak_mb"], 1),
        "takes": n_takes, "takes_used": child["used"], "build_outcome": child["outcome"],
        "source_frames": frames, "peak_memory_method": child["method"],
    }
