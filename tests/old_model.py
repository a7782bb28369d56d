"""A model file as reach wrote it before the generator gained Table 2's stride-1 convolutions
(one upsampling convolution per level, no architecture field), built from that layout's
parameter names and shapes with weights drawn from a seeded NumPy generator, so that it is
the same file whichever reach builds it.

fixtures/models/old-layout-samples.npz holds what the old code sampled from this file
(`python tests/old_model.py OUT.npz` run against the tree before the change; see
fixtures/models/README.md); test_model_table2.py checks that today's code loads the file and
samples the same motions. This module uses only what both versions have (the model file's
format and the public sampling API), nothing from the new layout.
"""

from __future__ import annotations

import sys

import numpy as np
import torch

FRAMES, LATENT = 32, 200
SEED, SAMPLES = 0, 3
PICK, PLACE = [0.3, -0.4, -0.4], [-0.2, 0.5, -0.5]

# The generator's state dict before the change (fast preset: goals at every level, coord code):
# dense 206 -> 600 x 4, then one upsampling convolution per level, 600 -> 300 -> 150 -> 75,
# each reading its input, the 6 goals and the 3 coord code channels.
OLD_LAYOUT = {
    "dense.weight": (2400, 206), "dense.bias": (2400,),
    "convs.0.weight": (600 + 6 + 3, 3, 300), "convs.0.bias": (300,),
    "convs.1.weight": (300 + 6 + 3, 3, 150), "convs.1.bias": (150,),
    "convs.2.weight": (150 + 6 + 3, 3, 75), "convs.2.bias": (75,),
}


def _space(rng) -> dict:
    """A plausible body (bone lengths, identity reference frames) and whitening statistics."""
    return {
        "bone_lengths": np.r_[0.0, rng.uniform(0.05, 0.45, 24)],
        "reference_rotations": np.tile(np.eye(3), (25, 1, 1)),
        "relative_mean": rng.normal(0, 0.1, 75), "relative_std": rng.uniform(0.2, 0.6, 75),
        "positions_mean": rng.normal(0, 0.3, 75), "positions_std": rng.uniform(0.1, 0.5, 75),
        "goal_min": -rng.uniform(0.5, 1.0, 6), "goal_max": rng.uniform(0.5, 1.0, 6),
    }


def old_payload() -> dict:
    """The model file's payload, with the keys reach wrote before the change."""
    rng = np.random.default_rng(20261216)
    space = _space(rng)
    state = {}
    for name, shape in OLD_LAYOUT.items():
        fan_in = 206 if name.startswith("dense") else 3 * OLD_LAYOUT[name.replace("bias", "weight")][0]
        bound = 1 / np.sqrt(fan_in)  # the layers' default initialisation range
        state[name] = torch.from_numpy(rng.uniform(-bound, bound, shape).astype(np.float32))
    for name, value in space.items():
        state[f"space.{name}"] = torch.from_numpy(np.asarray(value, np.float32))
    t = lambda a: torch.from_numpy(np.asarray(a, np.float32))  # noqa: E731
    return {
        "format": "reach-model", "version": 1, "reach_version": "0.1.0",
        "generator": state, "config": {"preset": "fast", "latent_dim": LATENT, "ablation": "none"},
        "iteration": 1, "frames": FRAMES, "fps": 10.0, "mean_duration_s": 3.2, "source_fps": 30.0,
        "latent_dim": LATENT, "ablation": "none", "goals_every_level": True,
        "latent": {"distribution": "normal", "std": 1.0},
        "skeleton": {"joint_names": [f"j{i}" for i in range(25)], "parents": [-1] + [0] * 24},
        "bone_lengths": t(space["bone_lengths"]), "reference_rotations": t(space["reference_rotations"]),
        "normalisation": {"relative": {"mean": t(space["relative_mean"]), "std": t(space["relative_std"])},
                          "positions": {"mean": t(space["positions_mean"]), "std": t(space["positions_std"])}},
        "goal_min": t(space["goal_min"]), "goal_max": t(space["goal_max"]),
        "dataset": {"path": "none", "takes_sha256": "0" * 64, "train_takes": 0},
    }


def write_old_model(path) -> None:
    from reach.model import checkpoint as ckpt

    ckpt.save(path, old_payload())


def old_samples(path) -> np.ndarray:
    """What load_model(path).sample gives at the fixture's goals and seed."""
    from reach.model.generate import load_model

    return load_model(path).sample(PICK, PLACE, n=SAMPLES, seed=SEED)


if __name__ == "__main__":  # write the fixture with the reach on PYTHONPATH
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        model = Path(tmp) / "model.pt"
        write_old_model(model)
        np.savez_compressed(sys.argv[1], positions=old_samples(model))
