"""The model's parts: layers, networks, losses, goal measures, configuration and data loading."""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest
import torch
from model_fixtures import write_dataset

from reach.core.errors import InputFormatError, ReachError
from reach.core.skeleton import FEET, HAND_LEFT, HAND_RIGHT, bone_lengths
from reach.model import config as C
from reach.model import data as D
from reach.model.goals import soft_goal_loss, training_goal_metrics
from reach.model.losses import critic_loss, critic_loss_autograd, foot_slide_loss, jerk_moment_loss, moment_loss
from reach.model.measures import goal_errors
from reach.model.migrations import migrate
from reach.model.networks import Critic, Generator, MotionSpace, TimeConv, build, coord_code, to_reference


def _reference_conv(conv: TimeConv, x, cond=None):
    """The reference row (nn.Upsample, nn.Conv1d on [x, cond repeated, coord code]) with the
    fast conv's weights, on channels-last x like the fast conv's."""
    return to_reference(conv)(x.transpose(1, 2), cond).transpose(1, 2)


@pytest.mark.parametrize("kind", [dict(), dict(stride=2), dict(upsample=True), dict(upsample=True, code_frames=16),
                                  dict(stride=2, cond=6, code_frames=16), dict(cond=6, code_frames=16)])
def test_time_conv_differentiates_twice_like_the_reference_conv(kind):
    """The autograd gradient penalty differentiates through the critic's convolutions twice:
    the weights' gradient of a penalty-like function of x's gradient equals the reference's,
    and the double backward agrees with finite differences (gradgradcheck)."""
    torch.manual_seed(0)
    conv = TimeConv(7, 5, **kind).double()
    reference = to_reference(conv)
    frames = 8 if kind.get("upsample") else 16
    x = torch.randn(3, frames, 7, dtype=torch.float64, requires_grad=True)
    cond = torch.randn(3, 6, dtype=torch.float64) if kind.get("cond") else None
    y = conv(x, cond)
    y_ref = reference(x.transpose(1, 2), cond).transpose(1, 2)
    torch.testing.assert_close(y, y_ref, rtol=1e-12, atol=1e-12)
    w, v = torch.randn_like(y), torch.randn_like(x)
    second = []
    for out, weight in [(y, conv.weight), (y_ref, reference.conv.weight)]:  # (the bias leaves x's gradient alone)
        (gx,) = torch.autograd.grad((out * w).sum(), x, create_graph=True)
        second.append(torch.autograd.grad((gx.square() * v).sum(), weight)[0])
    assert second[1].abs().max() > 0
    torch.testing.assert_close(second[0].permute(2, 0, 1), second[1], rtol=1e-10, atol=1e-10)
    assert torch.autograd.gradgradcheck(lambda v: conv(v, cond), (x,))


def test_coord_code_is_ramp_and_two_octaves():
    code = coord_code(32).double()
    assert code.shape == (32, 3)
    assert code[0, 0] == -1 and code[-1, 0] == 1
    phase = 2 * math.pi * torch.arange(32, dtype=torch.float64) / 32
    torch.testing.assert_close(code[:, 1], torch.sin(phase), atol=1e-6, rtol=0)
    torch.testing.assert_close(code[:, 2], torch.sin(2 * phase), atol=1e-6, rtol=0)


@pytest.fixture(scope="module")
def data(model_dataset):  # noqa: F811
    return D.load(model_dataset)


@pytest.mark.parametrize("ablation", ["none", "no-coord", "absolute-root", "absolute-positions"])
def test_networks_follow_the_dataset_frames(data, ablation):
    g, c = build(data.frames, ablation, 200, data.space_arrays())
    z, goals = torch.randn(5, 200), torch.rand(5, 6) * 2 - 1
    pos = g(z, goals)
    assert pos.shape == (5, 32, 25, 3)
    score = c(g.space.whiten_positions(pos), goals)
    assert score.shape == (5,)
    assert (g.convs[0].code is None) == (ablation == "no-coord")
    if ablation in ("none", "no-coord"):
        lengths = bone_lengths(pos.detach().numpy())
        assert np.abs(lengths - data.bone_lengths).max() < 1e-5
        assert pos[:, 0, 0].abs().max() == 0
    if ablation == "absolute-root":  # bones still rigid; the root is wherever the network puts it
        assert np.abs(bone_lengths(pos.detach().numpy()) - data.bone_lengths).max() < 1e-5


