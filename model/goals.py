"""Goal reaching during training: the quick metric for metrics.jsonl and the fast preset's
auxiliary loss, both on the evaluation's one definition (reach.model.measures.goal_errors).

The metric is measures.goal_summary of measures.goal_errors (and measures.strict_success),
flattened into metrics.jsonl's keys. The loss learns the strict criterion, the headline of
`reach evaluate`: a soft minimum over effectors e (left hand, right hand, their midpoint) and
frames t1 < t2 of e's pick distance at t1 plus e's place distance at t2, so it asks for one
effector to pick, then place, and is differentiable everywhere. Its hard counterpart,
hard_goal_loss, is measures.effector_goal_errors' best effector's pick + place, not a second
implementation of it.
"""

from __future__ import annotations

import numpy as np
import torch

from reach.model.measures import SUCCESS_M, effector_goal_errors, goal_errors, goal_summary, hand_points, strict_success


def hand_distances(positions: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """(B, T, 3): each effector's (skeleton.HANDS) distance to goal (B, 3) in every frame."""
    diff = hand_points(positions) - goal[:, None, None, :]
    return diff.square().sum(-1).clamp_min(1e-12).sqrt()


def soft_goal_loss(positions: torch.Tensor, goals_m: torch.Tensor, temperature: float) -> torch.Tensor:
    """Soft error (B,) in metres of one effector reaching pick then place; goals_m (B, 6) pick
    then place.

    softmin_tau(x) = -tau log sum exp(-x / tau) is below the hard minimum by at most
    tau log n (n terms), and its gradient spreads over the terms close to the minimum. For
    each effector the place at frame t2 pairs with that effector's soft best pick over frames
    before t2 (the evaluation's "place strictly after the pick"); the effectors then enter
    one soft minimum, so a pick with one hand and a place with the other earns nothing.
    """
    d_pick = hand_distances(positions, goals_m[:, :3]) / temperature    # (B, T, E)
    d_place = hand_distances(positions, goals_m[:, 3:]) / temperature
    best_pick_so_far = -torch.logcumsumexp(-d_pick, dim=1)
    pairs = best_pick_so_far[:, :-1] + d_place[:, 1:]                   # (B, T-1, E)
    return -temperature * torch.logsumexp(-pairs.flatten(1), dim=1)


def hard_goal_loss(positions, goals_m) -> np.ndarray:
    """(B,) metres: the best effector's pick error + place error by
    measures.effector_goal_errors, the value the soft loss approaches as its temperature goes
    to 0 (on motions whose closest pick is also the best one to place after). Positions
    (B, T, 25, 3), goals_m (B, 6), either tensors or arrays."""
    positions, goals_m = (np.asarray(x.detach().cpu() if isinstance(x, torch.Tensor) else x)
                          for x in (positions, goals_m))
    e_pick, e_place = effector_goal_errors(positions, goals_m[:, :3], goals_m[:, 3:])
    return (e_pick + e_place).min(axis=1)


def training_goal_metrics(positions, pick, place, threshold: float = SUCCESS_M) -> dict:
    """metrics.jsonl's goal keys: median errors in cm and success rates at `threshold`, the
    report's goal_error_cm, success_10cm and success_10cm_strict's "both" under flat names."""
    summary = goal_summary(goal_errors(positions, pick, place), threshold)
    errors, success = summary["goal_error_cm"], summary["success_10cm"]
    strict = strict_success(positions, pick, place, threshold)
    return {
        "goal_success_strict_both": strict["both"],
        "goal_error_pick_cm": errors["pick"],
        "goal_error_place_cm": errors["place"],
        "goal_success_pick": success["pick"],
        "goal_success_place": success["place"],
        "goal_success_both": success["both"],
    }


__all__ = ["hand_distances", "soft_goal_loss", "hard_goal_loss", "training_goal_metrics"]
