"""What `reach train` checks of a dataset folder before it trains on it.

A dataset is years of a lab's captures on a disk that may rot: `build-dataset` lists its
output files with their sha256 in manifest.json ("outputs"), and training verifies them, so a
flipped bit or a hand edit is a one-line error naming the file rather than a model quietly
trained on something else. The manifest's scalar fields that set the model's clock are checked
here too: they come from JSON, where 1e999 reads as infinity.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from pathlib import Path

from reach.core.checks import finite_number
from reach.core.errors import InputFormatError
from reach.core.fileio import open_regular, read_json_object

# A reach-and-place action segment longer than this is not one action; the fixtures' last
# about 3 s. The model plays frames at frames / mean_duration_s.
MAX_MEAN_DURATION_S = 60.0
MAX_SOURCE_FPS = 1000.0  # the Kinect v2 records at 30 Hz, motion capture systems at up to a few hundred


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open_regular(path, "dataset file") as f:
        while block := f.read(1 << 20):
            h.update(block)
    return h.hexdigest()


def verify_dataset(dataset, log: Callable[[str], None] | None = None) -> dict:
    """The dataset's manifest, after checking that every output file it lists is there with
    the listed sha256 and that its duration and frame rate are finite and plausible.

    A manifest without an "outputs" listing (an older or hand-made dataset) has nothing to
    verify the files against: takes.parquet must still be a regular file, and `log` says
    that its bytes were not verified."""
    dataset = Path(dataset)
    mpath = dataset / "manifest.json"
    manifest = read_json_object(mpath, "no such file (is this a dataset folder from `reach build-dataset`?)")
    outputs = manifest.get("outputs")
    if outputs is not None and not isinstance(outputs, dict):
        raise InputFormatError(mpath, "outputs", "expected an object of file name to sha256")
    if outputs:
        if "takes.parquet" not in outputs:
            raise InputFormatError(mpath, "outputs", "does not list takes.parquet")
        for name, listed in outputs.items():
            if not isinstance(name, str) or name in ("", ".", "..") or Path(name).name != name:
                raise InputFormatError(mpath, "outputs", f"{name!r} is not a file name in the dataset folder")
            if not isinstance(listed, str) or len(listed) != 64:
                raise InputFormatError(mpath, f"outputs.{name}", "expected a sha256 as 64 hex digits")
            path = dataset / name
            if not path.exists():
                raise InputFormatError(path, None, "listed in manifest.json but missing")
            actual = _sha256(path)
            if actual != listed.lower():
                raise InputFormatError(path, None, f"sha256 {actual[:12]}... differs from the {listed[:12]}... "
                                                   "that manifest.json lists: the file changed after the build "
                                                   "(bit rot or an edit); rebuild the dataset")
    else:
        takes = dataset / "takes.parquet"
        if not takes.exists():
            raise InputFormatError(takes, None, "no such file")
        open_regular(takes, "dataset file").close()
        if log:
            log(f"warning: {mpath} lists no output hashes (an older or hand-made dataset); "
                "takes.parquet is read unverified")
    finite_number(manifest.get("mean_duration_s"), "mean_duration_s (seconds)", low=0.0, low_open=True,
                  high=MAX_MEAN_DURATION_S, where=str(mpath))
    if "source_fps" in manifest:
        finite_number(manifest["source_fps"], "source_fps", low=0.0, low_open=True, high=MAX_SOURCE_FPS,
                      where=str(mpath))
    return manifest


__all__ = ["verify_dataset", "MAX_MEAN_DURATION_S", "MAX_SOURCE_FPS"]
