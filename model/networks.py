"""The generator and critic the package trains and samples (the paper's Tables 1 and 2), and
the fixed layers between them (MotionSpace).

What the networks compute, and the choices where the paper's tables are loose, are written in
reference.py as plain torch layers; fast.py holds the CPU path these classes run on (TimeConv,
the no-autograd sampling path, the critic's directional pass for the gradient penalty). The
classes here fix the structure and the parameter names that model files store (dense.*,
convs.N.weight / bias, stride1.N.* for Table 2's stride-1 rows when level_convs is 2, out.*,
space.*), and to_reference builds the reference network with the same weights, which is what
tests/model/test_model_fast.py and tests/model/test_model_table2.py compare against.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from reach.core.geometry import unit
from reach.core.skeleton import N_JOINTS
from reach.dataset.representation import denormalise, normalise, r_to_a, scale_goals, unscale_goals
from reach.model import fast
from reach.model.fast import BONES_BY_AXIS, TimeConv
from reach.model.reference import (
    CRITIC_DENSE,
    CRITIC_LAYERS,
    GENERATOR_WIDTHS,
    GOAL_DIM,
    LEAK,
    MOTION_CHANNELS,
    UNIT_EPS,
    ReferenceConv,
    ReferenceCritic,
    ReferenceGenerator,
    coord_code,
)

REPRESENTATIONS = {"none": "relative", "no-coord": "relative", "absolute-root": "absolute-root",
                   "absolute-positions": "absolute-positions"}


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

    def bone_map(self) -> torch.Tensor:
        """(72, 75): rToA of one frame as a matrix, from the 24 unit directions to the 25 positions.

        For a fixed shape, r_to_a is linear in the bone directions (each joint is its parent
        plus length times rotated direction), so its matrix is r_to_a applied to the 72
        basis vectors: the shared implementation defines it, and the generator then applies
        it as one matrix product per batch instead of per-joint rotations and a tree sum.
        Cached until a buffer changes (loading a state dict bumps their version counters).
        """
        key = (self.bone_lengths._version, self.reference_rotations._version, self.bone_lengths.device,
               self.bone_lengths.dtype)
        if getattr(self, "_bone_map_key", None) != key:
            with torch.no_grad():
                basis = torch.zeros(72, 1, N_JOINTS, 3, dtype=torch.float64, device=self.bone_lengths.device)
                basis[:, 0, 1:, :].view(72, 72).copy_(torch.eye(72, dtype=torch.float64))
                m = r_to_a(basis, self.bone_lengths.double(), self.reference_rotations.double())
                self._bone_map = m.reshape(72, MOTION_CHANNELS).to(self.bone_lengths.dtype)
            self._bone_map_key = key
        return self._bone_map

    def decode(self, out: torch.Tensor) -> torch.Tensor:
        """Generator output (B, T, 75), whitened -> positions (B, T, 25, 3) in metres."""
        b, t, _ = out.shape
        if self.representation == "absolute-positions":
            return self.unwhiten_positions(out)
        rel = torch.addcmul(self.relative_mean, out, self.relative_std).view(b, t, N_JOINTS, 3)
        directions = unit(rel[:, :, 1:], UNIT_EPS).reshape(b * t, 72)
        body = torch.mm(directions, self.bone_map()).view(b, t, N_JOINTS, 3)
        if self.representation == "relative":
            # Frame 0's displacement is zero by definition: the root starts at the origin.
            steps = torch.cat([torch.zeros_like(rel[:, :1, 0]), rel[:, 1:, 0]], 1)
            root = torch.cumsum(steps, 1)
        else:
            root = torch.addcmul(self.positions_mean[:3], out[..., :3], self.positions_std[:3])
        return body + root[:, :, None, :]


    def whiten_positions(self, positions: torch.Tensor) -> torch.Tensor:
        """Positions (B, T, 25, 3) metres -> the critic's motion input (B, T, 75)."""
        b, t = positions.shape[:2]
        return normalise(positions.reshape(b, t, MOTION_CHANNELS), self.positions_mean, self.positions_std)

    def unwhiten_positions(self, motion: torch.Tensor) -> torch.Tensor:
        """The critic's motion input (B, T, 75) -> positions (B, T, 25, 3) metres."""
        b, t = motion.shape[:2]
        return denormalise(motion, self.positions_mean, self.positions_std).view(b, t, N_JOINTS, 3)

    def scale_goals(self, goals_m: torch.Tensor) -> torch.Tensor:
        return scale_goals(goals_m, self.goal_min, self.goal_max)

    def unscale_goals(self, goals: torch.Tensor) -> torch.Tensor:
        return unscale_goals(goals, self.goal_min, self.goal_max)




