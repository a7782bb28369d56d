"""Model files and checkpoints of every older version load in the newest layout (one step per
version, reach.model.migrations); a file from a newer reach is one line naming it."""

from __future__ import annotations

import numpy as np
import pytest
from old_model import PICK, PLACE, SAMPLES, SEED, old_payload

from reach.core.errors import InputFormatError
from reach.model import checkpoint as ckpt
from reach.model import config as C
from reach.model.generate import load_model
from reach.model.migrations import STEPS, VERSION, migrate


def test_there_is_one_step_from_each_older_version():
    assert VERSION == 3 and sorted(STEPS) == list(range(1, VERSION))


def test_a_version_1_model_file_reads_as_the_newest_layout(tmp_path):
    path = tmp_path / "model.pt"
    ckpt.save(path, old_payload())  # no level_convs, no latent mean, a partial config
    payload = ckpt.load(path, ckpt.MODEL_FORMAT)
    assert payload["version"] == VERSION
    assert payload["level_convs"] == 1 and payload["latent"] == {"distribution": "normal", "std": 1.0, "mean": 0.0}
    assert payload["goals_every_level"] is True  # recorded in the file: kept, not defaulted
    assert payload["config"]["ema_decay"] == 0.0 and payload["config"]["smooth_weight"] == 0.0


def test_a_version_2_model_file_loads_and_samples_as_the_same_file_at_version_1(tmp_path):
    """Version 2 recorded level_convs and the latent mean but not ema_decay; the same network
    written as version 1 (fields absent) and as version 2 (fields present) samples alike."""
    v1, v2 = tmp_path / "v1.pt", tmp_path / "v2.pt"
    ckpt.save(v1, old_payload())
    payload = old_payload()
    payload.update(version=2, level_convs=1, latent={"distribution": "normal", "std": 1.0, "mean": 0.0})
    payload["config"] = {**payload["config"], "level_convs": 1, "latent_mean": 0.0}
    ckpt.save(v2, payload)
    assert ckpt.load(v2, ckpt.MODEL_FORMAT)["config"]["ema_decay"] == 0.0
    a = load_model(v1).sample(PICK, PLACE, n=SAMPLES, seed=SEED)
    b = load_model(v2).sample(PICK, PLACE, n=SAMPLES, seed=SEED)
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("version, absent", [
    (1, ("smooth_weight", "foot_weight", "latent_mean", "level_convs", "ema_decay")),
    (2, ("ema_decay",)),
])
def test_an_older_checkpoint_resumes_with_the_settings_its_run_had(tmp_path, version, absent):
    saved = C.TrainConfig().to_dict()
    for name in absent:
        del saved[name]
    path = tmp_path / "checkpoint.pt"
    ckpt.save(path, {"format": ckpt.CHECKPOINT_FORMAT, "version": version, "iteration": 3, "config": saved})
    payload = ckpt.load(path, ckpt.CHECKPOINT_FORMAT)
    assert payload["version"] == VERSION and "level_convs" not in payload  # model-file fields stay out
    config = C.from_dict(payload["config"], str(path))
    expected = {"smooth_weight": 0.0, "foot_weight": 0.0, "latent_mean": 0.0, "level_convs": 1, "ema_decay": 0.0}
    for name in absent:
        assert getattr(config, name) == expected[name]
    kept = C.TrainConfig()
    for name in set(C.TrainConfig().to_dict()) - set(absent):
        assert getattr(config, name) == getattr(kept, name)


def test_the_newest_layout_is_left_as_it_is():
    payload = {"format": ckpt.CHECKPOINT_FORMAT, "version": VERSION, "config": {"ema_decay": 0.5}}
    assert migrate(payload, "x", False) == payload


@pytest.mark.parametrize("version, message", [
    (VERSION + 1, f"version {VERSION + 1} was written by a newer reach; this reach reads versions up to "
                  f"{VERSION} (update reach)"),
    ("1", "'1' is not a version of this format"),
    (0, "0 is not a version of this format"),
])
def test_a_file_from_a_newer_reach_or_without_a_version_is_one_line(tmp_path, version, message):
    path = tmp_path / "model.pt"
    payload = old_payload()
    payload["version"] = version
    ckpt.save(path, payload)
    with pytest.raises(InputFormatError) as caught:
        load_model(path)
    text = str(caught.value)
    assert "\n" not in text and text == f"{path}: version: {message}"
