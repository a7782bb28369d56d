"""DATASET/manifest.json as one typed record: the one reader and the one writer of it.

`Manifest.read(folder)` checks every field it finds (types, shapes, finite numbers, the bounds
of reach.core.checks) and refuses a bad one with a one-line error naming the file and the key;
`manifest.write(folder)` writes what `reach build-dataset` records. Training, `reach evaluate`,
the studio and anyone loading a dataset by hand read through it.

Schema versions (the manifest's "schema_version"):

- 2, written today: every field of Manifest is present, and "outputs" lists each other file
  of the folder with its sha256.
- 1 (or none: a hand-made manifest): only "frames" is required. Read as a 2 with these
  defaults: source_fps 30 (the Kinect v2's rate), joint_names and parents the Kinect v2's in SDK
  order, outputs none (the files are read unverified), and any other absent field None. A
  reader that needs such a field names it in `required` and gets "missing" for it.

A version newer than this code is refused: its meaning is not known here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from reach.core.checks import MAX_MEAN_DURATION_S, MAX_POSITION_M, finite_number
from reach.core.errors import InputFormatError
from reach.core.fileio import atomic_write_json, read_json_object
from reach.core.skeleton import JOINT_NAMES, KINECT_FPS, N_JOINTS, PARENTS

MANIFEST_FILE = "manifest.json"
MANIFEST_KIND = "reach-dataset"
SCHEMA_VERSION = 2
SOURCE_FPS = int(KINECT_FPS)  # what the builder resamples from: the sensor's rate, written as an integer
MAX_SOURCE_FPS = 1000.0  # the Kinect v2 records at 30 Hz, motion capture systems at up to a few hundred

# The arrays and their shapes ("normalisation" holds four more, see _NORMALISATION).
_ARRAYS = {"bone_lengths": (N_JOINTS,), "reference_directions": (N_JOINTS, 3),
           "reference_rotations": (N_JOINTS, 3, 3), "goal_min": (6,), "goal_max": (6,)}
_NORMALISATION = tuple(f"{rep}.{stat}" for rep in ("relative", "positions") for stat in ("mean", "std"))
# What a schema 2 manifest always holds (frames_requested only when --frames was lowered).
_WRITTEN = ("kind", "schema_version", "reach_version", "frames", "source_fps", "joint_names", "parents",
            "bone_lengths", "reference_directions", "reference_rotations", "frame", "units",
            "normalisation", "goal_min", "goal_max", "mean_duration_s", "splits", "mirrored_takes",
            "sessions", "inputs", "left_out", "cleaning", "seed", "options", "outputs")


def _defaults_of_schema_1(raw: dict) -> dict:
    """Schema 1 -> 2: the values older builders and hand-made folders left out."""
    raw = dict(raw)
    raw.setdefault("source_fps", SOURCE_FPS)
    raw.setdefault("joint_names", list(JOINT_NAMES))
    raw.setdefault("parents", list(PARENTS))
    raw["schema_version"] = 2
    return raw


# Version k -> the step to k + 1.
_MIGRATIONS = {1: _defaults_of_schema_1}


@dataclass(frozen=True, eq=False)
class Normalisation:
    """Per-channel statistics (N_JOINTS * 3,) of the training split, per representation."""

    relative_mean: np.ndarray
    relative_std: np.ndarray
    positions_mean: np.ndarray
    positions_std: np.ndarray

    def to_json(self) -> dict:
        return {rep: {stat: getattr(self, f"{rep}_{stat}").tolist() for stat in ("mean", "std")}
                for rep in ("relative", "positions")}


@dataclass(frozen=True, eq=False)
class Manifest:
    """A dataset's fixed quantities and provenance (dataset_format in the docs). Arrays are
    float64; a field an old-schema manifest lacks is None."""

    frames: int
    schema_version: int = SCHEMA_VERSION
    kind: str | None = MANIFEST_KIND
    reach_version: str | None = None
    source_fps: float = SOURCE_FPS
    joint_names: tuple[str, ...] = JOINT_NAMES
    parents: tuple[int, ...] = PARENTS
    bone_lengths: np.ndarray | None = None          # (25,) metres
    reference_directions: np.ndarray | None = None  # (25, 3) unit
    reference_rotations: np.ndarray | None = None   # (25, 3, 3)
    frame: str | None = None                        # the body frame, in words
    units: str | None = None
    normalisation: Normalisation | None = None
    goal_min: np.ndarray | None = None              # (6,) metres, pick then place, body frame
    goal_max: np.ndarray | None = None
    mean_duration_s: float | None = None            # the training split's mean action duration
    splits: dict[str, int] = field(default_factory=dict)  # split -> number of takes
    mirrored_takes: int | None = None
    sessions: list = field(default_factory=list)   # a summary of each input session
    inputs: list = field(default_factory=list)     # each input take: session, take, sha256, used
    left_out: list = field(default_factory=list)   # takes left out and why
    cleaning: dict = field(default_factory=dict)
    seed: int | None = None
    options: dict = field(default_factory=dict)     # the build options, "clean" among them
    outputs: dict[str, str] | None = None           # file name -> sha256; None: not recorded

    @property
    def fps(self) -> float:
        """The rate generated clips play at: frames over the training split's mean action
        duration (the source rate for an old manifest that does not record the duration)."""
        return self.frames / self.mean_duration_s if self.mean_duration_s else self.source_fps

    def to_json(self) -> dict:
        """The manifest as written, in the builder's key order; None fields left out."""
        out = {}
        for name in _WRITTEN:
            value = getattr(self, name)
            if value is None:
                continue
            if isinstance(value, np.ndarray):
                value = value.tolist()
            elif isinstance(value, Normalisation):
                value = value.to_json()
            elif isinstance(value, tuple):
                value = list(value)
            out[name] = value
        return out

    def write(self, folder) -> Path:
        """FOLDER/manifest.json, atomically."""
        path = Path(folder) / MANIFEST_FILE
        atomic_write_json(path, self.to_json())
        return path

    @classmethod
    def read(cls, folder, required=()) -> Manifest:
        """FOLDER/manifest.json, migrated to the current schema and checked; `required`: the
        fields the caller needs that an old-schema manifest may lack ("missing" if absent)."""
        path = Path(folder) / MANIFEST_FILE
        raw = read_json_object(path, "no such file (is this a dataset folder from `reach build-dataset`?)")
        return cls.from_json(raw, path, required)

    @classmethod
    def from_json(cls, raw: dict, path, required=()) -> Manifest:
        version = raw.get("schema_version", 1)
        if isinstance(version, bool) or not isinstance(version, int) or version < 1:
            raise InputFormatError(path, "schema_version", f"expected a positive integer, got {version!r}")
        if version > SCHEMA_VERSION:
            raise InputFormatError(path, "schema_version", f"{version} is newer than this reach reads "
                                   f"(up to {SCHEMA_VERSION}); update reach")
        current = version
        while current < SCHEMA_VERSION:
            raw = _MIGRATIONS[current](raw)
            current += 1
        needed = ("frames",) + (_WRITTEN if version == SCHEMA_VERSION else ()) + tuple(required)
        for key in needed:
            if key not in raw:
                raise InputFormatError(path, key, "missing")
        return cls(**_checked(raw, path))


