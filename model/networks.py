"""The paper's generator and critic (its Tables 1 and 2), and the fixed layers between them.

Tensors are channels-last throughout, (batch, frames, channels): a kernel-3 convolution in
time is then one matrix product over batch x frames rows (im2col), which runs faster on CPU
than Conv1d's (batch, channels, frames) path forward and backward at these sizes, and the
network output is already laid out as (batch, frames, 25, 3) for rToA, with no transposes.

Choices where the paper's tables are loose (model.md lists them):
- Generator upsampling: nearest-neighbour x2, then a kernel-3 convolution that halves the
  channels (603 -> 300, 303 -> 150, 153 -> 75). A plain upsample cannot halve channels as the
  table's "upsample" rows do; nearest + conv is the reading the brief asks for, avoids the
  checkerboard artefacts of strided transposed convolutions (Odena et al. 2016), and costs
  fewer FLOPs than transposed conv + conv.
- Coordinate code at every generator level: computed at the resolution of the convolution
  that reads it (after the upsample), so each conv knows the exact time of each frame rather
  than seeing two copies of a coarse code. The table's "607" is taken as 600 + 3.
- Coordinate code: t a ramp from -1 to 1 over the clip, sin(t), sin(2t) with phase 2 pi i / T,
  so that sin(t) is the clip's fundamental and sin(2t) its octave ("two octaves").
- Activation: leaky ReLU with slope 0.2 (the DCGAN / WGAN-GP reference value; the paper names
  leaky ReLU without a slope) after every layer except the last of each network: the
  generator's last conv is linear (its output is a whitened signal with both signs), and the
  critic's last dense is linear (a Wasserstein critic's score is unbounded).
- Dense after the generator's input: followed by leaky ReLU, like every hidden layer.
- Critic: no batch norm (the gradient penalty is per sample; Gulrajani et al. 2017, sec. 4).
  Its convolutions follow Table 1 with kernel 3, padding 1; stride-2 layers halve time.
- Root frame 0: the data's frame-0 root displacement is zero by definition, so the
  generator's is masked to zero, and every generated motion starts with its root at the
  origin (relative representation).

Ablations (paper, Fig. Ablation): no-coord drops every coordinate code; absolute-root makes
the root channels the root's position per frame (whitened with the positions statistics)
instead of its displacement; absolute-positions makes the generator output whitened
positions of every joint, with no unit normalisation and no rToA.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from ..capture.skeleton import N_JOINTS
from ..dataset.representation import denormalise, normalise, r_to_a, unit

LEAK = 0.2
GOAL_DIM = 6
MOTION_CHANNELS = N_JOINTS * 3
GENERATOR_WIDTHS = (600, 300, 150)   # dense width, then each upsampling level's conv output
CRITIC_LAYERS = ((84, 2), (162, 1), (162, 2), (324, 1), (324, 2))  # (channels, stride), Table 1
CRITIC_DENSE = 1200
REPRESENTATIONS = {"none": "relative", "no-coord": "relative", "absolute-root": "absolute-root",
                   "absolute-positions": "absolute-positions"}


def coord_code(frames: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """(frames, 3): a ramp from -1 to 1, sin(phase), sin(2 phase), phase = 2 pi i / frames."""
    i = torch.arange(frames, dtype=torch.float64)
    ramp = 2 * i / max(frames - 1, 1) - 1
    phase = 2 * math.pi * i / frames
    code = torch.stack([ramp, torch.sin(phase), torch.sin(2 * phase)], -1)
    return code.to(device=device, dtype=dtype)


class TimeConv(nn.Module):
    """A kernel-3, padding-1 convolution in time on (batch, frames, channels).

    Same arithmetic as nn.Conv1d(c_in, c_out, 3, stride, padding=1) on the transposed input;
    its weight is stored as (3 * c_in, c_out) with rows ordered (tap, input channel).
    """

    def __init__(self, c_in: int, c_out: int, stride: int = 1):
        super().__init__()
        if stride not in (1, 2):
            raise ValueError("stride must be 1 or 2")
        self.c_in, self.c_out, self.stride = c_in, c_out, stride
        self.weight = nn.Parameter(torch.empty(3 * c_in, c_out))
        self.bias = nn.Parameter(torch.empty(c_out))
        self.reset_parameters()

    def reset_parameters(self):
        # Conv1d's default: uniform(+-1/sqrt(fan_in)) for weight and bias, fan_in = 3 * c_in.
        bound = 1 / math.sqrt(3 * self.c_in)
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, t, _ = x.shape
        padded = F.pad(x, (0, 0, 1, 1))
        taps = torch.cat([padded[:, k:k + t:self.stride] for k in range(3)], -1)
        t_out = taps.shape[1]
        out = torch.addmm(self.bias, taps.reshape(b * t_out, 3 * self.c_in), self.weight)
        return out.view(b, t_out, self.c_out)

    def extra_repr(self):
        return f"{self.c_in}, {self.c_out}, kernel=3, stride={self.stride}"


def _with_code(x: torch.Tensor, code: torch.Tensor | None) -> torch.Tensor:
    if code is None:
        return x
    return torch.cat([x, code.expand(x.shape[0], -1, -1)], -1)


class MotionSpace(nn.Module):
    """The dataset's fixed quantities and the parameter-free layers that use them.

    Buffers: bone lengths (25,), reference rotations (25, 3, 3), whitening statistics of the
    relative and positions representations (75,), goal range (6,). Saved with the generator,
    so a model file samples without its dataset.
    """

    def __init__(self, representation: str, bone_lengths, reference_rotations, relative_mean,
                 relative_std, positions_mean, positions_std, goal_min, goal_max):
        super().__init__()
        if representation not in ("relative", "absolute-root", "absolute-positions"):
            raise ValueError(f"unknown representation {representation!r}")
        self.representation = representation
        for name, value, shape in [
            ("bone_lengths", bone_lengths, (N_JOINTS,)),
            ("reference_rotations", reference_rotations, (N_JOINTS, 3, 3)),
            ("relative_mean", relative_mean, (MOTION_CHANNELS,)),
            ("relative_std", relative_std, (MOTION_CHANNELS,)),
            ("positions_mean", positions_mean, (MOTION_CHANNELS,)),
            ("positions_std", positions_std, (MOTION_CHANNELS,)),
            ("goal_min", goal_min, (GOAL_DIM,)),
            ("goal_max", goal_max, (GOAL_DIM,)),
        ]:
            tensor = torch.as_tensor(np.asarray(value, dtype=np.float32)).reshape(shape)
            self.register_buffer(name, tensor.clone())

    def decode(self, out: torch.Tensor) -> torch.Tensor:
        """Generator output (B, T, 75), whitened -> positions (B, T, 25, 3) in metres."""
        b, t, _ = out.shape
        if self.representation == "absolute-positions":
            return denormalise(out, self.positions_mean, self.positions_std).view(b, t, N_JOINTS, 3)
        rel = denormalise(out, self.relative_mean, self.relative_std).view(b, t, N_JOINTS, 3)
        directions = unit(rel[:, :, 1:])
        if self.representation == "relative":
            first = torch.ones(t, 1, 1, dtype=out.dtype, device=out.device)
            first[0] = 0
            root = rel[:, :, :1] * first
            return r_to_a(torch.cat([root, directions], 2), self.bone_lengths, self.reference_rotations)
        root = denormalise(out[..., :3], self.positions_mean[:3], self.positions_std[:3])
        still = torch.cat([torch.zeros_like(rel[:, :, :1]), directions], 2)
        return r_to_a(still, self.bone_lengths, self.reference_rotations) + root[:, :, None, :]

    def whiten_positions(self, positions: torch.Tensor) -> torch.Tensor:
        """Positions (B, T, 25, 3) metres -> the critic's motion input (B, T, 75)."""
        b, t = positions.shape[:2]
        return normalise(positions.reshape(b, t, MOTION_CHANNELS), self.positions_mean, self.positions_std)

    def scale_goals(self, goals_m: torch.Tensor) -> torch.Tensor:
        return 2 * (goals_m - self.goal_min) / (self.goal_max - self.goal_min) - 1

    def unscale_goals(self, goals: torch.Tensor) -> torch.Tensor:
        return (goals + 1) / 2 * (self.goal_max - self.goal_min) + self.goal_min


