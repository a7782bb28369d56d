"""Checkpoints (to continue training) and model files (to sample), tensors and plain types only.

Both load with torch.load(weights_only=True). Both are written atomically: a temporary file
beside the target, renamed into place, so a kill at any moment leaves the previous file whole.
"""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import torch

from .. import __version__
from ..errors import InputFormatError
from ..fileio import atomic_path
from ..capture.skeleton import JOINT_NAMES, PARENTS

CHECKPOINT_FORMAT = "reach-checkpoint"
MODEL_FORMAT = "reach-model"
VERSION = 1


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


def save(path, payload: dict) -> None:
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def load(path, expected_format: str) -> dict:
    path = Path(path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise InputFormatError(path, None, "no such file") from None
    except Exception as exc:  # a truncated or foreign file: unpickling raises many types
        raise InputFormatError(path, None, f"not a readable {expected_format} file ({type(exc).__name__}: {exc})") from None
    if not isinstance(payload, dict) or payload.get("format") != expected_format:
        raise InputFormatError(path, "format", f"not a {expected_format} file")
    if payload.get("version") != VERSION:
        raise InputFormatError(path, "version", f"version {payload.get('version')!r}; this reach reads version {VERSION}")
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
        "latent": {"distribution": config["latent_distribution"], "std": config["latent_std"]},
        "skeleton": {"joint_names": list(JOINT_NAMES), "parents": list(PARENTS)},
        "bone_lengths": torch.as_tensor(data.bone_lengths),
        "reference_rotations": torch.as_tensor(data.reference_rotations),
        "normalisation": {rep: {k: torch.as_tensor(v) for k, v in n[rep].items()} for rep in n},
        "goal_min": torch.as_tensor(data.goal_min), "goal_max": torch.as_tensor(data.goal_max),
        "dataset": {"path": data.path, "takes_sha256": data.sha256,
                    "train_takes": len(data.take_ids["train"])},
    }


__all__ = ["rng_state", "set_rng_state", "save", "load", "model_payload", "CHECKPOINT_FORMAT",
           "MODEL_FORMAT", "VERSION"]
