"""A simulated take's noise-free truth (takes/NNNN.truth.npz): the one writer and the one reader.

The simulator (capture/sim) knows what the sensor's noisy frames hide: the actor's exact joint
positions, the labelled frames and goals, where the box rested. The recorder writes that
beside the take with `write_truth`; labelling, denoising, evaluation and the benchmarks read
it with `read_truth`, which checks every key (shape, type, finite numbers, frames inside the
take) and refuses a damaged file with one line naming it and the key.

Camera space, metres; timestamps in the sensor's 100 ns ticks. The keys written since the
first simulator are required; the box's resting places (object_*) were added on 2026-12-16
and are None in older files.
"""

from __future__ import annotations

import os
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reach.core.checks import ValueRangeError, position
from reach.core.errors import InputFormatError
from reach.core.skeleton import HANDS, N_JOINTS

_POINTS = ("pick", "place", "planned_pick", "planned_place", "object_pick", "object_place")
_OPTIONAL = ("segment", "actor_tracking_id", "planned_pick", "planned_place",
             "object_pick", "object_place", "object_offset", "object_yaw")


@dataclass(frozen=True, eq=False)
class SimTruth:
    positions: np.ndarray               # (F, 25, 3) float, as written (float32 from the simulator)
    timestamps: np.ndarray              # (F,) int64 ticks
    pick: np.ndarray                    # (3,) the carrying hand(s) at pick_frame
    place: np.ndarray                   # (3,)
    hands: str                          # left | right | both
    pick_frame: int
    place_frame: int
    segment: tuple[int, int] | None = None  # the action's first and last frame
    actor_tracking_id: int | None = None
    planned_pick: np.ndarray | None = None  # (3,) the goals the take was planned with
    planned_place: np.ndarray | None = None
    object_pick: np.ndarray | None = None   # (3,) the box's centre where it rested (since 2026-12-16)
    object_place: np.ndarray | None = None
    object_offset: np.ndarray | None = None  # (3,) the grip's offset from the box's centre
    object_yaw: np.ndarray | None = None     # (2,) the box's yaw at pick and at place, radians

    @property
    def frames(self) -> int:
        return len(self.positions)

    def arrays(self) -> dict[str, np.ndarray]:
        """The npz's arrays, key by key (None fields left out)."""
        out = {}
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if value is not None:
                out[name] = np.array(value) if isinstance(value, str) else np.asarray(value)
        return out

    @classmethod
    def from_arrays(cls, arrays, source) -> SimTruth:
        """A truth from a mapping of its keys (an npz, or the simulator's dict), checked;
        `source` names it in errors."""
        return cls(**_checked(arrays, source))


def _checked(z, source) -> dict:
    keys = set(z.keys()) if hasattr(z, "keys") else set(z.files)
    for key in SimTruth.__dataclass_fields__:
        if key not in keys and key not in _OPTIONAL:
            raise InputFormatError(source, key, "missing")

    def array(key, shape=None, kind="f"):
        try:
            a = np.asarray(z[key])
        except ValueError as exc:  # an object array in a file read without pickle
            raise InputFormatError(source, key, f"not an array of numbers ({exc})") from None
        if a.dtype.kind not in ("iu" if kind == "i" else "fiu"):
            raise InputFormatError(source, key, f"expected {'integers' if kind == 'i' else 'numbers'}, got {a.dtype}")
        if shape is not None and a.shape != shape:
            raise InputFormatError(source, key, f"expected shape {shape}, got {a.shape}")
        if kind == "f" and not np.all(np.isfinite(a)):
            raise InputFormatError(source, key, "holds a non-finite number")
        return a

    out = {}
    positions = array("positions")
    if positions.ndim != 3 or positions.shape[1:] != (N_JOINTS, 3) or len(positions) < 1:
        raise InputFormatError(source, "positions", f"expected shape (frames, {N_JOINTS}, 3), got {positions.shape}")
    n = len(positions)
    out["positions"] = positions
    out["timestamps"] = array("timestamps", (n,), kind="i")
    for key in _POINTS:
        if key in keys:
            a = array(key, (3,))
            try:
                position(a, key, where=str(source))
            except ValueRangeError as exc:
                raise InputFormatError(source, key, str(exc).split(": ", 1)[-1]) from None
            out[key] = a
    for key, shape in (("object_offset", (3,)), ("object_yaw", (2,))):
        if key in keys:
            out[key] = array(key, shape)
    hands = np.asarray(z["hands"])
    if hands.dtype.kind != "U" or hands.shape != () or str(hands) not in HANDS:
        raise InputFormatError(source, "hands", f"expected one of {', '.join(HANDS)}")
    out["hands"] = str(hands)
    for key in ("pick_frame", "place_frame"):
        value = int(array(key, (), kind="i"))
        if not 0 <= value < n:
            raise InputFormatError(source, key, f"frame {value} is not in the take's {n} frames")
        out[key] = value
    if "segment" in keys:
        start, end = (int(v) for v in array("segment", (2,), kind="i"))
        if not 0 <= start <= end < n:
            raise InputFormatError(source, "segment", f"[{start}, {end}] is not a span of the take's {n} frames")
        out["segment"] = (start, end)
    if "actor_tracking_id" in keys:
        out["actor_tracking_id"] = int(array("actor_tracking_id", (), kind="i"))
    return out


def write_truth(path, truth: SimTruth) -> None:
    """Write a simulated take's truth (npz) whole, before its frames are recorded and only
    under an id this process has claimed. It is linked into place rather than renamed, so
    even then it never replaces a file another process made (FileExistsError instead)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".npz", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **truth.arrays())
        os.chmod(tmp, 0o644)
        os.link(tmp, path)
    finally:
        os.unlink(tmp)


def read_truth(path) -> SimTruth:
    """takes/NNNN.truth.npz as a SimTruth; a missing, unreadable or damaged file is one
    InputFormatError naming it (and the key)."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            if not isinstance(z, np.lib.npyio.NpzFile):
                raise InputFormatError(path, None, "not a truth file (an .npy array, not an .npz archive)")
            return SimTruth.from_arrays({k: z[k] for k in z.files}, path)
    except FileNotFoundError:
        raise InputFormatError(path, None, "no such file") from None
    except InputFormatError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        detail = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputFormatError(path, None, f"not a readable truth file ({detail})") from None


def truth_goals(path) -> dict | None:
    """The goals a take's truth file records, for listings (`reach info`): the hand's pick and
    place and, where recorded, the box's own resting places, rounded to 0.01 mm. None where the
    take has no truth file or it cannot be read: an unreadable truth file is not the take's
    damage, it shows as no truth."""
    if not Path(path).exists():
        return None
    try:
        truth = read_truth(path)
    except InputFormatError:
        return None
    goals = {"pick": truth.pick, "place": truth.place, "object_pick": truth.object_pick,
             "object_place": truth.object_place}
    return {k: [round(float(v), 5) for v in g] for k, g in goals.items() if g is not None}


__all__ = ["SimTruth", "write_truth", "read_truth", "truth_goals"]