def test_frames_must_be_a_multiple_of_8(data):
    space = MotionSpace("relative", **data.space_arrays())
    with pytest.raises(ValueError, match="multiple of 8"):
        Generator(20, space)
    with pytest.raises(ValueError, match="multiple of 8"):
        Critic(12)
    g = Generator(16, space)
    assert g(torch.randn(2, 200), torch.zeros(2, 6)).shape == (2, 16, 25, 3)


def test_paper_sizes():
    g = Generator(32, MotionSpace("relative", np.ones(25), np.tile(np.eye(3), (25, 1, 1)), np.zeros(75),
                                  np.ones(75), np.zeros(75), np.ones(75), -np.ones(6), np.ones(6)))
    assert g.dense.out_features == 600 * 4
    # (input channels with the coord code, output channels, frames out) per level
    assert [(m.weight.shape[0], m.c_out, m.code.shape[0]) for m in g.convs] == [
        (603, 300, 8),
        (303, 150, 16),
        (153, 75, 32),
    ]
    c = Critic(32)
    assert [(m.weight.shape[0], m.c_out, m.stride) for m in c.convs] == [
        (84, 84, 2), (84, 162, 1), (162, 162, 2), (162, 324, 1), (324, 324, 2)]
    assert (c.dense.in_features, c.dense.out_features, c.out.out_features) == (324 * 4, 1200, 1)


def test_space_round_trips(data):
    space = MotionSpace("relative", **data.space_arrays())
    goals = torch.as_tensor(data.goals["train"])
    torch.testing.assert_close(space.unscale_goals(space.scale_goals(goals)), goals, atol=1e-5, rtol=0)
    scaled = space.scale_goals(goals)
    assert scaled.min() >= -1 - 1e-5 and scaled.max() <= 1 + 1e-5
    # The data's own relative motion, whitened, decodes back to its positions.
    from reach.dataset.representation import a_to_r, normalise
    pos = torch.as_tensor(data.positions["train"][:3], dtype=torch.float64)
    rel = a_to_r(pos, torch.as_tensor(data.reference_rotations, dtype=torch.float64))
    out = normalise(rel.reshape(3, 32, 75), space.relative_mean.double(), space.relative_std.double())
    torch.testing.assert_close(space.double().decode(out), pos, atol=1e-5, rtol=0)


