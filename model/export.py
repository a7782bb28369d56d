"""Sampled motions to files people can open; the format follows the output's extension.

- .npz: positions (n, frames, 25, 3) metres, pick and place (n, 3), joint_names, parents, fps.
- .csv / .parquet: long format, one row per sample, frame and joint: sample, frame, joint, x, y, z.
- .bvh: one file per sample (numbered NAME_001.bvh ... when n > 1); see model/bvh.py.
- .mp4 / .gif / .webm: all samples side by side, pick goal pink, place goal cyan.
- .png: a strip of frames over time, one band per sample.

Positions are checked finite before anything is written: a NaN reaching OpenCV surfaces as a
screenful of overload signatures, and in the other formats as a file of NaN.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reach.core.checks import finite_array
from reach.core.errors import ReachError
from reach.core.fileio import atomic_path
from reach.core.skeleton import JOINT_NAMES, PARENTS
from reach.model.bvh import write_bvh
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


__all__ = ["export", "bvh_paths", "FORMATS", "MAX_PICTURED"]
