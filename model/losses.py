"""WGAN-GP losses (Gulrajani et al. 2017) and the fast preset's extra generator terms: moment
matching of positions and of jerk, and foot sliding."""

from __future__ import annotations

import torch

from reach.core.skeleton import FEET
from reach.model.measures import CONTACT_HEIGHT_M, FLOOR_PERCENTILE


def critic_loss(critic, real: torch.Tensor, fake: torch.Tensor, goals: torch.Tensor,
                epsilon: torch.Tensor, gp_lambda: float) -> tuple[torch.Tensor, dict]:
    """E[D(fake)] - E[D(real)] + lambda E[(|grad D(interp)| - 1)^2]: a loss whose gradient with
    respect to the critic's weights is that of the WGAN-GP loss, and the loss's parts.

    The penalty's gradient needs the derivative of grad D with respect to the weights. Autograd
    gets it by a double backward over the interpolates' graph: many small operations and a
    second pass over every layer. The critic is piecewise linear (leaky ReLU), so with its
    activation pattern fixed the directional derivative u . grad D(x) is the critic's linear
    part (no biases, coord code or goals) applied to u, with x's slopes; differentiating the
    penalty through grad D therefore equals differentiating sum_b D_lin(u_b) with
    u_b = d(lambda penalty)/d(grad_b) held fixed (the slopes' own derivative is zero almost
    everywhere, as autograd also takes it). Those directional rows go through the critic in one
    batch with the real and fake motions, so each layer's weight gradient is one product over
    3B rows. tests/model/test_model.py checks the gradient against autograd's double backward.

    The penalty's gradient is taken with respect to the motion only (the goals are the
    condition), its norm per sample over all frames and channels; epsilon (B,) is U[0, 1] per
    sample.
    """
    b = real.shape[0]
    eps = epsilon.view(b, 1, 1)
    interp = (eps * real + (1 - eps) * fake).requires_grad_(True)
    slopes: list = []
    d_interp = critic(interp, goals, slopes=slopes)
    (grad,) = torch.autograd.grad(d_interp.sum(), interp)
    flat = grad.reshape(b, -1)
    norm = flat.square().sum(1).add(1e-12).sqrt()
    penalty = (norm - 1).square().mean()
    direction = (grad * (gp_lambda * 2 / b * (norm - 1) / norm).view(b, 1, 1)).detach()
    scores = critic(torch.cat([real, fake, direction]), torch.cat([goals, goals, torch.zeros_like(goals)]),
                    slopes=slopes, n_directions=b)
    d_real, d_fake, d_direction = scores.split(b)
    wasserstein = d_real.mean() - d_fake.mean()
    loss = -wasserstein + d_direction.sum()
    value = -wasserstein.detach() + gp_lambda * penalty
    return loss, {"loss_d": value, "wasserstein": wasserstein.detach(),
                  "gp": penalty.detach(), "critic_real": d_real.mean().detach()}


def critic_loss_autograd(critic, real: torch.Tensor, fake: torch.Tensor, goals: torch.Tensor,
                         epsilon: torch.Tensor, gp_lambda: float) -> tuple[torch.Tensor, dict]:
    """The same loss by autograd's double backward (Gulrajani et al. 2017): the reference the
    tests compare critic_loss with."""
    b = real.shape[0]
    eps = epsilon.view(b, 1, 1)
    interp = (eps * real + (1 - eps) * fake).requires_grad_(True)
    d_real, d_fake = critic(torch.cat([real, fake]), goals.repeat(2, 1)).split(b)
    d_interp = critic(interp, goals)
    (grad,) = torch.autograd.grad(d_interp.sum(), interp, create_graph=True)
    norm = grad.reshape(b, -1).square().sum(1).add(1e-12).sqrt()
    penalty = (norm - 1).square().mean()
    wasserstein = d_real.mean() - d_fake.mean()
    loss = -wasserstein + gp_lambda * penalty
    return loss, {"loss_d": loss.detach(), "wasserstein": wasserstein.detach(),
                  "gp": penalty.detach(), "critic_real": d_real.mean().detach()}


def generator_adversarial_loss(critic, fake: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
    return -critic(fake, goals).mean()


def moment_loss(fake: torch.Tensor, real: torch.Tensor) -> torch.Tensor:
    """Mean squared difference of per-(frame, channel) batch mean and standard deviation.

    Both inputs are whitened positions (B, T, C), so every channel weighs alike.
    """
    mean = (fake.mean(0) - real.mean(0)).square().mean()
    spread = (fake.std(0) - real.std(0)).square().mean()
    return mean + spread


def jerk_moment_loss(fake: torch.Tensor, real: torch.Tensor) -> torch.Tensor:
    """moment_loss of the third differences in time (jerk), in units of the real batch's
    spread of them, so that its size does not depend on the frame rate or the whitening."""
    jerk_fake, jerk_real = fake.diff(n=3, dim=1), real.diff(n=3, dim=1)
    scale = jerk_real.std().detach() + 1e-8
    return moment_loss(jerk_fake / scale, jerk_real / scale)


def _contact_slide(positions: torch.Tensor, floor_y: torch.Tensor, feet, height: float, softness: float):
    """Mean squared horizontal step of the feet, weighted by a soft 'near the floor at both
    frames' (a sigmoid of the height below `height`, `softness` wide), metres^2."""
    f = positions[:, :, feet]                                        # (B, T, feet, 3)
    near = torch.sigmoid((floor_y + height - f[..., 1]) / softness)  # (B, T, feet)
    step = (f[:, 1:, :, 0::2] - f[:, :-1, :, 0::2]).square().sum(-1)  # x and z: (B, T-1, feet)
    return (near[:, 1:] * near[:, :-1] * step).mean()


def foot_slide_loss(fake_m: torch.Tensor, real_m: torch.Tensor, feet=FEET, height: float = CONTACT_HEIGHT_M,
                    softness: float = 0.01) -> torch.Tensor:
    """How much more the generated feet slide while on the floor than the real batch's do,
    as a fraction of the real batch's sliding (0 when no more); positions in metres
    (B, T, 25, 3), y up. Contact height and floor follow the evaluation's skating measure:
    the floor is the real batch's low percentile of foot heights, as measures.estimate_floor
    takes it over the held-out takes."""
    feet = list(feet)
    with torch.no_grad():
        floor_y = torch.quantile(real_m[:, :, feet, 1].flatten(), FLOOR_PERCENTILE / 100)
        reference = _contact_slide(real_m, floor_y, feet, height, softness) + 1e-10
    return torch.relu(_contact_slide(fake_m, floor_y, feet, height, softness) / reference - 1)


__all__ = ["critic_loss", "critic_loss_autograd", "generator_adversarial_loss", "moment_loss", "jerk_moment_loss",
           "foot_slide_loss"]
