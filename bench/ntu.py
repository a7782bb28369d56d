"""The NTU import benchmark: synthetic NTU RGB+D files, imported through the importer's own
functions and read by a re-implementation of the official reader (ntu_baseline.py).

synthetic_ntu_recording also makes test data and made fixtures/ntu's file.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from reach.bench import ntu_baseline
from reach.capture.importer import import_files, parse_file
from reach.capture.ntu import NtuRecording, format_ntu_skeleton
from reach.capture.session import Session
from reach.core.skeleton import KINECT_FPS

# A standing person seen from the front, metres relative to SpineBase (x to the sensor's
# left, mirror-like as the sensor reports it: the person's left side has the smaller x).
_STANDING = np.array([
    (0.00, 0.00, 0), (0.00, 0.30, 0), (0.00, 0.62, 0), (0.00, 0.75, 0),
    (-0.18, 0.52, 0), (-0.25, 0.27, 0.02), (-0.26, 0.05, 0.04), (-0.26, -0.03, 0.05),
    (0.18, 0.52, 0), (0.25, 0.27, 0.02), (0.26, 0.05, 0.04), (0.26, -0.03, 0.05),
    (-0.08, -0.02, 0), (-0.09, -0.45, 0.01), (-0.09, -0.85, 0.02), (-0.09, -0.90, -0.08),
    (0.08, -0.02, 0), (0.09, -0.45, 0.01), (0.09, -0.85, 0.02), (0.09, -0.90, -0.08),
    (0.00, 0.55, 0), (-0.26, -0.10, 0.06), (-0.22, -0.02, 0.06), (0.26, -0.10, 0.06),
    (0.22, -0.02, 0.06),
])
_BASE_ID = 72057594037927936  # 0x0100000000000000: Kinect v2 tracking ids sit just above it


def synthetic_ntu_recording(rng: np.random.Generator, n_frames: int, n_bodies: int):
    """A plausible NTU take: people standing 2.5-3.5 m away, one arm reaching, with jitter,
    a few inferred joints and changing hand states. Returns the recording and the extra
    fields (pixels, orientations, lean) its file holds."""
    t = np.arange(n_frames) / KINECT_FPS
    body_frame = np.repeat(np.arange(n_frames), n_bodies)
    ids = _BASE_ID + rng.integers(1000, 9000) + np.arange(n_bodies)
    joints = np.empty((n_frames, n_bodies, 25, 3))
    for b in range(n_bodies):
        base = np.array([rng.uniform(-0.8, 0.8), rng.uniform(-0.5, -0.2), rng.uniform(2.5, 3.5)])
        pose = _STANDING + base
        reach = 0.25 * np.sin(2 * np.pi * t / rng.uniform(2, 4))[:, None]
        joints[:, b] = pose
        joints[:, b, [6, 7, 21, 22], 2] -= reach  # the left hand reaches toward the sensor
        joints[:, b, [6, 7, 21, 22], 1] += 0.5 * reach
    joints += rng.normal(0, 0.004, joints.shape)
    n_rows = n_frames * n_bodies
    joints = joints.reshape(n_rows, 25, 3)
    states = np.where(rng.random((n_rows, 25)) < 0.08, 1, 2)
    hands = np.stack([rng.integers(0, 5, n_rows), rng.integers(0, 2, n_rows),
                      rng.integers(0, 5, n_rows), rng.integers(0, 2, n_rows)], axis=1)
    quats = rng.normal(0, 1, (n_rows, 25, 4))
    quats /= np.linalg.norm(quats, axis=-1, keepdims=True)
    quats[:, [3, 15, 19, 21, 22, 23, 24]] = 0  # end joints carry no orientation
    quats[rng.random((n_rows, 25)) < 0.01, 1] = 3.1e-5  # the odd tiny value, written 3.1E-05
    recording = NtuRecording(
        path=Path("synthetic"), n_frames=n_frames, body_frame=body_frame.astype(np.int32),
        body_ids=np.tile(ids, n_frames).astype(np.int64), joints=joints.astype(np.float32),
        states=states.astype(np.int8), hands=hands.astype(np.int8))
    return recording, {"orientations": quats, "lean": rng.normal(0, 0.1, (n_rows, 2))}


def write_synthetic_ntu_files(folder, n_files: int = 300, seed: int = 0) -> list[Path]:
    """NTU-like .skeleton files of 80-120 frames with 1 or 2 bodies, named as NTU names them."""
    rng = np.random.default_rng(seed)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(n_files):
        recording, extras = synthetic_ntu_recording(rng, int(rng.integers(80, 121)),
                                                    int(rng.integers(1, 3)))
        # Setup 099 does not exist in NTU RGB+D: these names cannot be mistaken for its files.
        path = folder / f"S099C{1 + i % 3:03d}P{1 + i // 3 % 999:03d}R{1 + i // 2997:03d}A006.skeleton"
        path.write_bytes(format_ntu_skeleton(recording, **extras))
        paths.append(path)
    return paths



def bench_ntu_import(workdir, n_files: int = 300, repeats: int = 3) -> dict:
    """NTU import throughput, take files written included, against a re-implementation of
    the official reader's algorithm (ntu_baseline.py) on the same files.

    Returns {"ntu_import_mb_per_s", "files", "mb", "seconds", "ntu_parse_mb_per_s" (the
    parse alone, no take written), "baseline_mb_per_s", "speedup"}. Each figure is the best
    of `repeats` runs (the machines are shared; the best run is the least disturbed one),
    each import into a fresh session under `workdir`.
    """
    workdir = Path(workdir)
    paths = write_synthetic_ntu_files(workdir / "ntu", n_files)
    mb = sum(p.stat().st_size for p in paths) / 1e6
    for p in paths:  # both readers then find the files in the page cache
        p.read_bytes()

    def best(run) -> float:
        times = []
        for k in range(repeats):
            t0 = time.perf_counter()
            run(k)
            times.append(time.perf_counter() - t0)
        return min(times)

    def ours(k):
        import_files(Session.create_or_open(workdir / f"session-{k}"), paths, "ntu")

    seconds = best(ours)
    parse_s = best(lambda k: [parse_file(p, "ntu") for p in paths])
    base_s = best(lambda k: [ntu_baseline.read_skeleton(p) for p in paths])
    return {"ntu_import_mb_per_s": round(mb / seconds, 1), "files": len(paths),
            "mb": round(mb, 1), "seconds": round(seconds, 3),
            # Parsing and checking alone, to show what writing the takes costs.
            "ntu_parse_mb_per_s": round(mb / parse_s, 1),
            "baseline_mb_per_s": round(mb / base_s, 1), "speedup": round(base_s / seconds, 2)}