def _checked(raw: dict, path) -> dict:
    """The constructor's arguments from a migrated manifest, each field checked."""
    where = str(path)
    frames = raw["frames"]
    if isinstance(frames, bool) or not isinstance(frames, int) or frames < 8 or frames % 8:
        raise InputFormatError(path, "frames", f"must be a positive multiple of 8 (the networks halve "
                               f"time 3 times), got {frames!r}")
    out = {"frames": frames, "schema_version": raw["schema_version"]}
    for key, expected in (("joint_names", JOINT_NAMES), ("parents", PARENTS)):
        if not isinstance(raw[key], list) or raw[key] != list(expected):
            raise InputFormatError(path, key, "not the Kinect v2 skeleton in SDK order")
        out[key] = tuple(expected)
    fps = finite_number(raw["source_fps"], "source_fps", low=0.0, low_open=True, high=MAX_SOURCE_FPS, where=where)
    # A whole rate stays an int, so that writing what was read gives the same bytes.
    whole = isinstance(raw["source_fps"], int) and not isinstance(raw["source_fps"], bool)
    out["source_fps"] = raw["source_fps"] if whole else fps
    if raw.get("mean_duration_s") is not None:
        out["mean_duration_s"] = finite_number(raw["mean_duration_s"], "mean_duration_s (seconds)", low=0.0,
                                               low_open=True, high=MAX_MEAN_DURATION_S, where=where)
    for key, shape in _ARRAYS.items():
        if key in raw:
            out[key] = _array(path, raw[key], key, shape)
    if out.get("bone_lengths") is not None and np.any(out["bone_lengths"] < 0):
        raise InputFormatError(path, "bone_lengths", "must not be negative")
    for key in ("goal_min", "goal_max"):
        if key in out and np.abs(out[key]).max() > MAX_POSITION_M:
            raise InputFormatError(path, key, f"a goal further than {MAX_POSITION_M:g} m from the root")
    if "goal_min" in out and "goal_max" in out and np.any(out["goal_max"] <= out["goal_min"]):
        raise InputFormatError(path, "goal_max", "must exceed goal_min in every coordinate")
    if "normalisation" in raw:
        out["normalisation"] = _normalisation(path, raw["normalisation"])
    for key in ("kind", "reach_version", "frame", "units"):
        if key in raw:
            if not isinstance(raw[key], str):
                raise InputFormatError(path, key, f"expected text, got {raw[key]!r}")
            out[key] = raw[key]
    if "kind" not in raw:
        out["kind"] = None
    if "splits" in raw:
        splits = raw["splits"]
        if not isinstance(splits, dict) or not all(
                isinstance(k, str) and isinstance(v, int) and not isinstance(v, bool) and v >= 0
                for k, v in splits.items()):
            raise InputFormatError(path, "splits", "expected an object of split name to a count of takes")
        out["splits"] = dict(splits)
    for key in ("mirrored_takes", "seed"):
        if raw.get(key) is not None:
            value = raw[key]
            if isinstance(value, bool) or not isinstance(value, int):
                raise InputFormatError(path, key, f"expected an integer, got {value!r}")
            out[key] = value
    for key, kind, what in (("sessions", list, "a list"), ("inputs", list, "a list"),
                            ("left_out", list, "a list"), ("cleaning", dict, "an object"),
                            ("options", dict, "an object")):
        if key in raw:
            if not isinstance(raw[key], kind):
                raise InputFormatError(path, key, f"expected {what}")
            out[key] = raw[key]
    if "inputs" in out and not all(isinstance(e, dict) for e in out["inputs"]):
        raise InputFormatError(path, "inputs", "expected a list of objects")
    if "sessions" in out and not all(isinstance(e, dict) for e in out["sessions"]):
        raise InputFormatError(path, "sessions", "expected a list of objects")
    if not isinstance(out.get("options", {}).get("clean", {}), dict):
        raise InputFormatError(path, "options.clean", "expected an object")
    if raw.get("outputs") is not None:
        out["outputs"] = _outputs(path, raw["outputs"])
    return out