class Generator(nn.Module):
    """Latent code and scaled goals -> positions in metres (B, frames, 25, 3)."""

    def __init__(self, frames: int, space: MotionSpace, latent_dim: int = 200, coord: bool = True):
        super().__init__()
        if frames % 8 or frames < 8:
            raise ValueError(f"frames must be a positive multiple of 8, got {frames}")
        self.frames, self.latent_dim, self.coord = frames, latent_dim, coord
        self.space = space
        self.t0 = frames // 8
        w0, w1, w2 = GENERATOR_WIDTHS
        extra = 3 if coord else 0
        self.dense = nn.Linear(latent_dim + GOAL_DIM, w0 * self.t0)
        self.convs = nn.ModuleList([
            TimeConv(w0 + extra, w1), TimeConv(w1 + extra, w2), TimeConv(w2 + extra, MOTION_CHANNELS)])
        for level in range(3):
            steps = self.t0 * 2 ** (level + 1)
            self.register_buffer(f"code{level}", coord_code(steps) if coord else None, persistent=False)

    def raw(self, z: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        """The network's own output: (B, frames, 75), the whitened representation."""
        x = F.leaky_relu(self.dense(torch.cat([z, goals], -1)), LEAK)
        x = x.view(z.shape[0], GENERATOR_WIDTHS[0], self.t0).transpose(1, 2)
        for level, conv in enumerate(self.convs):
            x = torch.repeat_interleave(x, 2, dim=1)
            x = conv(_with_code(x, getattr(self, f"code{level}")))
            if level < 2:
                x = F.leaky_relu(x, LEAK)
        return x

    def forward(self, z: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        return self.space.decode(self.raw(z, goals))


class Critic(nn.Module):
    """Whitened positions (B, frames, 75) and scaled goals (B, 6) -> a score (B,)."""

    def __init__(self, frames: int, coord: bool = True):
        super().__init__()
        if frames % 8 or frames < 8:
            raise ValueError(f"frames must be a positive multiple of 8, got {frames}")
        self.frames, self.coord = frames, coord
        c = MOTION_CHANNELS + GOAL_DIM + (3 if coord else 0)
        convs = []
        for width, stride in CRITIC_LAYERS:
            convs.append(TimeConv(c, width, stride))
            c = width
        self.convs = nn.ModuleList(convs)
        self.dense = nn.Linear(c * (frames // 8), CRITIC_DENSE)
        self.out = nn.Linear(CRITIC_DENSE, 1)
        self.register_buffer("code", coord_code(frames) if coord else None, persistent=False)

    def forward(self, motion: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        b, t, _ = motion.shape
        x = torch.cat([motion, goals[:, None, :].expand(b, t, GOAL_DIM)], -1)
        x = _with_code(x, self.code)
        for conv in self.convs:
            x = F.leaky_relu(conv(x), LEAK)
        x = F.leaky_relu(self.dense(x.reshape(b, -1)), LEAK)
        return self.out(x).squeeze(-1)


def build(frames: int, ablation: str, latent_dim: int, space_arrays: dict) -> tuple[Generator, Critic]:
    """A generator and critic for a dataset's frame count and statistics."""
    space = MotionSpace(REPRESENTATIONS[ablation], **space_arrays)
    coord = ablation != "no-coord"
    return Generator(frames, space, latent_dim, coord), Critic(frames, coord)


__all__ = ["coord_code", "TimeConv", "MotionSpace", "Generator", "Critic", "build", "REPRESENTATIONS",
           "GOAL_DIM", "MOTION_CHANNELS", "LEAK"]
