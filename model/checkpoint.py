"""Checkpoints (to continue training) and model files (to sample), tensors and plain types only.

Both load with torch.load(weights_only=True): a file that carries pickled code is refused
with one line. Both are written atomically (serialised in memory, then a temporary file beside
the target renamed into place), so a kill or a full disk leaves the previous file whole and
is reported as one line. Neither is written, nor read, holding a non-finite number: a NaN
weight is a diverged training, never a model.
"""

from __future__ import annotations

import errno
import io
import math
import pickle
import random
from pathlib import Path

import numpy as np
import torch

from reach import __version__
from reach.core.errors import InputFormatError, ReachError
from reach.core.fileio import atomic_write_bytes
from reach.core.skeleton import JOINT_NAMES, PARENTS
from reach.model.migrations import VERSION, migrate

# What a run folder holds (model/train.py writes them; sample and evaluate read them).
CONFIG_FILE, METRICS_FILE, CHECKPOINT_FILE, MODEL_FILE = "config.json", "metrics.jsonl", "checkpoint.pt", "model.pt"
RUN_FILES = (CONFIG_FILE, METRICS_FILE, CHECKPOINT_FILE, MODEL_FILE)

CHECKPOINT_FORMAT = "reach-checkpoint"
MODEL_FORMAT = "reach-model"


def rng_state(train_generator: torch.Generator) -> dict:
    """Every random state a training step can touch, as tensors and lists."""
    np_state = np.random.get_state()
    py_state = random.getstate()
    state = {
        "train": train_generator.get_state(),
        "torch": torch.get_rng_state(),
        "numpy": {"keys": torch.from_numpy(np_state[1].astype(np.int64)), "pos": int(np_state[2]),
                  "has_gauss": int(np_state[3]), "cached_gaussian": float(np_state[4])},
        "python": {"version": py_state[0], "state": list(py_state[1]),
                   "gauss_next": py_state[2]},
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict, train_generator: torch.Generator) -> None:
    train_generator.set_state(state["train"])
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    np.random.set_state(("MT19937", n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"],
                         n["cached_gaussian"]))
    p = state["python"]
    random.setstate((p["version"], tuple(p["state"]), p["gauss_next"]))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def first_non_finite(payload, where: str = "") -> str | None:
    """The key path of the first NaN or infinity in a payload (tensors, numbers, nested dicts
    and lists; integer tensors cannot hold one), or None when every number is finite."""
    if isinstance(payload, torch.Tensor):
        if payload.is_floating_point() or payload.is_complex():
            if not bool(torch.isfinite(payload).all()):
                return where or "value"
        return None
    if isinstance(payload, float):
        return None if math.isfinite(payload) else (where or "value")
    if isinstance(payload, dict):
        items = payload.items()
    elif isinstance(payload, (list, tuple)):
        items = enumerate(payload)
    else:
        return None
    for key, value in items:
        found = first_non_finite(value, f"{where}.{key}" if where else str(key))
        if found:
            return found
    return None


def write_error(path, exc: OSError) -> ReachError:
    """A failed write as one line: a full disk says so and names the folder."""
    path = Path(path)
    if exc.errno == errno.ENOSPC:
        return ReachError(f"{path}: no space left on the device holding {path.parent}; "
                          "the previous file, if any, is untouched")
    return ReachError(f"{path}: cannot write ({exc.strerror or exc})")


def save(path, payload: dict) -> None:
    """Write `payload` whole under `path`, refusing one that holds a non-finite number.

    torch.save streaming to a file reports a failed write (a full disk) as "unexpected pos
    ..."; serialising into memory first leaves only the plain write to fail, with its errno."""
    bad = first_non_finite(payload)
    if bad:
        raise ReachError(f"{path}: not written: {bad} holds a non-finite number")
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    try:
        atomic_write_bytes(path, buffer.getbuffer())
    except OSError as exc:
        raise write_error(path, exc) from None


def _refused_global(message: str) -> str:
    """The line of torch's weights-only refusal that names what the file wanted to run."""
    for line in message.splitlines():
        if "GLOBAL" in line or "Unsupported" in line:
            return line.strip().rstrip(".")
    return "a pickled object that is not a tensor or plain value"


def load(path, expected_format: str) -> dict:
    """The payload of a file of `expected_format`, in the newest layout (an older version is
    migrated by reach.model.migrations; a newer one is refused)."""
    path = Path(path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise InputFormatError(path, None, "no such file") from None
    except IsADirectoryError:
        raise InputFormatError(path, None, f"is a folder, not a {expected_format} file") from None
    except pickle.UnpicklingError as exc:
        if "Weights only load failed" in str(exc):
            raise InputFormatError(path, None, f"model file refused: it carries code ({_refused_global(str(exc))}); "
                                               "reach loads only tensors and plain values") from None
        raise InputFormatError(path, None, f"not a readable {expected_format} file "
                                           f"({str(exc).splitlines()[0] if str(exc) else 'UnpicklingError'})") from None
    except Exception as exc:  # a truncated or foreign file: unpickling raises many types
        detail = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise InputFormatError(path, None, f"not a readable {expected_format} file "
                                           f"({type(exc).__name__}: {detail})") from None
    if not isinstance(payload, dict) or payload.get("format") != expected_format:
        raise InputFormatError(path, "format", f"not a {expected_format} file")
    payload = migrate(payload, path, model_file=expected_format == MODEL_FORMAT)
    bad = first_non_finite(payload)
    if bad:
        raise InputFormatError(path, bad, "holds a non-finite number (a diverged or damaged file)")
    return payload


def model_payload(generator_state: dict, config: dict, data, iteration: int) -> dict:
    """Everything sampling needs, and nothing that needs the dataset to read."""
    n = data.normalisation
    return {
        "format": MODEL_FORMAT, "version": VERSION, "reach_version": __version__,
        "generator": generator_state, "config": config, "iteration": iteration,
        "frames": data.frames, "fps": data.fps, "mean_duration_s": data.mean_duration_s,
        "source_fps": data.source_fps, "latent_dim": config["latent_dim"],
        "ablation": config["ablation"], "goals_every_level": bool(config["goals_every_level"]),
        # The generator's layout (networks.Generator); version 1 files lack it (see migrations).
        "level_convs": int(config["level_convs"]),
        "latent": {"distribution": config["latent_distribution"], "mean": config["latent_mean"],
                   "std": config["latent_std"]},
        "skeleton": {"joint_names": list(JOINT_NAMES), "parents": list(PARENTS)},
        "bone_lengths": torch.as_tensor(data.bone_lengths),
        "reference_rotations": torch.as_tensor(data.reference_rotations),
        "normalisation": {rep: {k: torch.as_tensor(v) for k, v in n[rep].items()} for rep in n},
        "goal_min": torch.as_tensor(data.goal_min), "goal_max": torch.as_tensor(data.goal_max),
        "dataset": {"path": data.path, "takes_sha256": data.sha256,
                    "train_takes": len(data.take_ids["train"])},
    }


__all__ = ["rng_state", "set_rng_state", "save", "load", "model_payload", "first_non_finite", "write_error",
           "CHECKPOINT_FORMAT", "MODEL_FORMAT", "VERSION", "CONFIG_FILE", "METRICS_FILE", "CHECKPOINT_FILE",
           "MODEL_FILE", "RUN_FILES"]
