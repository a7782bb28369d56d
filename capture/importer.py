"""Bring recordings made elsewhere (NTU RGB+D .skeleton, KinectReader CSV) into a session.

An import is all or nothing: every file is parsed and checked before the first take is
written; the takes are written into a hidden staging folder inside the session and moved into
takes/ only when every one is whole, so a failure (or a kill) part way leaves takes/ as it was.
A staging folder left by a killed import is removed by the next import, which says so.
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import tempfile
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor, wait
from pathlib import Path
from typing import Protocol

import numpy as np

from reach.capture.kinectreader import parse_kinectreader_csv
from reach.capture.ntu import ntu_file_code, parse_ntu_skeleton
from reach.capture.session import IDS_LOCK, Session, now_iso
from reach.capture.takefile import TakeWriter
from reach.core.errors import ReachError
from reach.core.fileio import check_inside, read_input_bytes
from reach.core.locking import LockTimeout, exclusive, lock_path, locked
from reach.core.progress import NULL_PROGRESS, Progress

log = logging.getLogger(__name__)

FORMATS = ("ntu", "kinectreader")
WRITE_THREADS = 2
STAGING_PREFIX = ".import-"


class Recording(Protocol):
    n_frames: int
    timestamps: np.ndarray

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
        return parse_ntu_skeleton
    if fmt == "kinectreader":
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
        meta["timestamps"] = "nominal 30 Hz (the format has none)"
        meta["ntu"] = ntu_file_code(path.name)
    else:
        meta["timestamps"] = "sensor RelativeTime"
    return meta


def import_files(session: Session, files: list, fmt: str, progress: Progress = NULL_PROGRESS) -> list[dict]:
    """Import each file as one take. Returns [{"take", "file", "frames", "bodies"}, ...].

    Every file is parsed first (parse_files); a bad one raises InputFormatError (naming the
    file and the line or frame) before anything is written. `progress` follows the files
    read, then the takes written. Staging folders of killed imports that are removed are
    logged (one line each).
    """
    return import_parsed(session, parse_files(files, fmt, session.root, progress), fmt, progress)


def parse_files(files: list, fmt: str, session_root, progress: Progress = NULL_PROGRESS) -> list[tuple]:
    """Parse every file, refusing any that lies inside the session at `session_root`, which
    need not exist yet: a command checks its inputs before it creates the session."""
    _parser(fmt)  # an unknown format fails before any file is read
    files = [Path(f) for f in files]
    root = Path(session_root).resolve()
    for path in files:
        if root in path.resolve().parents:
            raise ReachError(f"{path}: lies inside the session {session_root}; import reads "
                             f"recordings made elsewhere, never the session's own files")
    parsed = []
    progress.start(len(files), "Reading", "files")
    for path in files:
        recording, sha256 = parse_file(path, fmt)
        parsed.append((path, recording, sha256))
        progress.advance(1)
    progress.done()
    return parsed


def import_parsed(session: Session, parsed: list[tuple], fmt: str,
                  progress: Progress = NULL_PROGRESS) -> list[dict]:
    """Write files parse_files read as takes of `session` (all or nothing, see _write_takes)."""
    for removed in remove_leftover_staging(session):
        log.info(f"removed {removed}, left by an import that was stopped before it finished "
                 f"(none of its takes had been moved in)")
    progress.start(len(parsed), "Importing", "takes")
    try:
        return _write_takes(session, parsed, fmt, progress)
    finally:
        progress.done()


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


def _write_takes(session: Session, parsed: list, fmt: str, progress: Progress) -> list[dict]:
    """Write the parsed files as takes, ids in file order, into a staging folder; move them
    into takes/ once all are whole. The id lock is held throughout, so the ids stay free.

    Most of a take's cost is waiting for the disk, so while the main thread opens the next
    stream, a few threads fill and close the takes already open.
    """

    session.takes_dir.mkdir(parents=True, exist_ok=True)
    check_inside(session.takes_dir, session.root)  # never through a linked takes/ folder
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


def _write_staged(session: Session, staging: Path, parsed: list, fmt: str, progress: Progress) -> list[dict]:
    results: list[dict] = []
    pending: deque = deque()

    def finish_oldest():
        future, _, path, recording = pending.popleft()
        take_id = future.result()
        results.append({"take": take_id, "file": str(path), "frames": recording.n_frames,
                        "bodies": len(recording.distinct_body_ids())})
        progress.advance(1)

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
