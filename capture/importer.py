"""Bring recordings made elsewhere (NTU RGB+D .skeleton, KinectReader CSV) into a session.

An import is all or nothing: every file is parsed and checked before the first take is
written; the takes are written into a hidden staging folder inside the session and moved into
takes/ only when every one is whole, so a failure (or a kill) part way leaves takes/ as it was.
A staging folder left by a killed import is removed by the next import, which says so.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor, wait
from pathlib import Path
from typing import Callable, Iterator, Protocol

import numpy as np

from ..errors import ReachError
from ..fileio import read_input_bytes
from ..locking import LockTimeout, exclusive, lock_path, locked
from .session import IDS_LOCK, Session, now_iso
from .takefile import TakeWriter

FORMATS = ("ntu", "kinectreader")
WRITE_THREADS = 2
STAGING_PREFIX = ".import-"


class Recording(Protocol):
    n_frames: int
    timestamps: "np.ndarray"

    def frames(self) -> Iterator: ...

    def distinct_body_ids(self) -> list[int]: ...

    def body_rows(self) -> tuple: ...


def parse_file(path, fmt: str) -> tuple[Recording, str]:
    """Read and parse one file; returns the recording and the file's sha256."""
    path = Path(path)
    parser = _parser(fmt)
    data = read_input_bytes(path)
    return parser(data, path), hashlib.sha256(data).hexdigest()


def _parser(fmt: str) -> Callable:
    if fmt == "ntu":
        from .ntu import parse_ntu_skeleton
        return parse_ntu_skeleton
    if fmt == "kinectreader":
        from .kinectreader import parse_kinectreader_csv
        return parse_kinectreader_csv
    raise ReachError(f"unknown import format {fmt!r}: use one of {', '.join(FORMATS)}")


def take_metadata(session: Session, path: Path, fmt: str, sha256: str) -> dict:
    """An imported take's metadata; its take_id is added when the id is claimed."""
    meta = {
        "session": session.name,
        "source": f"import:{fmt}",
        "source_file": path.name,
        "source_sha256": sha256,
        "planned": None,
        "imported": now_iso(),
        # The host clock of the original recording is unknown: wall_time_ns is 0 throughout.
        "wall_time_known": False,
    }
    if fmt == "ntu":
        from .ntu import ntu_file_code
        meta["timestamps"] = "nominal 30 Hz (the format has none)"
        meta["ntu"] = ntu_file_code(path.name)
    else:
        meta["timestamps"] = "sensor RelativeTime"
    return meta


def import_files(session: Session, files: list, fmt: str, progress=None, log=None) -> list[dict]:
    """Import each file as one take. Returns [{"take", "file", "frames", "bodies"}, ...].

    Every file is parsed first; a bad one raises InputFormatError (naming the file and the
    line or frame) before anything is written. `progress`, if given, is called with 1 after
    each file is parsed and again after each take is written: 2 * len(files) steps in all,
    which suits `click.progressbar(length=2 * len(files))` and its `update`. `log`, if
    given, is told (one line) about staging folders of killed imports that were removed.
    """
    _parser(fmt)  # an unknown format fails before any file is read
    files = [Path(f) for f in files]
    root = session.root.resolve()
    for path in files:
        if root in path.resolve().parents:
            raise ReachError(f"{path}: lies inside the session {session.root}; import reads "
                             f"recordings made elsewhere, never the session's own files")
    parsed = []
    for path in files:
        recording, sha256 = parse_file(path, fmt)
        parsed.append((path, recording, sha256))
        if progress:
            progress(1)
    for removed in remove_leftover_staging(session):
        if log:
            log(f"removed {removed}, left by an import that was stopped before it finished "
                f"(none of its takes had been moved in)")
    return _write_takes(session, parsed, fmt, progress)


def remove_leftover_staging(session: Session) -> list[Path]:
    """Remove staging folders of imports that died: a running import holds its folder's
    lock, so a folder whose lock can be taken has no owner left."""
    removed = []
    for folder in sorted(session.root.glob(STAGING_PREFIX + "*")):
        if not folder.is_dir() or folder.is_symlink():
            continue
        try:
            with exclusive(folder, "in use by a running import"):
                shutil.rmtree(folder)
        except LockTimeout:
            continue
        lock_path(folder).unlink(missing_ok=True)
        removed.append(folder)
    return removed


def _write_takes(session: Session, parsed: list, fmt: str, progress) -> list[dict]:
    """Write the parsed files as takes, ids in file order, into a staging folder; move them
    into takes/ once all are whole. The id lock is held throughout, so the ids stay free.

    Most of a take's cost is waiting for the disk, so while the main thread opens the next
    stream, a few threads fill and close the takes already open.
    """
    session.takes_dir.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=session.root))
    try:
        with exclusive(staging, "in use by a running import"), \
                locked(session.root / IDS_LOCK, what="take ids are being claimed"):
            results = _write_staged(session, staging, parsed, fmt, progress)
            _move_in(session, staging, [r["take"] for r in results])
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        lock_path(staging).unlink(missing_ok=True)
    return results


