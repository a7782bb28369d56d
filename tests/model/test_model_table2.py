"""The generator as Table 2 has it (level_convs=2: each level an upsampling convolution that
changes the width, then a stride-1 convolution of the same width), the fast path against the
plain reference layers for it, and model files written before the stride-1 rows were added."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from old_model import OLD_LAYOUT, PICK, PLACE, SAMPLES, SEED, write_old_model
from test_model_fast import (
    ABLATIONS,
    TOL,
    _assert_same_gradients,
    _float64,
    _space_arrays,
    check_generator_equals_its_reference,
)

from reach.model import checkpoint as ckpt
from reach.model.generate import load_model
from reach.model.networks import TimeConv, build, to_reference
from reach.model.reference import ReferenceGenerator

FIXTURE = Path(__file__).resolve().parents[2] / "fixtures" / "models" / "old-layout-samples.npz"


def test_reference_generator_has_table_2s_rows():
    """Written out from Table 2: per level, (input channels incl. coord code [+ goals], output
    channels, frames out) of the upsampling row and then of the stride-1 row."""
    from reach.model.networks import MotionSpace

    for goals, extra in [(False, 3), (True, 9)]:
        g = ReferenceGenerator(32, MotionSpace("relative", **_space_arrays()), goals_every_level=goals, level_convs=2)
        rows = [(r.conv.in_channels, r.conv.out_channels, r.conv.stride[0], type(r.upsample).__name__)
                for level in range(3) for r in (g.convs[level], g.stride1[level])]
        assert rows == [(600 + extra, 300, 1, "Upsample"), (300 + extra, 300, 1, "Identity"),
                        (300 + extra, 150, 1, "Upsample"), (150 + extra, 150, 1, "Identity"),
                        (150 + extra, 75, 1, "Upsample"), (75 + extra, 75, 1, "Identity")]
        z, goal = torch.randn(2, 200), torch.rand(2, 6) * 2 - 1
        x = g.act(g.dense(torch.cat([z, goal], 1))).view(2, 600, 4)
        frames = []
        for level in range(3):
            x = g.act(g.convs[level](x, goal if goals else None))
            frames.append(x.shape[2])
            x = g.stride1[level](x, goal if goals else None)
            frames.append(x.shape[2])
            x = g.act(x)
        assert frames == [8, 8, 16, 16, 32, 32]
    assert len(ReferenceGenerator(32, MotionSpace("relative", **_space_arrays())).stride1) == 0


@pytest.mark.parametrize("kind", [dict(), dict(cond=6), dict(code_frames=8), dict(cond=6, code_frames=8)])
def test_stride_1_sampling_path_is_the_reference_conv(kind):
    """The stride-1 row's no-autograd path (three shifted adds), with and without the folded
    unwhitening and channel order, against nn.Conv1d on the explicit concatenation."""
    torch.manual_seed(3)
    conv = _float64(TimeConv(7, 5, **kind))
    reference = to_reference(conv)
    x = torch.randn(4, 8, 7, dtype=torch.float64)
    cond = torch.randn(4, 6, dtype=torch.float64) if kind.get("cond") else None
    expected = reference(x.transpose(1, 2), cond).transpose(1, 2).detach()
    scale, shift = torch.rand(5, dtype=torch.float64) + 0.5, torch.randn(5, dtype=torch.float64)
    order = [3, 0, 4, 1, 2]
    with torch.inference_mode():
        torch.testing.assert_close(conv.sample(x, cond), expected, **TOL)
        folded = conv.sample(x, cond, conv.sample_weights(8, scale, shift, order))
    torch.testing.assert_close(folded, (expected * scale + shift)[..., order], **TOL)


@pytest.mark.parametrize("kind", [dict(), dict(cond=6), dict(cond=6, code_frames=8)])
def test_generator_stride_1_row_equals_the_reference_conv_goals_gradient_included(kind):
    """The generator's stride-1 rows (goal_gradient): outputs and the gradients of x, the goals
    and the weights as nn.Conv1d on the explicit concatenation gives them."""
    torch.manual_seed(6)
    conv = _float64(TimeConv(7, 5, goal_gradient=True, **kind))
    reference = to_reference(conv)
    x = torch.randn(3, 8, 7, dtype=torch.float64, requires_grad=True)
    x_ref = x.detach().clone().requires_grad_(True)
    cond = cond_ref = None
    if kind.get("cond"):
        cond = torch.randn(3, 6, dtype=torch.float64, requires_grad=True)
        cond_ref = cond.detach().clone().requires_grad_(True)
    y, y_ref = conv(x, cond), reference(x_ref.transpose(1, 2), cond_ref).transpose(1, 2)
    torch.testing.assert_close(y, y_ref, **TOL)
    w = torch.randn_like(y)
    (y * w).sum().backward()
    (y_ref * w).sum().backward()
    torch.testing.assert_close(x.grad, x_ref.grad, **TOL)
    if cond is not None:
        assert cond_ref.grad.abs().max() > 0
        torch.testing.assert_close(cond.grad, cond_ref.grad, **TOL)
    _assert_same_gradients(conv, reference)


def test_stride_2_has_no_sampling_path():
    with pytest.raises(ValueError, match="stride 2"):
        TimeConv(7, 5, stride=2).sample_weights(8)


@pytest.mark.parametrize("ablation", ABLATIONS)
@pytest.mark.parametrize("goals_every_level", [False, True])
def test_table_2_generator_equals_the_reference_forward_backward_and_sampling(ablation, goals_every_level):
    g, reference = check_generator_equals_its_reference(ablation, goals_every_level, seed=4, level_convs=2)
    assert len(g.stride1) == 3
    # every stride1.* weight and bias is among the gradients compared
    assert any(name.startswith("stride1.") for name, _ in reference.named_parameters())


def test_stride_1_rows_change_the_function():
    """The added rows are not an identity: the same upsampling weights with and without them
    give different motions (so a test of level_convs=2 cannot pass on the old network)."""
    torch.manual_seed(5)
    two, _ = build(32, "none", 200, _space_arrays(), True, level_convs=2)
    one, _ = build(32, "none", 200, _space_arrays(), True, level_convs=1)
    one.load_state_dict({k: v for k, v in two.state_dict().items() if not k.startswith("stride1.")})
    z, goals = torch.randn(3, 200), torch.rand(3, 6) * 2 - 1
    with torch.inference_mode():
        assert (two(z, goals) - one(z, goals)).abs().max() > 1e-3


def test_table_2_model_file_layout():
    """The state dict of the Table 2 generator, written out: the old keys unchanged, plus the
    stride-1 rows (input channels: width + goals + coord code)."""
    g, _ = build(32, "none", 200, _space_arrays(), goals_every_level=True, level_convs=2)
    shapes = {n: tuple(t.shape) for n, t in g.state_dict().items() if not n.startswith("space.")}
    assert shapes == {**OLD_LAYOUT,
                      "stride1.0.weight": (300 + 6 + 3, 3, 300), "stride1.0.bias": (300,),
                      "stride1.1.weight": (150 + 6 + 3, 3, 150), "stride1.1.bias": (150,),
                      "stride1.2.weight": (75 + 6 + 3, 3, 75), "stride1.2.bias": (75,)}


def test_a_model_file_from_before_the_stride_1_rows_loads_and_samples_as_it_did(tmp_path):
    """The file has no level_convs field and no stride1.* weights; today's reach reads it as
    the one-convolution-per-level layout and samples what the old code sampled from it."""
    path = tmp_path / "model.pt"
    write_old_model(path)
    assert "level_convs" not in torch.load(path, map_location="cpu", weights_only=True)  # the file as written
    model = load_model(path)
    assert model.generator.level_convs == 1 and len(model.generator.stride1) == 0
    positions = model.sample(PICK, PLACE, n=SAMPLES, seed=SEED)
    expected = np.load(FIXTURE)["positions"]
    assert positions.shape == expected.shape
    np.testing.assert_allclose(positions, expected, rtol=0, atol=2e-5)


def test_a_model_file_records_its_layout_and_loads_with_it(tmp_path):
    """A Table 2 model file says level_convs 2 and samples with the stride-1 rows; the same
    file claiming the old layout is refused by name instead of sampling something else."""
    from old_model import old_payload

    payload = old_payload()
    g, _ = build(32, "none", 200, _space_arrays(), True, level_convs=2)
    state = g.state_dict()
    for name in list(state):
        if name.startswith("space."):
            state[name] = payload["generator"][name]
    g.load_state_dict(state)  # the file's body and statistics, so that g is the file's network
    payload.update(generator=state, level_convs=2)
    path = tmp_path / "model.pt"
    ckpt.save(path, payload)
    model = load_model(path)
    assert model.generator.level_convs == 2
    z = model.latents(2, 0)
    goals = model.goals(PICK, PLACE, 2)
    with torch.inference_mode():
        expected = to_reference(g)(z, g.space.scale_goals(torch.as_tensor(goals, dtype=torch.float32)))
    np.testing.assert_allclose(model.generate(z, goals), expected.numpy(), rtol=0, atol=1e-4)
    payload["level_convs"] = 1
    ckpt.save(path, payload)
    from reach.core.errors import InputFormatError
    with pytest.raises(InputFormatError, match="generator"):
        load_model(path)
