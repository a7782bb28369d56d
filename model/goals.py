"""Goal reaching during training: the quick metric for metrics.jsonl and the fast preset's
auxiliary loss, both on the evaluation's one definition (reach.model.measures.goal_errors).

The metric is measures.goal_summary of measures.goal_errors, flattened into metrics.jsonl's
keys. The loss is a soft version of the pair (pick error + place error): a soft minimum over
frames t1 < t2 of the pick distance at t1 plus the place distance at t2, so it asks for pick,
then place, and is differentiable everywhere. Its hard counterpart, hard_goal_loss, is
measures.goal_errors' pick + place, not a second implementation of it.
"""

from __future__ import annotations

import numpy as np
import torch

from .measures import SUCCESS_M, goal_errors, goal_summary, hand_points


def hand_distances(positions: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """(B, T): the nearest hand point's distance to goal (B, 3) in every frame."""
    diff = hand_points(positions) - goal[:, None, None, :]
    return diff.square().sum(-1).clamp_min(1e-12).sqrt().amin(-1)


def soft_goal_loss(positions: torch.Tensor, goals_m: torch.Tensor, temperature: float) -> torch.Tensor:
    """Soft error (B,) in metres of reaching pick then place; goals_m (B, 6) pick then place.

    softmin_tau(x) = -tau log sum exp(-x / tau) is below the hard minimum by at most
    tau log T, and its gradient spreads over the frames close to the minimum. The place at
    frame t2 pairs with the soft best pick over frames before t2, the evaluation's "place
    strictly after the pick".
    """
    d_pick = hand_distances(positions, goals_m[:, :3]) / temperature
    d_place = hand_distances(positions, goals_m[:, 3:]) / temperature
    best_pick_so_far = -torch.logcumsumexp(-d_pick, dim=1)
    return -temperature * torch.logsumexp(-(best_pick_so_far[:, :-1] + d_place[:, 1:]), dim=1)


def hard_goal_loss(positions, goals_m) -> np.ndarray:
    """(B,) metres: pick error + place error by measures.goal_errors, the value the soft loss
    approaches as its temperature goes to 0 (on motions whose closest pick is also the best
    one to place after). Positions (B, T, 25, 3), goals_m (B, 6), either tensors or arrays."""
    positions, goals_m = (np.asarray(x.detach().cpu() if isinstance(x, torch.Tensor) else x)
                          for x in (positions, goals_m))
    errors = goal_errors(positions, goals_m[:, :3], goals_m[:, 3:])
    return errors.pick + errors.place


def training_goal_metrics(positions, pick, place, threshold: float = SUCCESS_M) -> dict:
    """metrics.jsonl's goal keys: median errors in cm and success rates at `threshold`, the
    report's goal_error_cm and success_10cm under flat names."""
    summary = goal_summary(goal_errors(positions, pick, place), threshold)
    errors, success = summary["goal_error_cm"], summary["success_10cm"]
    return {
        "goal_error_pick_cm": errors["pick"],
        "goal_error_place_cm": errors["place"],
        "goal_success_pick": success["pick"],
        "goal_success_place": success["place"],
        "goal_success_both": success["both"],
    }


__all__ = ["hand_distances", "soft_goal_loss", "hard_goal_loss", "training_goal_metrics"]
