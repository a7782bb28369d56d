"""NumPy views of Arrow arrays, read straight from their buffers.

pyarrow's own to_numpy (and pa.array) import pandas on first use, a quarter second that every
`reach info`, capture and import would pay; reading the buffers costs nothing.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from reach.core.errors import TakeDamagedError

_DTYPES = {pa.int8(): np.int8, pa.int16(): np.int16, pa.int32(): np.int32, pa.int64(): np.int64,
           pa.float32(): np.float32, pa.float64(): np.float64}


def values(arr, dtype=None) -> np.ndarray:
    """A primitive array's values (nulls hold whatever the buffer holds). Chunked arrays are
    concatenated. dtype defaults to the array's own type."""
    if dtype is None:
        dtype = _DTYPES[arr.type]
    if isinstance(arr, pa.ChunkedArray):
        if not arr.num_chunks:
            return np.zeros(0, dtype)
        return np.concatenate([values(c, dtype) for c in arr.chunks])
    buf = arr.buffers()[1]
    if buf is None or len(arr) == 0:
        return np.zeros(0, dtype)
    return np.frombuffer(buf, dtype=dtype, count=arr.offset + len(arr))[arr.offset:]


def valid(arr) -> np.ndarray:
    """Which entries are not null."""
    if isinstance(arr, pa.ChunkedArray):
        if not arr.num_chunks:
            return np.zeros(0, bool)
        return np.concatenate([valid(c) for c in arr.chunks])
    bitmap = arr.buffers()[0]
    if bitmap is None or arr.null_count == 0:
        return np.ones(len(arr), bool)
    bits = np.unpackbits(np.frombuffer(bitmap, np.uint8), bitorder="little")
    return bits[arr.offset: arr.offset + len(arr)].astype(bool)


def read_whole_batches(data: bytes, path, what: str):
    """(schema, batches, cut) of an Arrow IPC stream held in `data`, read batch by batch so
    that a stream cut off mid-batch (a crash while recording) still gives every whole batch
    before the cut (`cut` is then True). A stream with no readable header is
    TakeDamagedError naming `path` and `what` ("take", "colour stream")."""

    try:
        reader = pa.ipc.open_stream(pa.BufferReader(data))
    except (pa.ArrowInvalid, OSError, ValueError):
        raise TakeDamagedError(f"{path}: damaged {what}, no readable header") from None
    batches, cut = [], False
    while True:
        try:
            batches.append(reader.read_next_batch())
        except StopIteration:
            break
        except (pa.ArrowInvalid, OSError, ValueError):
            cut = True
            break
    return reader.schema, batches, cut
