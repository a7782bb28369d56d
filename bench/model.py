"""Speed figures: training and sampling throughput against the machine's own fp32 matmul rate.

Counting rule (docs/reference/model.md): FLOPs are 3 x the forward FLOPs that
torch.utils.flop_counter.FlopCounterMode reports for every network pass of an iteration,
the gradient penalty's pass counted like the others (the counter cannot see the penalty's
autograd.grad itself). A paper-settings iteration (batch B, 5 critic steps) is 5 x
[generator(B) + critic(3B: real, fake, interpolates)] + generator(B) + critic(B), with the
paper preset's generator (Table 2: an upsampling and a stride-1 convolution per level). Sampling
counts the generator's forward FLOPs once per motion (no backward), for the fast preset's
generator (one convolution per level; sample_*) and the paper preset's (sample_paper_*). Ratios divide by a
2048^3 fp32 matmul timed in the same run, so they compare across machines; absolute rates
do not. `reach bench --only model [--threads N]` shows them.
"""

from __future__ import annotations

import time

import numpy as np
import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils.flop_counter import FlopCounterMode

from reach.model.config import TrainConfig, resolve
from reach.model.generate import SAMPLE_BATCH
from reach.model.networks import build
from reach.model.train import Stepper, sample_latent


def _space_arrays(seed: int = 0) -> dict:
    """Plausible dataset quantities without a dataset: the arithmetic does not depend on them."""
    rng = np.random.default_rng(seed)
    return dict(bone_lengths=np.r_[0, rng.uniform(0.05, 0.45, 24)], reference_rotations=np.tile(np.eye(3), (25, 1, 1)),
                relative_mean=np.zeros(75), relative_std=np.full(75, 0.3), positions_mean=np.zeros(75),
                positions_std=np.full(75, 0.3), goal_min=-np.ones(6), goal_max=np.ones(6))


def _best_time(fn, repeats: int, warmup: int = 2) -> float:
    for _ in range(warmup):
        fn()
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def _matmul(size: int = 2048):
    a, b = torch.randn(size, size), torch.randn(size, size)
    out = torch.empty(size, size)
    return (lambda: torch.mm(a, b, out=out)), 2 * size**3


def _interleaved(work, repeats: int, warmup: int = 2) -> tuple[float, float]:
    """Best times of `work` and of the reference matmul, timed in turn.

    These machines' cores are shared: timing the two alternately and keeping each one's best
    compares them at the same quiet moments instead of whenever each happened to run.
    """
    mm, _ = _matmul()
    for _ in range(warmup):
        work()
        mm()
    best_work = best_mm = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        mm()
        best_mm = min(best_mm, time.perf_counter() - t)
        t = time.perf_counter()
        work()
        best_work = min(best_work, time.perf_counter() - t)
    return best_work, best_mm


def matmul_gflops(size: int = 2048, repeats: int = 5) -> float:
    mm, flops = _matmul(size)
    return flops / _best_time(mm, repeats) / 1e9


def _forward_flops(fn) -> int:
    with FlopCounterMode(display=False) as counter:
        fn()
    return int(counter.get_total_flops())


class _ProductLog(TorchDispatchMode):
    """Records the (m, k, n) of every matrix product dispatched, backward passes included."""

    def __init__(self):
        super().__init__()
        self.shapes: list[tuple[int, int, int]] = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        packet = func._overloadpacket
        if packet in (torch.ops.aten.mm, torch.ops.aten.addmm):
            a, b = (args[0], args[1]) if packet is torch.ops.aten.mm else (args[1], args[2])
            self.shapes.append((int(a.shape[0]), int(a.shape[1]), int(b.shape[1])))
        return func(*args, **(kwargs or {}))


def _products_alone(fn, repeats: int = 5) -> tuple[float, int]:
    """Seconds that fn's matrix products take alone, each timed at its own shape (best of
    `repeats`) and summed, and how many there are: the time fn would take if all its other
    work were free, so flops / this time bounds what any arrangement of the same products
    can reach."""
    with _ProductLog() as log:
        fn()
    counts: dict = {}
    for shape in log.shapes:
        counts[shape] = counts.get(shape, 0) + 1
    total = 0.0
    for (m, k, n), count in counts.items():
        a, b, out = torch.randn(m, k), torch.randn(k, n), torch.empty(m, n)
        total += count * _best_time(lambda: torch.mm(a, b, out=out), repeats)  # noqa: B023 (used within this iteration)
    return total, len(log.shapes)


