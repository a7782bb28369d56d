"""Baselines that learn nothing, measured like the model so that its figures mean something.

Each answers `sample(pick (n, 3), place (n, 3), n, seed) -> (n, T, 25, 3)` from the training
split alone, as a model does:

- lookup: the training take whose goal pair (pick, place; 6-d, metres) is nearest;
- knn: a seeded random pick among the k training takes with the nearest goal pairs;
- shift: the nearest take with every joint offset, blending over time from the pick offset
  (the asked pick minus the take's own pick goal) at its pick frame to the place offset at its
  place frame, so that its hands meet both goals while nothing else is learned (the feet slide
  with the offset).

A model that does no better than these has memorised, not learned.
"""

from __future__ import annotations

import numpy as np

from reach.model.evaluation.data import Split
from reach.model.measures import nearest_goal_groups

KNN_K = 5


class _Retrieval:
    def __init__(self, train: Split, fps: float):
        self.train, self.fps, self.frames = train, float(fps), int(train.positions.shape[1])

    def _goals(self, pick, place, n) -> np.ndarray:
        return np.concatenate([np.broadcast_to(pick, (n, 3)), np.broadcast_to(place, (n, 3))], axis=1)


class LookupBaseline(_Retrieval):
    """The nearest-goal training take, whatever the seed."""

    def sample(self, pick, place, n, seed):
        idx = nearest_goal_groups(self._goals(pick, place, n), self.train.goals, 1)[:, 0]
        return self.train.positions[idx].copy()


class KnnBaseline(_Retrieval):
    """A random one of the k nearest-goal training takes (seeded)."""

    def __init__(self, train: Split, fps: float, k: int = KNN_K):
        super().__init__(train, fps)
        self.k = min(k, len(train))

    def sample(self, pick, place, n, seed):
        groups = nearest_goal_groups(self._goals(pick, place, n), self.train.goals, self.k)
        pick_one = np.random.default_rng(seed).integers(0, self.k, n)
        return self.train.positions[groups[np.arange(n), pick_one]].copy()


class ShiftBaseline(_Retrieval):
    """The nearest take, offset so that it reaches the asked goals (retrieve-and-shift)."""

    def sample(self, pick, place, n, seed):
        goals = self._goals(pick, place, n)
        idx = nearest_goal_groups(goals, self.train.goals, 1)[:, 0]
        t = np.arange(self.frames)[None, :]
        start = self.train.pick_frame[idx][:, None]
        end = np.maximum(self.train.place_frame[idx], self.train.pick_frame[idx] + 1)[:, None]
        w = np.clip((t - start) / (end - start), 0, 1)
        w = w * w * (3 - 2 * w)  # smoothstep: the blend itself adds no kink
        d_pick = goals[:, :3] - self.train.pick[idx]
        d_place = goals[:, 3:] - self.train.place[idx]
        offset = (1 - w)[..., None] * d_pick[:, None] + w[..., None] * d_place[:, None]  # (n, T, 3)
        return self.train.positions[idx] + offset[:, :, None, :]


def baselines(train: Split, fps: float) -> dict:
    """The three baselines by report key."""
    return {"lookup": LookupBaseline(train, fps), "knn": KnnBaseline(train, fps), "shift": ShiftBaseline(train, fps)}


__all__ = ["LookupBaseline", "KnnBaseline", "ShiftBaseline", "baselines", "KNN_K"]
