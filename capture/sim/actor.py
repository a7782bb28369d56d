"""The simulated actor (`--source sim`): reach-and-place takes with known truth.

No public captures of reach-and-place exist, so this stands in for a person in front of a
Kinect v2. One `SimSource` is one actor for one session: body height and proportions, rest
spot, handedness, the sensor's tilt and the actor's tracking id come from `seed`; each take
is deterministic in (seed, plan.index).

A take: rest facing the sensor; the gaze turns to the pick goal; the hand follows a
minimum-jerk path (Flash and Hogan 1985) to it while the trunk bends, the knees flex, the
shoulders turn and the feet step (one at a time) as the goal requires; a short grasp; a
carry to the place goal, stepping again if needed; release; return to rest. Whole-body
postures for each goal come from a small search over stepping distance, trunk flexion and
knee flexion (`solve_reach`); arms and legs from analytic IK (body.py). The sensor's
view (noise.py) is laid over the noise-free motion, which is kept as the take's truth.

The parts live beside this file: the random settings (params.py: SimParams, every range
the simulator draws from), when things happen (timeline.py), where the feet are and how
they step (stance.py), and the passer-by walking behind the actor (walker.py).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from reach.capture.colour import nominal_kinect2_camera
from reach.capture.protocol import FLOOR_Y, SENSOR_HEIGHT_M, STAND_SPOT, WORKSPACE
from reach.capture.sim.body import (
    UP,
    BodyDims,
    Pose,
    draw_body,
    forward,
    forward_kinematics,
    hang_target,
    leftward,
    shoulder,
    trunk,
    unit,
)
from reach.capture.sim.camera import TakeRenderer, grip_offset, object_track
from reach.capture.sim.noise import KinectNoise, dropped_frames, frame_times, sensor_view
from reach.capture.sim.params import ActorParams, SimParams, Style, draw_style
from reach.capture.sim.stance import (
    Stance,
    Step,
    feet_tracks,
    plan_steps,
    stance_at,
    steps_home,
    wrap_angle,
    xz,
    yaw_of,
)
from reach.capture.sim.timeline import Timeline, minimum_jerk, phase_of, plan_timeline, smooth_bump, transitions
from reach.capture.sim.walker import passer_bodies
from reach.core.box import ObjectDescription, held_box_in_frame
from reach.core.camera import CameraModel
from reach.core.errors import GoalError
from reach.core.frames import TICKS_PER_SECOND, Body, ColourImage, SensorFrame, TakePlan
from reach.core.skeleton import (
    HAND_CLOSED,
    HAND_LEFT,
    HAND_OPEN,
    HAND_RIGHT,
    HANDS,
    JOINT,
    KINECT_FPS,
    N_JOINTS,
    TRACKED,
)

# Kinect v2 tracking ids seen in real files sit just above 2**56 (e.g. 72057594037931101).
TRACKING_ID_BASE = 72_057_594_037_927_936
_SIDES = {"left": 1.0, "right": -1.0}
# Colour on: drawn goals keep the held box this far (m) inside the colour frame on every side
# (the grasp lands up to 2.5 cm off the goal per axis, the grip slips about a centimetre), and
# a pair is drawn again up to this many times to find one in view.
COLOUR_VIEW_PAD_M = 0.04
COLOUR_VIEW_TRIES = 200


@dataclass
class SimulatedTake:
    frames: list[SensorFrame]  # what the sensor reports, noise and glitches included
    truth: dict


# --- the whole-body reach solver ------------------------------------------------------------

@dataclass
class Posture:
    """A whole-body posture that reaches a goal, and the steps that lead to it."""

    root_xz: np.ndarray
    knee_drop: float
    heel: float
    rise: float  # pelvis lift from standing on the toes
    yaw: float
    twist: float
    flex: float
    lean: float
    stance: Stance
    steps: list[Step]
    targets: dict  # side -> hand target (3,)
    goal: np.ndarray  # the grasp point: the carrying hand, or the midpoint of both
    object_yaw: float
    shortfall: float  # metres the planned reach falls short of a target (0: reachable)


def _heel_for_rise(d: BodyDims, rise: float) -> float:
    s = np.clip(np.sin(d.foot_angle) + rise / d.foot, -1.0, 0.98)
    return float(np.arcsin(s) - d.foot_angle)


# The posture grid: pelvis travel towards the goal (m), trunk flexion (rad), knee drop (m;
# negative: rising onto the toes). Searched coarse, then refined around the best.
SHIFT_RANGE, SHIFT_STEP = (-0.3, 1.5), 0.1
FLEX_RANGE, FLEX_STEP = (-0.1, 1.45), 0.155
DROP_RANGE, DROP_STEP = (-0.035, 0.42), 0.057


def _grid(lo, hi, step):
    return np.linspace(lo, hi, int(round((hi - lo) / step)) + 1)


def solve_reach(d: BodyDims, goal: np.ndarray, hands: str, half_width: float, stance: Stance,
                style: Style, floor_y: float, neutral_yaw: float | None = None) -> Posture:
    """The posture (and steps) with which this actor reaches `goal` from `stance`.

    A grid search over how far the pelvis travels towards the goal, trunk flexion and knee
    flexion (or rising on the toes), scored by reach (a hard constraint with the elbow a
    little bent), effort in the actor's style, and clearance of the feet for low goals. The
    body turns towards the goal's bearing, the shoulders taking part of the turn, and leans
    sideways into low goals off to one side."""
    c = stance.centre
    vec = xz(goal) - c
    dist = float(np.linalg.norm(vec))
    direction = vec / dist if dist > 1e-6 else xz(forward(stance.yaw))
    # The bearing is taken from the actor's neutral facing (towards the sensor), so a body
    # already turned for one goal turns back as far as the next goal needs.
    neutral = stance.yaw if neutral_yaw is None else neutral_yaw
    bearing = float(wrap_angle(yaw_of(vec) - neutral)) if dist > 1e-6 else 0.0
    # Reaching across the body turns it further, a goal on the hand's own side less; the
    # body faces what both hands hold, and faces low goals, where bending sideways is hard.
    height = goal[1] - floor_y
    low = float(np.clip((0.30 * d.height - height) / 0.2, 0.0, 1.0))
    handed = 0.0 if hands == "both" else _SIDES[hands] * np.sign(bearing)
    turn_share = style.turn * (1.0 - 0.4 * handed if handed < 0 else 1.0 - 0.15 * handed)
    if hands == "both":
        turn_share = max(turn_share, 0.9)
    turn_share = min(1.0, turn_share + 0.3 * low)
    turn = float(np.clip(turn_share * bearing * min(1.0, dist / 0.35), -1.5, 1.5))
    body_yaw = neutral + turn
    twist = float(np.clip(0.55 * turn, -0.6, 0.6))
    pelvis_yaw = body_yaw - twist
    fwd = xz(forward(pelvis_yaw))
    targets = _hand_targets(goal, hands, half_width, leftward(body_yaw))
    side_offset = float(np.clip((xz(goal) - c) @ xz(leftward(body_yaw)) / 0.6, -1.0, 1.0))
    comfort = 0.94 * d.arm + d.wrist_hand
    limit = 0.9995 * d.arm + d.wrist_hand
    lateral = abs(float((xz(goal) - c) @ xz(leftward(pelvis_yaw))))

    def evaluate(S, F, D):
        n = len(S)
        knee, rise = np.maximum(D, 0.0), np.maximum(-D, 0.0)
        # Balance: the hips move back as the trunk bends forward and as the knees bend.
        back = 0.22 * d.trunk * np.sin(np.maximum(F, 0)) + 0.3 * knee
        root_xz = c + S[:, None] * direction - back[:, None] * fwd
        y = floor_y + d.stand_pelvis_height - knee + rise
        root = np.column_stack([root_xz[:, 0], y, root_xz[:, 1]])
        lean = 0.3 * side_offset * np.sin(np.maximum(F, 0))
        tr = trunk(d, root, np.full(n, pelvis_yaw), np.full(n, twist), F, lean)
        cost = style.w_step * S ** 2 + 0.08 * (np.abs(S) > 0.07) + style.w_flex * F ** 2
        cost += style.w_knee * knee ** 2 + 60.0 * rise ** 2
        shortfall = np.zeros(n)
        for side, target in targets.items():
            s, _ = shoulder(d, tr, _SIDES[side], np.broadcast_to(target, (n, 3)))
            reach = np.linalg.norm(target - s, axis=-1)
            cost += 2e4 * np.maximum(0, reach - comfort) ** 2
            cost += 3.0 * np.maximum(0, reach - 0.8 * (d.arm + d.wrist_hand)) ** 2
            cost += 30.0 * np.maximum(0, 0.55 * d.arm - reach) ** 2
            shortfall = np.maximum(shortfall, np.maximum(0, reach - limit))
        # Low goals just in front of the toes: step back rather than reach through the shins.
        if low > 0 and lateral < 0.25:
            ahead = (xz(goal) - (c + S[:, None] * direction)) @ fwd
            cost += 150.0 * low * np.maximum(0, 0.09 - (ahead - 0.076 * d.height)) ** 2
        i = int(np.argmin(cost))
        return dict(S=S[i], F=F[i], D=D[i], root_xz=root_xz[i], lean=lean[i], shortfall=shortfall[i])

    def search(shifts, flexes, drops):
        return evaluate(*(a.ravel() for a in np.meshgrid(shifts, flexes, drops, indexing="ij")))

    best = search(_grid(*SHIFT_RANGE, SHIFT_STEP), _grid(*FLEX_RANGE, FLEX_STEP), _grid(*DROP_RANGE, DROP_STEP))
    fine = [np.clip(best[k] + np.linspace(-0.5, 0.5, 5) * step, lo, hi) for k, (lo, hi), step in
            (("S", SHIFT_RANGE, SHIFT_STEP), ("F", FLEX_RANGE, FLEX_STEP), ("D", DROP_RANGE, DROP_STEP))]
    best = search(*fine)

    new_centre = c + float(best["S"]) * direction
    steps, new_stance = plan_steps(stance, new_centre, pelvis_yaw, direction, hands, style)
    return Posture(
        root_xz=best["root_xz"], knee_drop=float(max(best["D"], 0.0)),
        heel=_heel_for_rise(d, float(max(-best["D"], 0.0))), rise=float(max(-best["D"], 0.0)),
        yaw=pelvis_yaw, twist=twist, flex=float(best["F"]), lean=float(best["lean"]), stance=new_stance, steps=steps,
        targets=targets, goal=np.asarray(goal, float), object_yaw=body_yaw, shortfall=float(best["shortfall"]),
    )


def _hand_targets(goal, hands: str, half_width: float, obj_left: np.ndarray) -> dict:
    if hands == "both":
        return {"left": goal + half_width * obj_left, "right": goal - half_width * obj_left}
    return {hands: np.asarray(goal, float)}


def _keyframe_arm(d: BodyDims, k: Posture, side: str) -> tuple[np.ndarray, np.ndarray]:
    """Shoulder and relaxed-hand positions of a posture (without shoulder elevation)."""
    y = FLOOR_Y + d.stand_pelvis_height - k.knee_drop
    root = np.array([[k.root_xz[0], y, k.root_xz[1]]])
    tr = trunk(d, root, np.array([k.yaw]), np.array([k.twist]), np.array([k.flex]), np.array([k.lean]))
    _, base = shoulder(d, tr, _SIDES[side], None)
    return base[0], hang_target(d, base, tr, _SIDES[side])[0]


_TAU = np.linspace(0, 1, 201)
_MJ = minimum_jerk(_TAU)


def _clearance(a, b, s, need: float, fwd) -> np.ndarray:
    """Via displacement (peak of a smooth bump) that keeps a straight hand path from a to b
    at least `need` from the shoulder s: hands swing around the shoulder, the arm does not
    fold through it."""
    ab = b - a
    p = float(np.clip((s - a) @ ab / max(ab @ ab, 1e-9), 0.0, 1.0))
    gap = float(np.linalg.norm(a + p * ab - s))
    if gap >= need:
        return np.zeros(3)
    # Out in front of the body: pushing "away from the shoulder" can send the hand across it.
    direction = unit(np.asarray(fwd, float))
    tau = float(np.interp(p, _MJ, _TAU))
    return direction * (need - gap) / max(float(smooth_bump(tau)), 0.35)


# --- the actor -------------------------------------------------------------------------------

@dataclass(frozen=True)
class Actor:
    """What stays fixed over a session."""

    body: BodyDims
    spot: np.ndarray  # (x, z) rest spot, camera space
    handedness: str
    tilt: np.ndarray  # (3, 3) level world -> camera rotation
    tilt_deg: tuple[float, float]
    tracking_id: int
    cadence: float  # session-wide speed factor


def _tilt(pitch: float, roll: float) -> np.ndarray:
    cp, sp, cr, sr = np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    rz = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1]])
    return rz @ rx


def draw_actor(seed: int, height_m: float | None, ranges: ActorParams = ActorParams()) -> Actor:
    """The session's actor, drawn from `seed` within `ranges`."""
    rng = np.random.default_rng(seed)
    body = draw_body(rng, height_m)
    spot = np.array([STAND_SPOT[0] + rng.uniform(*ranges.spot_dx_m), STAND_SPOT[1] + rng.uniform(*ranges.spot_dz_m)])
    limit = ranges.tilt_limit_deg
    pitch, roll = np.clip(rng.normal(0, ranges.tilt_sd_deg, 2), -limit, limit) * [1.0, 0.5]
    return Actor(
        body=body, spot=spot, handedness="right" if rng.random() < ranges.right_handed_probability else "left",
        tilt=_tilt(np.radians(pitch), np.radians(roll)), tilt_deg=(round(float(pitch), 3), round(float(roll), 3)),
        tracking_id=TRACKING_ID_BASE + int(rng.integers(*ranges.tracking_id_offset)),
        cadence=float(rng.uniform(*ranges.cadence)),
    )


