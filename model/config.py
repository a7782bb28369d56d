"""Training configuration: one dataclass, two presets, TOML files, and command-line overrides.

`paper` is the paper's method where the paper states it, and this package's choice where it
does not. What the paper states (shared/paper/reach-and-place-paper.tex, sections
Discriminator and Generator):
- the Wasserstein loss (Arjovsky et al. 2017) between the critic's scores of real and
  generated actions, both conditioned on the goals;
- a latent code of 200 numbers, "during training drawn from a normal distribution with mu of 1
  and sigma of 100": N(1, 100^2), which `--latent paper` (LATENTS["paper"]) draws literally;
- the start and end goals scaled to [-1, 1] and concatenated to the latent (206 inputs), and
  nowhere else in the generator (goals_every_level False);
- the two tables: Table 1 (critic) and Table 2 (generator, level_convs 2: at each level an
  upsampling layer that changes the width, then a stride-1 convolution of the same width),
  kernel-3 convolutions in time, leaky ReLU, coordinate codes, 32 frames.

What the paper leaves open, and what the preset takes (Gulrajani et al. 2017, Algorithm 1,
unless said otherwise):
- how the critic is kept Lipschitz (weight clipping or a gradient penalty): the gradient
  penalty, lambda 10 (gp_lambda);
- the optimiser and its rates: Adam, lr 1e-4 for both networks, betas (0, 0.9), constant
  (lr_decay 1);
- the batch: 64; critic steps per generator step: 5 (n_critic);
- the number of iterations: none is given; the preset keeps the package's 3000 (iterations),
  which on a CPU is far too few for this recipe to learn (docs/benchmarks/training-speed.md);
- the latent the preset draws by default: a standard normal N(0, 1), the one place the preset
  departs from what the paper writes (the text's sigma 100 would leave the goals about a
  millionth of the dense layer's input variance: docs/decisions/0006-paper-preset-latent.md);
  `--latent paper` restores the literal draw;
- the layers' details the tables leave loose (upsampling kind, leaky slope, the coordinate
  code's form, the table's "607"): model/reference.py, where the networks are written out.

`fast` (the default) adds switchable extras that make the model learn in minutes on a CPU;
each is a field here, and setting it to its paper value turns it off:

- goal_weight > 0: an auxiliary goal-reaching loss, a soft minimum over frames of the hand to
  goal distance, place after pick (model/goals.py). The adversarial game alone needs thousands
  of steps to discover that the conditioning goals matter; this tells the generator directly.
- moment_weight > 0: match the batch mean and spread of generated positions to the real
  batch's, per channel and frame. No sample is paired with a real take (no reconstruction);
  it pulls the generator's marginals toward the data early on and pushes against collapse.
- smooth_weight > 0: the same moment matching for the third differences in time (jerk), in
  units of the real batch's spread of them. The goal loss rewards reaching at any cost to
  smoothness; this holds the generated motion's frame-to-frame jitter toward the data's.
- foot_weight > 0: how much more the generated feet slide while on the floor than the real
  batch's feet do (model/losses.py, foot_slide_loss); zero when they slide no more.
- goals_every_level: every generator convolution also reads the goals (as a per-sample input
  repeated over time), not only the dense layer: the goal signal reaches the frames that
  must meet it without passing through 600 x 4 dense units first.
- level_convs 1: only the upsampling convolution at each generator level, without Table 2's
  stride-1 convolutions (docs/benchmarks/throughput.md has what they cost; the fast preset's loss
  weights and figures were tuned and measured on this layout).
- a larger learning rate and fewer critic steps per generator step: the critic is small and
  the penalty keeps it Lipschitz, so it keeps up at 2 steps.
- ema_decay > 0: model.pt holds a moving average of the generator's weights over roughly the
  last 1 / (1 - decay) steps, not the last step's weights, which wander with the adversarial
  game (Yazici et al. 2019; the decay's choice: docs/decisions/0005-generator-weight-average.md).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from reach.core.checks import finite_number
from reach.core.errors import InputFormatError, ReachError

ABLATIONS = ("none", "no-coord", "absolute-root", "absolute-positions")
PRESETS = ("fast", "paper")
DEVICES = ("auto", "cpu", "cuda")


# Practical bounds of the real-valued settings, (low, high, low excluded): far beyond any value
# that trains (the presets use lr 1e-3 and 1e-4, loss weights up to 15, lambda 10; the paper's
# latent is N(1, 100^2)), near enough to refuse a typo such as 1e9 before it trains to NaN.
# Options, TOML files and saved configurations are all checked against this one table.
FLOAT_BOUNDS = {
    "lr": (0.0, 0.1, True),
    "gp_lambda": (0.0, 1000.0, False),
    "latent_mean": (-1000.0, 1000.0, False),
    "latent_std": (0.0, 1000.0, True),       # the paper's text: 100
    "goal_weight": (0.0, 1000.0, False),
    "goal_temperature": (0.0, 1.0, True),     # metres
    "moment_weight": (0.0, 1000.0, False),
    "smooth_weight": (0.0, 1000.0, False),
    "foot_weight": (0.0, 1000.0, False),
    "lr_decay": (0.0, 1.0, True),
    "ema_decay": (0.0, 0.9999, False),
    "time_limit_s": (0.0, 30 * 86400.0, False),  # a month
}


def check_setting(name: str, value, where: str | None = None) -> float:
    """`value` of the real-valued setting `name` as a float, or ValueRangeError (a
    ReachError) naming the setting and its bound when it is not finite or outside it."""
    low, high, low_open = FLOAT_BOUNDS[name]
    return finite_number(value, name, low=low, high=high, low_open=low_open, where=where)


@dataclass
class TrainConfig:
    preset: str = "fast"
    ablation: str = "none"
    iterations: int = 3000          # generator steps
    batch_size: int = 64
    n_critic: int = 2
    lr: float = 1e-3                # generator and critic
    betas: tuple[float, float] = (0.5, 0.9)
    gp_lambda: float = 10.0
    latent_dim: int = 200
    latent_distribution: str = "normal"   # "normal" (latent_mean, latent_std) or "uniform" in [-1, 1]
    latent_mean: float = 0.0
    latent_std: float = 1.0
    # Auxiliary goal loss, per metre of soft goal error (docs/benchmarks/training-speed.md).
    goal_weight: float = 15.0
    goal_temperature: float = 0.02  # metres: softness of the minimum over frames
    moment_weight: float = 0.5
    smooth_weight: float = 4.0      # moment matching of third differences in time (jerk)
    foot_weight: float = 2.0        # excess foot sliding on the floor over the real batch's
    goals_every_level: bool = True  # generator convolutions read the goals too (paper: dense layer only)
    level_convs: int = 1            # convolutions per generator level (Table 2: 2, upsampling then stride 1)
    lr_decay: float = 0.1           # final lr as a fraction of lr (linear decay); 1 = constant
    # Exponential moving average of the generator's weights (Yazici et al. 2019): model.pt and
    # the training metrics use the average, updated after every generator step with this decay
    # (0: off, the last step's weights as the paper has them). 0.995 chosen on validation
    # (docs/decisions/0005-generator-weight-average.md).
    ema_decay: float = 0.995
    seed: int = 0
    device: str = "auto"
    checkpoint_every: int = 200
    eval_every: int = 100           # metrics.jsonl line every N iterations (and at the end)
    eval_samples: int = 64          # generated samples per metrics line
    threads: int = 0                # torch intra-op threads; 0 = all cores this process may use
    # Wall-clock budget in seconds (0: none). Training then ends at whichever comes first, the
    # budget or `iterations`, and the learning-rate schedule follows the larger of the two
    # fractions done, so a budgeted run still anneals. Runs that stop on time are not
    # reproducible to the iteration across machines.
    time_limit_s: float = 0.0

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["betas"] = list(self.betas)
        return d

    def validate(self) -> TrainConfig:
        for name in FLOAT_BOUNDS:
            check_setting(name, getattr(self, name), where="configuration")
        checks = [
            (self.preset in PRESETS, f"preset must be one of {', '.join(PRESETS)}"),
            (self.ablation in ABLATIONS, f"ablation must be one of {', '.join(ABLATIONS)}"),
            (self.device in DEVICES, f"device must be one of {', '.join(DEVICES)}"),
            (self.iterations >= 1, "iterations must be at least 1"),
            (self.batch_size >= 2, "batch_size must be at least 2"),
            (self.n_critic >= 1, "n_critic must be at least 1"),
            (len(self.betas) == 2 and all(0 <= b < 1 for b in self.betas),  # NaN fails both comparisons
             "betas must be two numbers in [0, 1)"),
            (self.latent_dim >= 1, "latent_dim must be at least 1"),
            (self.latent_distribution in ("normal", "uniform"), "latent_distribution must be normal or uniform"),
            (self.level_convs in (1, 2), "level_convs must be 1 or 2"),
            (self.checkpoint_every >= 1 and self.eval_every >= 1, "checkpoint_every and eval_every must be at least 1"),
            (self.eval_samples >= 2, "eval_samples must be at least 2"),
            (self.threads >= 0, "threads must not be negative"),
        ]
        for ok, message in checks:
            if not ok:
                raise ReachError(f"configuration: {message}")
        return self


# The paper preset (the module docstring says which settings the paper states and which it
# leaves open): Table 2's generator, goals into the dense layer only, no additions; for what
# the paper leaves open, WGAN-GP as Gulrajani et al. give it (their Algorithm 1: lambda 10,
# 5 critic steps, Adam lr 1e-4, betas (0, 0.9)), batch 64, a constant rate; latent N(0, 1)
# (LATENTS["paper"] is the text's N(1, 100^2)).
PAPER = dict(preset="paper", level_convs=2, goals_every_level=False, n_critic=5, lr=1e-4, betas=(0.0, 0.9),
             lr_decay=1.0, batch_size=64, gp_lambda=10.0, goal_weight=0.0, moment_weight=0.0, smooth_weight=0.0,
             foot_weight=0.0, ema_decay=0.0, latent_distribution="normal", latent_mean=0.0, latent_std=1.0)
FAST = dict(preset="fast")

# The latent draws `reach train --latent` names: the settings each one sets.
LATENTS = {
    "standard": dict(latent_distribution="normal", latent_mean=0.0, latent_std=1.0),   # N(0, 1): both presets
    "paper": dict(latent_distribution="normal", latent_mean=1.0, latent_std=100.0),    # the text's N(1, 100^2)
    "uniform": dict(latent_distribution="uniform"),                                     # U[-1, 1]
}

_FIELDS = {f.name: f for f in dataclasses.fields(TrainConfig)}


def preset(name: str) -> dict:
    if name not in PRESETS:
        raise ReachError(f"configuration: unknown preset {name!r} (choose {', '.join(PRESETS)})")
    return dict(PAPER if name == "paper" else FAST)


def _coerce(name: str, value, source: str):
    """A value from TOML or JSON as the field's type, or an error naming the key."""
    kind = type(getattr(TrainConfig(), name))
    try:
        if kind is tuple:
            out = tuple(float(v) for v in value)
        elif kind is bool:
            if not isinstance(value, bool):
                raise TypeError
            out = value
        elif kind is int:
            if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                raise TypeError
            out = int(value)
        elif kind is float:
            if isinstance(value, bool):
                raise TypeError
            out = float(value)
            if name in FLOAT_BOUNDS:  # TOML reads nan and inf; JSON reads 1e999 as inf
                out = check_setting(name, out, where=source)
        else:
            if not isinstance(value, str):
                raise TypeError
            out = value
    except (TypeError, ValueError):
        raise InputFormatError(source, name, f"expected {kind.__name__}, got {value!r}") from None
    return out


