"""Goal reaching: the quick metric for metrics.jsonl and the fast preset's auxiliary loss.

The metric follows model.md: the pick error is the smallest distance over frames from either
hand (HandLeft, HandRight or their midpoint, for two-handed carries) to the pick goal; the
place error likewise, over the frames from the pick frame on. The loss is a soft version of
the pair: a soft minimum over t1 <= t2 of pick distance at t1 plus place distance at t2, so
it asks for pick, then place, and is differentiable everywhere.
"""

from __future__ import annotations

import numpy as np
import torch

from ..capture.skeleton import HAND_LEFT, HAND_RIGHT

SUCCESS_M = 0.10  # the 10 cm wrist-goal threshold WANDR reports


def hand_candidates(positions):
    """(..., T, 3, 3): the left hand, the right hand and their midpoint per frame."""
    left, right = positions[..., HAND_LEFT, :], positions[..., HAND_RIGHT, :]
    mid = (left + right) / 2
    if isinstance(positions, torch.Tensor):
        return torch.stack([left, right, mid], -2)
    return np.stack([left, right, mid], -2)


def hand_distances(positions: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """(B, T): the nearest hand candidate's distance to goal (B, 3) in every frame."""
    diff = hand_candidates(positions) - goal[:, None, None, :]
    return diff.square().sum(-1).clamp_min(1e-12).sqrt().amin(-1)


def soft_goal_loss(positions: torch.Tensor, goals_m: torch.Tensor, temperature: float) -> torch.Tensor:
    """Soft error (B,) in metres of reaching pick then place; goals_m (B, 6) pick then place.

    softmin_tau(x) = -tau log sum exp(-x / tau) is below the hard minimum by at most
    tau log T, and its gradient spreads over the frames close to the minimum.
    """
    d_pick = hand_distances(positions, goals_m[:, :3]) / temperature
    d_place = hand_distances(positions, goals_m[:, 3:]) / temperature
    best_pick_so_far = -torch.logcumsumexp(-d_pick, dim=1)
    return -temperature * torch.logsumexp(-(best_pick_so_far + d_place), dim=1)


def goal_errors(positions, pick, place) -> tuple[np.ndarray, np.ndarray]:
    """Hard pick and place errors (n,) in metres for positions (n, T, 25, 3), goals (n, 3)."""
    p = np.asarray(positions, np.float64)
    cand = hand_candidates(p)
    d_pick = np.linalg.norm(cand - np.asarray(pick, np.float64)[:, None, None, :], axis=-1).min(-1)
    d_place = np.linalg.norm(cand - np.asarray(place, np.float64)[:, None, None, :], axis=-1).min(-1)
    pick_frame = d_pick.argmin(1)
    after = np.arange(p.shape[1])[None, :] >= pick_frame[:, None]
    place_err = np.where(after, d_place, np.inf).min(1)
    return d_pick.min(1), place_err


def goal_summary(positions, pick, place, threshold: float = SUCCESS_M) -> dict:
    """Median errors in cm and success rates at `threshold` for pick, place and both."""
    e_pick, e_place = goal_errors(positions, pick, place)
    return {
        "goal_error_pick_cm": float(np.median(e_pick) * 100),
        "goal_error_place_cm": float(np.median(e_place) * 100),
        "goal_success_pick": float(np.mean(e_pick <= threshold)),
        "goal_success_place": float(np.mean(e_place <= threshold)),
        "goal_success_both": float(np.mean((e_pick <= threshold) & (e_place <= threshold))),
    }


__all__ = ["SUCCESS_M", "hand_candidates", "hand_distances", "soft_goal_loss", "goal_errors", "goal_summary"]
