"""The fast CPU path of the networks: the same functions as reference.py's plain layers,
arranged for speed on a few CPU cores. tests/model/test_model_fast.py checks every piece against the
reference with the same weights (outputs and gradients, float64).

Tensors are channels-last throughout, (batch, frames, channels): a kernel-3 convolution in
time is then one matrix product over batch x frames rows (TimeConv), which runs faster on CPU
than Conv1d's (batch, channels, frames) path forward and backward at these sizes, and the
generator's output is already laid out as (batch, frames, 25, 3) for rToA, with no transposes.

- TimeConv: the tables' convolution rows. With upsampling, and at stride 1 in the generator,
  the taps' products at the input's resolution combined by shifted adds (_Shift); in the
  critic, one product of im2col columns (_Taps) that differentiates twice for the gradient
  penalty.
- sample / prepare_sampling: the generator without autograd, each upsampling convolution in
  three strided passes (a stride-1 row in three shifted adds), the unwhitening and decode's
  channel order folded into the last convolution's weights (sampling_layout), and the bones
  placed by one product (sampling_map, decode_sampled).
- critic_scores: the critic, with the gradient penalty's directional rows
  (losses.critic_loss) passed through its linear part with recorded slopes.

The modules' parameters are laid out for these computations (TimeConv.weight is (input
channels, tap, output channels)); networks.to_reference maps them onto the reference's.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from reach.core.skeleton import N_JOINTS
from reach.model.reference import GENERATOR_WIDTHS, LEAK, MOTION_CHANNELS, UNIT_EPS, coord_code

# The relative representation's bone channels (joint j's axis k is channel 3 j + k) grouped by
# axis: the 24 bones' x, then their y, then their z (the sampling path's layout).
BONES_BY_AXIS = [3 * j + k for k in range(3) for j in range(1, N_JOINTS)]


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

    The function is exactly reference.ReferenceConv's, nn.Conv1d applied to the explicit
    concatenation (tests/model/test_model_fast.py checks it). Two computations, by what is cheaper
    where:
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

    - Stride 1 in the generator (Table 2's same-width rows, goal_gradient=True): the shifted
      adds of the upsampling form at the output's own resolution. There the goals are an input
      that gradients flow to (the generator is conditioned on them), where the im2col columns
      hold them as constants (the critic's goals are data).

    weight: (input channels, tap, output channels) with input channels ordered x, cond, code.
    """

    def __init__(self, c_in: int, c_out: int, stride: int = 1, upsample: bool = False, cond: int = 0,
                 code_frames: int | None = None, goal_gradient: bool = False):
        super().__init__()
        if stride not in (1, 2) or (upsample and stride != 1):
            raise ValueError("stride must be 1 or 2, and 1 when upsampling")
        if goal_gradient and stride != 1:
            raise ValueError("goal_gradient is for stride-1 rows (the generator's)")
        self.c_in, self.c_out, self.stride, self.upsample, self.cond = c_in, c_out, stride, upsample, cond
        self.goal_gradient = goal_gradient or upsample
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
        if not self.goal_gradient:
            return self._forward_taps(x, cond, affine)
        if affine is not None:
            raise ValueError("affine is for the critic's convolutions, not the generator's")
        if not torch.is_grad_enabled():
            return self.sample(x, cond)
        b, t, c = x.shape
        p = torch.mm(x.reshape(b * t, c), self.weight[:c].reshape(c, 3 * self.c_out)).view(b, t, 3, self.c_out)
        if self.cond:
            # A per-sample input repeated over time adds the same vector to each tap's product
            # at every frame; the shifts below then drop the taps that read the padding.
            tap_cond = torch.mm(cond, self.weight[c:c + self.cond].reshape(self.cond, 3 * self.c_out))
            p = p + tap_cond.view(b, 1, 3, self.c_out)
        p0, p1, p2 = p.unbind(2)
        if not self.upsample:  # y[s] = x[s-1] W0 + x[s] W1 + x[s+1] W2
            return p1 + shift(p0, 1) + shift(p2, -1) + self._code_term(t)
        # nearest x2 upsampling: y[2s] = x[s-1] W0 + x[s] (W1 + W2), y[2s+1] = x[s] (W0 + W1) + x[s+1] W2
        even = p1 + p2 + shift(p0, 1)
        odd = p0 + p1 + shift(p2, -1)
        y = torch.stack((even, odd), 2).view(b, 2 * t, self.c_out)
        return y + self._code_term(2 * t)

    def sample_weights(self, t: int, scale: torch.Tensor | None = None, shift: torch.Tensor | None = None,
                       order: list[int] | None = None) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor]:
        """What sample() multiplies by, for inputs of t frames: the taps' weights (c_in,
        3 c_out), the goals' weights (cond, 3 c_out) as [all three taps summed | tap 0 | tap 2]
        (or None), and the per-frame term of the bias and coord code. Upsampling: taps laid
        out [W1 | W2 | W0], per-frame term (t, 2, c_out) (even/odd output frames); stride 1:
        [W1 | W0 | W2], (t, c_out). Optionally for y * scale + shift per output channel, and
        with the output channels in `order` (y[..., j] is channel order[j])."""
        if not self.upsample and self.stride != 1:
            raise ValueError("sample() is the generator's path (upsampling or stride 1); stride 2 uses forward()")
        weight, bias = self.weight, self.bias
        if scale is not None:
            weight = weight * scale
            bias = torch.addcmul(shift, bias, scale)
        per_frame = self._code_term(2 * t if self.upsample else t, weight, bias)
        if order is not None:
            weight, per_frame = weight[..., order], per_frame[..., order]
        c, co = self.c_in, self.c_out
        taps = weight[:c][:, [1, 2, 0] if self.upsample else [1, 0, 2]].reshape(c, 3 * co)
        cond = None
        if self.cond:
            w = weight[c:c + self.cond]
            cond = torch.cat([w.sum(1), w[:, 0], w[:, 2]], 1)
        return taps, cond, per_frame.reshape(t, 2, co) if self.upsample else per_frame

    def sample(self, x: torch.Tensor, cond: torch.Tensor | None = None, weights: tuple | None = None) -> torch.Tensor:
        """The generator's convolution without autograd (sampling), with sample_weights()
        (computed here when not given).

        Upsampling: the same three tap products as the autograd path, laid out so that the
        output (B, t, even/odd, c_out) takes them in three passes with no intermediate: the
        middle tap's product broadcast to both parities plus the per-frame term, then the two
        same-frame taps as one strided block, then the two neighbouring-frame taps as one
        strided view of the products (interior frames; the end frames are small fix-ups).
        Stride 1 (Table 2's same-width rows): one product with the three taps side by side,
        the middle tap's block plus the per-frame term, then the two neighbours' blocks added
        one frame later and one earlier. The goals' per-sample term is added once, to the
        middle tap's block, as the sum of all three taps' shares, and the shares of the taps
        that read the padding are taken back at the two ends.
        """
        b, t, c = x.shape
        taps, cond_weight, per_frame = self.sample_weights(t) if weights is None else weights
        co = per_frame.shape[-1]
        p = torch.mm(x.reshape(b * t, c), taps).view(b, t, 3, co)
        if self.cond:
            tap_cond = torch.mm(cond, cond_weight).view(b, 3, co)
            p[:, :, 0] += tap_cond[:, None, 0]
        if not self.upsample:
            y = p[:, :, 0] + per_frame
            y[:, 1:] += p[:, :-1, 1]  # x[s-1] W0
            y[:, :-1] += p[:, 1:, 2]  # x[s+1] W2
            if self.cond:  # the taps that read the padding see no goals
                y[:, 0] -= tap_cond[:, 1]
                y[:, -1] -= tap_cond[:, 2]
            return y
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
        extra = ", upsample x2" if self.upsample else ", goal gradient" if self.goal_gradient else ""
        extra += f", cond={self.cond}" if self.cond else ""
        extra += ", coord code" if self.code is not None else ""
        return f"{self.c_in}, {self.c_out}, kernel=3, stride={self.stride}{extra}"