class Generator(nn.Module):
    """Latent code and scaled goals -> positions in metres (B, frames, 25, 3).

    level_convs: convolutions per level of Table 2. 2 is the table: an upsampling convolution
    that changes the width, then a stride-1 convolution of the same width (stride1.N); 1 is
    the upsampling convolution alone, the layout of model files written before the stride-1
    rows were added (their state dicts have no stride1.* keys) and the fast preset's.
    """

    def __init__(self, frames: int, space: MotionSpace, latent_dim: int = 200, coord: bool = True,
                 goals_every_level: bool = False, level_convs: int = 1):
        super().__init__()
        if frames % 8 or frames < 8:
            raise ValueError(f"frames must be a positive multiple of 8, got {frames}")
        if level_convs not in (1, 2):
            raise ValueError(f"level_convs must be 1 or 2, got {level_convs}")
        self.frames, self.latent_dim, self.coord = frames, latent_dim, coord
        self.goals_every_level, self.level_convs = goals_every_level, level_convs
        self.space = space
        self.t0 = frames // 8
        w0, w1, w2 = GENERATOR_WIDTHS
        # The dense layer's 600 x t0 outputs are laid out frame-major, so its output is already
        # (B, t0, 600) channels-last; a permutation of its units, the same layer.
        self.dense = nn.Linear(latent_dim + GOAL_DIM, self.t0 * w0)
        # goals_every_level (the fast preset's, not the paper's): each convolution also reads
        # the scaled goals, as the critic's first layer does, instead of only the dense layer.
        cond = GOAL_DIM if goals_every_level else 0
        widths = [(w0, w1), (w1, w2), (w2, MOTION_CHANNELS)]
        code = [self.t0 * 2 ** (level + 1) if coord else None for level in range(3)]
        self.convs = nn.ModuleList([TimeConv(c_in, c_out, upsample=True, cond=cond, code_frames=code[level])
                                    for level, (c_in, c_out) in enumerate(widths)])
        # Table 2's stride-1 rows, each reading the coord code at its level's resolution too.
        self.stride1 = nn.ModuleList([TimeConv(c_out, c_out, cond=cond, code_frames=code[level], goal_gradient=True)
                                      for level, (_, c_out) in enumerate(widths)] if level_convs == 2 else [])

    def rows(self) -> list[tuple[TimeConv, int]]:
        """The convolutions in the order they run, each with the frames of its input: every
        one but the last is followed by leaky ReLU."""
        out = []
        for level, up in enumerate(self.convs):
            t = self.t0 * 2 ** level
            out.append((up, t))
            if self.stride1:
                out.append((self.stride1[level], 2 * t))
        return out

    def raw(self, z: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        """The network's own output: (B, frames, 75), the whitened representation."""
        x = self.dense(torch.cat([z, goals], -1)).view(z.shape[0], self.t0, GENERATOR_WIDTHS[0])
        x = F.leaky_relu(x, LEAK, inplace=True)
        cond = goals if self.goals_every_level else None
        rows = self.rows()
        for conv, _ in rows[:-1]:
            x = F.leaky_relu(conv(x, cond), LEAK, inplace=True)
        return rows[-1][0](x, cond)

    def forward(self, z: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        if not torch.is_grad_enabled():
            return self.sample(z, goals)
        return self.space.decode(self.raw(z, goals))

    def sample(self, z: torch.Tensor, goals: torch.Tensor, prepared: tuple | None = None) -> torch.Tensor:
        """forward() without autograd (fast.sample): the same function, fewer passes.
        `prepared`: prepare_sampling()'s weights, for a generator whose weights no longer
        change (made here when not given)."""
        return fast.sample(self, z, goals, prepared)

    def prepare_sampling(self) -> tuple[list, torch.Tensor]:
        """What sample() multiplies by, from the current weights (fast.prepare_sampling); an
        optimiser step does not mark its change, so whoever keeps it knows the weights are fixed."""
        return fast.prepare_sampling(self)


class Critic(nn.Module):
    """Whitened positions (B, frames, 75) and scaled goals (B, 6) -> a score (B,)."""

    def __init__(self, frames: int, coord: bool = True):
        super().__init__()
        if frames % 8 or frames < 8:
            raise ValueError(f"frames must be a positive multiple of 8, got {frames}")
        self.frames, self.coord = frames, coord
        convs, c = [], MOTION_CHANNELS
        for i, (width, stride) in enumerate(CRITIC_LAYERS):
            first = i == 0  # the goals (repeated over time) and the coord code enter here
            convs.append(TimeConv(c, width, stride, cond=GOAL_DIM if first else 0,
                                  code_frames=frames if first and coord else None))
            c = width
        self.convs = nn.ModuleList(convs)
        self.dense = nn.Linear(c * (frames // 8), CRITIC_DENSE)
        self.out = nn.Linear(CRITIC_DENSE, 1)

    def forward(self, motion: torch.Tensor, goals: torch.Tensor, slopes: list | None = None,
                n_directions: int = 0) -> torch.Tensor:
        """Scores (B,) of motions (B, T, 75) at goals (B, 6); `slopes` and `n_directions` are
        the gradient penalty's directional pass (fast.critic_scores)."""
        return fast.critic_scores(self, motion, goals, slopes, n_directions)


def build(frames: int, ablation: str, latent_dim: int, space_arrays: dict,
          goals_every_level: bool = False, level_convs: int = 1) -> tuple[Generator, Critic]:
    """A generator and critic for a dataset's frame count and statistics."""
    space = MotionSpace(REPRESENTATIONS[ablation], **space_arrays)
    coord = ablation != "no-coord"
    return Generator(frames, space, latent_dim, coord, goals_every_level, level_convs), Critic(frames, coord)


def to_reference(module: nn.Module) -> nn.Module:
    """The reference network (reference.py) of a Generator, Critic or TimeConv, with the same
    weights: the same function in plain torch layers.

    The layouts differ only by permutations: TimeConv.weight (input channels, tap, output
    channels) is Conv1d's (output, input, tap) transposed; the generator's dense units are
    frame-major ((frames, 600), channels-last) where the reference's are channel-major
    ((600, frames), channels-first), and the critic's dense reads its input frame-major where
    the reference flattens channel-major. A generator's reference shares its MotionSpace.
    """
    if isinstance(module, TimeConv):
        reference = ReferenceConv(module.c_in, module.c_out, module.stride, module.upsample, module.cond,
                                  None if module.code is None else module.code.shape[0]).to(module.weight.dtype)
        reference.conv.weight.data.copy_(module.weight.permute(2, 0, 1))
        reference.conv.bias.data.copy_(module.bias)
        return reference
    dtype = module.dense.weight.dtype
    if isinstance(module, Generator):
        reference = ReferenceGenerator(module.frames, module.space, module.latent_dim, module.coord,
                                       module.goals_every_level, module.level_convs).to(dtype)
        w0, t0 = GENERATOR_WIDTHS[0], module.t0
        dense = reference.dense
        dense.weight.data.copy_(module.dense.weight.view(t0, w0, -1).transpose(0, 1).reshape(w0 * t0, -1))
        dense.bias.data.copy_(module.dense.bias.view(t0, w0).T.reshape(-1))
    elif isinstance(module, Critic):
        reference = ReferenceCritic(module.frames, module.coord).to(dtype)
        t, c = module.frames // 8, module.convs[-1].c_out
        reference.dense.weight.data.copy_(module.dense.weight.view(-1, t, c).transpose(1, 2).reshape(-1, t * c))
        reference.dense.bias.data.copy_(module.dense.bias)
        reference.out.load_state_dict(module.out.state_dict())
    else:
        raise TypeError(f"no reference for {type(module).__name__}")
    pairs = list(zip(module.convs, reference.convs))
    if isinstance(module, Generator):
        pairs += zip(module.stride1, reference.stride1)
    for mine, theirs in pairs:
        theirs.load_state_dict(to_reference(mine).state_dict())
    return reference


__all__ = ["coord_code", "TimeConv", "MotionSpace", "Generator", "Critic", "build", "to_reference", "REPRESENTATIONS",
           "GOAL_DIM", "MOTION_CHANNELS", "GENERATOR_WIDTHS", "CRITIC_LAYERS", "CRITIC_DENSE", "LEAK", "UNIT_EPS",
           "BONES_BY_AXIS"]
