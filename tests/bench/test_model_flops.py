"""The model benchmark runs and reports consistent figures (speeds are never asserted)."""

from __future__ import annotations

import pytest
import torch

from reach.bench import model as flops


def test_forward_flops_count_a_known_product():
    a, b = torch.randn(8, 16), torch.randn(16, 4)
    assert flops._forward_flops(lambda: a @ b) == 2 * 8 * 16 * 4


def test_train_and_sample_figures_are_consistent():
    train = flops.train_figures(batch_size=8, n_critic=1, repeats=1)
    assert train["train_gflops"] > 0 and train["matmul_gflops"] > 0
    assert train["train_ratio"] == pytest.approx(train["train_gflops"] / train["matmul_gflops"])
    assert train["train_gflop_per_iteration"] * 1e9 / train["train_seconds_per_iteration"] / 1e9 == pytest.approx(
        train["train_gflops"]
    )
    sample = flops.sample_figures(batch_size=16, batches=1, repeats=1)
    assert sample["sample_motions_per_s"] > 0
    assert sample["sample_ratio"] == pytest.approx(sample["sample_gflops"] / sample["matmul_gflops"])
    # The generator's forward pass: dense, then three convolutions (at half resolution after
    # the fused upsampling), plus the rToA product; about 8.7 MFLOP per 32-frame motion.
    assert 8.0 < sample["sample_mflop_per_motion"] < 9.5


def test_counting_rule_for_one_paper_iteration(monkeypatch):
    calls = []
    monkeypatch.setattr(flops, "_interleaved", lambda work, repeats: (calls.append(work) or 1.0, 1.0))
    train = flops.train_figures(batch_size=4, n_critic=5, repeats=1)
    g = flops._forward_flops
    config = flops.resolve(overrides=dict(preset="paper", batch_size=4))
    generator, critic, _ = flops._setup(config, 32, n_takes=8)
    with torch.no_grad():
        gen = g(lambda: generator(torch.randn(4, 200), torch.rand(4, 6)))
        d3 = g(lambda: critic(torch.randn(12, 32, 75), torch.rand(12, 6)))
        d1 = g(lambda: critic(torch.randn(4, 32, 75), torch.rand(4, 6)))
    assert train["train_gflop_per_iteration"] * 1e9 == 3 * (5 * (gen + d3) + gen + d1)


def test_bench_model_returns_both_figures_against_one_matmul_rate(monkeypatch):
    original_train, original_sample = flops.train_figures, flops.sample_figures
    monkeypatch.setattr(flops, "train_figures", lambda: original_train(batch_size=8, n_critic=1, repeats=1))
    monkeypatch.setattr(flops, "sample_figures",
                        lambda **kw: original_sample(batch_size=16, batches=1, repeats=1, **kw))
    result = flops.bench_model()
    for key in ("matmul_gflops", "train_gflops", "train_ratio", "sample_motions_per_s", "sample_ratio"):
        assert result[key] > 0
    # The headline matmul rate is the better of the two timed alongside the work.
    assert result["matmul_gflops"] == max(result["matmul_gflops_train"], result["matmul_gflops_sample"])
    assert result["train_ratio"] == pytest.approx(result["train_gflops"] / result["matmul_gflops_train"])
    assert result["sample_ratio"] == pytest.approx(result["sample_gflops"] / result["matmul_gflops_sample"])
    assert result["threads"] >= 1


def test_product_log_sees_forward_and_backward_products():
    a = torch.randn(8, 16, requires_grad=True)
    b, c = torch.randn(16, 4), torch.randn(4)
    with flops._ProductLog() as log:
        (a @ b).sum().backward()
        torch.addmm(c, a.detach(), b)
    # forward a @ b, its backward for a (grad @ b.T), then the addmm
    assert log.shapes == [(8, 16, 4), (8, 4, 16), (8, 16, 4)]
    seconds, count = flops._products_alone(lambda: torch.addmm(c, a.detach(), b), repeats=1)
    assert count == 1 and seconds > 0