def _array(path, value, key: str, shape: tuple[int, ...]) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputFormatError(path, key, "not an array of numbers") from None
    if a.shape != tuple(shape):
        raise InputFormatError(path, key, f"expected shape {tuple(shape)}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputFormatError(path, key, "holds a non-finite number")
    return a


def _normalisation(path, value) -> Normalisation:
    arrays = {}
    for dotted in _NORMALISATION:
        key = f"normalisation.{dotted}"
        rep, stat = dotted.split(".")
        part = value.get(rep) if isinstance(value, dict) else None
        if not isinstance(part, dict) or stat not in part:
            raise InputFormatError(path, key, "missing")
        a = _array(path, part[stat], key, (N_JOINTS * 3,))
        if stat == "std" and np.any(a <= 0):
            raise InputFormatError(path, key, "must be positive")
        arrays[f"{rep}_{stat}"] = a
    return Normalisation(**arrays)


def _outputs(path, outputs) -> dict[str, str]:
    if not isinstance(outputs, dict):
        raise InputFormatError(path, "outputs", "expected an object of file name to sha256")
    for name, listed in outputs.items():
        if not isinstance(name, str) or name in ("", ".", "..", MANIFEST_FILE) or Path(name).name != name:
            raise InputFormatError(path, "outputs", f"{name!r} is not a file name in the dataset folder")
        if not isinstance(listed, str) or len(listed) != 64 or any(c not in "0123456789abcdefABCDEF" for c in listed):
            raise InputFormatError(path, f"outputs.{name}", "expected a sha256 as 64 hex digits")
    return {name: listed.lower() for name, listed in outputs.items()}


__all__ = ["Manifest", "Normalisation", "MANIFEST_FILE", "MANIFEST_KIND", "SCHEMA_VERSION", "SOURCE_FPS",
           "MAX_SOURCE_FPS"]
