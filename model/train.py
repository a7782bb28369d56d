"""The training loop: WGAN-GP on the dataset's takes, with checkpoints, resume and Ctrl-C.

A run folder holds config.json (the resolved configuration), metrics.jsonl (one JSON object
per evaluation), checkpoint.pt (everything needed to continue) and, once finished, model.pt
(everything needed to sample).

Determinism: every random draw of a step (batch indices, latent codes, penalty epsilons)
comes from one torch.Generator whose state is checkpointed with the models, the optimisers
and the global torch, NumPy and Python states; evaluation uses its own fixed latents. So a run
interrupted and resumed on CPU ends with the weights of one left alone.

One run folder, one training: the folder is locked (reach/locking.exclusive) for the whole
run, so a second `reach train` or `train --resume` on it fails at once and writes nothing.
A loss or weight that goes non-finite stops training with a message; checkpoint.pt keeps the
last good state and no model.pt is written from the diverged weights.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import json
import logging
import math
import random
import signal
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from reach.core.errors import ReachError
from reach.core.fileio import append_line, atomic_path, atomic_write_json, to_json
from reach.core.locking import exclusive
from reach.core.outputs import refuse_overlap
from reach.core.progress import NULL_PROGRESS, Progress
from reach.model import checkpoint as ckpt
from reach.model import distributed
from reach.model.checkpoint import CHECKPOINT_FILE, CONFIG_FILE, METRICS_FILE, MODEL_FILE, RUN_FILES
from reach.model.config import TrainConfig, from_dict
from reach.model.data import MotionData, load
from reach.model.dataset_check import verify_dataset
from reach.model.goals import soft_goal_loss, training_goal_metrics
from reach.model.losses import critic_loss, foot_slide_loss, generator_adversarial_loss, jerk_moment_loss, moment_loss
from reach.model.networks import build

log = logging.getLogger(__name__)

EVAL_SEED_OFFSET = 7919  # evaluation latents never share a stream with training draws


@dataclass
class TrainResult:
    run: Path
    iteration: int
    interrupted: bool
    seconds: float
    last_metrics: dict | None
    main: bool = True  # False on the other ranks under torchrun: they report nothing

    @property
    def model_path(self) -> Path:
        return self.run / MODEL_FILE


class _StopFlag:
    """First Ctrl-C asks for a checkpoint at the end of the step; a second one stops at once."""

    def __init__(self):
        self.requested = False
        self._previous = None

    def __enter__(self):
        try:
            self._previous = signal.signal(signal.SIGINT, self._handle)
        except ValueError:  # not the main thread: leave signals alone
            self._previous = None
        return self

    def _handle(self, signum, frame):
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __exit__(self, *exc):
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
        return False


def sample_latent(n: int, config: TrainConfig, generator: torch.Generator) -> torch.Tensor:
    if config.latent_distribution == "uniform":
        return torch.rand(n, config.latent_dim, generator=generator) * 2 - 1
    return torch.randn(n, config.latent_dim, generator=generator) * config.latent_std + config.latent_mean


class _Tensors:
    """One split on the device: whitened positions for the critic, scaled goals, goals in metres."""

    def __init__(self, data: MotionData, split: str, space, device):
        positions = torch.as_tensor(data.positions[split], device=device)
        self.n = positions.shape[0]
        self.goals_m = torch.as_tensor(data.goals[split], device=device)
        with torch.no_grad():
            self.motion = space.whiten_positions(positions).contiguous()
            self.goals = space.scale_goals(self.goals_m).contiguous()


def _adam(params, config: TrainConfig) -> torch.optim.Adam:
    """Adam with the fused kernel (one pass over all parameters; 6x faster on CPU than the
    default per-tensor loop, measured here) where this torch has it for the device."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=config.lr, betas=tuple(config.betas), fused=True)
    except (RuntimeError, TypeError):
        return torch.optim.Adam(params, lr=config.lr, betas=tuple(config.betas))