def load_toml(path) -> dict:
    """Settings from a TOML file: top-level keys, or a [train] table. Unknown keys are errors."""
    import tomllib

    path = Path(path)
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise InputFormatError(path, None, "no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputFormatError(path, None, f"not valid TOML: {exc}") from None
    if isinstance(data.get("train"), dict):
        data = data["train"]
    return from_mapping(data, str(path))


def from_mapping(data: dict, source: str) -> dict:
    out = {}
    for key, value in data.items():
        name = key.replace("-", "_")
        if name not in _FIELDS:
            raise InputFormatError(source, key, f"unknown setting (known: {', '.join(sorted(_FIELDS))})")
        out[name] = _coerce(name, value, source)
    return out


def resolve(file_settings: dict | None = None, overrides: dict | None = None) -> TrainConfig:
    """Preset, then the file's settings, then command-line overrides (None means not given).

    The preset comes from the overrides if given there, else from the file, else `fast`.
    """
    file_settings = dict(file_settings or {})
    overrides = {k: v for k, v in (overrides or {}).items() if v is not None}
    name = overrides.get("preset", file_settings.get("preset", "fast"))
    merged = preset(name)
    merged.update(file_settings)
    merged.update(overrides)
    merged["preset"] = name
    if "betas" in merged:
        merged["betas"] = tuple(float(b) for b in merged["betas"])
    return TrainConfig(**merged).validate()


def from_dict(d: dict, source: str = "config") -> TrainConfig:
    """The configuration saved in a run (a checkpoint's, migrated to the newest layout by
    reach.model.migrations, which gives a setting newer than the run the value under which
    the run was trained), exactly as saved."""
    return TrainConfig(**from_mapping(d, source)).validate()


__all__ = ["TrainConfig", "FLOAT_BOUNDS", "check_setting", "ABLATIONS", "PRESETS", "DEVICES", "PAPER", "LATENTS",
           "preset", "load_toml", "from_mapping", "resolve", "from_dict"]