def _setup(config: TrainConfig, frames: int, n_takes: int = 600):
    torch.manual_seed(config.seed)
    generator, critic = build(frames, config.ablation, config.latent_dim, _space_arrays(), config.goals_every_level,
                              config.level_convs)
    g = torch.Generator().manual_seed(1)
    motion = torch.randn(n_takes, frames, 75, generator=g)
    goals = torch.rand(n_takes, 6, generator=g) * 2 - 1
    goals_m = goals * 0.5
    stepper = Stepper(generator, critic, config, motion, goals, goals_m, g, config.batch_size, torch.device("cpu"))
    return generator, critic, stepper


def train_figures(batch_size: int = 64, n_critic: int = 5, frames: int = 32, repeats: int = 6,
                  preset: str = "paper", **settings) -> dict:
    """GFLOP/s of training iterations at the paper's settings (default: the paper preset, its
    generator Table 2's), by the counting rule; `settings` override the preset's."""
    config = resolve(overrides=dict(preset=preset, batch_size=batch_size, n_critic=n_critic, **settings))
    generator, critic, stepper = _setup(config, frames)
    b = batch_size
    z, goals = torch.randn(b, config.latent_dim), torch.rand(b, 6)
    motion3, goals3 = torch.randn(3 * b, frames, 75), torch.rand(3 * b, 6)
    with torch.no_grad():
        g_fwd = _forward_flops(lambda: generator(z, goals))
        d_fwd_3b = _forward_flops(lambda: critic(motion3, goals3))
        d_fwd_b = _forward_flops(lambda: critic(motion3[:b], goals3[:b]))
    per_iteration = 3 * (n_critic * (g_fwd + d_fwd_3b) + g_fwd + d_fwd_b)
    seconds, mm_seconds = _interleaved(lambda: stepper.iteration(config.lr), repeats)
    products, n_products = _products_alone(lambda: stepper.iteration(config.lr))
    matmul = _matmul()[1] / mm_seconds / 1e9
    gflops = per_iteration / seconds / 1e9
    return {"train_gflops": gflops, "train_ratio": gflops / matmul, "train_seconds_per_iteration": seconds,
            "train_gflop_per_iteration": per_iteration / 1e9, "train_batch_size": b, "train_n_critic": n_critic,
            "train_products_seconds": products, "train_products": n_products,
            "train_ratio_products_alone": per_iteration / products / 1e9 / matmul,
            "matmul_gflops": matmul}


def sample_figures(batch_size: int = SAMPLE_BATCH, batches: int = 16, frames: int = 32, repeats: int = 6,
                   preset: str = "fast", **settings) -> dict:
    """Motions per second of batched sampling (generator forward under inference_mode), of the
    preset's generator (default fast: one convolution per level; paper: Table 2's two).

    Each timed unit samples `batches` batches of `batch_size`, as ReachModel.generate does
    for a large request, with the sampling weights prepared once, as ReachModel does.
    """
    config = resolve(overrides=dict(preset=preset, **settings))
    generator, _, _ = _setup(config, frames, n_takes=8)
    generator.eval()
    g = torch.Generator().manual_seed(2)
    z = sample_latent(batch_size, config, g)
    goals = torch.rand(batch_size, 6, generator=g) * 2 - 1

    def work():
        for _ in range(batches):
            generator.sample(z, goals, prepared)

    with torch.inference_mode():
        prepared = generator.prepare_sampling()  # once per model, as ReachModel does on loading
        flops = _forward_flops(lambda: generator.sample(z, goals, prepared)) * batches
        seconds, mm_seconds = _interleaved(work, repeats)
        products, _ = _products_alone(work)
    matmul = _matmul()[1] / mm_seconds / 1e9
    rate = batch_size * batches / seconds
    gflops = flops / seconds / 1e9
    return {"sample_motions_per_s": rate, "sample_gflops": gflops, "sample_ratio": gflops / matmul,
            "sample_mflop_per_motion": flops / (batch_size * batches) / 1e6, "sample_batch_size": batch_size,
            "sample_products_seconds": products, "sample_ratio_products_alone": flops / products / 1e9 / matmul,
            "matmul_gflops": matmul}


def bench_model(workdir=None, threads: int | None = None) -> dict:
    """`reach bench`'s model section: both figures, each against the matmul rate timed
    alongside it, and their details (`workdir` is unused: nothing is written).

    Denormal floats are flushed to zero, as training does; `threads` sets torch's thread
    count for this process (None: torch's default).
    """
    torch.set_flush_denormal(True)
    if threads:
        torch.set_num_threads(threads)
    train = train_figures()
    sample = sample_figures()
    paper = sample_figures(preset="paper")
    return {**train, **sample, **{k.replace("sample_", "sample_paper_"): v for k, v in paper.items()
                                  if k.startswith("sample_")},
            "threads": torch.get_num_threads(),
            "matmul_gflops": max(train["matmul_gflops"], sample["matmul_gflops"]),
            "matmul_gflops_train": train["matmul_gflops"], "matmul_gflops_sample": sample["matmul_gflops"]}
