"""What `reach train` checks of a dataset folder before it trains on it.

A dataset is years of a lab's captures on a disk that may rot: `build-dataset` lists its
output files with their sha256 in manifest.json ("outputs"), and training verifies them, so a
flipped bit or a hand edit is a one-line error naming the file rather than a model quietly
trained on something else. The manifest's scalar fields that set the model's clock are checked
by its reader (reach.dataset.manifest): they come from JSON, where 1e999 reads as infinity.
"""

from __future__ import annotations

import hashlib
import logging
from pathlib import Path

from reach.core.errors import InputFormatError
from reach.core.fileio import open_regular
from reach.dataset.manifest import MANIFEST_FILE, Manifest

log = logging.getLogger(__name__)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open_regular(path, "dataset file") as f:
        while block := f.read(1 << 20):
            h.update(block)
    return h.hexdigest()


def verify_dataset(dataset) -> Manifest:
    """The dataset's manifest (read and checked by reach.dataset.manifest: its duration and
    frame rate finite and plausible), after checking that every output file it lists is
    there with the listed sha256.

    A manifest without an "outputs" listing (an older or hand-made dataset) has nothing to
    verify the files against: takes.parquet must still be a regular file, and a warning to
    this module's logger says that its bytes were not verified."""
    dataset = Path(dataset)
    mpath = dataset / MANIFEST_FILE
    manifest = Manifest.read(dataset, ("mean_duration_s",))
    if manifest.outputs:
        if "takes.parquet" not in manifest.outputs:
            raise InputFormatError(mpath, "outputs", "does not list takes.parquet")
        for name, listed in manifest.outputs.items():
            path = dataset / name
            if not path.exists():
                raise InputFormatError(path, None, "listed in manifest.json but missing")
            actual = _sha256(path)
            if actual != listed:
                raise InputFormatError(path, None, f"sha256 {actual[:12]}... differs from the {listed[:12]}... "
                                                   "that manifest.json lists: the file changed after the build "
                                                   "(bit rot or an edit); rebuild the dataset")
    else:
        takes = dataset / "takes.parquet"
        if not takes.exists():
            raise InputFormatError(takes, None, "no such file")
        open_regular(takes, "dataset file").close()
        log.warning(f"{mpath} lists no output hashes (an older or hand-made dataset); "
                    "takes.parquet is read unverified")
    return manifest


__all__ = ["verify_dataset"]
