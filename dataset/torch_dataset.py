"""A PyTorch Dataset over a built DATASET folder (takes.parquet + manifest.json).

torch is imported inside the methods that need it, so importing this module stays cheap.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ReachError
from ..capture.skeleton import N_JOINTS
from .build import read_manifest
from .representation import normalise, scale_goals

REPRESENTATIONS = ("relative", "positions")
SPLITS = ("train", "val", "all")


def load_split(path, split: str = "train") -> tuple[dict, dict[str, np.ndarray]]:
    """The manifest and one split's columns as stacked NumPy arrays."""
    import pyarrow.parquet as pq

    if split not in SPLITS:
        raise ReachError(f"split must be one of {', '.join(SPLITS)}, not {split!r}")
    path = Path(path)
    manifest = read_manifest(path)
    frames = int(manifest["frames"])
    table = pq.read_table(path / "takes.parquet")
    if split != "all":
        import pyarrow.compute as pc
        table = table.filter(pc.equal(table.column("split"), split))

    def stacked(name: str, shape: tuple[int, ...]) -> np.ndarray:
        col = table.column(name).combine_chunks()
        values = col.values.to_numpy(zero_copy_only=False) if len(col) else np.zeros(0, np.float32)
        return values.astype(np.float32).reshape(len(col), *shape)

    arrays = {
        "take_id": np.array(table.column("take_id").to_pylist(), dtype=object),
        "pick": stacked("pick", (3,)),
        "place": stacked("place", (3,)),
        "positions": stacked("positions", (frames, N_JOINTS, 3)),
        "relative": stacked("relative", (frames, N_JOINTS, 3)),
        "pick_frame": table.column("pick_frame").to_numpy().astype(np.int64),
        "place_frame": table.column("place_frame").to_numpy().astype(np.int64),
        "mirrored": table.column("mirrored").to_numpy(zero_copy_only=False).astype(bool),
    }
    return manifest, arrays


class ReachDataset:
    """`ds[i]` -> {"goals" (6,) scaled to [-1, 1], "motion" (frames, 75) in the chosen
    representation (normalised unless normalised=False), "positions" (frames, 25, 3) metres,
    retargeted, "goals_m" (6,) metres}, all float32 tensors."""

    def __init__(self, path, split: str = "train", representation: str = "relative",
                 normalised: bool = True):
        if representation not in REPRESENTATIONS:
            raise ReachError(f"representation must be relative or positions, not {representation!r}")
        self.path = Path(path)
        self.split = split
        self.representation = representation
        self.normalised = normalised
        self.manifest, arrays = load_split(self.path, split)
        m = self.manifest
        self.frames = int(m["frames"])
        self.bone_lengths = np.asarray(m["bone_lengths"], np.float64)
        self.reference_rotations = np.asarray(m["reference_rotations"], np.float64)
        self.goal_min = np.asarray(m["goal_min"], np.float64)
        self.goal_max = np.asarray(m["goal_max"], np.float64)
        stats = m["normalisation"][representation]
        self.mean = np.asarray(stats["mean"], np.float64)
        self.std = np.asarray(stats["std"], np.float64)
        self.take_ids = list(arrays["take_id"])
        self.pick_frame = arrays["pick_frame"]
        self.place_frame = arrays["place_frame"]
        self.mirrored = arrays["mirrored"]

        n = len(self.take_ids)
        goals_m = np.concatenate([arrays["pick"], arrays["place"]], axis=1).astype(np.float64)
        motion = arrays[representation].reshape(n, self.frames, N_JOINTS * 3).astype(np.float64)
        if normalised:
            motion = normalise(motion, self.mean, self.std)
        self._arrays = {
            "goals": scale_goals(goals_m, self.goal_min, self.goal_max).astype(np.float32),
            "motion": motion.astype(np.float32),
            "positions": arrays["positions"],
            "goals_m": goals_m.astype(np.float32),
        }

    def __len__(self) -> int:
        return len(self.take_ids)

    def __getitem__(self, i: int) -> dict:
        import torch
        if not -len(self) <= i < len(self):
            raise IndexError(i)
        return {k: torch.from_numpy(v[i].copy()) for k, v in self._arrays.items()}

    def tensors(self, device=None) -> dict:
        """The whole split as stacked tensors (N, ...), keys as for one item."""
        import torch
        return {k: torch.as_tensor(v, device=device) for k, v in self._arrays.items()}

    def arrays(self) -> dict[str, np.ndarray]:
        """The whole split as NumPy arrays (copies), keys as for one item."""
        return {k: v.copy() for k, v in self._arrays.items()}

    def __repr__(self) -> str:
        return (f"ReachDataset({str(self.path)!r}, split={self.split!r}, "
                f"representation={self.representation!r}, n={len(self)}, frames={self.frames})")
