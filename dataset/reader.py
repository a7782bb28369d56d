"""Reading a built dataset's takes.parquet (the dataset contract; its manifest.json is
reach.dataset.manifest's): the one reader that training (reach.model.data), `reach evaluate`
(reach.model.evaluation.data) and anyone loading a dataset by hand use.

Every problem is an InputFormatError naming the file and the row and column: a missing file or
column, an array of the wrong shape, a non-finite number. Only the columns asked for are read,
so a reader of goals does not pay for positions.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reach.core.errors import InputFormatError
from reach.core.skeleton import N_JOINTS

TAKES_FILE = "takes.parquet"
SPLITS = ("train", "val")

# The contract's list columns: each row's shape, "frames" standing for the manifest's frames.
VECTOR_COLUMNS: dict[str, tuple] = {
    "pick": (3,), "place": (3,), "pick_raw": (3,), "place_raw": (3,),
    "positions": ("frames", N_JOINTS, 3), "positions_raw": ("frames", N_JOINTS, 3),
    "relative": ("frames", N_JOINTS, 3),
}


def read_takes(dataset, columns, frames: int) -> dict[str, np.ndarray]:
    """The named columns of DATASET/takes.parquet, one entry per take in the file's order.

    List columns (VECTOR_COLUMNS) come back as float64 arrays (n, *row shape), checked row by
    row for their length and for finite values; text columns as lists of str; others as
    NumPy arrays.
    """
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    path = Path(dataset) / TAKES_FILE
    if not path.exists():
        raise InputFormatError(path, None, "no such file (not a dataset folder?)")
    try:
        table = pq.read_table(path, columns=list(columns))
    except Exception as exc:  # pyarrow raises several types for a bad file or a missing column
        raise InputFormatError(path, None, f"cannot read the columns {', '.join(columns)}: {exc}") from None
    out: dict[str, np.ndarray] = {}
    for name in columns:
        column = table.column(name)
        if name in VECTOR_COLUMNS:
            shape = tuple(frames if d == "frames" else d for d in VECTOR_COLUMNS[name])
            out[name] = _vectors(path, name, column, shape, pc)
        elif pa.types.is_string(column.type) or pa.types.is_large_string(column.type):
            out[name] = column.to_pylist()
        else:
            out[name] = column.to_numpy()
    return out


def _vectors(path: Path, name: str, column, shape: tuple[int, ...], pc) -> np.ndarray:
    width = int(np.prod(shape))
    lengths = pc.list_value_length(column).to_numpy(zero_copy_only=False)
    bad = np.flatnonzero(lengths != width)
    if len(bad):
        raise InputFormatError(path, f"row {bad[0]}, column {name}", f"expected {width} values, got {lengths[bad[0]]}")
    values = pc.list_flatten(column).to_numpy(zero_copy_only=False).astype(np.float64).reshape(len(column), width)
    finite = np.isfinite(values).all(axis=1)
    if not finite.all():
        raise InputFormatError(path, f"row {np.flatnonzero(~finite)[0]}, column {name}", "holds a non-finite value")
    return values.reshape(len(column), *shape)


def split_rows(takes: dict, split: str) -> np.ndarray:
    """Indices of the takes in `split` ("train" or "val"), from the takes' split column."""
    return np.flatnonzero(np.asarray(takes["split"]) == split)


__all__ = ["TAKES_FILE", "SPLITS", "VECTOR_COLUMNS", "read_takes", "split_rows"]
