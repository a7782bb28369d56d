"""A dataset folder (takes.parquet + manifest.json, see the dataset contract) as in-memory arrays
for training, read by reach.dataset.reader.

Training reads whole splits, not items of a per-sample Dataset: a split fits in memory many
times over (600 takes x 32 frames x 75 floats is 5.8 MB), and training draws batches by index
from one tensor, which a per-item Dataset and DataLoader would only slow down.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reach.core.errors import InputFormatError
from reach.core.fileio import sha256_file
from reach.dataset.manifest import Manifest
from reach.dataset.reader import TAKES_FILE, read_takes, split_rows

# What training may see: it fits on train and measures (and is tuned) on val. The test split is
# for `reach evaluate`'s final figures alone, so no training code path asks for its rows.
TRAINING_SPLITS = ("train", "val")

# What training needs of the manifest (an old-schema one may lack them: see reach.dataset.manifest).
MANIFEST_NEEDS = ("bone_lengths", "reference_rotations", "normalisation", "goal_min", "goal_max",
                  "mean_duration_s")


@dataclass
class MotionData:
    """One split's takes (positions retargeted, metres) and the dataset's fixed quantities."""

    path: str
    frames: int
    fps: float                       # generated clips play at frames / mean action duration
    mean_duration_s: float
    source_fps: float
    bone_lengths: np.ndarray         # (25,)
    reference_rotations: np.ndarray  # (25, 3, 3)
    normalisation: dict              # {"relative"|"positions": {"mean": (75,), "std": (75,)}}
    goal_min: np.ndarray             # (6,)
    goal_max: np.ndarray
    take_ids: dict                   # split -> list of take ids
    positions: dict                  # split -> (n, frames, 25, 3) float32
    goals: dict                      # split -> (n, 6) float32 metres, pick then place
    sha256: str                      # of takes.parquet

    def space_arrays(self) -> dict:
        """Keyword arguments for networks.MotionSpace."""
        n = self.normalisation
        return dict(bone_lengths=self.bone_lengths, reference_rotations=self.reference_rotations,
                    relative_mean=n["relative"]["mean"], relative_std=n["relative"]["std"],
                    positions_mean=n["positions"]["mean"], positions_std=n["positions"]["std"],
                    goal_min=self.goal_min, goal_max=self.goal_max)


def load(dataset, splits=TRAINING_SPLITS) -> MotionData:
    """Read `splits` of a dataset folder through reach.dataset.reader (by default the training
    splits, never test); errors name the file and the key, column or row."""
    dataset = Path(dataset)
    manifest = Manifest.read(dataset, MANIFEST_NEEDS)
    frames = manifest.frames
    n = manifest.normalisation
    f32 = lambda a: a.astype(np.float32)  # noqa: E731
    norm = {"relative": {"mean": f32(n.relative_mean), "std": f32(n.relative_std)},
            "positions": {"mean": f32(n.positions_mean), "std": f32(n.positions_std)}}
    duration = manifest.mean_duration_s

    takes = read_takes(dataset, ("take_id", "split", "pick", "place", "positions"), frames)
    positions = takes["positions"].astype(np.float32)
    goals = np.concatenate([takes["pick"], takes["place"]], 1).astype(np.float32)
    ids = np.asarray(takes["take_id"])
    rows = {s: split_rows(takes, s) for s in splits}
    if "train" in rows and not len(rows["train"]):
        raise InputFormatError(dataset / TAKES_FILE, "column split", "no training takes")
    return MotionData(
        path=str(dataset), frames=frames, fps=frames / duration, mean_duration_s=duration,
        source_fps=manifest.source_fps,
        bone_lengths=f32(manifest.bone_lengths), reference_rotations=f32(manifest.reference_rotations),
        normalisation=norm, goal_min=f32(manifest.goal_min), goal_max=f32(manifest.goal_max),
        take_ids={s: ids[r].tolist() for s, r in rows.items()},
        positions={s: positions[r] for s, r in rows.items()},
        goals={s: goals[r] for s, r in rows.items()},
        sha256=sha256_file(dataset / TAKES_FILE),
    )


__all__ = ["MotionData", "load", "MANIFEST_NEEDS", "TRAINING_SPLITS"]
