"""The simulated actor's random settings in one place: every range the simulator draws from.

Each (low, high) pair is the range of one `rng.uniform` draw; the simulator draws them in a
fixed order, so a seed gives the same takes for the same SimParams. The defaults are the values
the simulator has always used (tests/capture/test_sim.py checks the takes they give against the real
Kinect figures); `SimSource(params=...)` changes them and `take_metadata` records them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

Range = tuple[float, float]


@dataclass(frozen=True)
class ActorParams:
    """What stays fixed over a session, drawn once from the seed."""

    spot_dx_m: Range = (-0.1, 0.1)  # rest spot, off protocol.STAND_SPOT across
    spot_dz_m: Range = (-0.15, 0.15)  # and in depth
    tilt_sd_deg: float = 0.5  # sensor pitch and roll: normal, this spread ...
    tilt_limit_deg: float = 1.0  # ... clipped to this, roll then halved
    right_handed_probability: float = 0.88
    tracking_id_offset: tuple[int, int] = (1000, 40000)  # above sim.TRACKING_ID_BASE
    cadence: Range = (0.9, 1.1)  # session-wide speed factor


@dataclass(frozen=True)
class StyleParams:
    """How the actor moves in one take: the ranges of the Style fields of the same names."""

    speed: Range = (0.78, 1.08)  # times the actor's cadence
    turn: Range = (0.55, 0.85)
    w_step: Range = (1.5, 4.0)
    w_flex: Range = (0.25, 1.0)
    w_knee: Range = (3.0, 10.0)
    half_stance: Range = (0.08, 0.13)
    toe_out: Range = (0.05, 0.2)
    elbow_out: Range = (0.3, 0.8)
    pronation: Range = (-0.3, 0.5)
    wrist_flex: Range = (0.0, 0.25)
    step_time: Range = (0.38, 0.52)
    step_lift: Range = (0.04, 0.09)


@dataclass(frozen=True)
class TimelineParams:
    """When things happen in a take (seconds; see sim_timeline.plan_timeline)."""

    onset: Range = (0.18, 0.4)  # rest before the gaze moves
    gaze_lead: Range = (0.12, 0.3)  # the head leads the hand and the body
    first_step_offset: Range = (-0.12, 0.03)  # first step relative to the hand's start
    after_last_step: Range = (0.03, 0.12)  # the hand arrives this long after the last step
    grasp_delay: Range = (0.03, 0.1)  # hand arrives -> hand closed
    pick_dwell: Range = (0.17, 0.38)  # hand arrives at the pick goal -> carry starts
    release_delay: Range = (0.03, 0.1)
    place_dwell: Range = (0.17, 0.33)
    back_step_offset: Range = (-0.05, 0.1)  # steps home relative to the hand's return
    body_settle: Range = (0.1, 0.3)  # the body settles after the hand is home
    gaze_to_pick: Range = (0.35, 0.55)  # duration of each gaze shift, and how far it leads
    gaze_to_place_lead: Range = (0.05, 0.25)
    gaze_to_place: Range = (0.25, 0.4)
    gaze_home_lead: Range = (0.0, 0.2)
    gaze_home: Range = (0.4, 0.6)
    body_to_pick_lead: Range = (0.0, 0.1)  # the body starts with the hand or a little before
    body_to_place_lead: Range = (0.0, 0.12)
    body_home_lead: Range = (0.0, 0.1)
    body_end_jitter: Range = (-0.03, 0.03)  # the body settles about when the hand closes/opens
    end_after_settle: Range = (0.13, 0.3)
    step_time_jitter: Range = (0.9, 1.1)  # times Style.step_time
    between_steps: Range = (0.02, 0.08)


@dataclass(frozen=True)
class SimParams:
    actor: ActorParams = field(default_factory=ActorParams)
    style: StyleParams = field(default_factory=StyleParams)
    timeline: TimelineParams = field(default_factory=TimelineParams)

    def as_dict(self) -> dict:
        """Plain JSON-ready values, for a take's metadata."""
        return asdict(self)


@dataclass(frozen=True)
class Style:
    """How this actor moves in this take."""

    speed: float  # duration multiplier (> 1 slower)
    turn: float  # share of a goal's bearing the body turns towards
    w_step: float  # reluctance to step
    w_flex: float  # reluctance to bend the trunk (a stooper has a low value)
    w_knee: float  # reluctance to bend the knees (a squatter has a low value)
    half_stance: float
    toe_out: float
    elbow_out: float
    pronation: float
    wrist_flex: float
    step_time: float  # seconds per step
    step_lift: float  # metres the foot clears the floor mid-swing


def draw_style(rng: np.random.Generator, cadence: float, ranges: StyleParams) -> Style:
    """One take's Style, each field drawn from its range in `ranges` (in field order)."""
    return Style(
        speed=cadence * rng.uniform(*ranges.speed), turn=rng.uniform(*ranges.turn),
        w_step=rng.uniform(*ranges.w_step), w_flex=rng.uniform(*ranges.w_flex),
        w_knee=rng.uniform(*ranges.w_knee), half_stance=rng.uniform(*ranges.half_stance),
        toe_out=rng.uniform(*ranges.toe_out), elbow_out=rng.uniform(*ranges.elbow_out),
        pronation=rng.uniform(*ranges.pronation), wrist_flex=rng.uniform(*ranges.wrist_flex),
        step_time=rng.uniform(*ranges.step_time), step_lift=rng.uniform(*ranges.step_lift),
    )
