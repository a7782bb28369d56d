"""The fast CPU path (model/fast.py, behind networks.Generator / Critic / TimeConv) computes the
paper's networks as the plain reference layers (model/reference.py) do: with the same weights,
the same outputs and gradients in float64, with and without autograd. The reference itself is
checked against hand-written expectations (the tables' sizes, what a convolution row reads,
rToA inverting aToR), and the parameter layout that model files store is written out."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from model_fixtures import REST_POSE
from torch import nn

from reach.core.geometry import unit
from reach.core.skeleton import bone_lengths
from reach.dataset.representation import a_to_r, bone_vectors, normalise, reference_rotations
from reach.model.networks import Critic, MotionSpace, TimeConv, build, to_reference
from reach.model.reference import ReferenceConv, ReferenceCritic, ReferenceGenerator, coord_code, decode

ABLATIONS = ["none", "no-coord", "absolute-root", "absolute-positions"]
TOL = dict(rtol=1e-10, atol=1e-10)


def _space_arrays(seed: int = 0) -> dict:
    """A body with the fixtures' rest-pose bones and reference frames, and whitening
    statistics away from 0 and 1, so that a swapped or dropped statistic shows."""
    rng = np.random.default_rng(seed)
    directions = unit(bone_vectors(REST_POSE))
    return dict(bone_lengths=bone_lengths(REST_POSE), reference_rotations=reference_rotations(directions),
                relative_mean=rng.normal(0, 0.2, 75), relative_std=rng.uniform(0.3, 1.5, 75),
                positions_mean=rng.normal(0, 0.3, 75), positions_std=rng.uniform(0.1, 0.6, 75),
                goal_min=-rng.uniform(0.5, 1, 6), goal_max=rng.uniform(0.5, 1, 6))


def _float64(module: nn.Module) -> nn.Module:
    """The module in float64 with weights that float32 cannot hold (a copy through float32
    would show), each scaled by a random factor near 1."""
    module.double()
    with torch.no_grad():
        for p in module.parameters():
            p.mul_(1 + 0.1 * torch.randn_like(p))
    return module


def _grads_in_reference_layout(module: nn.Module) -> dict:
    """The fast module's parameter gradients under the reference's parameter names: the
    weights' own copy (to_reference) applied to a twin whose weights are the gradients."""
    twin = copy.deepcopy(module)
    with torch.no_grad():
        for mine, theirs in zip(module.parameters(), twin.parameters()):
            theirs.copy_(mine.grad)
    return {name: p.detach() for name, p in to_reference(twin).named_parameters()}


def _assert_same_gradients(module: nn.Module, reference: nn.Module):
    expected = _grads_in_reference_layout(module)
    for name, p in reference.named_parameters():
        assert p.grad is not None and p.grad.abs().max() > 0, name
        torch.testing.assert_close(p.grad, expected[name], **TOL, msg=lambda text: f"{name}: {text}")  # noqa: B023 (used within this iteration)


# --- the reference against hand-written expectations ----------------------------------------

def test_reference_layers_are_the_papers_tables():
    g = ReferenceGenerator(32, MotionSpace("relative", **_space_arrays()))
    assert (g.dense.in_features, g.dense.out_features) == (200 + 6, 600 * 4)
    # (input channels with the coord code, output channels, stride, frames of the code), Table 2
    assert [(m.conv.in_channels, m.conv.out_channels, m.conv.stride[0], m.code.shape[1]) for m in g.convs] == [
        (603, 300, 1, 8), (303, 150, 1, 16), (153, 75, 1, 32)]
    assert all(isinstance(m.upsample, nn.Upsample) and m.conv.kernel_size == (3,) for m in g.convs)
    c = ReferenceCritic(32)
    assert [(m.conv.in_channels, m.conv.out_channels, m.conv.stride[0]) for m in c.convs] == [
        (84, 84, 2), (84, 162, 1), (162, 162, 2), (162, 324, 1), (324, 324, 2)]  # Table 1
    assert (c.dense.in_features, c.dense.out_features, c.out.out_features) == (324 * 4, 1200, 1)
    assert g.raw(torch.randn(2, 200), torch.zeros(2, 6)).shape == (2, 32, 75)
    assert c(torch.randn(2, 32, 75), torch.zeros(2, 6)).shape == (2,)


@pytest.mark.parametrize("upsample", [False, True])
def test_reference_conv_reads_its_input_goals_and_coord_code(upsample):
    """With the middle tap the identity, a row returns what it reads: x (each frame twice
    after the upsample), the goals at every frame, the coord code; with the first tap the
    identity, the same one frame later, zero at frame 0 (padding)."""
    conv = ReferenceConv(4, 4 + 6 + 3, upsample=upsample, cond=6, code_frames=10 if upsample else 5).double()
    x, goals = torch.randn(2, 4, 5, dtype=torch.float64), torch.randn(2, 6, dtype=torch.float64)
    frames = 10 if upsample else 5
    wide = x.repeat_interleave(2, 2) if upsample else x
    expected = torch.cat([wide, goals[:, :, None].expand(2, 6, frames),
                          coord_code(frames).double().T.expand(2, 3, frames)], 1)
    with torch.no_grad():
        conv.conv.bias.zero_()
        for tap in (1, 0):
            conv.conv.weight.zero_()
            conv.conv.weight[:, :, tap] = torch.eye(13, dtype=torch.float64)
            out = conv(x, goals)
            if tap == 1:
                torch.testing.assert_close(out, expected, rtol=0, atol=0)
            else:
                torch.testing.assert_close(out[:, :, 1:], expected[:, :, :-1], rtol=0, atol=0)
                assert out[:, :, 0].abs().max() == 0


