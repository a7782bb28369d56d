"""The evaluation's view of a dataset: its splits as arrays (read by reach.dataset.reader), the
split the figures are reported on (test by default, val where the dataset has no test split),
the run's dataset found from its config, and the held-out takes chosen for diversity."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from reach.core.errors import InputFormatError, ReachError
from reach.core.fileio import read_json_object
from reach.dataset.manifest import MANIFEST_FILE, Manifest
from reach.dataset.reader import TAKES_FILE, read_takes, split_rows
from reach.model.evaluation.provenance import data_kind, find_sessions

MIN_TAKES_PER_SPLIT = 4
HELD_OUT_SPLITS = ("test", "val")
COLUMNS = ("take_id", "session", "split", "mirrored", "pick", "place", "floor_y",
           "duration_s", "pick_frame", "place_frame", "positions")


@dataclass
class Split:
    """One split's takes as arrays (retargeted positions, body frame)."""

    take_ids: list[str]
    sessions: list[str]
    positions: np.ndarray   # (N, T, 25, 3)
    pick: np.ndarray        # (N, 3)
    place: np.ndarray       # (N, 3)
    fps: np.ndarray         # (N,) the clip's own rate: frames / action duration
    floor_y: np.ndarray     # (N,)
    mirrored: np.ndarray    # (N,) bool
    duration_s: np.ndarray  # (N,)
    pick_frame: np.ndarray  # (N,) labelled frames, resampled
    place_frame: np.ndarray

    def __len__(self) -> int:
        return len(self.take_ids)

    @property
    def goals(self) -> np.ndarray:
        return np.concatenate([self.pick, self.place], axis=1)


@dataclass
class EvalData:
    path: Path
    manifest: Manifest
    train: Split
    val: Split
    test: Split | None = None       # None: the dataset was built without a test split
    split: str = "val"              # the split the figures are reported on: "test" or "val"
    split_note: str = ""            # why it is not the one asked for, when it is not
    kind: str = "unknown"           # simulated | real | mixed | unknown
    truth: np.ndarray | None = None  # (n, T, 25, 3) noise-free held-out takes, resampled alike
    truth_fps: np.ndarray | None = None
    truth_ids: list[str] = field(default_factory=list)

    @property
    def held_out(self) -> Split:
        """The takes the figures are about: test, or val where there is no test split."""
        return self.test if self.split == "test" else self.val

    @property
    def frames(self) -> int:
        return self.manifest.frames

    @property
    def fps(self) -> float:
        """The one rate every set is measured at: frames over the training split's mean action
        duration, the rate generated clips play at (measures' stated rule, see evaluate)."""
        return self.manifest.fps

    @property
    def bone_lengths(self) -> np.ndarray:
        return self.manifest.bone_lengths


def read_dataset(path, search=(), split: str = "test") -> EvalData:
    """The dataset's manifest and its splits, checked against the format contract.

    `split` ("test" or "val") is the split to report on; a dataset without test takes is
    reported on val, and data.split_note says so. `search`: folders where the input sessions
    may be (see eval_provenance.find_sessions), which decide whether the data is simulated or
    recorded."""
    if split not in HELD_OUT_SPLITS:
        raise ReachError(f"evaluate: --split must be one of {', '.join(HELD_OUT_SPLITS)}, got {split!r}")
    path = Path(path)
    manifest = Manifest.read(path, ("bone_lengths", "mean_duration_s"))
    frames = manifest.frames
    takes = read_takes(path, COLUMNS, frames)
    ids = takes["take_id"]
    duration = takes["duration_s"].astype(np.float64)
    bad = np.flatnonzero(~(duration > 0))
    if len(bad):
        raise InputFormatError(path / TAKES_FILE, f"row {bad[0]} (take {ids[bad[0]]})", "duration_s must be positive")

    def part(name: str) -> Split:
        rows = split_rows(takes, name)
        return Split([ids[i] for i in rows], [takes["session"][i] for i in rows], takes["positions"][rows],
                     takes["pick"][rows], takes["place"][rows], frames / duration[rows],
                     takes["floor_y"][rows].astype(np.float64), takes["mirrored"][rows].astype(bool),
                     duration[rows], takes["pick_frame"][rows].astype(int), takes["place_frame"][rows].astype(int))

    train, val, test = part("train"), part("val"), part("test")
    note = ""
    if split == "test" and not len(test):
        split, note = "val", "the dataset has no test split (built before --test-fraction?): reported on val"
    held_out = test if split == "test" else val
    if len(held_out) < MIN_TAKES_PER_SPLIT or len(train) < MIN_TAKES_PER_SPLIT:
        raise InputFormatError(path / TAKES_FILE, "column split",
                               f"evaluation needs at least {MIN_TAKES_PER_SPLIT} train and "
                               f"{MIN_TAKES_PER_SPLIT} {split} takes, found {len(train)} and {len(held_out)}")
    data = EvalData(path, manifest, train, val, test if len(test) else None, split, note)
    data.kind = data_kind(manifest, find_sessions(manifest, path, search))
    return data


def run_dataset(run_dir: Path) -> Path:
    """The dataset a run was trained on, from RUN/config.json's "dataset"."""
    config_path = run_dir / "config.json"
    config = read_json_object(config_path, "no such file; pass --dataset")
    if not config.get("dataset"):
        raise InputFormatError(config_path, "dataset", "missing; pass --dataset")
    recorded = Path(config["dataset"])
    # A relative path was relative to wherever training ran: try there, then beside the run.
    for path in (recorded, run_dir / recorded, run_dir.parent / recorded.name):
        if (path / MANIFEST_FILE).exists():
            return path
    raise InputFormatError(config_path, "dataset", f"{recorded} is not a dataset folder seen from "
                           "here; pass --dataset")


def goal_pairs_for_diversity(n_held_out: int, m: int) -> np.ndarray:
    """M held-out takes spread evenly over the split (its order is the builder's, seeded)."""
    return np.unique(np.linspace(0, n_held_out - 1, min(m, n_held_out)).round().astype(int))


__all__ = ["Split", "EvalData", "read_dataset", "run_dataset", "goal_pairs_for_diversity", "COLUMNS",
           "HELD_OUT_SPLITS"]
