"""Where the simulated feet are and how they step: stances, step plans and foot tracks.

Shared by the actor (sim.py, which plans steps towards each goal) and the passer-by
(walker.py, who walks across the room).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reach.capture.sim.body import forward, leftward
from reach.capture.sim.params import Style
from reach.capture.sim.timeline import minimum_jerk, phase_of, smooth_bump


def wrap_angle(a):
    """An angle (rad) wrapped into [-pi, pi)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


def yaw_of(v_xz) -> float:
    """Yaw that faces along horizontal vector (x, z)."""
    return float(np.arctan2(-v_xz[0], -v_xz[1]))


def xz(v) -> np.ndarray:
    """The horizontal (x, z) part of 3D points."""
    return np.asarray(v)[..., [0, 2]]



@dataclass(frozen=True)
class Stance:
    """Where the feet are: Foot joints (left, right) on the floor, and their yaws."""

    feet: np.ndarray  # (2, 3)
    yaws: np.ndarray  # (2,)

    @property
    def yaw(self) -> float:
        return float(np.mean(self.yaws))

    @property
    def centre(self) -> np.ndarray:
        """The pelvis' neutral horizontal position over these feet."""
        return xz(self.feet).mean(0) - 0.02 * xz(forward(self.yaw))


def stance_at(centre_xz, yaw: float, half_width: float, toe_out: float, floor_foot_y: float) -> Stance:
    mid = np.asarray(centre_xz, float) + 0.02 * xz(forward(yaw))
    feet = np.array([[*(mid + side * half_width * xz(leftward(yaw)))] for side in (1.0, -1.0)])
    feet = np.column_stack([feet[:, 0], np.full(2, floor_foot_y), feet[:, 1]])
    return Stance(feet, np.array([yaw + toe_out, yaw - toe_out]))


@dataclass(frozen=True)
class Step:
    foot: int  # 0 left, 1 right
    to: np.ndarray  # (3,) Foot joint position
    yaw: float


MAX_STEP_M = 0.65


def plan_steps(stance: Stance, new_centre, yaw: float, direction, hands: str, style: Style):
    """Steps that carry the feet under the new pelvis position: none for a small shift
    (the pelvis moves over planted feet), one step of the leading foot into a staggered
    stance, or two steps, one foot after the other."""
    shift = float(np.linalg.norm(new_centre - stance.centre))
    if shift <= 0.07 and abs(wrap_angle(yaw - stance.yaw)) <= 0.4:
        return [], stance
    floor_foot_y = float(stance.feet[:, 1].mean())
    target = stance_at(new_centre, yaw, style.half_stance, style.toe_out, floor_foot_y)
    lateral = float(direction @ xz(leftward(stance.yaw)))
    if abs(lateral) > 0.35:
        lead = 0 if lateral > 0 else 1
    else:
        lead = 1 if hands == "right" else 0 if hands == "left" else int(shift * 1000) % 2
    trail = 1 - lead
    side = 1.0 if lead == 0 else -1.0
    mid = xz(target.feet).mean(0)
    lead_to = 2 * mid - xz(stance.feet[trail])
    separation = side * float((lead_to - xz(stance.feet[trail])) @ xz(leftward(yaw)))
    single = (np.linalg.norm(lead_to - xz(stance.feet[lead])) <= 0.55 and separation >= 0.12
              and abs(wrap_angle(yaw - stance.yaw)) <= 0.6)
    if single:
        to = np.array([lead_to[0], floor_foot_y, lead_to[1]])
        feet = stance.feet.copy()
        feet[lead] = to
        yaws = stance.yaws.copy()
        yaws[lead] = target.yaws[lead]
        return [Step(lead, to, float(target.yaws[lead]))], Stance(feet, yaws)
    # Two steps, or more pairs for long moves: no single step longer than MAX_STEP_M.
    travel = np.linalg.norm(target.feet - stance.feet, axis=1).max()
    pairs = max(1, int(np.ceil(travel / MAX_STEP_M)))
    steps = []
    for k in range(1, pairs + 1):
        f = k / pairs
        for foot in (lead, trail):
            to = stance.feet[foot] + f * (target.feet[foot] - stance.feet[foot])
            steps.append(Step(foot, to, float(stance.yaws[foot] + f * (target.yaws[foot] - stance.yaws[foot]))))
    return steps, target


def steps_home(stance: Stance, home: Stance) -> list[Step]:
    """Steps that bring each foot that has moved back to its home spot, the furthest first."""
    moved = [i for i in (0, 1) if np.linalg.norm(stance.feet[i] - home.feet[i]) > 0.03
             or abs(stance.yaws[i] - home.yaws[i]) > 0.1]
    moved.sort(key=lambda i: -np.linalg.norm(stance.feet[i] - home.feet[i]))
    return [Step(i, home.feet[i], float(home.yaws[i])) for i in moved]


def feet_tracks(t, home: Stance, phases: list[list[Step]], times, lift: float):
    """Each foot planted, or swinging along a minimum-jerk path to its next spot with the
    heel leaving the floor first and the foot landing heel first."""
    feet = [np.broadcast_to(home.feet[i], (len(t), 3)).copy() for i in (0, 1)]
    yaws = [np.full(len(t), home.yaws[i]) for i in (0, 1)]
    heels = [np.zeros(len(t)) for _ in (0, 1)]
    current = home.feet.copy()
    current_yaw = home.yaws.copy()
    for steps, spans in zip(phases, times):
        for step, (a, b) in zip(steps, spans):
            i = step.foot
            u = phase_of(t, a, b)
            s = minimum_jerk(u)[:, None]
            after = (t >= a)
            moved = current[i] + (step.to - current[i]) * s
            moved[:, 1] += lift * smooth_bump(u)
            feet[i] = np.where(after[:, None], moved, feet[i])
            yaws[i] = np.where(after, current_yaw[i] + (step.yaw - current_yaw[i]) * s[:, 0], yaws[i])
            swing = (u > 0) & (u < 1)
            heels[i] = heels[i] + np.where(swing, 0.35 * np.sin(2 * np.pi * u), 0.0)
            current[i], current_yaw[i] = step.to, step.yaw
    return feet, yaws, heels