def sampling_layout(space) -> tuple[torch.Tensor, torch.Tensor, list[int] | None]:
    """(scale, shift, order) for the generator's last convolution when sampling: the space's
    unwhitening, out * scale + shift per channel, and the channel order decode_sampled reads
    (None: as it is). `space`: a networks.MotionSpace."""
    if space.representation == "absolute-positions":
        return space.positions_std, space.positions_mean, None
    if space.representation == "relative":
        scale, shift = space.relative_std, space.relative_mean
    else:
        scale = torch.cat([space.positions_std[:3], space.relative_std[3:]])
        shift = torch.cat([space.positions_mean[:3], space.relative_mean[3:]])
    return scale, shift, list(range(3)) + BONES_BY_AXIS


def sampling_map(space) -> torch.Tensor:
    """(75, 75): rows for the root's 3 channels, which add it to every joint, then the space's
    bone_map rows in decode_sampled's order: from its columns straight to positions."""
    root = torch.eye(3, dtype=space.bone_lengths.dtype, device=space.bone_lengths.device).repeat(1, N_JOINTS)
    return torch.cat([root, space.bone_map()[[i - 3 for i in BONES_BY_AXIS]]])


def decode_sampled(space, rel: torch.Tensor, bone_columns_map: torch.Tensor | None = None) -> torch.Tensor:
    """space.decode() for sampling (no autograd), from the last convolution's output with
    sampling_layout() folded in: unwhitened, and for the bone representations laid out
    [root (3) | the 24 bones' x | their y | their z]. rel (B, T, 75) is consumed.

    The same function as decode, in fewer passes over memory: with each axis's 24 bones side
    by side, the squared lengths are three multiply-adds over contiguous rows, the unit
    directions are written beside the root's path into one buffer, and one product with
    sampling_map (`bone_columns_map`, computed here when not given) places the bones and adds
    the root.
    """
    b, t, _ = rel.shape
    if space.representation == "absolute-positions":
        return rel.view(b, t, N_JOINTS, 3)
    bones = rel[:, :, 3:].view(b, t, 3, N_JOINTS - 1)
    inverse = bones[:, :, 0] * bones[:, :, 0]
    inverse.addcmul_(bones[:, :, 1], bones[:, :, 1]).addcmul_(bones[:, :, 2], bones[:, :, 2])
    inverse.sqrt_().clamp_min_(UNIT_EPS).reciprocal_()
    columns = rel.new_empty(b, t, MOTION_CHANNELS)
    torch.mul(bones, inverse[:, :, None], out=columns[:, :, 3:].view(b, t, 3, N_JOINTS - 1))
    if space.representation == "relative":
        rel[:, 0, :3] = 0  # frame 0's displacement: the root starts at the origin
        torch.cumsum(rel[:, :, :3], 1, out=columns[:, :, :3])
    else:
        columns[:, :, :3] = rel[:, :, :3]
    bone_columns_map = sampling_map(space) if bone_columns_map is None else bone_columns_map
    return torch.mm(columns.view(b * t, MOTION_CHANNELS), bone_columns_map).view(b, t, N_JOINTS, 3)


