"""Sampled motions to files people can open; the format follows the output's extension.

- .npz: positions (n, frames, 25, 3) metres, pick and place (n, 3), joint_names, parents, fps.
- .csv / .parquet: long format, one row per sample, frame and joint: sample, frame, joint, x, y, z.
- .bvh: one file per sample (numbered NAME_001.bvh ... when n > 1); see model/bvh.py.
- .mp4 / .gif / .webm: all samples side by side, pick goal pink, place goal cyan.
- .png: a strip of frames over time, one band per sample.

Positions are checked finite before anything is written: a NaN reaching OpenCV surfaces as a
screenful of overload signatures, and in the other formats as a file of NaN.

`sample_pairs` draws the samples for goal pairs (`reach sample`, the demo's samples, the
studio's generate route all go through it) and `export_samples` writes them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reach.core.checks import finite_array
from reach.core.errors import GoalError, ReachError
from reach.core.fileio import atomic_path
from reach.core.goals import GoalPair, Goals
from reach.core.skeleton import JOINT_NAMES, PARENTS
from reach.model.bvh import rest_offsets, write_bvh
from reach.viz.render import render_animation, render_strip

FORMATS = (".npz", ".csv", ".parquet", ".bvh", ".mp4", ".gif", ".webm", ".png")
MAX_PICTURED = 16  # samples drawn side by side in a video or strip before it gets unreadable


def _long_table(positions: np.ndarray):
    import pyarrow as pa

    n, t, j, _ = positions.shape
    flat = positions.reshape(-1, 3)
    names = pa.array(list(JOINT_NAMES)).take(pa.array(np.tile(np.arange(j), n * t)))
    return pa.table({
        "sample": pa.array(np.repeat(np.arange(n), t * j).astype(np.int32)),
        "frame": pa.array(np.tile(np.repeat(np.arange(t), j), n).astype(np.int32)),
        "joint": names,
        "x": pa.array(flat[:, 0].astype(np.float32)),
        "y": pa.array(flat[:, 1].astype(np.float32)),
        "z": pa.array(flat[:, 2].astype(np.float32)),
    })


def bvh_paths(path: Path, n: int) -> list[Path]:
    if n == 1:
        return [path]
    width = max(3, len(str(n)))
    return [path.with_name(f"{path.stem}_{i + 1:0{width}d}{path.suffix}") for i in range(n)]


def export(path, positions, pick, place, fps: float, offsets=None, extra: dict | None = None) -> list[Path]:
    """Write samples (n, frames, 25, 3) metres with their goals (n, 3); returns the files written.

    offsets: the skeleton's rest offsets (25, 3) metres for BVH (default: each sample's frame 0).
    extra: more arrays for the .npz (for example the seeds).
    """
    path = Path(path)
    ext = path.suffix.lower()
    positions = np.asarray(positions, np.float32)
    pick, place = np.asarray(pick, np.float32), np.asarray(place, np.float32)
    n = positions.shape[0]
    if ext not in FORMATS:
        raise ReachError(f"{path}: unknown output format {ext or '(none)'!r}; use one of {', '.join(FORMATS)}")
    finite_array(positions, "sampled positions", where=str(path))
    finite_array(np.concatenate([pick, place], -1), "goals", where=str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    if ext == ".npz":
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as f:
                np.savez_compressed(f, positions=positions, pick=pick, place=place,
                                    joint_names=np.array(JOINT_NAMES), parents=np.array(PARENTS),
                                    fps=np.float64(fps), **(extra or {}))
        return [path]
    if ext in (".csv", ".parquet"):
        table = _long_table(positions)
        with atomic_path(path) as tmp:
            if ext == ".csv":
                import pyarrow.csv as pcsv
                pcsv.write_csv(table, tmp, pcsv.WriteOptions(quoting_style="none", quoting_header="none"))
            else:
                import pyarrow.parquet as pq
                pq.write_table(table, tmp)
        return [path]
    if ext == ".bvh":
        paths = bvh_paths(path, n)
        for p, motion in zip(paths, positions):
            write_bvh(p, motion, 1.0 / fps, offsets)
        return paths
    shown = min(n, MAX_PICTURED)
    motions = [positions[i] for i in range(shown)]
    goals = [(pick[i], place[i]) for i in range(shown)]
    titles = [f"sample {i}" for i in range(shown)]
    import cv2

    try:
        if ext == ".png":
            render_strip(motions, goals, out_png=path, titles=titles)
        else:
            render_animation(motions, goals, path, fps=fps, titles=titles)
    except cv2.error as exc:  # OpenCV's message lists every overload of the failing call
        lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
        raise ReachError(f"{path}: drawing failed in OpenCV ({lines[0] if lines else 'cv2.error'})") from None
    return [path]


@dataclass
class Samples:
    """Sampled motions with the goals they were drawn for."""

    positions: np.ndarray   # (m, frames, 25, 3) metres, body frame
    goals: np.ndarray       # (m, 6) pick then place, metres, body frame
    goal_index: np.ndarray  # (m,) which of the goal pairs asked for each sample is of
    seed: int
    candidates: int

    @property
    def pick(self) -> np.ndarray:
        return self.goals[:, :3]

    @property
    def place(self) -> np.ndarray:
        return self.goals[:, 3:]

    def __len__(self) -> int:
        return len(self.positions)


def _body_goals(goal_pairs) -> Goals:
    """Goals as given, or an (k, 6) / (6,) array of body-frame pick then place."""
    if isinstance(goal_pairs, Goals):
        return goal_pairs.require("body", "the model's goals")
    if isinstance(goal_pairs, GoalPair):
        return Goals.of([goal_pairs]).require("body", "the model's goals")
    return Goals.from_array(np.atleast_2d(np.asarray(goal_pairs, np.float64)), "body")


def sample_pairs(model, goal_pairs, n: int, seed: int = 0, candidates: int = 1) -> Samples:
    """`n` samples for each goal pair of `goal_pairs` (Goals in the body frame, or a (k, 6) /
    (6,) array of them, metres), drawn in one batch from `seed`: sample i is for pair i // n
    and uses latent code i (codes i * candidates ... with goal-checked sampling, see
    ReachModel.sample)."""
    pairs = _body_goals(goal_pairs)
    if not len(pairs):
        raise GoalError("no goal pairs to sample")
    if n < 1:
        raise GoalError("n must be at least 1")
    goals = pairs.repeat(n)
    positions = model.sample_goals(goals, seed=seed, candidates=candidates)
    return Samples(positions, goals.as_array(), np.arange(len(goals)) // n, int(seed), int(candidates))


def interpolate_pair(model, goal_pair, seed_a: int, seed_b: int, steps: int) -> Samples:
    """`steps` motions for one goal pair walking the latent space from seed_a's code to
    seed_b's (ReachModel.interpolate)."""
    pair = _body_goals(goal_pair)[0]
    positions = model.interpolate(pair.pick, pair.place, seed_a, seed_b, steps)
    goals = np.repeat(pair.as_array()[None], len(positions), 0)
    return Samples(positions, goals, np.zeros(len(goals), np.int64), int(seed_a), 1)


def export_samples(path, samples: Samples, model) -> list[Path]:
    """Write `samples` of `model` to `path` (format by extension, see `export`), with the
    model's rest offsets for BVH and the seed, goal index and candidates in the .npz."""
    return export(path, samples.positions, samples.pick, samples.place, model.fps,
                  offsets=rest_offsets(model.bone_lengths, model.reference_rotations),
                  extra={"seed": np.int64(samples.seed), "goal_index": samples.goal_index,
                         "candidates": np.int64(samples.candidates)})


__all__ = ["export", "export_samples", "sample_pairs", "interpolate_pair", "Samples", "bvh_paths",
           "FORMATS", "MAX_PICTURED"]
