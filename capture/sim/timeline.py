"""When things happen in a simulated take: time profiles and the take's timeline.

The time profiles shape every movement (the hand's path, the body's turn, each step); the
timeline places the take's events (gaze shifts, reach, grasp, carry, release, return, steps)
in time, drawing their spacing from SimParams.timeline.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from reach.capture.sim.params import Style, TimelineParams
from reach.core.skeleton import KINECT_FPS

MIN_FRAMES, MAX_FRAMES = 62, 195


# --- time profiles ------------------------------------------------------------------------

def minimum_jerk(tau) -> np.ndarray:
    """Flash and Hogan's minimum-jerk position profile on [0, 1]: 10t^3 - 15t^4 + 6t^5."""
    tau = np.clip(tau, 0.0, 1.0)
    return tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)


def smooth_bump(tau) -> np.ndarray:
    """0 at both ends with zero velocity and acceleration there, 1 at the middle: a
    displacement that curves a minimum-jerk path through a via region without stopping."""
    tau = np.clip(tau, 0.0, 1.0)
    return 64.0 * tau ** 3 * (1 - tau) ** 3


def phase_of(t, t0, t1):
    """How far time t is through the span t0..t1, as a fraction (not clipped)."""
    return (t - t0) / max(t1 - t0, 1e-6)


def transitions(t: np.ndarray, initial, moves: list[tuple[float, float, object]]) -> np.ndarray:
    """A value over time that starts at `initial` and moves to each (t0, t1, value) along a
    minimum-jerk profile. Moves superpose, so they may overlap."""
    initial = np.asarray(initial, float)
    out = np.broadcast_to(initial, t.shape + initial.shape).astype(float).copy()
    prev = initial
    for t0, t1, value in moves:
        value = np.asarray(value, float)
        s = minimum_jerk(phase_of(t, t0, t1))
        out += s.reshape(s.shape + (1,) * initial.ndim) * (value - prev)
        prev = value
    return out


# --- the timeline of one take ---------------------------------------------------------------

@dataclass
class Timeline:
    """Times (s from the take's start) of a take's events; spans are (start, end)."""

    onset: float  # the gaze starts to move
    reach: tuple[float, float]  # the hand moves to the pick goal
    grasp: float  # the hand has closed
    carry: tuple[float, float]  # the hand carries to the place goal
    release: float  # the hand has opened
    back: tuple[float, float]  # the hand returns to rest
    settle: float  # the whole body is at rest again
    end: float  # the take ends
    gaze: list[tuple[float, float]]  # to the pick goal, the place goal, back to rest
    body: list[tuple[float, float]]  # the body's posture changes, one per hand move
    steps: list[list[tuple[float, float]]]  # per hand move, per step: (start, end)


def schedule_steps(rng, start: float, n: int, style: Style, ranges: TimelineParams) -> list[tuple[float, float]]:
    """`n` steps one after the other from `start`, each about Style.step_time long."""
    out, t = [], start
    for _ in range(n):
        d = style.step_time * rng.uniform(*ranges.step_time_jitter)
        out.append((t, t + d))
        t += d + rng.uniform(*ranges.between_steps)
    return out


def _scaled(value, f: float):
    if isinstance(value, (list, tuple)):
        return type(value)(_scaled(v, f) for v in value)
    return value * f


def hand_path_length(a, b) -> float:
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)))


def plan_timeline(rng, ranges: TimelineParams, style: Style, rest_hand, pick, place,
                  n_steps: tuple[int, int, int]) -> Timeline:
    """The timeline of a take whose hand goes from `rest_hand` to `pick`, to `place` and back,
    with n_steps steps on the way to each goal and on the way home. Hand moves last longer
    for longer paths (and for slower actors), and at least as long as the steps under them."""
    sp = style.speed
    onset = rng.uniform(*ranges.onset)
    reach0 = onset + rng.uniform(*ranges.gaze_lead)

    def duration(a, b, steps_needed, start):
        base = sp * np.clip(0.4 + 0.34 * hand_path_length(a, b), 0.5, 1.1)
        first = max(start + rng.uniform(*ranges.first_step_offset), onset + 0.1)
        steps = schedule_steps(rng, first, steps_needed, style, ranges)
        if steps:
            base = max(base, steps[-1][1] - start + rng.uniform(*ranges.after_last_step))
        return base, steps

    d1, s1 = duration(rest_hand, pick, n_steps[0], reach0)
    arrive1 = reach0 + d1
    grasp = arrive1 + rng.uniform(*ranges.grasp_delay)
    carry0 = arrive1 + rng.uniform(*ranges.pick_dwell)
    d2, s2 = duration(pick, place, n_steps[1], carry0)
    arrive2 = carry0 + d2
    release = arrive2 + rng.uniform(*ranges.release_delay)
    back0 = arrive2 + rng.uniform(*ranges.place_dwell)
    d3 = sp * np.clip(0.42 + 0.32 * hand_path_length(place, rest_hand), 0.5, 1.05)
    s3 = schedule_steps(rng, back0 + rng.uniform(*ranges.back_step_offset), n_steps[2], style, ranges)
    back1 = back0 + d3
    body_end = back1 + rng.uniform(*ranges.body_settle)
    settle = max([body_end] + [e for _, e in s3])
    gaze = [
        (onset, onset + rng.uniform(*ranges.gaze_to_pick)),
        (carry0 - rng.uniform(*ranges.gaze_to_place_lead), carry0 + rng.uniform(*ranges.gaze_to_place)),
        (back0 - rng.uniform(*ranges.gaze_home_lead), back0 + rng.uniform(*ranges.gaze_home)),
    ]
    # The body moves more slowly than the hand: it starts to bend and turn with the hand
    # or during the dwell, and settles about when the hand closes or opens (the hand is
    # held on its target meanwhile).
    body = [
        (reach0 - rng.uniform(*ranges.body_to_pick_lead), grasp + rng.uniform(*ranges.body_end_jitter)),
        (carry0 - rng.uniform(*ranges.body_to_place_lead), release + rng.uniform(*ranges.body_end_jitter)),
        (back0 - rng.uniform(*ranges.body_home_lead), body_end),
    ]
    end = max(settle + rng.uniform(*ranges.end_after_settle), MIN_FRAMES / KINECT_FPS)
    timeline = Timeline(onset, (reach0, arrive1), grasp, (carry0, arrive2), release, (back0, back1),
                        settle, end, gaze, body, [s1, s2, s3])
    # Keep takes in the 60-200 frame range the rest of the pipeline expects: a take with
    # many steps is played a little faster rather than cut before the actor settles.
    if end * KINECT_FPS > MAX_FRAMES:
        f = MAX_FRAMES / (end * KINECT_FPS)
        timeline = Timeline(*(_scaled(getattr(timeline, x.name), f) for x in fields(timeline)))
    return timeline
