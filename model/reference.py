"""The paper's networks as its tables write them (Table 1 critic, Table 2 generator), in plain
torch layers: nn.Linear, nn.Upsample, nn.Conv1d, nn.LeakyReLU on (batch, channels, frames).

These are the definition the fast CPU path (fast.py, used by networks.Generator and
networks.Critic) is tested against: with the same weights (networks.to_reference copies them
across) both give the same outputs and gradients. Nothing here trains or samples in the
package; read this file to see what the networks compute.

Choices where the paper's tables are loose (docs/reference/model.md lists them):
- Generator levels (Table 2): each level is an "upsample" row that doubles time and changes the
  width (600 -> 300, 300 -> 150, 150 -> 75), then a "conv" row, stride 1, of the same width
  (300, 150, 75). A plain upsample cannot change channels as the table's "upsample" rows do;
  they are read as nearest-neighbour x2 followed by a kernel-3 convolution to the new width,
  which avoids the checkerboard artefacts of strided transposed convolutions (Odena et al.
  2016) and costs fewer FLOPs than transposed conv + conv. The stride-1 row is a kernel-3
  convolution at the level's resolution; the last one (75 -> 75) is the output.
  level_convs=2 is this layout (the paper preset's). level_convs=1 keeps only the upsampling
  row of each level: the layout of model files written before the stride-1 rows were added,
  and the fast preset's (cheaper, and what its loss weights were tuned on).
- Coordinate code at every generator convolution (the paper: "on all levels"): the table
  lists coordCode once, after the dense layer, and the text says the generator uses it "both
  on the encoding and on the decoding step and on all levels", so each convolution, upsampling
  or stride-1, reads the code computed at the resolution it convolves (after the upsample):
  each conv knows the exact time of each frame rather than seeing two copies of a coarse
  code. The table's "607" is taken as 600 + 3.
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
- goals_every_level (the fast preset's, not the paper's): each generator convolution also
  reads the scaled goals repeated over time, as the critic's first layer does.

Ablations (paper, Fig. Ablation): no-coord drops every coordinate code; absolute-root makes
the root channels the root's position per frame (whitened with the positions statistics)
instead of its displacement; absolute-positions makes the generator output whitened
positions of every joint, with no unit normalisation and no rToA.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from reach.core.geometry import unit
from reach.core.skeleton import N_JOINTS
from reach.dataset.representation import denormalise, r_to_a

LEAK = 0.2
UNIT_EPS = 1e-9  # a bone shorter than this is not divided by its length (geometry.unit)
GOAL_DIM = 6
MOTION_CHANNELS = N_JOINTS * 3
# Table 2 (generator): the dense layer's width (x frames / 8), then each upsampling level's
# convolution output; the last level outputs the 75 motion channels.
GENERATOR_WIDTHS = (600, 300, 150)
# Table 1 (critic): (output channels, stride) of each kernel-3 convolution, then the dense width.
CRITIC_LAYERS = ((84, 2), (162, 1), (162, 2), (324, 1), (324, 2))
CRITIC_DENSE = 1200


def coord_code(frames: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """(frames, 3): a ramp from -1 to 1, sin(phase), sin(2 phase), phase = 2 pi i / frames."""
    i = torch.arange(frames, dtype=torch.float64)
    ramp = 2 * i / max(frames - 1, 1) - 1
    phase = 2 * math.pi * i / frames
    code = torch.stack([ramp, torch.sin(phase), torch.sin(2 * phase)], -1)
    return code.to(device=device, dtype=dtype)


class ReferenceConv(nn.Module):
    """One convolution row of the tables: optionally nearest x2 upsampling, then
    Conv1d(kernel 3, padding 1) over concat([x, goals repeated over time, coord code]).

    x (B, c_in, T) -> (B, c_out, T_out); the coord code is made for the frames the convolution
    reads (after the upsample).
    """

    def __init__(self, c_in: int, c_out: int, stride: int = 1, upsample: bool = False, cond: int = 0,
                 code_frames: int | None = None):
        super().__init__()
        self.upsample = nn.Upsample(scale_factor=2, mode="nearest") if upsample else nn.Identity()
        self.cond = cond
        code = None if code_frames is None else coord_code(code_frames).T.contiguous()  # (3, frames)
        self.register_buffer("code", code, persistent=False)
        self.conv = nn.Conv1d(c_in + cond + (0 if code is None else 3), c_out, 3, stride, padding=1)

    def forward(self, x: torch.Tensor, goals: torch.Tensor | None = None) -> torch.Tensor:
        x = self.upsample(x)
        parts = [x]
        if self.cond:
            parts.append(goals[:, :, None].expand(-1, -1, x.shape[2]))
        if self.code is not None:
            parts.append(self.code.to(x.dtype).expand(x.shape[0], -1, -1))
        return self.conv(torch.cat(parts, 1))


class ReferenceGenerator(nn.Module):
    """Table 2: latent z (B, latent) and scaled goals (B, 6) -> the whitened motion (raw) or
    positions in metres (forward), given the dataset's fixed layers `space` (networks.MotionSpace).

        concat(latent 200, goals 6)             206
        dense, leaky ReLU                       600 x frames/8
        upsample x2, coord code, conv, leaky    300 x frames/4
        coord code, conv, leaky                 300 x frames/4    (level_convs=2)
        upsample x2, coord code, conv, leaky    150 x frames/2
        coord code, conv, leaky                 150 x frames/2    (level_convs=2)
        upsample x2, coord code, conv            75 x frames      (leaky when level_convs=2)
        coord code, conv                         75 x frames      (level_convs=2)
        unit bone directions, rToA              25 x 3 x frames   (decode)

    convs holds the upsampling rows, stride1 the stride-1 rows (empty when level_convs=1).
    """

    def __init__(self, frames: int, space: nn.Module, latent_dim: int = 200, coord: bool = True,
                 goals_every_level: bool = False, level_convs: int = 1):
        super().__init__()
        if level_convs not in (1, 2):
            raise ValueError(f"level_convs must be 1 or 2, got {level_convs}")
        self.t0, self.goals_every_level, self.space = frames // 8, goals_every_level, space
        w0, w1, w2 = GENERATOR_WIDTHS
        cond = GOAL_DIM if goals_every_level else 0
        widths = [(w0, w1), (w1, w2), (w2, MOTION_CHANNELS)]
        code = [self.t0 * 2 ** (level + 1) if coord else None for level in range(3)]
        self.dense = nn.Linear(latent_dim + GOAL_DIM, w0 * self.t0)
        self.convs = nn.ModuleList([ReferenceConv(c_in, c_out, upsample=True, cond=cond, code_frames=code[level])
                                    for level, (c_in, c_out) in enumerate(widths)])
        self.stride1 = nn.ModuleList([ReferenceConv(c_out, c_out, cond=cond, code_frames=code[level])
                                      for level, (_, c_out) in enumerate(widths)] if level_convs == 2 else [])
        self.act = nn.LeakyReLU(LEAK)

    def raw(self, z: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        """(B, frames, 75): the whitened representation, channels last (the data's layout)."""
        x = self.act(self.dense(torch.cat([z, goals], 1))).view(z.shape[0], GENERATOR_WIDTHS[0], self.t0)
        cond = goals if self.goals_every_level else None
        rows = [conv for level in range(3) for conv in (self.convs[level], *self.stride1[level:level + 1])]
        for row in rows[:-1]:
            x = self.act(row(x, cond))
        return rows[-1](x, cond).transpose(1, 2)

    def forward(self, z: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        return decode(self.space, self.raw(z, goals))


class ReferenceCritic(nn.Module):
    """Table 1: whitened positions (B, frames, 75) and scaled goals (B, 6) -> a score (B,).

        concat(positions 75, goals 6), coord code    84 x frames
        conv stride 2, leaky ReLU                    84 x frames/2
        conv, leaky ReLU                            162 x frames/2
        conv stride 2, leaky ReLU                   162 x frames/4
        conv, leaky ReLU                            324 x frames/4
        conv stride 2, leaky ReLU                   324 x frames/8
        dense, leaky ReLU                          1200
        dense                                         1
    """

    def __init__(self, frames: int, coord: bool = True):
        super().__init__()
        convs, c = [], MOTION_CHANNELS
        for i, (width, stride) in enumerate(CRITIC_LAYERS):
            first = i == 0  # the goals (repeated over time) and the coord code enter here
            convs.append(ReferenceConv(c, width, stride, cond=GOAL_DIM if first else 0,
                                       code_frames=frames if first and coord else None))
            c = width
        self.convs = nn.ModuleList(convs)
        self.dense = nn.Linear(c * (frames // 8), CRITIC_DENSE)
        self.out = nn.Linear(CRITIC_DENSE, 1)
        self.act = nn.LeakyReLU(LEAK)

    def forward(self, motion: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        x = self.act(self.convs[0](motion.transpose(1, 2), goals))
        for conv in self.convs[1:]:
            x = self.act(conv(x))
        x = self.act(self.dense(x.flatten(1)))
        return self.out(x).squeeze(-1)


def decode(space, out: torch.Tensor) -> torch.Tensor:
    """The generator's whitened output (B, T, 75) -> positions (B, T, 25, 3) in metres, by the
    representation's own functions: unwhiten, unit bone directions, then rToA (per-joint
    rotations and the walk down the tree) with the root's displacements summed from zero at
    frame 0 (relative), or the root's unwhitened position (absolute-root); absolute-positions
    is unwhitening alone. `space` holds the dataset's statistics (networks.MotionSpace)."""
    b, t, _ = out.shape
    positions = denormalise(out, space.positions_mean, space.positions_std).view(b, t, N_JOINTS, 3)
    if space.representation == "absolute-positions":
        return positions
    rel = denormalise(out, space.relative_mean, space.relative_std).view(b, t, N_JOINTS, 3)
    root_step = torch.zeros_like(rel[:, :, :1])
    if space.representation == "relative":
        root_step[:, 1:] = rel[:, 1:, :1]
    relative = torch.cat([root_step, unit(rel[:, :, 1:], UNIT_EPS)], 2)
    body = r_to_a(relative, space.bone_lengths, space.reference_rotations)
    if space.representation == "absolute-root":
        body = body + positions[:, :, :1]
    return body


__all__ = ["coord_code", "ReferenceConv", "ReferenceGenerator", "ReferenceCritic", "decode", "LEAK", "UNIT_EPS",
           "GOAL_DIM", "MOTION_CHANNELS", "GENERATOR_WIDTHS", "CRITIC_LAYERS", "CRITIC_DENSE"]
