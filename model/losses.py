"""WGAN-GP losses (Gulrajani et al. 2017) and the fast preset's moment-matching term."""

from __future__ import annotations

import torch


def critic_loss(critic, real: torch.Tensor, fake: torch.Tensor, goals: torch.Tensor,
                epsilon: torch.Tensor, gp_lambda: float) -> tuple[torch.Tensor, dict]:
    """E[D(fake)] - E[D(real)] + lambda E[(|grad D(interp)| - 1)^2], with its parts.

    Real and fake motions (B, T, C) go through the critic as one batch of 2B; the
    interpolates as a batch of their own, so that the penalty's gradient pass (and its
    double backward) runs over their graph alone rather than over zero gradients of the
    other 2B rows. The penalty's gradient is taken with respect to the motion only (the goals
    are the condition), its norm per sample over all frames and channels; epsilon (B,) is
    U[0, 1] per sample.
    """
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


__all__ = ["critic_loss", "generator_adversarial_loss", "moment_loss"]