# --- one take --------------------------------------------------------------------------------

class SimSource:
    """A simulated actor in front of a simulated Kinect v2 (see the module docstring)."""

    kind = "sim"
    paced = True

    def __init__(self, seed: int = 0, *, height_m: float | None = None,
                 noise: bool = True, second_body_probability: float = 0.15,
                 params: SimParams = SimParams(), obj=None, colour: bool = False, renderer=None):

        self.seed = int(seed)
        self.object = obj or ObjectDescription()  # the box the actor carries (its truth below)
        # Colour is drawn only when asked (milliseconds a frame): `renderer(truth_pose, camera=,
        # truth=, frame=)` -> (H, W, 3) uint8 BGR; default sim_camera.TakeRenderer.
        self.colour = bool(colour)
        self.renderer = renderer
        self.noise = bool(noise)
        self.second_body_probability = float(second_body_probability)
        self.params = params
        self.actor = draw_actor(self.seed, height_m, params.actor)
        self.noise_model = KinectNoise()
        self.last_truth: dict | None = None
        self._stop = False

    @property
    def height_m(self) -> float:
        return self.actor.body.height

    def stop(self) -> None:
        self._stop = True

    def frames(self, plan: TakePlan) -> Iterator[SensorFrame]:
        self._stop = False
        take = self.simulate(plan)
        self.last_truth = take.truth
        for frame in take.frames:
            if self._stop:
                return
            yield frame

    def colour_camera(self) -> dict | None:
        return nominal_kinect2_camera() if self.colour else None

    def with_colour(self, take: SimulatedTake) -> Iterator[SensorFrame]:
        """The take's frames, each given its colour view as it is delivered (never all at once:
        a take of full-resolution frames would not fit in memory). The renderer is found
        here, before the recorder opens the take, so a missing one writes nothing."""
        import time

        render = self.renderer
        if render is None:
            render = self.renderer = TakeRenderer(self.object, self.seed)
        camera = self.colour_camera()

        def frames():
            for i, frame in enumerate(take.frames):
                image = render(take.truth["positions"][i], camera=camera, truth=take.truth, frame=i)
                frame.colour = ColourImage(frame.timestamp, time.time_ns(), image)
                yield frame
        return frames()

    def take_metadata(self) -> dict:
        a = self.actor
        return {"source": "sim", "sim": {
            "seed": self.seed, "height_m": round(a.body.height, 4), "noise": self.noise,
            "second_body_probability": self.second_body_probability,
            "handedness": a.handedness, "rest_spot_xz": [round(float(v), 4) for v in a.spot],
            "sensor_tilt_deg": {"pitch": a.tilt_deg[0], "roll": a.tilt_deg[1]},
            "actor_tracking_id": a.tracking_id, "body": a.body.as_dict(),
            "params": self.params.as_dict(),
        }}

    # -- geometry between camera space and the level world frame
    def _to_level(self, p) -> np.ndarray:
        return np.asarray(p, float) @ self.actor.tilt  # inverse rotation: R^T p

    def _to_camera(self, p) -> np.ndarray:
        return np.asarray(p, float) @ self.actor.tilt.T

    @property
    def floor_plane(self) -> tuple[float, float, float, float]:
        n = self.actor.tilt @ UP
        return (float(n[0]), float(n[1]), float(n[2]), SENSOR_HEIGHT_M)

    def _home(self, rng) -> tuple[Stance, Style]:
        style = draw_style(rng, self.actor.cadence, self.params.style)
        d = self.actor.body
        centre = self.actor.spot + rng.normal(0, 0.03, 2)
        yaw = float(rng.normal(0, 0.05))
        return stance_at(centre, yaw, style.half_stance, style.toe_out, FLOOR_Y + 0.010 * d.height), style

    def _choose_hands(self, rng, plan_hands, plan_index, pick_level) -> str:
        if plan_hands is not None:
            if plan_hands not in HANDS:
                raise GoalError(f"take {plan_index}: hands must be one of {', '.join(HANDS)}, not {plan_hands!r}")
            return plan_hands
        if rng.random() < 0.25:
            return "both"
        # The hand on the goal's side when it is well off to one side, else the dominant one.
        lateral = pick_level[0] - self.actor.spot[0]
        if abs(lateral) > 0.35 and rng.random() < 0.8:
            return "left" if lateral < 0 else "right"
        return self.actor.handedness

    def _draw_goals(self, rng, home: Stance, style: Style) -> tuple[np.ndarray, np.ndarray]:
        """A random pair over the workspace that this actor can reach (stepping allowed).
        With colour on, only pairs where the held box lies wholly in the colour camera's
        frame (a lab sets its camera up to see the goal area); without colour the draws are
        exactly those of a session without the check."""
        lo = np.array([WORKSPACE[a][0] for a in "xyz"])
        hi = np.array([WORKSPACE[a][1] for a in "xyz"])
        seen = self._goal_seen() if self.colour else None
        best = None
        for _ in range(40):
            pick, place = self._goal_pair(rng, lo, hi, seen)
            if np.linalg.norm(pick - place) < 0.25:
                continue
            p1 = solve_reach(self.actor.body, self._to_level(pick), "right", 0.12, home, style, FLOOR_Y)
            p2 = solve_reach(self.actor.body, self._to_level(place), "right", 0.12, p1.stance, style, FLOOR_Y,
                             neutral_yaw=home.yaw)
            short = p1.shortfall + p2.shortfall
            if best is None or short < best[0]:
                best = (short, pick, place)
            if short < 0.005:
                break
        return best[1], best[2]

    def _goal_seen(self):
        """Whether the colour camera sees the whole box held at a goal, by either grip and at
        any turn, with room for where the hand actually closes (a few cm off the goal)."""

        camera = CameraModel.from_metadata(self.colour_camera(), "simulated colour camera")
        return lambda goal: held_box_in_frame(camera, self.object, goal, pad_m=COLOUR_VIEW_PAD_M)

    @staticmethod
    def _goal_pair(rng, lo, hi, seen) -> tuple[np.ndarray, np.ndarray]:
        """A pick and a place drawn over the box lo..hi; with `seen`, drawn again (up to
        COLOUR_VIEW_TRIES times) until it holds for both."""
        for _ in range(COLOUR_VIEW_TRIES if seen is not None else 1):
            pick, place = lo + rng.random(3) * (hi - lo), lo + rng.random(3) * (hi - lo)
            if seen is None or (seen(pick) and seen(place)):
                break
        return pick, place

    def simulate(self, plan: TakePlan) -> SimulatedTake:
        rng = np.random.default_rng([self.seed, int(plan.index)])
        dims = self.actor.body
        home, style = self._home(rng)
        if plan.pick is None or plan.place is None:
            drawn = self._draw_goals(rng, home, style)
            planned_pick = np.asarray(plan.pick if plan.pick is not None else drawn[0], float)
            planned_place = np.asarray(plan.place if plan.place is not None else drawn[1], float)
        else:
            planned_pick, planned_place = np.asarray(plan.pick, float), np.asarray(plan.place, float)
        pick_level, place_level = self._to_level(planned_pick), self._to_level(planned_place)
        hands = self._choose_hands(rng, plan.hands, plan.index, pick_level)
        half_width = float(rng.uniform(0.1, 0.17)) if hands == "both" else 0.0

        # Where the palm actually closes: a little off the object's nominal point, never
        # through the floor.
        def grasp_point(g):
            p = g + np.clip(rng.normal(0, 0.01, 3), -0.025, 0.025)
            p[1] = max(p[1], FLOOR_Y + 0.035)
            return p

        g1, g2 = grasp_point(pick_level), grasp_point(place_level)
        k1 = solve_reach(dims, g1, hands, half_width, home, style, FLOOR_Y)
        k2 = solve_reach(dims, g2, hands, half_width, k1.stance, style, FLOOR_Y, neutral_yaw=home.yaw)
        rest = self._rest_posture(rng, home)
        back_steps = steps_home(k2.stance, home)
        # Roughly where a hanging hand rests, for the durations of the hand's moves.
        rest_hand = np.array([home.centre[0], FLOOR_Y + 0.45 * dims.height, home.centre[1]])
        timeline = plan_timeline(rng, self.params.timeline, style, rest_hand, g1, g2,
                           (len(k1.steps), len(k2.steps), len(back_steps)))

        n_sim = int(np.ceil(timeline.end * KINECT_FPS)) + 1
        offset = int(rng.integers(10_000_000, 3_000_000_000))
        ticks = frame_times(rng, n_sim, offset, self.noise)
        t = (ticks - ticks[0]) / TICKS_PER_SECOND
        pose = self._pose(rng, t, timeline, style, home, rest, k1, k2, back_steps, hands, half_width)
        level = forward_kinematics(dims, pose)
        positions = self._to_camera(level)

        keep = ~dropped_frames(rng, n_sim, self.noise_model) if self.noise else np.ones(n_sim, bool)
        positions, ticks, t_kept = positions[keep], ticks[keep], t[keep]
        truth_pos = positions.astype(np.float32)

        def first_at_or_after(time_s):
            return int(min(np.searchsorted(t_kept, time_s - 1e-9), len(t_kept) - 1))

        pick_frame, place_frame = first_at_or_after(timeline.grasp), first_at_or_after(timeline.release)
        start = int(max(np.searchsorted(t_kept, timeline.onset + 1e-9, side="right") - 1, 0))
        end = first_at_or_after(timeline.settle)
        carried = ([JOINT["HandLeft"], JOINT["HandRight"]] if hands == "both"
                   else [HAND_LEFT if hands == "left" else HAND_RIGHT])

        def carried_at(frame):
            return truth_pos[frame, carried].astype(np.float64).mean(0)

        truth = {
            "positions": truth_pos,
            "timestamps": ticks.astype(np.int64),
            "pick": carried_at(pick_frame),
            "place": carried_at(place_frame),
            "hands": hands,
            "pick_frame": pick_frame,
            "place_frame": place_frame,
            "segment": [start, end],
            "actor_tracking_id": self.actor.tracking_id,
            "planned_pick": planned_pick.astype(float),
            "planned_place": planned_place.astype(float),
            **self._object_truth(truth_pos, t_kept, hands, pick_frame, place_frame, plan.index),
        }
        holding = np.zeros(len(ticks), bool)
        holding[pick_frame:place_frame] = True
        hand_state = {s: np.where(holding & (hands in (s, "both")), HAND_CLOSED, HAND_OPEN) for s in ("left", "right")}
        quiet = np.ones(len(ticks), bool)
        quiet[start:end + 1] = False
        turned = np.clip(np.abs(wrap_angle(pose.yaw + pose.twist - home.yaw))[keep] / 1.2, 0.0, 1.0)
        frames = self._sensor_frames(rng, truth_pos, ticks, t_kept, hand_state, quiet, turned)
        return SimulatedTake(frames, truth)

    def _object_truth(self, positions, times, hands, pick_frame, place_frame, index) -> dict:
        """The box's own resting places: the hand grips it at an offset from its centre, so
        object_pick/object_place differ from the hand's pick/place. Drawn from a generator of
        their own, so the motion a seed gives is unchanged."""

        rng = np.random.default_rng([self.seed, int(index), 13])
        offset = grip_offset(hands, self.object, rng)
        yaws = rng.uniform(-0.6, 0.6, 2)
        track = object_track(positions, times, hands, pick_frame, place_frame, offset, tuple(yaws))
        return {"object_pick": track.object_pick, "object_place": track.object_place,
                "object_offset": offset, "object_yaw": yaws}

    # -- posture at rest, timing and per-frame pose tracks

    def _rest_posture(self, rng, home: Stance) -> Posture:
        return Posture(
            root_xz=home.centre, knee_drop=float(rng.uniform(0.004, 0.02)), heel=0.0, rise=0.0, yaw=home.yaw,
            twist=float(rng.normal(0, 0.03)), flex=float(rng.uniform(-0.03, 0.06)), lean=float(rng.normal(0, 0.02)),
            stance=home, steps=[], targets={}, goal=np.zeros(3), object_yaw=home.yaw, shortfall=0.0,
        )

    def _pose(self, rng, t, timeline: Timeline, style: Style, home: Stance, rest: Posture,
              k1: Posture, k2: Posture, back_steps, hands: str, half_width: float) -> Pose:
        dims = self.actor.body
        n = len(t)
        keys = [rest, k1, k2, rest]

        def body_track(attr):
            return transitions(t, getattr(rest, attr),
                               [(a, b, getattr(k, attr)) for (a, b), k in zip(timeline.body, keys[1:])])

        # The pelvis moves over the whole of any stepping as well as with the posture.
        root_moves = []
        for (a, b), k, steps in zip(timeline.body, keys[1:], timeline.steps):
            if steps:
                a, b = min(a, steps[0][0]), max(b, steps[-1][1])
            root_moves.append((a, b, k.root_xz))
        root_xz = transitions(t, rest.root_xz, root_moves)
        # Postural sway: a standing person is never quite still (a few millimetres).
        sway_f = rng.uniform(0.15, 0.6, (3, 1))
        sway_a = rng.uniform(0.001, 0.003, (3, 2))
        sway_phase = rng.uniform(0, 2 * np.pi, (3, 1))
        root_xz = root_xz + np.einsum("kn,kc->nc", np.sin(2 * np.pi * sway_f * t[None] + sway_phase), sway_a)
        breathing = 0.008 * np.sin(2 * np.pi * rng.uniform(0.2, 0.35) * t + rng.uniform(0, 6.3))

        heel_both = body_track("heel")
        feet, yaws, heels = feet_tracks(t, home, [k1.steps, k2.steps, back_steps], timeline.steps, style.step_lift)

        # Gaze points 1 m from the eyes in the direction of each target, so that moving
        # between them turns the head at an even angular pace.
        eye = np.array([home.centre[0], FLOOR_Y + 0.936 * dims.height, home.centre[1]])
        rest_gaze = eye + unit(3.0 * forward(home.yaw) - [0.0, 0.55, 0.0])

        def look(target):
            return eye + unit(np.asarray(target) - eye)

        gaze_targets = [look(k1.goal), look(k2.goal), rest_gaze]
        gaze = transitions(t, rest_gaze, [(a, b, g) for (a, b), g in zip(timeline.gaze, gaze_targets)])

        hand = {s: np.zeros((n, 3)) for s in ("left", "right")}
        hang = {s: np.ones(n) for s in ("left", "right")}
        grip = {s: np.zeros(n) for s in ("left", "right")}
        r0, r1 = timeline.reach
        c0, c1 = timeline.carry
        b0, b1 = timeline.back
        bumps = [rng.uniform([-0.02, 0.0, 0.04], [0.02, 0.05, 0.12]),
                 rng.uniform([-0.02, 0.03, 0.0], [0.02, 0.12, 0.06]),
                 rng.uniform([-0.02, -0.02, 0.03], [0.02, 0.03, 0.1])]

        def bump_vec(v, yaw):  # (lateral, up, forward) in the body's frame -> world
            return v[0] * leftward(yaw) + v[1] * UP + v[2] * forward(yaw)

        need = 0.7 * (dims.arm + dims.wrist_hand)

        u_reach = phase_of(t, r0, r1)
        u_carry = phase_of(t, c0, c1)
        u_back = phase_of(t, b0, b1)
        obj_yaw = k1.object_yaw + (k2.object_yaw - k1.object_yaw) * minimum_jerk(u_carry)
        mid = k1.goal + (k2.goal - k1.goal) * minimum_jerk(u_carry)[:, None]
        for side in ([hands] if hands != "both" else ["left", "right"]):
            sign = _SIDES[side] if hands == "both" else 0.0
            p1, p2 = k1.targets[side], k2.targets[side]
            carry_path = mid + sign * half_width * leftward(obj_yaw)
            target = np.where((t < c0)[:, None], p1, np.where((t < b0)[:, None], carry_path, p2))
            s_rest, hang_rest = _keyframe_arm(dims, rest, side)
            s1, s2 = _keyframe_arm(dims, k1, side)[0], _keyframe_arm(dims, k2, side)[0]
            via = [
                bump_vec(bumps[0], k1.object_yaw)
                + _clearance(hang_rest, p1, (s_rest + s1) / 2, need, forward(k1.object_yaw)),
                bump_vec(bumps[1], obj_yaw) + _clearance(p1, p2, (s1 + s2) / 2, need, forward(k2.object_yaw)),
                bump_vec(bumps[2], k2.object_yaw)
                + _clearance(p2, hang_rest, (s2 + s_rest) / 2, need, forward(home.yaw)),
            ]
            for u, v in zip((u_reach, u_carry, u_back), via):
                target = target + smooth_bump(u)[:, None] * v
            hand[side] = target
            hang[side] = np.where(t < c0, 1 - minimum_jerk(u_reach), minimum_jerk(u_back))
            close = minimum_jerk(phase_of(t, timeline.grasp - 0.12, timeline.grasp))
            open_ = minimum_jerk(phase_of(t, timeline.release, timeline.release + 0.15))
            grip[side] = close - open_

        return Pose(
            root_xz=root_xz, knee_drop=body_track("knee_drop"), yaw=body_track("yaw"),
            twist=body_track("twist"), flex=body_track("flex") + breathing, lean=body_track("lean"),
            gaze=gaze, foot_l=feet[0], foot_r=feet[1], foot_yaw_l=yaws[0], foot_yaw_r=yaws[1],
            heel_l=heels[0] + heel_both, heel_r=heels[1] + heel_both, rise=body_track("rise"),
            hand_l=hand["left"], hand_r=hand["right"], hang_l=hang["left"], hang_r=hang["right"],
            grip_l=grip["left"], grip_r=grip["right"], floor_y=FLOOR_Y,
            elbow_out=style.elbow_out, pronation=style.pronation, wrist_flex=style.wrist_flex,
        )

    # -- what the sensor reports

    def _sensor_frames(self, rng, truth_pos, ticks, t, hand_state, quiet, turned) -> list[SensorFrame]:
        floor = self.floor_plane
        n = len(ticks)
        if self.noise:
            joints, states = sensor_view(rng, truth_pos, self.noise_model, turned=turned, quiet=quiet)
        else:
            joints, states = truth_pos.copy(), np.full((n, N_JOINTS), TRACKED, np.int8)
        others: dict[int, list[Body]] = {}
        passer_first = bool(rng.random() < 0.5)
        if self.noise and rng.random() < self.second_body_probability:
            others = passer_bodies(rng, t, truth_pos, self.actor.tracking_id, self._to_camera,
                                   self.noise_model)
        frames = []
        for i in range(n):
            actor = Body(self.actor.tracking_id, joints[i], states[i],
                         int(hand_state["left"][i]), 1, int(hand_state["right"][i]), 1)
            bodies = [actor]
            for other in others.get(i, []):
                bodies.insert(0 if passer_first else len(bodies), other)
            frames.append(SensorFrame(int(ticks[i]), bodies, floor))
        return frames

