"""The moving average of the generator's weights: its recursion, what model.pt holds, old runs."""

from __future__ import annotations

import json

import torch
from cli_helpers import reach

from reach.model import config as C
from reach.model.migrations import migrate
from reach.model.train import WeightAverage

SMALL = ["--iterations", "12", "--batch-size", "8", "--eval-every", "6", "--threads", "1"]


def test_average_follows_its_recursion_and_forgets_the_start():
    net = torch.nn.Linear(1, 1, bias=False)
    net.register_buffer("count", torch.zeros(()))
    with torch.no_grad():
        net.weight.fill_(0.0)
    average = WeightAverage(net, decay=0.9)
    expected = 0.0
    for t in range(1, 201):
        with torch.no_grad():
            net.weight.fill_(float(t))
            net.count.fill_(float(t))
        average.update(net)
        d = min(0.9, (1 + t) / (10 + t))  # warm-up, then the decay
        expected = d * expected + (1 - d) * t
        assert abs(float(average.module.weight) - expected) < 1e-4 * max(1.0, expected)
        assert float(average.module.count) == t  # buffers are copied, not averaged
    # The warm-up ends at t = 80 ((1 + t) / (10 + t) = 0.9); after 120 steps more of w = t the
    # average lags the ramp by about d / (1 - d) = 9 steps, as an exponential average does.
    assert 200 - 9.5 < float(average.module.weight) < 200 - 8.5
    assert not average.module.weight.requires_grad
    state = average.state_dict()
    again = WeightAverage(net, decay=0.9)
    again.load_state_dict(state)
    assert again.updates == 200 and float(again.module.weight) == float(average.module.weight)


def _weights(path, key):
    return torch.load(path, map_location="cpu", weights_only=True)[key]


def test_model_file_holds_the_average_and_zero_turns_it_off(model_dataset, tmp_path):  # noqa: F811
    run = tmp_path / "avg"
    reach("train", model_dataset, "--out", run, *SMALL)
    assert json.loads((run / "config.json").read_text())["ema_decay"] == 0.995
    shipped, checkpoint = _weights(run / "model.pt", "generator"), torch.load(
        run / "checkpoint.pt", map_location="cpu", weights_only=True)
    average, raw = checkpoint["generator_average"]["weights"], checkpoint["generator"]
    assert checkpoint["generator_average"]["updates"] == 12
    assert all(torch.equal(shipped[k], average[k]) for k in shipped)
    assert any(not torch.equal(shipped[k], raw[k]) for k in shipped)

    plain = tmp_path / "plain"
    reach("train", model_dataset, "--out", plain, *SMALL, "--ema-decay", "0")
    shipped, checkpoint = _weights(plain / "model.pt", "generator"), torch.load(
        plain / "checkpoint.pt", map_location="cpu", weights_only=True)
    assert "generator_average" not in checkpoint
    assert all(torch.equal(shipped[k], checkpoint["generator"][k]) for k in shipped)


def test_bad_decay_is_refused_and_old_runs_and_the_paper_preset_have_none(tmp_path):
    proc = reach("train", tmp_path, "--out", tmp_path / "r", "--ema-decay", "1.5", check=False)
    assert proc.returncode == 2 and "ema_decay" in proc.stderr
    saved = C.resolve().to_dict()
    del saved["ema_decay"]
    saved = migrate({"format": "reach-checkpoint", "version": 2, "config": saved}, "checkpoint.pt", False)["config"]
    assert C.from_dict(saved).ema_decay == 0.0
    assert C.resolve(overrides={"preset": "paper"}).ema_decay == 0.0
