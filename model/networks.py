"""The paper's generator and critic (its Tables 1 and 2), and the fixed layers between them.

Tensors are channels-last throughout, (batch, frames, channels): a kernel-3 convolution in
time is then one matrix product over batch x frames rows (see TimeConv), which runs faster on
CPU than Conv1d's (batch, channels, frames) path forward and backward at these sizes, and the
network output is already laid out as (batch, frames, 25, 3) for rToA, with no transposes.
The Python layers compute exactly the functions of nn.Conv1d on the concatenated inputs the
tables describe; tests/test_model.py checks each against it.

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
from ..dataset.representation import denormalise, normalise, r_to_a, scale_goals, unscale_goals
from ..geometry import unit

LEAK = 0.2
UNIT_EPS = 1e-9  # a bone shorter than this is not divided by its length (geometry.unit)
# The relative representation's bone channels (joint j's axis k is channel 3 j + k) grouped by
# axis: the 24 bones' x, then their y, then their z (the sampling path's layout).
BONES_BY_AXIS = [3 * j + k for k in range(3) for j in range(1, N_JOINTS)]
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


class _Shift(torch.autograd.Function):
    """x (B, T, C) moved `step` frames later (step > 0) or earlier, zero-filled.

    A linear map whose adjoint is the opposite shift, so its backward is itself a shift (and
    differentiates again) at the cost of one copy, where sliced in-place adds would leave
    autograd chains of zero-fills and copies.
    """

    @staticmethod
    def forward(ctx, x, step):
        ctx.step = step
        out = x.new_empty(x.shape)
        if step > 0:
            out[:, :step] = 0
            out[:, step:] = x[:, :-step]
        else:
            out[:, step:] = 0
            out[:, :step] = x[:, -step:]
        return out

    @staticmethod
    def backward(ctx, grad):
        return _Shift.apply(grad, -ctx.step), None


def shift(x: torch.Tensor, step: int) -> torch.Tensor:
    return _Shift.apply(x, step)


class _Taps(torch.autograd.Function):
    """The columns of a kernel-3 convolution with padding 1 (im2col), channels last.

    x (B, T, c) -> (B, T_out, 3c + 3e + 1): for each output frame, the three input frames its
    taps read (zeros past either end), then the extra channels' taps (goals and coord code,
    zero where the tap falls on the padding), then a column for the bias. Only x is
    differentiable; the backward adds each tap's block back onto the frame it came from, with
    ordinary operations, so that autograd can differentiate it again.
    """

    @staticmethod
    def forward(ctx, x, stride, extra, bias_column):
        b, t, c = x.shape
        t_out = t // stride
        cols = x.new_empty(b, t_out, 3 * c + extra.shape[-1] + 1)
        taps = cols[..., :3 * c].view(b, t_out, 3, c)
        if stride == 1:
            taps[:, :, 1] = x
            taps[:, 1:, 0] = x[:, :-1]
            taps[:, :-1, 2] = x[:, 1:]
            taps[:, -1, 2] = 0
        else:
            taps[:, :, 1] = x[:, 0::2]
            taps[:, :, 2] = x[:, 1::2]
            taps[:, 1:, 0] = x[:, 1:-1:2]
        taps[:, 0, 0] = 0
        cols[..., 3 * c:-1] = extra
        cols[..., -1] = bias_column
        ctx.shape, ctx.stride = (b, t, c), stride
        return cols

    @staticmethod
    def backward(ctx, grad):
        b, t, c = ctx.shape
        taps = grad[..., :3 * c].view(b, -1, 3, c)
        if ctx.stride == 1:
            gx = taps[:, :, 1].clone()
            gx[:, :-1] += taps[:, 1:, 0]
            gx[:, 1:] += taps[:, :-1, 2]
        else:
            gx = grad.new_empty(b, t, c)
            gx[:, 0::2] = taps[:, :, 1]
            gx[:, 1::2] = taps[:, :, 2]
            gx[:, 1:-1:2] += taps[:, 1:, 0]
        return gx, None, None, None


class TimeConv(nn.Module):
    """Conv1d(kernel 3, padding 1) in time over concat([x, cond repeated over time, coord code]),
    optionally after nearest x2 upsampling of x, on channels-last tensors (batch, frames, channels).

    The function is exactly that of nn.Conv1d applied to the explicit concatenation (the
    tests check it). Two computations, by what is cheaper where:
    - With upsampling (the generator): one matrix product of the input with all three taps'
      weights side by side gives each tap's contribution, and shifted adds combine them. After
      nearest upsampling, frames 2s and 2s+1 both read input frame s, so the product runs at
      the input's resolution: half the arithmetic of upsample-then-convolve, same result. The
      goal and coord code channels contribute a per-sample and a per-frame term, computed once
      and added. Without autograd (sampling), sample() combines them in three strided passes
      with weights that the generator prepares once (sample_weights).
    - Without (the critic): the im2col columns (each output frame's three input frames side by
      side, then the goals', coord code's and bias's columns) times the weights, one product.
      Its inputs are narrow (75 to 324 channels), so the columns' K = 3 x channels makes a
      larger, faster product than the taps-side-by-side form, and no combining pass is left.

    weight: (input channels, tap, output channels) with input channels ordered x, cond, code.
    """

    def __init__(self, c_in: int, c_out: int, stride: int = 1, upsample: bool = False, cond: int = 0,
                 code_frames: int | None = None):
        super().__init__()
        if stride not in (1, 2) or (upsample and stride != 1):
            raise ValueError("stride must be 1 or 2, and 1 when upsampling")
        self.c_in, self.c_out, self.stride, self.upsample, self.cond = c_in, c_out, stride, upsample, cond
        n_code = 0 if code_frames is None else 3
        self.weight = nn.Parameter(torch.empty(c_in + cond + n_code, 3, c_out))
        self.bias = nn.Parameter(torch.empty(c_out))
        self.register_buffer("code", None if code_frames is None else coord_code(code_frames), persistent=False)
        self.reset_parameters()

    @property
    def fan_in(self) -> int:
        return 3 * self.weight.shape[0]

    def reset_parameters(self):
        # Conv1d's default: uniform(+-1/sqrt(fan_in)) for weight and bias.
        bound = 1 / math.sqrt(self.fan_in)
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def _code_term(self, t_out: int, weight: torch.Tensor | None = None,
                   bias: torch.Tensor | None = None) -> torch.Tensor:
        """(t_out, c_out): the coord code's contribution plus the bias (an explicit tiny conv)."""
        weight = self.weight if weight is None else weight
        bias = self.bias if bias is None else bias
        if self.code is None:
            return bias.expand(t_out, -1)
        w = weight[self.c_in + self.cond:]  # (3 code channels, 3 taps, c_out)
        padded = F.pad(self.code, (0, 0, 1, 1))
        taps = torch.stack([padded[k:k + self.code.shape[0]:self.stride] for k in range(3)], 1)  # (t_out, tap, code)
        return torch.addmm(bias, taps.reshape(t_out, 9), w.transpose(0, 1).reshape(9, self.c_out))

    def forward(self, x: torch.Tensor, cond: torch.Tensor | None = None,
                affine: torch.Tensor | None = None) -> torch.Tensor:
        """affine (B, 1, 1): a per-row factor on the bias and coord code term (0 leaves a row's
        linear part alone; the gradient penalty's directional rows use it)."""
        if not self.upsample:
            return self._forward_taps(x, cond, affine)
        if affine is not None:
            raise ValueError("affine is for the critic's convolutions, which do not upsample")
        if not torch.is_grad_enabled():
            return self.sample(x, cond)
        b, t, c = x.shape
        p = torch.mm(x.reshape(b * t, c), self.weight[:c].reshape(c, 3 * self.c_out)).view(b, t, 3, self.c_out)
        if self.cond:
            # A per-sample input repeated over time adds the same vector to each tap's product
            # at every frame; the shifts below then drop the taps that read the padding.
            tap_cond = torch.mm(cond, self.weight[c:c + self.cond].reshape(self.cond, 3 * self.c_out))
            p = p + tap_cond.view(b, 1, 3, self.c_out)
        # nearest x2 upsampling: y[2s] = x[s-1] W0 + x[s] (W1 + W2), y[2s+1] = x[s] (W0 + W1) + x[s+1] W2
        p0, p1, p2 = p.unbind(2)
        even = p1 + p2 + shift(p0, 1)
        odd = p0 + p1 + shift(p2, -1)
        y = torch.stack((even, odd), 2).view(b, 2 * t, self.c_out)
        return y + self._code_term(2 * t)

    def sample_weights(self, t: int, scale: torch.Tensor | None = None, shift: torch.Tensor | None = None,
                       order: list[int] | None = None) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor]:
        """What sample() multiplies by, for inputs of t frames: the taps' weights (c_in,
        3 c_out) laid out [W1 | W2 | W0], the goals' weights (cond, 3 c_out) as [all three
        taps summed | tap 0 | tap 2] (or None), and the per-frame term (t, 2, c_out) of the
        bias and coord code. Optionally for y * scale + shift per output channel, and with
        the output channels in `order` (y[..., j] is channel order[j])."""
        weight, bias = self.weight, self.bias
        if scale is not None:
            weight = weight * scale
            bias = torch.addcmul(shift, bias, scale)
        per_frame = self._code_term(2 * t, weight, bias)
        if order is not None:
            weight, per_frame = weight[..., order], per_frame[..., order]
        c, co = self.c_in, self.c_out
        taps = weight[:c][:, [1, 2, 0]].reshape(c, 3 * co)
        cond = None
        if self.cond:
            w = weight[c:c + self.cond]
            cond = torch.cat([w.sum(1), w[:, 0], w[:, 2]], 1)
        return taps, cond, per_frame.reshape(t, 2, co)

    def sample(self, x: torch.Tensor, cond: torch.Tensor | None = None, weights: tuple | None = None) -> torch.Tensor:
        """The upsampling convolution without autograd (sampling), with sample_weights()
        (computed here when not given).

        The same three tap products as the autograd path, laid out so that the output (B, t,
        even/odd, c_out) takes them in three passes with no intermediate: the middle tap's
        product broadcast to both parities plus the per-frame term, then the two same-frame
        taps as one strided block, then the two neighbouring-frame taps as one strided view of
        the products (interior frames; the end frames are small fix-ups). The goals'
        per-sample term is added once, to the middle tap's block, as the sum of all three
        taps' shares, and the shares of the taps that read the padding are taken back at the
        two ends.
        """
        if not self.upsample:
            raise ValueError("sample() is the upsampling convolutions' path; the critic's convolutions use forward()")
        b, t, c = x.shape
        taps, cond_weight, per_frame = self.sample_weights(t) if weights is None else weights
        co = per_frame.shape[-1]
        p = torch.mm(x.reshape(b * t, c), taps).view(b, t, 3, co)
        if self.cond:
            tap_cond = torch.mm(cond, cond_weight).view(b, 3, co)
            p[:, :, 0] += tap_cond[:, None, 0]
        y = p[:, :, :1] + per_frame
        y += p[:, :, 1:]  # even frames: x[s] W2; odd frames: x[s] W0
        # even s: + x[s-1] W0 (block 2 of frame s-1); odd s: + x[s+1] W2 (block 1 of frame s+1)
        if t >= 3:
            y[:, 1:-1] += p.as_strided((b, t - 2, 2, co), (3 * co * t, 3 * co, 5 * co, 1),
                                       p.storage_offset() + 2 * co)
        if t >= 2:
            y[:, 0, 1] += p[:, 1, 1]
            y[:, -1, 0] += p[:, -2, 2]
        if self.cond:  # the taps that read the padding see no goals
            y[:, 0, 0] -= tap_cond[:, 1]
            y[:, -1, 1] -= tap_cond[:, 2]
        return y.view(b, 2 * t, co)

    def _forward_taps(self, x, cond, affine):
        """Without upsampling (the critic): one product of the im2col columns (K = 3 x input
        channels + bias) with the weights; larger products than the shifted-adds form and no
        combining passes. The goals and coord code enter as columns, exactly the paper's
        concatenation; affine scales the bias column (and the goals are the caller's)."""
        b, t, c = x.shape
        t_out = t // self.stride
        extra = x.new_zeros(b, t_out, 3, self.weight.shape[0] - c)
        if self.cond:
            extra[..., :self.cond] = cond[:, None, None]
            # the taps that read the padding see zeros, goals included
            extra[:, 0, 0, :self.cond] = 0
            if self.stride == 1:
                extra[:, -1, 2, :self.cond] = 0
        if self.code is not None:
            padded = F.pad(self.code, (0, 0, 1, 1))
            extra[..., self.cond:] = torch.stack(
                [padded[k:k + t:self.stride] for k in range(3)], 1).to(x.dtype)
            if affine is not None:  # the code, like the bias, is left out of directional rows
                extra[..., self.cond:] *= affine.view(b, 1, 1, 1)
        bias_column = 1.0 if affine is None else affine.view(b, 1)
        cols = _Taps.apply(x, self.stride, extra.view(b, t_out, -1), bias_column)
        weight = torch.cat([self.weight[:c].transpose(0, 1).reshape(3 * c, self.c_out),
                            self.weight[c:].transpose(0, 1).reshape(-1, self.c_out), self.bias[None]])
        return torch.mm(cols.view(b * t_out, -1), weight).view(b, t_out, self.c_out)

    def extra_repr(self):
        extra = ", upsample x2" if self.upsample else ""
        extra += f", cond={self.cond}" if self.cond else ""
        extra += ", coord code" if self.code is not None else ""
        return f"{self.c_in}, {self.c_out}, kernel=3, stride={self.stride}{extra}"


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

    def sampling_layout(self) -> tuple[torch.Tensor, torch.Tensor, list[int] | None]:
        """(scale, shift, order) for the generator's last convolution when sampling: decode's
        unwhitening, out * scale + shift per channel, and the channel order decode_sampled
        reads (None: as it is)."""
        if self.representation == "absolute-positions":
            return self.positions_std, self.positions_mean, None
        if self.representation == "relative":
            scale, shift = self.relative_std, self.relative_mean
        else:
            scale = torch.cat([self.positions_std[:3], self.relative_std[3:]])
            shift = torch.cat([self.positions_mean[:3], self.relative_mean[3:]])
        return scale, shift, list(range(3)) + BONES_BY_AXIS

    def sampling_map(self) -> torch.Tensor:
        """(75, 75): rows for the root's 3 channels, which add it to every joint, then
        bone_map's rows in decode_sampled's order: from its columns straight to positions."""
        root = torch.eye(3, dtype=self.bone_lengths.dtype, device=self.bone_lengths.device).repeat(1, N_JOINTS)
        return torch.cat([root, self.bone_map()[[i - 3 for i in BONES_BY_AXIS]]])

    def decode_sampled(self, rel: torch.Tensor, sampling_map: torch.Tensor | None = None) -> torch.Tensor:
        """decode() for sampling (no autograd), from the last convolution's output with
        sampling_layout() folded in: unwhitened, and for the bone representations laid out
        [root (3) | the 24 bones' x | their y | their z]. rel (B, T, 75) is consumed.

        The same function as decode, in fewer passes over memory: with each axis's 24 bones
        side by side, the squared lengths are three multiply-adds over contiguous rows, the
        unit directions are written beside the root's path into one buffer, and one product
        with sampling_map places the bones and adds the root.
        """
        b, t, _ = rel.shape
        if self.representation == "absolute-positions":
            return rel.view(b, t, N_JOINTS, 3)
        bones = rel[:, :, 3:].view(b, t, 3, N_JOINTS - 1)
        inverse = bones[:, :, 0] * bones[:, :, 0]
        inverse.addcmul_(bones[:, :, 1], bones[:, :, 1]).addcmul_(bones[:, :, 2], bones[:, :, 2])
        inverse.sqrt_().clamp_min_(UNIT_EPS).reciprocal_()
        columns = rel.new_empty(b, t, MOTION_CHANNELS)
        torch.mul(bones, inverse[:, :, None], out=columns[:, :, 3:].view(b, t, 3, N_JOINTS - 1))
        if self.representation == "relative":
            rel[:, 0, :3] = 0  # frame 0's displacement: the root starts at the origin
            torch.cumsum(rel[:, :, :3], 1, out=columns[:, :, :3])
        else:
            columns[:, :, :3] = rel[:, :, :3]
        sampling_map = self.sampling_map() if sampling_map is None else sampling_map
        return torch.mm(columns.view(b * t, MOTION_CHANNELS), sampling_map).view(b, t, N_JOINTS, 3)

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
    """Latent code and scaled goals -> positions in metres (B, frames, 25, 3)."""

    def __init__(self, frames: int, space: MotionSpace, latent_dim: int = 200, coord: bool = True,
                 goals_every_level: bool = False):
        super().__init__()
        if frames % 8 or frames < 8:
            raise ValueError(f"frames must be a positive multiple of 8, got {frames}")
        self.frames, self.latent_dim, self.coord = frames, latent_dim, coord
        self.goals_every_level = goals_every_level
        self.space = space
        self.t0 = frames // 8
        w0, w1, w2 = GENERATOR_WIDTHS
        # The dense layer's 600 x t0 outputs are laid out frame-major, so its output is already
        # (B, t0, 600) channels-last; a permutation of its units, the same layer.
        self.dense = nn.Linear(latent_dim + GOAL_DIM, self.t0 * w0)
        # goals_every_level (the fast preset's, not the paper's): each convolution also reads
        # the scaled goals, as the critic's first layer does, instead of only the dense layer.
        cond = GOAL_DIM if goals_every_level else 0
        self.convs = nn.ModuleList([
            TimeConv(c_in, c_out, upsample=True, cond=cond,
                     code_frames=self.t0 * 2 ** (level + 1) if coord else None)
            for level, (c_in, c_out) in enumerate([(w0, w1), (w1, w2), (w2, MOTION_CHANNELS)])])

    def raw(self, z: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        """The network's own output: (B, frames, 75), the whitened representation."""
        x = self.dense(torch.cat([z, goals], -1)).view(z.shape[0], self.t0, GENERATOR_WIDTHS[0])
        x = F.leaky_relu(x, LEAK, inplace=True)
        cond = goals if self.goals_every_level else None
        for level, conv in enumerate(self.convs):
            x = conv(x, cond)
            if level < 2:
                x = F.leaky_relu(x, LEAK, inplace=True)
        return x

    def forward(self, z: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        if not torch.is_grad_enabled():
            return self.sample(z, goals)
        return self.space.decode(self.raw(z, goals))

    def sample(self, z: torch.Tensor, goals: torch.Tensor, prepared: tuple | None = None) -> torch.Tensor:
        """forward() without autograd: each convolution's sampling path, the unwhitening and
        decode's channel order folded into the last one, then the space's decode_sampled (the
        same function, fewer passes). `prepared`: prepare_sampling()'s weights, for a
        generator whose weights no longer change (made here when not given)."""
        weights, sampling_map = self.prepare_sampling() if prepared is None else prepared
        x = self.dense(torch.cat([z, goals], -1)).view(z.shape[0], self.t0, GENERATOR_WIDTHS[0])
        x = F.leaky_relu(x, LEAK, inplace=True)
        cond = goals if self.goals_every_level else None
        for conv, w in zip(self.convs[:-1], weights):
            x = F.leaky_relu(conv.sample(x, cond, w), LEAK, inplace=True)
        return self.space.decode_sampled(self.convs[-1].sample(x, cond, weights[-1]), sampling_map)

    def prepare_sampling(self) -> tuple[list, torch.Tensor]:
        """Each convolution's sample_weights and the space's sampling_map: what sample()
        multiplies by, from the current weights. Kept by whoever knows the weights are fixed
        (a loaded model file); an optimiser step does not mark its change (the fused Adam
        leaves tensors' version counters alone), so nothing here caches it."""
        with torch.no_grad():
            scale, shift, order = self.space.sampling_layout()
            weights = [conv.sample_weights(self.t0 * 2 ** level) for level, conv in enumerate(self.convs[:-1])]
            weights.append(self.convs[-1].sample_weights(self.t0 * 4, scale, shift, order))
            return weights, self.space.sampling_map()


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
        """Scores (B,) of motions (B, T, 75) at goals (B, 6).

        For the gradient penalty (losses.critic_loss): `slopes`, a list, receives each hidden
        layer's activation pattern (pre-activation > 0). With n_directions > 0, the last
        n_directions rows are directions rather than motions: they pass through the critic's
        linear part only (no biases, coord code or goals) with the slopes of `slopes`, which
        gives the directional derivative of the critic at the points those slopes came from.
        """
        b = motion.shape[0]
        affine = None
        if n_directions:
            affine = torch.ones(b, 1, 1, dtype=motion.dtype, device=motion.device)
            affine[b - n_directions:] = 0
        record = slopes if not n_directions else None

        def act(a, layer):
            if not n_directions:
                if record is not None:
                    record.append(torch.where(a.detach() > 0, a.new_ones(()), a.new_full((), LEAK)))
                return F.leaky_relu(a, LEAK, inplace=True)
            n = b - n_directions
            return torch.cat([F.leaky_relu(a[:n], LEAK), a[n:] * slopes[layer]])

        x = act(self.convs[0](motion, goals, affine), 0)
        for layer, conv in enumerate(self.convs[1:], 1):
            x = act(conv(x, None, affine), layer)
        x = x.reshape(b, -1)
        if affine is None:
            x = act(self.dense(x), len(self.convs))
            return self.out(x).squeeze(-1)
        rows = affine.view(b, 1)
        x = act(torch.addcmul(F.linear(x, self.dense.weight), rows, self.dense.bias), len(self.convs))
        return torch.addcmul(F.linear(x, self.out.weight), rows, self.out.bias).squeeze(-1)


def build(frames: int, ablation: str, latent_dim: int, space_arrays: dict,
          goals_every_level: bool = False) -> tuple[Generator, Critic]:
    """A generator and critic for a dataset's frame count and statistics."""
    space = MotionSpace(REPRESENTATIONS[ablation], **space_arrays)
    coord = ablation != "no-coord"
    return Generator(frames, space, latent_dim, coord, goals_every_level), Critic(frames, coord)


__all__ = ["coord_code", "TimeConv", "MotionSpace", "Generator", "Critic", "build", "REPRESENTATIONS",
           "GOAL_DIM", "MOTION_CHANNELS", "LEAK", "UNIT_EPS", "BONES_BY_AXIS"]
