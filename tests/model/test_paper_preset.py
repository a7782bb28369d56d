"""The paper preset as the paper states it, and `--latent paper`: the text's N(1, 100^2) drawn
literally, in training and when sampling the model file it writes."""

from __future__ import annotations

import json

import numpy as np
import torch
from cli_helpers import reach
from model_fixtures import write_dataset

from reach.model import config as C
from reach.model.generate import load_model
from reach.model.migrations import migrate
from reach.model.train import sample_latent


def _moments(z) -> tuple[float, float]:
    z = np.asarray(z, dtype=np.float64)
    return float(z.mean()), float(z.std())


def test_latent_paper_draws_mean_1_and_std_100_in_training():
    """10^6 draws: the mean's standard error is 0.1, so mean 1 and mean 0 lie 10 errors apart;
    the std's relative error is about 0.07 %."""
    config = C.resolve(overrides=dict(C.LATENTS["paper"]))
    mean, std = _moments(sample_latent(5000, config, torch.Generator().manual_seed(0)))
    assert abs(mean - 1.0) < 0.5
    assert abs(std - 100.0) < 0.5
    mean, std = _moments(sample_latent(5000, C.resolve(), torch.Generator().manual_seed(0)))
    assert abs(mean) < 0.01 and abs(std - 1.0) < 0.01  # the presets' N(0, 1)


def test_paper_preset_states_what_the_paper_states():
    """The paper's text (shared/paper): the two tables (Table 2's generator: two convolutions
    per level), goals into the dense layer only, a latent of 200, and no additions; the
    settings it leaves open take WGAN-GP's (Gulrajani et al. 2017, Algorithm 1)."""
    paper = C.resolve(overrides={"preset": "paper"})
    assert paper.level_convs == 2 and not paper.goals_every_level and paper.latent_dim == 200
    assert (paper.goal_weight, paper.moment_weight, paper.smooth_weight, paper.foot_weight) == (0, 0, 0, 0)
    assert (paper.gp_lambda, paper.n_critic, paper.lr, paper.betas, paper.batch_size, paper.lr_decay) == \
        (10.0, 5, 1e-4, (0.0, 0.9), 64, 1.0)
    assert (paper.latent_distribution, paper.latent_mean, paper.latent_std) == ("normal", 0.0, 1.0)
    literal = C.resolve(overrides={"preset": "paper", **C.LATENTS["paper"]})
    assert (literal.latent_mean, literal.latent_std, literal.level_convs) == (1.0, 100.0, 2)


def test_runs_saved_before_level_convs_and_latent_mean_resume_as_they_were_trained():
    saved = C.resolve(overrides={"preset": "paper"}).to_dict()
    del saved["level_convs"], saved["latent_mean"]
    saved = migrate({"format": "reach-checkpoint", "version": 1, "config": saved}, "checkpoint.pt", False)["config"]
    old = C.from_dict(saved)
    assert old.level_convs == 1 and old.latent_mean == 0.0


def test_no_wording_calls_the_preset_exactly_the_paper():
    proc = reach("train", "--help")
    assert "--latent [standard|paper|uniform]" in proc.stdout
    assert "N(1, 100^2)" in proc.stdout
    assert "exactly" not in proc.stdout.lower()


def test_train_latent_paper_writes_it_and_the_model_file_samples_it(tmp_path):
    data = write_dataset(tmp_path / "data", n_takes=12)
    run = tmp_path / "run"
    reach("train", data, "--out", run, "--preset", "paper", "--latent", "paper", "--iterations", "1",
          "--batch-size", "4", "--n-critic", "1", "--eval-every", "1", "--threads", "1")
    config = json.loads((run / "config.json").read_text())
    assert (config["latent_distribution"], config["latent_mean"], config["latent_std"]) == ("normal", 1.0, 100.0)
    assert config["level_convs"] == 2
    model = load_model(run / "model.pt")
    assert model.generator.level_convs == 2 and len(model.generator.stride1) == 3
    mean, std = _moments(model.latents(5000, seed=3).numpy())
    assert abs(mean - 1.0) < 0.5 and abs(std - 100.0) < 0.5
