"""Bring recordings made elsewhere (NTU RGB+D .skeleton, KinectReader CSV) into a session.

An import is all or nothing: every file is parsed and checked before the first take is
written, and if writing fails part way the takes this import created are removed again.
"""

from __future__ import annotations

import hashlib
from collections import deque
from concurrent.futures import ThreadPoolExecutor, wait
from pathlib import Path
from typing import Callable, Iterator, Protocol

import numpy as np

from ..errors import ReachError
from ..fileio import read_input_bytes
from .session import Session, now_iso
from .takefile import TakeWriter, sidecar_path

FORMATS = ("ntu", "kinectreader")
WRITE_THREADS = 2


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


def take_metadata(session: Session, take_id: str, path: Path, fmt: str, sha256: str) -> dict:
    meta = {
        "take_id": take_id,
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


def import_files(session: Session, files: list, fmt: str, progress=None) -> list[dict]:
    """Import each file as one take. Returns [{"take", "file", "frames", "bodies"}, ...].

    Every file is parsed first; a bad one raises InputFormatError (naming the file and the
    line or frame) before anything is written. `progress`, if given, is called with 1 after
    each file is parsed and again after each take is written: 2 * len(files) steps in all,
    which suits `click.progressbar(length=2 * len(files))` and its `update`.
    """
    _parser(fmt)  # an unknown format fails before any file is read
    parsed = []
    for path in map(Path, files):
        recording, sha256 = parse_file(path, fmt)
        parsed.append((path, recording, sha256))
        if progress:
            progress(1)

    return _write_takes(session, parsed, fmt, progress)


def _write_takes(session: Session, parsed: list, fmt: str, progress) -> list[dict]:
    """Write the parsed files as takes, ids in file order; on any failure remove them all.

    Most of a take's cost is waiting for the disk (TakeWriter syncs the stream when it opens
    and closes it, and syncs its sidecar), so while the main thread claims the next id and
    opens its stream, a few threads fill and close the takes already open.
    """
    created: list[Path] = []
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
                take_id, writer = _open_take(session, path, fmt, sha256)
                created.append(writer.path)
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
            for p in created:
                for q in (p, sidecar_path(p)):
                    try:
                        q.unlink()
                    except FileNotFoundError:
                        pass
            raise
    return results


def _open_take(session: Session, path: Path, fmt: str, sha256: str) -> tuple[str, TakeWriter]:
    while True:
        take_id, take_path = session.new_take_path()
        try:
            return take_id, TakeWriter(take_path,
                                       take_metadata(session, take_id, path, fmt, sha256))
        except FileExistsError:  # another recorder claimed this id first
            continue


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