def _moving_body(frames: int = 12) -> np.ndarray:
    """The rest pose turning about the vertical and walking: rigid, so its bones keep the
    rest pose's lengths, with the root at the origin at frame 0."""
    angle = np.linspace(0, 1.2, frames)
    c, s = np.cos(angle), np.sin(angle)
    turn = np.zeros((frames, 3, 3))
    turn[:, 0, 0], turn[:, 0, 2], turn[:, 1, 1], turn[:, 2, 0], turn[:, 2, 2] = c, s, 1, -s, c
    body = np.einsum("tij,nj->tni", turn, REST_POSE - REST_POSE[0])
    return body + np.linspace(0, 1, frames)[:, None, None] * [0.3, 0.05, -0.2]


@pytest.mark.parametrize("representation", ["relative", "absolute-root", "absolute-positions"])
def test_reference_decode_and_the_spaces_decode_invert_the_representation(representation):
    arrays = _space_arrays()
    space = MotionSpace(representation, **arrays).double()
    positions = torch.as_tensor(_moving_body()[None])
    rel = a_to_r(positions, torch.as_tensor(arrays["reference_rotations"])).reshape(1, -1, 75)
    whitened = normalise(rel, space.relative_mean, space.relative_std)
    absolute = normalise(positions.reshape(1, -1, 75), space.positions_mean, space.positions_std)
    if representation == "absolute-root":
        whitened[..., :3] = absolute[..., :3]
    elif representation == "absolute-positions":
        whitened = absolute
    # The space stores its statistics in float32 (as model files do): lengths and rotations
    # carry float32 rounding, about 1e-8 m here.
    torch.testing.assert_close(decode(space, whitened), positions, rtol=0, atol=1e-6)
    torch.testing.assert_close(space.decode(whitened), positions, rtol=0, atol=1e-6)
    torch.testing.assert_close(space.decode(whitened), decode(space, whitened), **TOL)


# --- the fast path against the reference, same weights --------------------------------------

TIME_CONVS = [dict(), dict(cond=6, code_frames=16), dict(stride=2), dict(stride=2, cond=6, code_frames=16),
              dict(upsample=True), dict(upsample=True, cond=6), dict(upsample=True, code_frames=16),
              dict(upsample=True, cond=6, code_frames=16)]


