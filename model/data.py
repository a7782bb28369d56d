"""A dataset folder (takes.parquet + manifest.json, see the dataset contract) as in-memory arrays.

The model reads the contract's columns directly: the whole split fits in memory many times
over (600 takes x 32 frames x 75 floats is 5.8 MB), and training draws batches by index from
one tensor instead of going through a per-sample Dataset.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputFormatError
from ..fileio import read_json_object, sha256_file
from ..capture.skeleton import JOINT_NAMES, N_JOINTS, PARENTS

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


def _array(manifest_path, manifest, key, shape):
    try:
        a = np.asarray(manifest[key], dtype=np.float64)
    except (TypeError, ValueError):
        raise InputFormatError(manifest_path, key, "not an array of numbers") from None
    if a.shape != shape:
        raise InputFormatError(manifest_path, key, f"expected shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputFormatError(manifest_path, key, "holds a non-finite number")
    return a


def read_manifest(dataset) -> dict:
    path = Path(dataset) / "manifest.json"
    manifest = read_json_object(path, "no such file (is this a dataset folder from `reach build-dataset`?)")
    for key in MANIFEST_KEYS:
        if key not in manifest:
            raise InputFormatError(path, key, "missing")
    frames = manifest["frames"]
    if not isinstance(frames, int) or frames < 8 or frames % 8:
        raise InputFormatError(path, "frames", f"must be a positive multiple of 8 (the networks halve time 3 times), got {frames!r}")
    if list(manifest["joint_names"]) != list(JOINT_NAMES) or list(manifest["parents"]) != list(PARENTS):
        raise InputFormatError(path, "joint_names", "not the Kinect v2 skeleton in SDK order")
    return manifest


def load(dataset, splits=("train", "val")) -> MotionData:
    """Read a dataset folder; errors name the file and the key, column or row."""
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    dataset = Path(dataset)
    manifest = read_manifest(dataset)
    mpath = dataset / "manifest.json"
    frames = manifest["frames"]
    norm = {}
    for rep in ("relative", "positions"):
        try:
            stats = manifest["normalisation"][rep]
            norm[rep] = {k: _array(mpath, stats, k, (N_JOINTS * 3,)).astype(np.float32) for k in ("mean", "std")}
        except (KeyError, TypeError):
            raise InputFormatError(mpath, f"normalisation.{rep}", "missing mean or std") from None
        if np.any(norm[rep]["std"] <= 0):
            raise InputFormatError(mpath, f"normalisation.{rep}.std", "must be positive")
    goal_min = _array(mpath, manifest, "goal_min", (6,))
    goal_max = _array(mpath, manifest, "goal_max", (6,))
    if np.any(goal_max <= goal_min):
        raise InputFormatError(mpath, "goal_max", "must exceed goal_min in every coordinate")
    duration = float(manifest["mean_duration_s"])
    if not duration > 0:
        raise InputFormatError(mpath, "mean_duration_s", "must be positive")

    tpath = dataset / "takes.parquet"
    try:
        table = pq.read_table(tpath, columns=["take_id", "split", "pick", "place", "positions"])
    except FileNotFoundError:
        raise InputFormatError(tpath, None, "no such file") from None
    except Exception as exc:  # pyarrow raises several types for a bad file or a missing column
        raise InputFormatError(tpath, None, f"cannot read the columns take_id, split, pick, place, positions: {exc}") from None

    def flat(name, width):
        col = table.column(name)
        lengths = pc.list_value_length(col).to_numpy(zero_copy_only=False)
        bad = np.nonzero(lengths != width)[0]
        if len(bad):
            raise InputFormatError(tpath, f"row {bad[0]}, column {name}", f"expected {width} values, got {lengths[bad[0]]}")
        values = pc.list_flatten(col).to_numpy(zero_copy_only=False).astype(np.float32)
        if not np.all(np.isfinite(values)):
            row = int(np.nonzero(~np.isfinite(values.reshape(len(table), width)).all(1))[0][0])
            raise InputFormatError(tpath, f"row {row}, column {name}", "holds a non-finite value")
        return values.reshape(len(table), width)

    positions = flat("positions", frames * N_JOINTS * 3).reshape(-1, frames, N_JOINTS, 3)
    goals = np.concatenate([flat("pick", 3), flat("place", 3)], 1)
    split = np.asarray(table.column("split").to_pylist())
    ids = np.asarray(table.column("take_id").to_pylist())
    if not np.any(split == "train"):
        raise InputFormatError(tpath, "column split", "no training takes")
    return MotionData(
        path=str(dataset), frames=frames, fps=frames / duration, mean_duration_s=duration,
        source_fps=float(manifest.get("source_fps", 30)),
        bone_lengths=_array(mpath, manifest, "bone_lengths", (N_JOINTS,)).astype(np.float32),
        reference_rotations=_array(mpath, manifest, "reference_rotations", (N_JOINTS, 3, 3)).astype(np.float32),
        normalisation=norm, goal_min=goal_min.astype(np.float32), goal_max=goal_max.astype(np.float32),
        take_ids={s: ids[split == s].tolist() for s in splits},
        positions={s: positions[split == s] for s in splits},
        goals={s: goals[split == s] for s in splits},
        sha256=sha256_file(tpath),
    )


__all__ = ["MotionData", "read_manifest", "load", "MANIFEST_KEYS"]
