"""The model file's and the checkpoint's versions, and the one place that reads an older one.

Each layout change of model.pt / checkpoint.pt bumps VERSION and adds one step here, from
version k to k + 1, that fills in what the older files lack with the value that reproduces how
they were trained and sampled. checkpoint.load applies the steps, so every other module reads
the newest layout only.

Versions:

1. Up to the stride-1 rows (written until 2026-12-16): one upsampling convolution per
   generator level and no "level_convs" field, latents drawn around 0 (no "latent.mean"),
   and, in files from before those settings, no "goals_every_level" (goals at the first level
   only) and no smooth_weight, foot_weight in the saved configuration (both 0 then).
2. Table 2's generator: "level_convs" (1 or 2) and "latent.mean" recorded, the configuration
   holds level_convs and latent_mean.
3. The moving average of the generator's weights: the configuration holds ema_decay
   (checkpoints then carry "generator_average" when it is above 0, and model.pt the average).
"""

from __future__ import annotations

from collections.abc import Callable

from reach.core.errors import InputFormatError

VERSION = 3


def _config_defaults(payload: dict, defaults: dict) -> None:
    """Settings the saved configuration lacks, with the value its run was trained under."""
    if isinstance(payload.get("config"), dict):
        payload["config"] = {**defaults, **payload["config"]}


def _1_to_2(payload: dict, model_file: bool) -> dict:
    _config_defaults(payload, {"smooth_weight": 0.0, "foot_weight": 0.0, "latent_mean": 0.0, "level_convs": 1})
    if model_file:
        payload.setdefault("level_convs", 1)
        payload.setdefault("goals_every_level", False)
        if isinstance(payload.get("latent"), dict):
            payload["latent"] = {"mean": 0.0, **payload["latent"]}
    return payload


def _2_to_3(payload: dict, model_file: bool) -> dict:
    _config_defaults(payload, {"ema_decay": 0.0})
    return payload


# Version k -> the step that makes it k + 1.
STEPS: dict[int, Callable[[dict, bool], dict]] = {1: _1_to_2, 2: _2_to_3}


def migrate(payload: dict, source, model_file: bool) -> dict:
    """`payload` (a model file's, or a checkpoint's when not `model_file`; its "format"
    already checked) in the newest layout. A version newer than this code, or not a version,
    is one line naming `source`."""
    version = payload.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise InputFormatError(source, "version", f"{version!r} is not a version of this format")
    if version > VERSION:
        raise InputFormatError(source, "version", f"version {version} was written by a newer reach; this "
                                                  f"reach reads versions up to {VERSION} (update reach)")
    payload = dict(payload)
    while payload["version"] < VERSION:
        payload = STEPS[payload["version"]](payload, model_file)
        payload["version"] += 1
    return payload


__all__ = ["VERSION", "STEPS", "migrate"]