@pytest.mark.parametrize("kind", TIME_CONVS)
def test_time_conv_equals_the_reference_conv_forward_backward_and_without_autograd(kind):
    torch.manual_seed(0)
    conv = _float64(TimeConv(7, 5, **kind))
    reference = to_reference(conv)
    frames = 8 if kind.get("upsample") else 16
    x = torch.randn(3, frames, 7, dtype=torch.float64, requires_grad=True)
    x_ref = x.detach().clone().requires_grad_(True)
    cond = torch.randn(3, 6, dtype=torch.float64) if kind.get("cond") else None
    y = conv(x, cond)
    y_ref = reference(x_ref.transpose(1, 2), cond).transpose(1, 2)
    assert y.shape == (3, 16 if kind.get("upsample") else 16 // kind.get("stride", 1), 5)
    torch.testing.assert_close(y, y_ref, **TOL)
    weights = torch.randn_like(y)
    (y * weights).sum().backward()
    (y_ref * weights).sum().backward()
    torch.testing.assert_close(x.grad, x_ref.grad, **TOL)
    _assert_same_gradients(conv, reference)
    with torch.inference_mode():  # the upsampling rows' sampling path; the critic's rows unchanged
        torch.testing.assert_close(conv(x.detach(), cond), y_ref.detach(), **TOL)


@pytest.mark.parametrize("ablation", ABLATIONS)
@pytest.mark.parametrize("goals_every_level", [False, True])
def test_generator_equals_the_reference_forward_backward_and_sampling(ablation, goals_every_level):
    check_generator_equals_its_reference(ablation, goals_every_level, seed=1)


def check_generator_equals_its_reference(ablation, goals_every_level, seed, level_convs=1):
    """A generator and its reference (same weights, float64) agree on the raw output, the
    positions, the latent's, goals' and every weight's gradient, and the no-autograd sampling
    path. Returns (generator, reference) for further checks."""
    torch.manual_seed(seed)
    g, _ = build(32, ablation, 200, _space_arrays(), goals_every_level, level_convs=level_convs)
    _float64(g)
    reference = to_reference(g)
    z = torch.randn(4, 200, dtype=torch.float64, requires_grad=True)
    goals = (torch.rand(4, 6, dtype=torch.float64) * 2 - 1).requires_grad_(True)
    z_ref, goals_ref = z.detach().clone().requires_grad_(True), goals.detach().clone().requires_grad_(True)
    torch.testing.assert_close(g.raw(z, goals), reference.raw(z_ref, goals_ref), **TOL)
    pos, pos_ref = g(z, goals), reference(z_ref, goals_ref)
    assert pos.shape == (4, 32, 25, 3)
    torch.testing.assert_close(pos, pos_ref, **TOL)
    weights = torch.randn_like(pos)
    (pos * weights).sum().backward()
    (pos_ref * weights).sum().backward()
    torch.testing.assert_close(z.grad, z_ref.grad, **TOL)
    torch.testing.assert_close(goals.grad, goals_ref.grad, **TOL)
    _assert_same_gradients(g, reference)
    with torch.inference_mode():  # the no-autograd path: folded unwhitening, strided passes
        sampled = g(z.detach(), goals.detach())
        prepared = g.sample(z.detach(), goals.detach(), g.prepare_sampling())
    torch.testing.assert_close(sampled, pos_ref.detach(), **TOL)
    torch.testing.assert_close(prepared, sampled, rtol=0, atol=0)
    return g, reference


@pytest.mark.parametrize("coord", [True, False])
def test_critic_equals_the_reference_forward_backward_and_directional_pass(coord):
    torch.manual_seed(2)
    critic = _float64(Critic(32, coord))
    reference = to_reference(critic)
    motion = torch.randn(5, 32, 75, dtype=torch.float64, requires_grad=True)
    motion_ref = motion.detach().clone().requires_grad_(True)
    goals = torch.rand(5, 6, dtype=torch.float64) * 2 - 1
    score, score_ref = critic(motion, goals), reference(motion_ref, goals)
    assert score.shape == (5,)
    torch.testing.assert_close(score, score_ref, **TOL)
    weights = torch.randn(5, dtype=torch.float64)
    (score * weights).sum().backward()
    (score_ref * weights).sum().backward()
    torch.testing.assert_close(motion.grad, motion_ref.grad, **TOL)
    _assert_same_gradients(critic, reference)
    # The gradient penalty's directional rows: u through the linear part with x's slopes is
    # the directional derivative u . grad D(x) of the reference critic.
    x, u = torch.randn(3, 32, 75, dtype=torch.float64), torch.randn(3, 32, 75, dtype=torch.float64)
    slopes: list = []
    critic(x, goals[:3], slopes=slopes)
    directional = critic(torch.cat([x, u]), torch.cat([goals[:3], torch.zeros(3, 6, dtype=torch.float64)]),
                         slopes=slopes, n_directions=3)[3:]
    x_ref = x.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(reference(x_ref, goals[:3]).sum(), x_ref)
    torch.testing.assert_close(directional, (grad * u).sum((1, 2)), **TOL)


def test_model_files_keep_their_parameter_names_and_shapes():
    """What a model file (state dict) holds, written out: files saved before the split load."""
    g, c = build(32, "none", 200, _space_arrays(), goals_every_level=True)
    space = {f"space.{n}": s for n, s in [("bone_lengths", (25,)), ("reference_rotations", (25, 3, 3)),
                                           ("relative_mean", (75,)), ("relative_std", (75,)),
                                           ("positions_mean", (75,)), ("positions_std", (75,)),
                                           ("goal_min", (6,)), ("goal_max", (6,))]}
    assert {n: tuple(t.shape) for n, t in g.state_dict().items()} == {
        **space, "dense.weight": (2400, 206), "dense.bias": (2400,),
        "convs.0.weight": (600 + 6 + 3, 3, 300), "convs.0.bias": (300,),
        "convs.1.weight": (300 + 6 + 3, 3, 150), "convs.1.bias": (150,),
        "convs.2.weight": (150 + 6 + 3, 3, 75), "convs.2.bias": (75,)}
    assert {n: tuple(t.shape) for n, t in c.state_dict().items()} == {
        "convs.0.weight": (84, 3, 84), "convs.0.bias": (84,), "convs.1.weight": (84, 3, 162), "convs.1.bias": (162,),
        "convs.2.weight": (162, 3, 162), "convs.2.bias": (162,), "convs.3.weight": (162, 3, 324),
        "convs.3.bias": (324,), "convs.4.weight": (324, 3, 324), "convs.4.bias": (324,),
        "dense.weight": (1200, 1296), "dense.bias": (1200,), "out.weight": (1, 1200), "out.bias": (1,)}
    fresh, _ = build(32, "none", 200, _space_arrays(seed=1), goals_every_level=True)
    fresh.load_state_dict(g.state_dict())
    z, goals = torch.randn(3, 200), torch.rand(3, 6) * 2 - 1
    with torch.inference_mode():
        torch.testing.assert_close(fresh(z, goals), g(z, goals), rtol=0, atol=0)
