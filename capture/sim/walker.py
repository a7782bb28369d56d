"""The passer-by: someone walking across the room behind the simulated actor.

Real sessions have people walking past in the background; the tracker picks them up as a
second body for part of a take, losing them and giving them a new tracking id when they come
back into view. SimSource adds one to a take with its `second_body_probability`.
"""

from __future__ import annotations

import numpy as np

from reach.capture.protocol import FLOOR_Y
from reach.capture.sim.body import BodyDims, Pose, draw_body, forward, forward_kinematics, leftward
from reach.capture.sim.noise import KinectNoise, sensor_view
from reach.capture.sim.stance import Stance, Step, feet_tracks, xz
from reach.core.frames import Body
from reach.core.skeleton import HAND_UNKNOWN, JOINT


def passer_bodies(rng, t, actor_pos, actor_tracking_id: int, to_camera,
                  noise_model: KinectNoise) -> dict[int, list[Body]]:
    """Someone walking across the room well behind the actor, tracked while in the
    sensor's field of view and not hidden behind the actor; a new tracking id each time
    the tracker acquires them again. Returns frame -> [Body]; `to_camera` maps the level
    world frame to camera space, `actor_pos` (F, 25, 3) is the actor in camera space."""
    body = draw_body(rng)
    actor_z = float(actor_pos[:, JOINT["SpineBase"], 2].mean())
    z = min(actor_z + rng.uniform(0.9, 1.8), 4.4)
    direction = float(rng.choice([-1.0, 1.0]))
    speed = rng.uniform(0.9, 1.4)
    t_mid = rng.uniform(0.2, 0.8) * t[-1]
    x_c = rng.uniform(-0.6, 0.6)
    level = forward_kinematics(body, walker_pose(rng, body, t, x_c, t_mid, direction, z, speed))
    pos = to_camera(level)
    root = pos[:, JOINT["SpineBase"]]
    # Kinect v2 sees about 70 degrees across, out to about 4.5 m.
    in_view = (np.abs(root[:, 0]) < root[:, 2] * np.tan(np.radians(35.3)) - 0.25) & (root[:, 2] < 4.5)
    actor_x = actor_pos[:, JOINT["SpineBase"], 0] / actor_pos[:, JOINT["SpineBase"], 2]
    hidden = np.abs(root[:, 0] / root[:, 2] - actor_x) < 0.3 / actor_z
    visible = in_view & ~hidden
    tracked = np.zeros(len(t), bool)
    ids = np.zeros(len(t), np.int64)
    next_id = actor_tracking_id + int(rng.integers(1, 5000))
    i = 0
    while i < len(t):
        if not visible[i]:
            i += 1
            continue
        j = i
        while j < len(t) and visible[j]:
            j += 1
        acquire = i + int(rng.integers(3, 9))  # the tracker needs a few frames to lock on
        if acquire < j:
            tracked[acquire:j] = True
            ids[acquire:j] = next_id
            next_id += int(rng.integers(1, 40))
        i = j
    if not tracked.any():
        return {}
    idx = np.flatnonzero(tracked)
    joints, states = sensor_view(rng, pos[idx].astype(np.float32), noise_model, hazard_scale=4.0,
                                 turned=np.ones(len(idx)))
    return {int(f): [Body(int(ids[f]), joints[k], states[k], HAND_UNKNOWN, 0, HAND_UNKNOWN, 0)]
            for k, f in enumerate(idx)}



def walker_pose(rng, d: BodyDims, t, x_c: float, t_mid: float, direction: float, z: float,
                speed: float) -> Pose:
    """A steady walk along X at depth z: alternating steps (each foot swings for 40 % of
    the gait cycle and lands ahead of the pelvis), arms swinging against the legs, the
    pelvis bobbing twice a cycle."""
    n = len(t)
    yaw = -direction * np.pi / 2
    cycle = 2 * rng.uniform(0.5, 0.6)
    stride = speed * cycle
    x = x_c + direction * speed * (t - t_mid)
    fwd, left = xz(forward(yaw)), xz(leftward(yaw))
    foot_y = FLOOR_Y + 0.010 * d.height
    phase0 = rng.uniform(0, cycle)
    feet0, steps = np.zeros((2, 3)), []
    for i, (side, lag) in enumerate(((1.0, 0.0), (-1.0, 0.5))):
        # Swing k of this foot starts at k * cycle + offset and lasts 0.4 cycle.
        offset = phase0 + lag * cycle

        def landing(k):
            t_land = k * cycle + offset + 0.4 * cycle  # noqa: B023 (used within this iteration)
            xz = np.array([x_c + direction * speed * (t_land - t_mid), z]) + 0.3 * stride * fwd + side * 0.09 * left  # noqa: B023 (used within this iteration)
            return np.array([xz[0], foot_y, xz[1]])

        first = int(np.floor((t[0] - offset) / cycle)) - 1
        last = int(np.ceil((t[-1] - offset) / cycle)) + 1
        feet0[i] = landing(first)
        steps += [(k * cycle + offset, Step(i, landing(k), yaw + side * 0.1)) for k in range(first + 1, last + 1)]
    steps.sort(key=lambda s: s[0])
    home = Stance(feet0, np.array([yaw + 0.1, yaw - 0.1]))
    spans = [(a, a + 0.4 * cycle) for a, _ in steps]
    feet, yaws, heels = feet_tracks(t, home, [[s for _, s in steps]], [spans], rng.uniform(0.05, 0.09))
    swing = 0.14 * np.sin(2 * np.pi * (t - phase0) / cycle)
    eye = FLOOR_Y + 0.936 * d.height
    zeros = np.zeros(n)
    return Pose(
        root_xz=np.column_stack([x, np.full(n, z)]),
        knee_drop=0.03 + 0.012 * np.cos(4 * np.pi * (t - phase0) / cycle),
        yaw=np.full(n, yaw), twist=0.08 * np.sin(2 * np.pi * (t - phase0) / cycle), flex=np.full(n, 0.05),
        lean=zeros, gaze=np.column_stack([x + direction * 3.0, np.full(n, eye - 0.4), np.full(n, z)]),
        foot_l=feet[0], foot_r=feet[1], foot_yaw_l=yaws[0], foot_yaw_r=yaws[1],
        heel_l=heels[0], heel_r=heels[1], rise=zeros, hand_l=np.zeros((n, 3)), hand_r=np.zeros((n, 3)),
        hang_l=np.ones(n), hang_r=np.ones(n), grip_l=zeros, grip_r=zeros,
        offset_l=-swing[:, None] * forward(yaw), offset_r=swing[:, None] * forward(yaw), floor_y=FLOOR_Y,
    )