def _write_staged(session: Session, staging: Path, parsed: list, fmt: str, progress) -> list[dict]:
    results: list[dict] = []
    pending: deque = deque()

    def finish_oldest():
        future, _, path, recording = pending.popleft()
        take_id = future.result()
        results.append({"take": take_id, "file": str(path), "frames": recording.n_frames,
                        "bodies": len(recording.distinct_body_ids())})
        if progress:
            progress(1)

    with ThreadPoolExecutor(max_workers=WRITE_THREADS) as pool:
        try:
            for path, recording, sha256 in parsed:
                take_id, writer = _open_take(session, staging, path, fmt, sha256)
                pending.append((pool.submit(_fill_take, writer, recording, take_id), writer,
                                path, recording))
                while len(pending) > 2 * WRITE_THREADS or (pending and pending[0][0].done()):
                    finish_oldest()
            while pending:
                finish_oldest()
        except BaseException:
            for future, writer, _, _ in pending:
                if future.cancel():
                    writer.abandon()
            wait([future for future, *_ in pending])
            raise
    return results


def _move_in(session: Session, staging: Path, take_ids: list[str]) -> None:
    """Link each staged take into takes/, sidecar first so a take appears whole. Links never
    replace a file: should an id have been taken by a writer that ignores the lock, the takes
    already moved are taken back out and the import fails."""
    moved: list[Path] = []
    try:
        for take_id in take_ids:
            for name in (f"{take_id}.json", f"{take_id}.arrows"):
                os.link(staging / name, session.takes_dir / name)
                moved.append(session.takes_dir / name)
    except FileExistsError as exc:
        for p in reversed(moved):
            p.unlink(missing_ok=True)
        raise ReachError(f"{exc.filename2 or exc.filename}: appeared while importing; "
                         f"nothing was imported, try again") from None


def _open_take(session: Session, staging: Path, path: Path, fmt: str,
               sha256: str) -> tuple[str, TakeWriter]:
    """The next free id (the caller holds the id lock) and a writer for it in `staging`."""
    take_id, take_path = session.new_take_path()
    return take_id, TakeWriter(staging / take_path.name,
                               {**take_metadata(session, path, fmt, sha256), "take_id": take_id})


def _fill_take(writer: TakeWriter, recording: Recording, take_id: str) -> str:
    try:
        rows = recording.body_rows()
        # One record batch for the whole file: the recording is already complete.
        writer.write_block(recording.timestamps, *rows)
        writer.close(sync=False)  # the source file is still there if power fails
    except BaseException:
        writer.abandon()
        raise
    return take_id


# --- benchmark ------------------------------------------------------------------------------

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
    from .ntu import NtuRecording

    t = np.arange(n_frames) / 30.0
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
    from .ntu import format_ntu_skeleton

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


def _load_baseline():
    """benchmarks/ntu_baseline.py, present in a source checkout only."""
    file = Path(__file__).resolve().parents[1] / "benchmarks" / "ntu_baseline.py"
    if not file.exists():
        return None
    spec = importlib.util.spec_from_file_location("reach_ntu_baseline", file)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def bench_ntu_import(tmpdir, n_files: int = 300, repeats: int = 3, cli: bool = True,
                     log=print) -> dict:
    """NTU import throughput, take files written included, against a re-implementation of
    the official reader's algorithm (benchmarks/ntu_baseline.py) on the same files.

    Returns {"ntu_import_mb_per_s", "files", "mb", "seconds", "ntu_parse_mb_per_s" (the
    parse alone, no take written)} and, where measured, "baseline_mb_per_s" and "speedup",
    and "cli_import_mb_per_s" and "cli_speedup" for the whole `reach import` command in a
    fresh interpreter, start-up included. Each figure is the best of `repeats` runs (the
    machines are shared; the best run is the least disturbed one), each import into a fresh
    session.
    """
    tmpdir = Path(tmpdir)
    paths = write_synthetic_ntu_files(tmpdir / "ntu", n_files)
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
        import_files(Session.create_or_open(tmpdir / f"session-{k}"), paths, "ntu")

    seconds = best(ours)
    parse_s = best(lambda k: [parse_file(p, "ntu") for p in paths])
    out = {"ntu_import_mb_per_s": round(mb / seconds, 1), "files": len(paths),
           "mb": round(mb, 1), "seconds": round(seconds, 3),
           # Parsing and checking alone, to show what writing the takes costs.
           "ntu_parse_mb_per_s": round(mb / parse_s, 1)}
    baseline = _load_baseline()
    if baseline is not None:
        base_s = best(lambda k: [baseline.read_skeleton(p) for p in paths])
        out["baseline_mb_per_s"] = round(mb / base_s, 1)
        out["speedup"] = round(base_s / seconds, 2)
    if cli and importlib.util.find_spec("reach.cli.capture_cmd") is not None:
        cli_s = best(lambda k: _run_cli_import(tmpdir / f"cli-session-{k}", paths))
        out["cli_import_mb_per_s"] = round(mb / cli_s, 1)
        if baseline is not None:
            out["cli_speedup"] = round(base_s / cli_s, 2)
    if log:
        log(" ".join(f"{k}={v}" for k, v in out.items()))
    return out


def _run_cli_import(session_dir: Path, paths: list[Path]) -> None:
    """`reach import` in a new interpreter, as a user runs it."""
    Session.create_or_open(session_dir)
    cmd = [sys.executable, "-m", "reach.cli.main", "import", str(session_dir),
           *map(str, paths), "--format", "ntu"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        tail = (done.stderr.strip().splitlines() or ["no message"])[-1]
        raise ReachError(f"reach import failed in the benchmark ({done.returncode}): {tail}")


if __name__ == "__main__":
    with tempfile.TemporaryDirectory() as tmp:
        bench_ntu_import(tmp, int(os.environ.get("REACH_BENCH_FILES", "300")))
