"""Sampling from a trained model file: the Python API behind `reach sample`.

    from reach.model.generate import load_model
    m = load_model("RUN/model.pt")
    motions = m.sample(pick=[0.3, -0.4, -0.4], place=[-0.2, 0.5, -0.5], n=8, seed=0)
    motions.shape  # (8, m.frames, 25, 3): metres, body frame, root at the origin at frame 0

Needs only the model file: the dataset's shape, reference pose, whitening statistics and goal
range travel inside it. Sample i of a seed is the same whatever n is, so
m.sample(..., n=8, seed=0)[:4] equals m.sample(..., n=4, seed=0).

Goals must be finite and within reach/checks.MAX_POSITION_M of the root, and a model file
must hold finite numbers and a plausible clock (checked on load): a NaN goal or weight would
otherwise come out as all-NaN motions written with success.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from reach.core.checks import MAX_MEAN_DURATION_S, finite_number
from reach.core.errors import GoalError, InputFormatError
from reach.core.goals import Goals
from reach.model import checkpoint as ckpt
from reach.model.measures import strict_goal_score
from reach.model.networks import REPRESENTATIONS, Generator, MotionSpace

SAMPLE_BATCH = 512  # motions per forward pass: its activations stay in cache (measured: 4096 runs slower)


class ReachModel:
    """A generator with the dataset quantities it was trained with."""

    def __init__(self, payload: dict, device="cpu", source: str = "model"):
        self.payload = payload
        self.device = torch.device(device)
        self.frames = int(payload["frames"])
        self.mean_duration_s = finite_number(payload["mean_duration_s"], "mean_duration_s", low=0.0, low_open=True,
                                             high=MAX_MEAN_DURATION_S, where=source)
        self.fps = finite_number(payload["fps"], "fps", low=0.0, low_open=True, where=source)
        self.latent_dim = int(payload["latent_dim"])
        self.ablation = str(payload["ablation"])
        self.latent_distribution = payload["latent"]["distribution"]
        self.latent_mean = finite_number(payload["latent"]["mean"], "latent.mean", where=source)
        self.latent_std = finite_number(payload["latent"]["std"], "latent.std", low=0.0, low_open=True, where=source)
        self.joint_names = list(payload["skeleton"]["joint_names"])
        self.parents = list(payload["skeleton"]["parents"])
        self.bone_lengths = payload["bone_lengths"].numpy().astype(np.float64)
        self.reference_rotations = payload["reference_rotations"].numpy().astype(np.float64)
        self.goal_min = payload["goal_min"].numpy().astype(np.float64)
        self.goal_max = payload["goal_max"].numpy().astype(np.float64)
        n = payload["normalisation"]
        space = MotionSpace(REPRESENTATIONS[self.ablation], payload["bone_lengths"], payload["reference_rotations"],
                            n["relative"]["mean"], n["relative"]["std"], n["positions"]["mean"],
                            n["positions"]["std"], payload["goal_min"], payload["goal_max"])
        level_convs = payload["level_convs"]
        if level_convs not in (1, 2):
            raise InputFormatError(source, "level_convs", f"{level_convs!r}; this reach builds 1 or 2")
        self.generator = Generator(self.frames, space, self.latent_dim, coord=self.ablation != "no-coord",
                                   goals_every_level=bool(payload["goals_every_level"]),
                                   level_convs=int(level_convs))
        try:
            self.generator.load_state_dict(payload["generator"])
        except RuntimeError as exc:
            detail = next((ln.strip() for ln in str(exc).splitlines()[1:] if ln.strip()), str(exc))
            raise InputFormatError(source, "generator", f"weights do not fit this reach's network "
                                                        f"(made by another version?): {detail}") from None
        self.generator.to(self.device).eval()
        # A loaded model's weights stay fixed: what sampling multiplies by is made once.
        self._prepared = self.generator.prepare_sampling()

    # --- latent codes --------------------------------------------------------------------
    def latents(self, n: int, seed: int) -> torch.Tensor:
        """n latent codes for a seed; code i does not depend on n.

        NumPy's generator draws element after element, so a longer draw extends a shorter one;
        torch.randn fills blocks of 16 and treats a ragged tail differently.
        """
        rng = np.random.default_rng(int(seed))
        if self.latent_distribution == "uniform":
            z = rng.uniform(-1.0, 1.0, (n, self.latent_dim))
        else:
            z = rng.standard_normal((n, self.latent_dim)) * self.latent_std + self.latent_mean
        return torch.from_numpy(z.astype(np.float32))

    # --- goals ---------------------------------------------------------------------------
    def goals(self, pick, place, n: int) -> np.ndarray:
        """(n, 6) goals in metres from (3,) or (n, 3) pick and place (body frame)."""
        return self.body_goals(pick, place, n).as_array()

    def body_goals(self, pick, place, n: int) -> Goals:
        """n body-frame goal pairs from (3,) or (n, 3) pick and place."""
        out = []
        for name, g in (("pick", pick), ("place", place)):
            a = np.asarray(g, dtype=np.float64)
            if a.shape == (3,):
                a = np.repeat(a[None], n, 0)
            if a.shape != (n, 3):
                raise GoalError(f"{name} must have shape (3,) or ({n}, 3), got {a.shape}")
            out.append(a)
        return Goals.from_array(check_goals(np.concatenate(out, 1)), "body")

    def out_of_range(self, goals: np.ndarray, margin: float = 0.0) -> list[str]:
        """One message per goal coordinate outside the training range (with the range)."""
        goals = np.atleast_2d(goals)
        messages = []
        for c, name in enumerate(("pick x", "pick y", "pick z", "place x", "place y", "place z")):
            lo, hi = self.goal_min[c] - margin, self.goal_max[c] + margin
            bad = (goals[:, c] < lo) | (goals[:, c] > hi)
            if bad.any():
                worst = goals[bad, c][np.argmax(np.abs(goals[bad, c] - (lo + hi) / 2))]
                messages.append(f"{name} {worst:+.3f} m is outside the training range "
                                f"[{self.goal_min[c]:+.3f}, {self.goal_max[c]:+.3f}] m"
                                + (f" ({int(bad.sum())} goal pairs)" if len(goals) > 1 else ""))
        return messages

    # --- generation ----------------------------------------------------------------------
    def generate(self, z: torch.Tensor, goals_m: np.ndarray, batch_size: int = SAMPLE_BATCH) -> np.ndarray:
        """Positions (n, frames, 25, 3) float32 for latent codes (n, latent) and goals (n, 6) m."""
        n = z.shape[0]
        goals = torch.as_tensor(check_goals(goals_m).astype(np.float32), device=self.device)
        out = np.empty((n, self.frames, len(self.joint_names), 3), np.float32)
        space = self.generator.space
        with torch.inference_mode():
            for s in range(0, n, batch_size):
                zz = z[s:s + batch_size].to(self.device)
                scaled = space.scale_goals(goals[s:s + batch_size])
                out[s:s + batch_size] = self.generator.sample(zz, scaled, self._prepared).cpu().numpy()
        return out

    def sample(self, pick, place, n: int = 8, seed: int = 0, candidates: int = 1) -> np.ndarray:
        """n motions (n, frames, 25, 3) in metres for one goal pair or n pairs ((n, 3) each).

        candidates > 1: goal-checked sampling. Motion i is the best of `candidates` draws (codes
        i * candidates ... i * candidates + candidates - 1 of the seed) by the strict goal rule
        (select_by_goals); it uses nothing but the goals asked for. candidates = 1 is the
        plain generator, sample i being code i.
        """
        if n < 1:
            raise GoalError("n must be at least 1")
        if candidates < 1:
            raise GoalError("candidates must be at least 1")
        return self.sample_goals(self.body_goals(pick, place, n), seed, candidates)

    def sample_goals(self, goals: Goals, seed: int = 0, candidates: int = 1) -> np.ndarray:
        """One motion (len(goals), frames, 25, 3) per goal pair, as sample() describes; the
        goals must be in the body frame (camera-space goals are refused, not read as body ones)."""
        goals.require("body", "the model's goals")
        if not len(goals):
            raise GoalError("n must be at least 1")
        if candidates < 1:
            raise GoalError("candidates must be at least 1")
        n = len(goals)
        if candidates == 1:
            return self.generate(self.latents(n, seed), goals.as_array())
        drawn = self.generate(self.latents(n * candidates, seed), goals.repeat(candidates).as_array())
        drawn = drawn.reshape(n, candidates, *drawn.shape[1:])
        return drawn[np.arange(n), select_by_goals(drawn, goals.pick, goals.place)]

    def interpolate(self, pick, place, seed_a: int = 0, seed_b: int = 1, n: int = 8) -> np.ndarray:
        """n motions walking the latent space from seed_a's first code to seed_b's.

        Spherical interpolation (White 2016, "Sampling Generative Networks"): a linear path
        between two Gaussian codes passes through norms the training never drew.
        """
        if n < 2:
            raise GoalError("interpolation needs n of at least 2")
        a, b = self.latents(1, seed_a)[0].double(), self.latents(1, seed_b)[0].double()
        t = torch.linspace(0, 1, n, dtype=torch.float64)[:, None]
        omega = torch.arccos(torch.clamp(torch.dot(a / a.norm(), b / b.norm()), -1, 1))
        if omega < 1e-6:
            z = (1 - t) * a + t * b
        else:
            z = (torch.sin((1 - t) * omega) * a + torch.sin(t * omega) * b) / torch.sin(omega)
        return self.generate(z.float(), self.goals(pick, place, n))


def select_by_goals(drawn, pick, place) -> np.ndarray:
    """(n,) index of the candidate with the smallest measures.strict_goal_score among drawn
    (n, C, T, 25, 3), candidate c of motion i meant for pick[i] and place[i]; ties go to the
    earlier candidate."""

    n, c = drawn.shape[:2]
    flat = drawn.reshape(n * c, *drawn.shape[2:])
    score = strict_goal_score(flat, np.repeat(pick, c, 0), np.repeat(place, c, 0))
    return score.reshape(n, c).argmin(axis=1)


def check_goals(goals_m) -> np.ndarray:
    """(n, 6) goals in metres as float64, or GoalError when a coordinate is not finite or lies
    beyond MAX_POSITION_M (naming the goal pair and the coordinate): Goals' own check."""
    return Goals.from_array(goals_m, "body").as_array()


def load_model(path, device="cpu") -> ReachModel:
    """A model file (RUN/model.pt, or the run folder holding it) ready to sample."""
    path = Path(path)
    if path.is_dir():
        path = path / "model.pt"
    payload = ckpt.load(path, ckpt.MODEL_FORMAT)
    return ReachModel(payload, device=device, source=str(path))


__all__ = ["ReachModel", "load_model", "check_goals", "SAMPLE_BATCH"]