def prepare_sampling(generator) -> tuple[list, torch.Tensor]:
    """Each of the generator's convolutions' sample_weights, in the order they run
    (generator.rows()), and its space's sampling_map: what sample() multiplies by, from the
    current weights. Kept by whoever knows the weights are fixed (a loaded model file); an
    optimiser step does not mark its change (the fused Adam leaves tensors' version counters
    alone), so nothing here caches it."""
    with torch.no_grad():
        scale, shift, order = sampling_layout(generator.space)
        rows = generator.rows()
        weights = [conv.sample_weights(t) for conv, t in rows[:-1]]
        conv, t = rows[-1]
        weights.append(conv.sample_weights(t, scale, shift, order))
        return weights, sampling_map(generator.space)


def sample(generator, z: torch.Tensor, goals: torch.Tensor, prepared: tuple | None = None) -> torch.Tensor:
    """The generator's forward without autograd (networks.Generator): each convolution's
    sampling path, the unwhitening and decode's channel order folded into the last one, then
    decode_sampled (the same function, fewer passes). `prepared`: prepare_sampling()'s
    weights (made here when not given)."""
    weights, bone_columns_map = prepare_sampling(generator) if prepared is None else prepared
    x = generator.dense(torch.cat([z, goals], -1)).view(z.shape[0], generator.t0, GENERATOR_WIDTHS[0])
    x = F.leaky_relu(x, LEAK, inplace=True)
    cond = goals if generator.goals_every_level else None
    rows = generator.rows()
    for (conv, _), w in zip(rows[:-1], weights):
        x = F.leaky_relu(conv.sample(x, cond, w), LEAK, inplace=True)
    return decode_sampled(generator.space, rows[-1][0].sample(x, cond, weights[-1]), bone_columns_map)


def critic_scores(critic, motion: torch.Tensor, goals: torch.Tensor, slopes: list | None = None,
                  n_directions: int = 0) -> torch.Tensor:
    """Scores (B,) of motions (B, T, 75) at goals (B, 6) by the critic's layers
    (networks.Critic: TimeConv convs, then the dense and out layers).

    For the gradient penalty (losses.critic_loss): `slopes`, a list, receives each hidden
    layer's activation pattern (pre-activation > 0). With n_directions > 0, the last
    n_directions rows are directions rather than motions: they pass through the critic's
    linear part only (no biases, coord code or goals) with the slopes of `slopes`, which gives
    the directional derivative of the critic at the points those slopes came from.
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

    x = act(critic.convs[0](motion, goals, affine), 0)
    for layer, conv in enumerate(critic.convs[1:], 1):
        x = act(conv(x, None, affine), layer)
    x = x.reshape(b, -1)
    if affine is None:
        x = act(critic.dense(x), len(critic.convs))
        return critic.out(x).squeeze(-1)
    rows = affine.view(b, 1)
    x = act(torch.addcmul(F.linear(x, critic.dense.weight), rows, critic.dense.bias), len(critic.convs))
    return torch.addcmul(F.linear(x, critic.out.weight), rows, critic.out.bias).squeeze(-1)


__all__ = ["TimeConv", "shift", "sampling_layout", "sampling_map", "decode_sampled", "prepare_sampling", "sample",
           "critic_scores", "BONES_BY_AXIS"]