class WeightAverage:
    """An exponential moving average of a network's weights (Yazici et al. 2019, "The Unusual
    Effectiveness of Averaging in GAN Training"): after each update t,
    avg <- d_t avg + (1 - d_t) w, with d_t = min(decay, (1 + t) / (10 + t)) so that the
    first steps' weights, near the initialisation, are soon forgotten. Buffers are copied."""

    def __init__(self, module: torch.nn.Module, decay: float):
        self.decay, self.updates = float(decay), 0
        self.module = copy.deepcopy(module)
        for p in self.module.parameters():
            p.requires_grad_(False)

    @torch.no_grad()
    def update(self, module: torch.nn.Module) -> None:
        self.updates += 1
        d = min(self.decay, (1 + self.updates) / (10 + self.updates))
        torch._foreach_lerp_(list(self.module.parameters()), list(module.parameters()), 1.0 - d)
        for mine, theirs in zip(self.module.buffers(), module.buffers()):
            mine.copy_(theirs)

    def state_dict(self) -> dict:
        return {"weights": self.module.state_dict(), "updates": self.updates}

    def load_state_dict(self, state: dict) -> None:
        self.module.load_state_dict(state["weights"])
        self.updates = int(state["updates"])


class Stepper:
    """One training iteration: n_critic critic steps, then one generator step.

    The loop and the throughput benchmark (model/flops.py) both run this, so the benchmark
    times the real training code. g_train / d_train are the networks as trained (DDP-wrapped
    under torchrun); the bare ones serve where no gradient has to be shared.
    """

    def __init__(self, generator, critic, config: TrainConfig, motion, goals, goals_m, draws: torch.Generator,
                 batch_size: int, device, g_train=None, d_train=None):
        self.generator, self.critic, self.config = generator, critic, config
        self.g_train, self.d_train = g_train or generator, d_train or critic
        self.motion, self.goals, self.goals_m = motion, goals, goals_m
        self.draws, self.batch_size, self.device = draws, batch_size, device
        self.opt_g = _adam(generator.parameters(), config)
        self.opt_d = _adam(critic.parameters(), config)
        self.space = generator.space
        self._sampling = None  # the generator's prepare_sampling(), until its next step
        self.average = WeightAverage(generator, config.ema_decay) if config.ema_decay > 0 else None

    def batch(self):
        idx = torch.randint(self.motion.shape[0], (self.batch_size,), generator=self.draws).to(self.device)
        z = sample_latent(self.batch_size, self.config, self.draws).to(self.device)
        return self.motion[idx], self.goals[idx], self.goals_m[idx], z

    def set_lr(self, lr: float) -> None:
        for opt in (self.opt_g, self.opt_d):
            for group in opt.param_groups:
                group["lr"] = lr

    def critic_step(self) -> dict:
        real, goals, _, z = self.batch()
        eps = torch.rand(self.batch_size, generator=self.draws).to(self.device)
        with torch.no_grad():  # the generator only supplies samples here
            if self._sampling is None:
                self._sampling = self.generator.prepare_sampling()
            fake = self.space.whiten_positions(self.generator.sample(z, goals, self._sampling))
        loss, parts = critic_loss(self.d_train, real, fake, goals, eps, self.config.gp_lambda)
        self.opt_d.zero_grad(set_to_none=True)
        loss.backward()
        self.opt_d.step()
        return parts

    def generator_step(self) -> dict:
        cfg = self.config
        real, goals, goals_m, z = self.batch()
        critic_params = list(self.critic.parameters())
        for p in critic_params:  # frozen: no weight gradients are computed for the critic
            p.requires_grad_(False)
        try:
            positions = self.g_train(z, goals)
            fake = self.space.whiten_positions(positions)
            adversarial = generator_adversarial_loss(self.critic, fake, goals)
            loss = adversarial
            terms = {"loss_adv": adversarial}
            if cfg.goal_weight > 0:
                terms["goal_loss_m"] = soft_goal_loss(positions, goals_m, cfg.goal_temperature).mean()
                loss = loss + cfg.goal_weight * terms["goal_loss_m"]
            if cfg.moment_weight > 0:
                terms["moment_loss"] = moment_loss(fake, real)
                loss = loss + cfg.moment_weight * terms["moment_loss"]
            if cfg.smooth_weight > 0:
                terms["jerk_loss"] = jerk_moment_loss(fake, real)
                loss = loss + cfg.smooth_weight * terms["jerk_loss"]
            if cfg.foot_weight > 0:
                real_m = self.space.unwhiten_positions(real)
                terms["foot_loss"] = foot_slide_loss(positions, real_m)
                loss = loss + cfg.foot_weight * terms["foot_loss"]
            self.opt_g.zero_grad(set_to_none=True)
            loss.backward()
            self.opt_g.step()
            self._sampling = None
            if self.average is not None:
                self.average.update(self.generator)
        finally:
            for p in critic_params:
                p.requires_grad_(True)
        terms["loss_g"] = loss
        return {k: v.detach() for k, v in terms.items()}

    def iteration(self, lr: float) -> dict:
        self.set_lr(lr)
        for _ in range(self.config.n_critic):
            parts = self.critic_step()
        g = self.generator_step()
        losses = {"loss_d": float(parts["loss_d"]), "loss_g": float(g["loss_g"]),
                  "wasserstein": float(parts["wasserstein"]), "gp": float(parts["gp"]),
                  "loss_adv": float(g["loss_adv"])}
        for key in ("goal_loss_m", "moment_loss", "jerk_loss", "foot_loss"):
            if key in g:
                losses[key] = float(g[key])
        losses["lr"] = lr
        return losses


