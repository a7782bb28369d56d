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
from reach.core.skeleton import KINECT_FPS, N_JOINTS
from reach.dataset.reader import MANIFEST_FILE, TAKES_FILE, manifest_array, read_manifest, read_takes, split_rows

# What training may see: it fits on train and measures (and is tuned) on val. The test split is
# for `reach evaluate`'s final figures alone, so no training code path asks for its rows.
TRAINING_SPLITS = ("train", "val")

MANIFEST_KEYS = ("frames", "joint_names", "parents", "bone_lengths", "reference_rotations",
                 "normalisation", "goal_min", "goal_max", "mean_duration_s")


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
    manifest = read_manifest(dataset, MANIFEST_KEYS)
    mpath = dataset / MANIFEST_FILE
    frames = manifest["frames"]

    def array(key, shape):
        return manifest_array(dataset, manifest, key, shape)

    norm = {}
    for rep in ("relative", "positions"):
        norm[rep] = {k: array(f"normalisation.{rep}.{k}", (N_JOINTS * 3,)).astype(np.float32)
                     for k in ("mean", "std")}
        if np.any(norm[rep]["std"] <= 0):
            raise InputFormatError(mpath, f"normalisation.{rep}.std", "must be positive")
    goal_min, goal_max = array("goal_min", (6,)), array("goal_max", (6,))
    if np.any(goal_max <= goal_min):
        raise InputFormatError(mpath, "goal_max", "must exceed goal_min in every coordinate")
    duration = float(array("mean_duration_s", ()))
    if not duration > 0:
        raise InputFormatError(mpath, "mean_duration_s", "must be positive")

    takes = read_takes(dataset, ("take_id", "split", "pick", "place", "positions"), frames)
    positions = takes["positions"].astype(np.float32)
    goals = np.concatenate([takes["pick"], takes["place"]], 1).astype(np.float32)
    ids = np.asarray(takes["take_id"])
    rows = {s: split_rows(takes, s) for s in splits}
    if "train" in rows and not len(rows["train"]):
        raise InputFormatError(dataset / TAKES_FILE, "column split", "no training takes")
    return MotionData(
        path=str(dataset), frames=frames, fps=frames / duration, mean_duration_s=duration,
        source_fps=float(manifest.get("source_fps", KINECT_FPS)),
        bone_lengths=array("bone_lengths", (N_JOINTS,)).astype(np.float32),
        reference_rotations=array("reference_rotations", (N_JOINTS, 3, 3)).astype(np.float32),
        normalisation=norm, goal_min=goal_min.astype(np.float32), goal_max=goal_max.astype(np.float32),
        take_ids={s: ids[r].tolist() for s, r in rows.items()},
        positions={s: positions[r] for s, r in rows.items()},
        goals={s: goals[r] for s, r in rows.items()},
        sha256=sha256_file(dataset / TAKES_FILE),
    )


__all__ = ["MotionData", "load", "MANIFEST_KEYS", "TRAINING_SPLITS"]