def _motion_reaching(pick, place, t_pick=10, t_place=20, frames=32):
    p = np.zeros((frames, 25, 3))
    p[:, HAND_LEFT] = [5, 5, 5]  # far away: the right hand does the work
    p[:, HAND_RIGHT] = np.where(np.arange(frames)[:, None] < (t_pick + t_place) // 2, pick, place)
    p[:, HAND_RIGHT] += (
        0.03 * np.abs(np.arange(frames) - np.where(np.arange(frames) < 15, t_pick, t_place))[:, None] * [1, 0, 0]
    )
    return p


def test_goal_errors_take_place_after_pick():
    pick, place = np.array([0.3, 0.0, -0.4]), np.array([-0.3, 0.5, -0.4])
    m = _motion_reaching(pick, place)
    e = goal_errors(m[None], pick[None], place[None])
    assert e.pick[0] == pytest.approx(0) and e.place[0] == pytest.approx(0)
    # Reversed in time, the place goal is reached only before the pick: the place error is large.
    e = goal_errors(m[None, ::-1], pick[None], place[None])
    assert e.pick[0] == pytest.approx(0) and e.place[0] > 0.3
    s = training_goal_metrics(np.stack([m, m[::-1]]), np.stack([pick] * 2), np.stack([place] * 2))
    assert s["goal_success_both"] == 0.5 and s["goal_success_pick"] == 1.0


def test_soft_goal_loss_approaches_the_hard_pair_error():
    pick, place = np.array([0.3, 0.0, -0.4]), np.array([-0.3, 0.5, -0.4])
    m = _motion_reaching(pick, place) + [0, 0.05, 0]  # every frame 5 cm above its goal
    goals = torch.tensor(np.concatenate([pick, place])[None])
    soft = soft_goal_loss(torch.tensor(m[None]), goals, temperature=1e-4)
    assert float(soft) == pytest.approx(0.10, abs=1e-3)
    # Looser temperatures sit below the hard value by at most tau log T per minimum.
    loose = float(soft_goal_loss(torch.tensor(m[None]), goals, temperature=0.02))
    assert 0.10 - 2 * 0.02 * math.log(32) <= loose <= 0.10
    reversed_ = float(soft_goal_loss(torch.tensor(m[None, ::-1].copy()), goals, temperature=1e-4))
    assert reversed_ > 0.3
    x = torch.tensor(m[None], requires_grad=True)
    soft_goal_loss(x, goals, 0.02).sum().backward()
    assert torch.isfinite(x.grad).all() and x.grad[0, :, HAND_RIGHT].abs().sum() > 0


def test_gradient_penalty_of_a_linear_critic():
    w = torch.randn(4, 3, dtype=torch.float64)

    def critic(motion, goals):
        return (motion * w).sum((1, 2)) + goals.sum(1)

    real, fake = torch.randn(6, 4, 3, dtype=torch.float64), torch.randn(6, 4, 3, dtype=torch.float64)
    goals = torch.zeros(6, 2, dtype=torch.float64)
    loss, parts = critic_loss_autograd(critic, real, fake, goals, torch.rand(6, dtype=torch.float64), 10.0)
    expected_w = float((real * w).sum((1, 2)).mean() - (fake * w).sum((1, 2)).mean())
    assert float(parts["wasserstein"]) == pytest.approx(expected_w)
    assert float(parts["gp"]) == pytest.approx((float(w.norm()) - 1) ** 2)
    assert float(loss.detach()) == pytest.approx(-expected_w + 10 * (float(w.norm()) - 1) ** 2)


@pytest.mark.parametrize("coord", [True, False])
def test_critic_loss_gradient_equals_autograds_double_backward(coord):
    """The directional-pass penalty gives the critic the weight gradient of WGAN-GP exactly."""
    torch.manual_seed(3)
    critic = Critic(16, coord).double()
    for p in critic.parameters():  # non-zero biases, so that leaving them out is tested
        p.data.normal_(0, 0.05)
    real, fake = torch.randn(5, 16, 75, dtype=torch.float64), torch.randn(5, 16, 75, dtype=torch.float64)
    goals, eps = torch.rand(5, 6, dtype=torch.float64) * 2 - 1, torch.rand(5, dtype=torch.float64)
    results = []
    for loss_fn in (critic_loss, critic_loss_autograd):
        critic.zero_grad(set_to_none=True)
        loss, parts = loss_fn(critic, real, fake, goals, eps, 10.0)
        loss.backward()
        results.append(({n: p.grad.clone() for n, p in critic.named_parameters()}, parts))
    (fast, fast_parts), (reference, ref_parts) = results
    assert float(ref_parts["gp"]) > 0.1  # the penalty is far from zero: its gradient matters
    for name, grad in reference.items():
        assert torch.allclose(fast[name], grad, rtol=1e-10, atol=1e-12 * float(grad.abs().max())), name
    for key in ("loss_d", "wasserstein", "gp", "critic_real"):
        assert float(fast_parts[key]) == pytest.approx(float(ref_parts[key]), rel=1e-12)


def test_moment_loss_is_zero_for_the_same_batch_and_grows_with_collapse():
    x = torch.randn(32, 8, 5)
    assert float(moment_loss(x, x)) == 0
    collapsed = x.mean(0, keepdim=True).expand_as(x)
    assert float(moment_loss(collapsed, x)) == pytest.approx(float(x.std(0).square().mean()), rel=1e-5)


def test_jerk_moment_loss_sees_frame_to_frame_noise_whatever_the_scale():
    t = torch.linspace(0, 1, 32)
    smooth = torch.rand(64, 1, 5) * t[None, :, None] ** 2  # quadratics in time: no jerk
    assert float(jerk_moment_loss(smooth, smooth)) == 0
    noisy = smooth + 0.01 * torch.randn_like(smooth)
    loss = float(jerk_moment_loss(noisy, smooth + 0.001 * torch.randn_like(smooth)))
    assert loss > 1  # ten times the reference's jerk spread: far from matched
    # in units of the reference's spread: scaling both batches leaves it unchanged
    a, b = smooth + 0.01 * torch.randn_like(smooth), smooth + 0.002 * torch.randn_like(smooth)
    assert float(jerk_moment_loss(100 * a, 100 * b)) == pytest.approx(float(jerk_moment_loss(a, b)), rel=1e-4)


def test_foot_slide_loss_counts_sliding_on_the_floor_beyond_the_real_batch():
    torch.manual_seed(0)
    real = torch.zeros(16, 12, 25, 3, dtype=torch.float64)
    real[:, :, :, 1] = 0.5                                   # the body well above the floor
    real[:, :, list(FEET), 1] = 0.0                          # feet on the floor (y = 0)
    real[:, :, list(FEET), 0] = 0.01 * torch.arange(12.0, dtype=torch.float64)[None, :, None]  # 1 cm a frame
    assert float(foot_slide_loss(real, real)) == 0
    fake = real.clone()
    fake[:, :, list(FEET), 0] *= 3                           # slides 3 cm a frame: 9x the squared step
    assert float(foot_slide_loss(fake, real)) == pytest.approx(8, rel=1e-5)
    lifted = fake.clone()
    lifted[:, :, list(FEET), 1] = 0.3                        # the same motion 30 cm up: not on the floor
    assert float(foot_slide_loss(lifted, real)) == 0
    still = real.clone()
    still[:, :, list(FEET), 0] = 0                           # sliding less than the data is not penalised
    assert float(foot_slide_loss(still, real)) == 0


def test_config_precedence_and_presets(tmp_path):
    f = tmp_path / "t.toml"
    f.write_text('[train]\nn_critic = 3\nlr = 0.002\nbatch-size = 16\n')
    cfg = C.resolve(C.load_toml(f), {"lr": 0.0005, "iterations": None})
    assert (cfg.n_critic, cfg.lr, cfg.batch_size, cfg.preset) == (3, 0.0005, 16, "fast")
    paper = C.resolve(overrides={"preset": "paper"})
    assert (paper.n_critic, paper.lr, paper.betas, paper.gp_lambda, paper.batch_size) == (5, 1e-4, (0.0, 0.9), 10.0, 64)
    assert paper.goal_weight == 0 and paper.moment_weight == 0 and paper.lr_decay == 1.0
    assert not paper.goals_every_level and C.TrainConfig().goals_every_level
    assert C.from_dict(paper.to_dict()) == paper
    assert paper.smooth_weight == 0 and C.TrainConfig().smooth_weight > 0
    assert paper.foot_weight == 0 and C.TrainConfig().foot_weight > 0
    older = {k: v for k, v in C.TrainConfig().to_dict().items() if k not in ("smooth_weight", "foot_weight")}
    # A run saved before the settings (a version 1 checkpoint) resumes unchanged.
    older = migrate({"format": "reach-checkpoint", "version": 1, "config": older}, "checkpoint.pt", False)["config"]
    assert C.from_dict(older).smooth_weight == 0
    assert C.from_dict(older).foot_weight == 0
    (tmp_path / "bad.toml").write_text("n_critics = 3\n")
    with pytest.raises(InputFormatError, match="bad.toml: n_critics: unknown setting"):
        C.load_toml(tmp_path / "bad.toml")
    (tmp_path / "typed.toml").write_text('iterations = "many"\n')
    with pytest.raises(InputFormatError, match="typed.toml: iterations: expected int"):
        C.load_toml(tmp_path / "typed.toml")
    with pytest.raises(ReachError, match="ablation must be one of"):
        C.resolve(overrides={"ablation": "sideways"})


def test_dataset_errors_name_file_and_place(tmp_path):
    with pytest.raises(InputFormatError, match="manifest.json: no such file"):
        D.load(tmp_path)
    folder = write_dataset(tmp_path / "ds", n_takes=4, frames=16)
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest["frames"] = 20
    (folder / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(InputFormatError, match="manifest.json: frames: must be a positive multiple of 8"):
        D.load(folder)
    manifest["frames"] = 24  # a multiple of 8, but not what the rows hold
    (folder / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(
        InputFormatError, match=r"takes.parquet: row 0, column positions: expected 1800 values, got 1200"
    ):
        D.load(folder)


@pytest.mark.parametrize("kind", [dict(), dict(upsample=True, code_frames=16, cond=6), dict(cond=6, code_frames=8)])
def test_time_conv_with_and_without_autograd_is_the_reference_conv(kind):
    """In float32, as training and sampling run: with autograd and under inference_mode (the
    upsampling rows' sampling path), each against the reference conv in float64 with the same
    weights."""
    torch.manual_seed(1)
    conv = TimeConv(7, 5, **kind)
    x, cond = torch.randn(4, 8, 7), torch.randn(4, 6)
    cond = cond if kind.get("cond") else None
    expected = _reference_conv(copy.deepcopy(conv).double(), x.double(), None if cond is None else cond.double())
    trained = conv(x, cond)
    with torch.inference_mode():
        sampled = conv(x, cond)
    torch.testing.assert_close(trained.double(), expected.detach(), rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(sampled.double(), expected.detach(), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("frames", [1, 2, 3, 8])  # no interior frames, end frames only, one interior, many
@pytest.mark.parametrize("extras", [dict(), dict(cond=6), dict(code=True), dict(cond=6, code=True)])
def test_upsampling_sample_path_with_folded_affine_and_order_is_the_conv(frames, extras):
    torch.manual_seed(2)
    conv = TimeConv(7, 5, upsample=True, cond=extras.get("cond", 0),
                    code_frames=2 * frames if extras.get("code") else None).double()
    x, cond = torch.randn(3, frames, 7, dtype=torch.float64), torch.randn(3, 6, dtype=torch.float64)
    cond = cond if extras.get("cond") else None
    scale, shift = torch.rand(5, dtype=torch.float64) + 0.5, torch.randn(5, dtype=torch.float64)
    order = [3, 0, 4, 1, 2]
    with torch.no_grad():
        reference = _reference_conv(conv, x, cond)
        expected = reference * scale + shift
        plain = conv.sample(x, cond)
        folded = conv.sample(x, cond, conv.sample_weights(frames, scale, shift, order))
    torch.testing.assert_close(plain, reference, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(folded, expected[..., order], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("ablation", ["none", "no-coord", "absolute-root", "absolute-positions"])
@pytest.mark.parametrize("goals_every_level", [False, True])
def test_generator_sampling_path_equals_decode_of_raw_and_follows_weight_changes(data, ablation, goals_every_level):
    torch.manual_seed(3)
    g, _ = build(data.frames, ablation, 200, data.space_arrays(), goals_every_level)
    g.double()
    z, goals = torch.randn(6, 200, dtype=torch.float64), torch.rand(6, 6, dtype=torch.float64) * 2 - 1
    optimiser = torch.optim.Adam(g.parameters(), lr=0.01, fused=True)  # training's; it bumps no versions
    for _step in range(2):
        reference = g.space.decode(g.raw(z, goals))
        with torch.inference_mode():
            sampled = g(z, goals)
            prepared = g.sample(z, goals, g.prepare_sampling())
        torch.testing.assert_close(sampled, reference.detach(), rtol=1e-10, atol=1e-10)
        torch.testing.assert_close(prepared, sampled, rtol=0, atol=0)
        if ablation in ("none", "no-coord"):
            assert sampled[:, 0, 0].abs().max() == 0  # the root starts exactly at the origin
        reference.square().mean().backward()  # a training step: the next samples must use its weights
        optimiser.step()
        optimiser.zero_grad()