def _truncate_metrics(path: Path, iteration: int) -> None:
    """Keep the lines up to the checkpoint's iteration (a kill can leave later ones)."""
    if not path.exists():
        return
    kept = []
    for line in path.read_text().splitlines():
        try:
            if json.loads(line).get("iteration", 0) <= iteration:
                kept.append(line)
        except json.JSONDecodeError:
            break  # a line cut by a kill: everything from here on is after the checkpoint
    with atomic_path(path) as tmp:
        tmp.write_text("".join(k + "\n" for k in kept))


class TrainingDiverged(ReachError):
    """A loss or a weight went non-finite: training stopped, the last good checkpoint kept."""


def _weights_digest(*modules) -> str:
    """A hash of every parameter's bytes: equal on two ranks only if their weights are identical."""
    h = hashlib.sha256()
    for module in modules:
        for name, p in module.state_dict().items():
            h.update(name.encode())
            h.update(p.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def _quiet(message: str) -> None:
    """What the other ranks under torchrun say: nothing (rank 0 reports)."""


def _losses_note(losses: dict) -> str:
    """A generator step's losses, short enough to sit beside a progress bar."""
    keys = [("loss_d", "D"), ("loss_g", "G"), ("wasserstein", "W"), ("goal_loss_m", "goal")]
    return " ".join(f"{label} {losses[k]:+.3f}" for k, label in keys if k in losses)


def _metrics_line(m: dict) -> str:
    """An evaluation's record (a line of metrics.jsonl) as one line for a person."""
    parts = [f"it {m['iteration']}", f"D {m['loss_d']:+.3f}", f"G {m['loss_g']:+.3f}",
             f"critic train {m['critic_train']:+.2f}"]
    if "critic_val" in m:
        parts.append(f"held-out {m['critic_val']:+.2f}")
    parts.append(f"goal error pick {m['goal_error_pick_cm']:.1f} cm, place {m['goal_error_place_cm']:.1f} cm, "
                 f"both within 10 cm {m['goal_success_both']:.0%}")
    return "  ".join(parts)


def train(dataset, out, config: TrainConfig | None = None, resume: bool = False,
          progress: Progress = NULL_PROGRESS) -> TrainResult:
    """Train (or, with resume, continue) a run in `out` on the dataset folder `dataset`.

    `progress` counts the generator steps this call makes (its note: the step's losses); each
    evaluation's metrics line and every notice go to this module's logger. Both on the main
    rank only.
    """
    out = Path(out)
    main = distributed.is_main_process()
    if not main:
        progress = NULL_PROGRESS
    started = time.perf_counter()
    refuse_overlap([(f"run file {name}", out / name) for name in RUN_FILES], [("the dataset", Path(dataset))])
    # The other ranks under torchrun share rank 0's folder; rank 0 holds the lock for them.
    held = exclusive(out.resolve(), "in use by another `reach train` (or `train --resume`); wait for it to "
                                    "finish or choose another --out") if main else contextlib.nullcontext()
    with held:
        saved = None
        if resume:
            saved = ckpt.load(out / CHECKPOINT_FILE, ckpt.CHECKPOINT_FORMAT)
            config = from_dict(saved["config"], str(out / CHECKPOINT_FILE))
        else:
            config = (config or TrainConfig()).validate()
            if (out / CHECKPOINT_FILE).exists() or (out / MODEL_FILE).exists():
                raise ReachError(f"{out} already holds a run; pass --resume to continue it, or choose another --out")
        verify_dataset(dataset)

        ranks, device = distributed.setup(config.device)
        try:
            return _train(dataset, out, config, saved, ranks, device, started, progress)
        finally:
            progress.done()
            distributed.teardown(ranks)


def _train(dataset, out, config, saved, ranks, device, started, progress: Progress) -> TrainResult:
    main = ranks.main
    note = log.info if main else _quiet
    torch.set_num_threads(config.threads or distributed.cpu_threads(ranks))
    torch.set_flush_denormal(True)  # denormal floats slow CPU arithmetic by orders of magnitude
    data = load(dataset)
    if saved is not None and saved["dataset"]["takes_sha256"] != data.sha256:
        raise ReachError(f"{dataset}: not the dataset this run was trained on (takes.parquet differs); "
                         "resume with the original dataset")
    if ranks.world > 1 and config.batch_size % ranks.world:
        raise ReachError(f"batch size {config.batch_size} does not split evenly over {ranks.world} processes")
    local_batch = config.batch_size // ranks.world

    torch.manual_seed(config.seed)  # the same initial weights on every rank (DDP also broadcasts)
    np.random.seed(config.seed)
    random.seed(config.seed)
    generator, critic = build(data.frames, config.ablation, config.latent_dim, data.space_arrays(),
                              config.goals_every_level, config.level_convs)
    generator.to(device)
    critic.to(device)
    draws = torch.Generator().manual_seed(config.seed * 1_000_003 + ranks.rank)
    g_train, d_train = generator, critic
    if ranks.distributed:
        from torch.nn.parallel import DistributedDataParallel as DDP
        ids = [device.index] if device.type == "cuda" else None
        g_train, d_train = DDP(generator, device_ids=ids), DDP(critic, device_ids=ids)
    space = generator.space
    train_set = _Tensors(data, "train", space, device)
    val_set = _Tensors(data, "val", space, device) if len(data.take_ids["val"]) else None
    stepper = Stepper(generator, critic, config, train_set.motion, train_set.goals, train_set.goals_m, draws,
                      local_batch, device, g_train, d_train)
    opt_g, opt_d = stepper.opt_g, stepper.opt_d
    start = 0
    if saved is not None:
        generator.load_state_dict(saved["generator"])
        critic.load_state_dict(saved["critic"])
        opt_g.load_state_dict(saved["opt_g"])
        opt_d.load_state_dict(saved["opt_d"])
        if stepper.average is not None:
            stepper.average.load_state_dict(saved["generator_average"])
        states = saved["rng"]
        if len(states) == ranks.world:
            ckpt.set_rng_state(states[ranks.rank], draws)
        else:
            note(f"resuming on {ranks.world} processes a run checkpointed on {len(states)}: "
                "random streams restart, so the result will differ from an uninterrupted run")
        start = int(saved["iteration"])
        if main:
            _truncate_metrics(out / METRICS_FILE, start)
    elif main:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_json(out / CONFIG_FILE, {**config.to_dict(), "dataset": str(Path(dataset).resolve()),
                                              "dataset_takes_sha256": data.sha256,
                                              "world_size": ranks.world})
        (out / METRICS_FILE).unlink(missing_ok=True)

    # What model.pt and the metrics hold: the weight average where the run keeps one.
    shipped = stepper.average.module if stepper.average is not None else generator
    eval_draws = torch.Generator().manual_seed(config.seed + EVAL_SEED_OFFSET)
    z_eval = sample_latent(config.eval_samples, config, eval_draws).to(device)
    goal_source = val_set if val_set is not None else train_set
    eval_index = torch.arange(config.eval_samples) % goal_source.n

    def evaluate(iteration: int, losses: dict) -> dict:
        generator.eval()
        critic.eval()
        shipped.eval()
        with torch.inference_mode():
            record = {"iteration": iteration, "time_s": round(time.perf_counter() - started, 3)}
            record.update({k: round(v, 6) for k, v in losses.items()})
            n_ref = min(train_set.n, 512)
            record["critic_train"] = float(critic(train_set.motion[:n_ref], train_set.goals[:n_ref]).mean())
            if val_set is not None:
                record["critic_val"] = float(critic(val_set.motion, val_set.goals).mean())
                record["critic_gap"] = record["critic_train"] - record["critic_val"]
            goals = goal_source.goals[eval_index.to(device)]
            goals_m = goal_source.goals_m[eval_index.to(device)].cpu().numpy()
            positions = shipped(z_eval, goals).cpu().numpy()
            record.update(training_goal_metrics(positions, goals_m[:, :3], goals_m[:, 3:]))
            record["goal_split"] = "val" if val_set is not None else "train"
        generator.train()
        critic.train()
        return record

    def diverged(iteration: int, what: str) -> TrainingDiverged:
        kept = (f"{out / CHECKPOINT_FILE} keeps iteration {last_checkpoint}" if last_checkpoint is not None
                else "no checkpoint was written yet")
        return TrainingDiverged(f"training diverged at iteration {iteration}: {what} is not finite; stopped, "
                                f"{kept}, no model.pt written; lower --lr or the loss weights and train again")

    def write_checkpoint(iteration: int) -> None:
        nonlocal last_checkpoint
        bad = ckpt.first_non_finite({"generator": generator.state_dict(), "critic": critic.state_dict(),
                                     "generator_average": shipped.state_dict()})
        if distributed.any_rank(bad is not None, ranks, device):
            raise diverged(iteration, bad or "a weight on another rank")
        states = distributed.gather(ckpt.rng_state(draws), ranks)
        last_checkpoint = iteration
        if not main:
            return
        ckpt.save(out / CHECKPOINT_FILE, {
            "format": ckpt.CHECKPOINT_FORMAT, "version": ckpt.VERSION, "iteration": iteration,
            "config": config.to_dict(), "generator": generator.state_dict(), "critic": critic.state_dict(),
            "opt_g": opt_g.state_dict(), "opt_d": opt_d.state_dict(), "rng": states,
            **({"generator_average": stepper.average.state_dict()} if stepper.average is not None else {}),
            "world_size": ranks.world,
            "dataset": {"path": str(dataset), "takes_sha256": data.sha256},
        })

    losses: dict = {}
    last_metrics = None
    last_checkpoint = start if saved is not None else None
    iteration = start
    interrupted = False
    budget_start = time.perf_counter()
    out_of_time = False

    def done_fraction(i: int) -> float:
        fraction = i / config.iterations
        if config.time_limit_s > 0:
            fraction = max(fraction, (time.perf_counter() - budget_start) / config.time_limit_s)
        return min(fraction, 1.0)

    if iteration < config.iterations:
        progress.start(config.iterations - start, "training" if start == 0 else f"training from iteration {start}",
                       "it")
    with _StopFlag() as stop:
        while iteration < config.iterations and not out_of_time:
            lr = config.lr * (1 - (1 - config.lr_decay) * done_fraction(iteration))
            losses = stepper.iteration(lr)
            iteration += 1
            bad = sorted(k for k, v in losses.items() if not math.isfinite(v))
            if distributed.any_rank(bool(bad), ranks, device):
                raise diverged(iteration, ", ".join(bad) or "a loss on another rank")
            if config.time_limit_s > 0:
                out_of_time = distributed.any_rank(
                    time.perf_counter() - budget_start >= config.time_limit_s, ranks, device)
                if out_of_time and main:
                    note(f"time budget of {config.time_limit_s:.0f} s reached at iteration {iteration}")
            progress.advance(1, note=_losses_note(losses))
            if main and (iteration % config.eval_every == 0 or iteration == config.iterations or out_of_time):
                last_metrics = evaluate(iteration, losses)
                bad = sorted(k for k, v in last_metrics.items() if isinstance(v, float) and not math.isfinite(v))
                if bad:  # the step's update broke the weights after its losses were taken
                    raise diverged(iteration, ", ".join(bad))
                append_line(out / METRICS_FILE, to_json(last_metrics, what=str(out / METRICS_FILE)), root=out,
                            sync=False)
                note(_metrics_line(last_metrics))
            stopping = distributed.any_rank(stop.requested, ranks, device)
            if (stopping or out_of_time or iteration % config.checkpoint_every == 0
                    or iteration == config.iterations):
                write_checkpoint(iteration)
            if stopping and iteration < config.iterations and not out_of_time:
                interrupted = True
                note(f"interrupted: checkpoint at iteration {iteration} in {out / CHECKPOINT_FILE}; "
                    f"continue with --resume")
                break

    if ranks.distributed:
        digests = distributed.gather(_weights_digest(generator, critic), ranks)
        if main:
            note(f"weights after {iteration} iterations on {ranks.world} processes: "
                + ("identical on every rank" if len(set(digests)) == 1 else "DIFFER between ranks"))
            if last_metrics is not None:
                last_metrics["weights_sha256_by_rank"] = digests
    if not interrupted and main:
        if saved is not None and start >= config.iterations:
            note(f"the run had already finished {config.iterations} iterations; model.pt rewritten")
        ckpt.save(out / MODEL_FILE, ckpt.model_payload(shipped.state_dict(), config.to_dict(), data, iteration))
    return TrainResult(out, iteration, interrupted, time.perf_counter() - started, last_metrics, main)


__all__ = ["train", "TrainResult", "TrainingDiverged", "sample_latent", "RUN_FILES", "CONFIG_FILE", "METRICS_FILE",
           "CHECKPOINT_FILE", "MODEL_FILE"]
