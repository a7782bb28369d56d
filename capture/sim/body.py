"""The simulated actor's body: Kinect v2 joint placement from anthropometric ratios, and
forward kinematics with analytic two-bone inverse kinematics for arms and legs.

Coordinates are a level world frame in metres with the camera-space axes (+Y up, +Z away
from the sensor, +X to the sensor's left); sim.py tilts the result into camera space. Yaw
0 faces the sensor (-Z); positive yaw turns the actor towards their own left (-X), so a
body at yaw 0 has its left side at smaller X, as Kinect's mirrored skeletons do.

Every bone is built as "parent + length * unit vector", so the noise-free body keeps its
bone lengths exactly in every frame whatever the pose asks for; a target out of reach leaves
the limb stretched towards it instead.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from reach.core.geometry import unit
from reach.core.skeleton import JOINT, KINECT_FPS, N_JOINTS

# Segment ratios of body height H from Winter, D. A. (2009), "Biomechanics and Motor Control
# of Human Movement", 4th ed., Wiley, Fig. 4.1 (after Drillis and Contini 1966): heights
# above the floor of landmarks, and segment lengths and breadths.
WINTER = {
    "eye_height": 0.936,
    "chin_height": 0.870,
    "shoulder_height": 0.818,
    "chest_height": 0.720,
    "hip_height": 0.530,  # greater trochanter
    "knee_height": 0.285,
    "ankle_height": 0.039,
    "upper_arm": 0.186,
    "forearm": 0.146,
    "hand": 0.108,  # wrist to fingertip
    "shoulder_breadth": 0.259,
    "hip_breadth": 0.191,
    "foot_length": 0.152,
}

UP = np.array([0.0, 1.0, 0.0])
LEG_STRAIGHTNESS = 0.996  # standing, the knee is not locked straight
LEG_REACH = 0.999  # fraction of thigh + shank the pelvis height may use
FLOOR_CLEARANCE_H = 0.010  # the Kinect "Foot" joint sits on the forefoot, about on the floor


@dataclass(frozen=True)
class BodyDims:
    """Segment lengths (m) of one simulated actor. Kinect's joints are joint centres, which
    sit inside the surface landmarks Winter's table measures; the placement choices are
    noted where they are made in `body_dims`."""

    height: float
    ankle_h: float
    thigh: float
    shank: float
    hip_half: float  # SpineBase to each hip joint centre
    lumbar: float  # SpineBase -> SpineMid
    thorax: float  # SpineMid -> SpineShoulder
    neck: float  # SpineShoulder -> Neck
    head: float  # Neck -> Head (the head's centre)
    clavicle: float  # SpineShoulder -> Shoulder
    clavicle_drop: float  # rad: shoulders sit a little below SpineShoulder
    upper_arm: float
    forearm: float
    wrist_hand: float  # Wrist -> Hand (the palm's centre)
    hand_tip: float  # Hand -> HandTip
    thumb: float  # Wrist -> Thumb (tip)
    foot: float  # Ankle -> Foot
    foot_angle: float  # rad: the ankle-to-foot vector points this far below horizontal

    @property
    def leg(self) -> float:
        return self.thigh + self.shank

    @property
    def arm(self) -> float:
        return self.upper_arm + self.forearm

    @property
    def trunk(self) -> float:
        return self.lumbar + self.thorax

    @property
    def stand_pelvis_height(self) -> float:
        """SpineBase height above the floor when standing upright on flat feet."""
        return self.ankle_h + self.leg * LEG_STRAIGHTNESS

    def as_dict(self) -> dict:
        return {f.name: round(float(getattr(self, f.name)), 5) for f in fields(self)}


def body_dims(height: float, leg_scale: float = 1.0, arm_scale: float = 1.0,
              shoulder_scale: float = 1.0, hip_scale: float = 1.0) -> BodyDims:
    """A body of `height` metres with Winter's proportions, varied by the scale factors.

    Longer legs make the trunk shorter: the eyes stay at Winter's 0.936 H."""
    w = {k: v * height for k, v in WINTER.items()}
    ankle_h = w["ankle_height"]
    thigh = (w["hip_height"] - w["knee_height"]) * leg_scale
    shank = (w["knee_height"] - w["ankle_height"]) * leg_scale
    pelvis = ankle_h + thigh + shank
    # Above the pelvis every landmark keeps its share of the remaining height.
    trunk_scale = (w["eye_height"] - pelvis) / (w["eye_height"] - w["hip_height"])

    def above_pelvis(landmark_a, landmark_b):
        return (w[landmark_a] - w[landmark_b]) * trunk_scale

    # Kinect's SpineMid sits about at chest level, SpineShoulder a little above the
    # shoulders, Neck at the chin and Head at the head's centre (eye level).
    lumbar = above_pelvis("chest_height", "hip_height")
    spine_shoulder = w["shoulder_height"] + 0.015 * height
    thorax = (spine_shoulder - w["chest_height"]) * trunk_scale
    neck = (w["chin_height"] - spine_shoulder) * trunk_scale
    head = above_pelvis("eye_height", "chin_height")
    # Shoulder joint centres at 85 % of half the biacromial breadth; hip joint centres at
    # 55 % of half the hip breadth (both inside the bony landmarks the table measures).
    shoulder_half = 0.85 * w["shoulder_breadth"] / 2 * shoulder_scale
    drop = 0.015 * height * trunk_scale
    clavicle = float(np.hypot(shoulder_half, drop))
    hand = w["hand"] * arm_scale
    # Ankle to the forefoot joint: forward 30 % of the foot length, down to just above the floor.
    foot_fwd = 0.30 * w["foot_length"]
    foot_down = ankle_h - FLOOR_CLEARANCE_H * height
    return BodyDims(
        height=float(height), ankle_h=ankle_h, thigh=thigh, shank=shank,
        hip_half=0.55 * w["hip_breadth"] / 2 * hip_scale,
        lumbar=lumbar, thorax=thorax, neck=neck, head=head,
        clavicle=clavicle, clavicle_drop=float(np.arctan2(drop, shoulder_half)),
        upper_arm=w["upper_arm"] * arm_scale, forearm=w["forearm"] * arm_scale,
        wrist_hand=0.36 * hand, hand_tip=0.62 * hand, thumb=0.55 * hand,
        foot=float(np.hypot(foot_fwd, foot_down)), foot_angle=float(np.arctan2(foot_down, foot_fwd)),
    )


def draw_body(rng: np.random.Generator, height_m: float | None = None) -> BodyDims:
    """A random adult: height from a normal population clipped to 1.55-1.95 m, unless given,
    and limb proportions varied by a few percent.

    The height is drawn even when given, so that a given height changes only the height: the
    same rng then draws the same proportions (and the caller the same stance, handedness and
    cadence) as without it. Fresh takes re-simulate a session's subject from its recorded seed
    and height; skipping the draw made them another person."""
    drawn = float(np.clip(rng.normal(1.72, 0.09), 1.55, 1.95))
    height = float(height_m) if height_m is not None else drawn
    scales = np.clip(rng.normal(1.0, [0.02, 0.025, 0.04, 0.05]), 0.9, 1.1)
    return body_dims(height, *map(float, scales))


@dataclass
class Pose:
    """Per-frame pose parameters (arrays of length T) that forward kinematics turns into
    joints. Positions are in the level world frame, angles in radians."""

    root_xz: np.ndarray  # (T, 2) SpineBase horizontal position
    knee_drop: np.ndarray  # (T,) how far the pelvis is lowered below standing (knee flexion)
    yaw: np.ndarray  # (T,) pelvis yaw
    twist: np.ndarray  # (T,) shoulder yaw relative to the pelvis
    flex: np.ndarray  # (T,) trunk flexion at the hips, from vertical
    lean: np.ndarray  # (T,) trunk side lean, towards the actor's left when positive
    gaze: np.ndarray  # (T, 3) the point the head looks at
    foot_l: np.ndarray  # (T, 3) Foot joint positions (the forefoot)
    foot_r: np.ndarray
    foot_yaw_l: np.ndarray  # (T,)
    foot_yaw_r: np.ndarray
    heel_l: np.ndarray  # (T,) extra ankle-to-foot pitch: the heel rises (tiptoe, push-off)
    heel_r: np.ndarray
    rise: np.ndarray  # (T,) how far the pelvis is lifted by standing on the toes
    hand_l: np.ndarray  # (T, 3) hand (palm centre) targets
    hand_r: np.ndarray
    hang_l: np.ndarray  # (T,) 1: the hand hangs relaxed from the shoulder, 0: at its target
    hang_r: np.ndarray
    grip_l: np.ndarray  # (T,) 0 open .. 1 closed fingers
    grip_r: np.ndarray
    offset_l: np.ndarray | None = None  # (T, 3) added to the hand target (arm swing)
    offset_r: np.ndarray | None = None
    floor_y: float = -0.8
    elbow_out: float = 0.5  # how far elbows swing outward (style)
    pronation: float = 0.0  # rad: palm rotation about the hand's axis (style)
    wrist_flex: float = 0.1  # how much the hand droops below the forearm line (style)

    def __len__(self) -> int:
        return len(self.yaw)


def forward(yaw) -> np.ndarray:
    yaw = np.asarray(yaw, float)
    return np.stack([-np.sin(yaw), np.zeros_like(yaw), -np.cos(yaw)], -1)


def leftward(yaw) -> np.ndarray:
    """The actor's left at this yaw: up x forward."""
    yaw = np.asarray(yaw, float)
    return np.stack([-np.cos(yaw), np.zeros_like(yaw), np.sin(yaw)], -1)


def _dot(a, b):
    return np.sum(a * b, -1, keepdims=True)


def _perp(v, axis, fallback):
    """v made perpendicular to the unit `axis`, blending in `fallback` where v is nearly
    parallel to it (keeps the result smooth instead of flipping)."""
    p = v - _dot(v, axis) * axis
    n = np.linalg.norm(p, axis=-1, keepdims=True)
    f = fallback - _dot(fallback, axis) * axis
    w = np.clip((0.25 - n) / 0.25, 0.0, 1.0)
    return unit(p + w * unit(f))


def two_bone_ik(root, target, a: float, b: float, pole):
    """Analytic two-bone IK: the middle joint (elbow, knee) and the reached end point.

    The middle joint lies in the plane of root, target and `pole`, on the pole's side. A
    target beyond reach is approached along the root-target line, bones kept at length."""
    v = target - root
    dist = np.linalg.norm(v, axis=-1, keepdims=True)
    axis = v / np.maximum(dist, 1e-9)
    c = np.clip(dist, abs(a - b) + 1e-4, (a + b) * 0.9995)
    cos_a = np.clip((a * a + c * c - b * b) / (2 * a * c), -1.0, 1.0)
    bend = _perp(pole, axis, np.cross(axis, UP) + 1e-3)
    mid = root + a * (cos_a * axis + np.sqrt(1 - cos_a ** 2) * bend)
    return mid, root + c * axis


def _bone_dir(tilt, fwd, lean, left):
    """Unit direction tilted `tilt` from vertical towards `fwd` and `lean` towards `left`."""
    return unit(np.cos(tilt)[..., None] * UP + np.sin(tilt)[..., None] * fwd + np.sin(lean)[..., None] * left)


@dataclass
class Trunk:
    spine_mid: np.ndarray
    spine_shoulder: np.ndarray
    up: np.ndarray
    fwd: np.ndarray
    left: np.ndarray


def trunk(d: BodyDims, root: np.ndarray, yaw, twist, flex, lean) -> Trunk:
    """Spine from SpineBase: the lumbar part takes about half the flexion and a third of
    the twist, the thorax the rest, as the spine bends along its length."""
    f0, l0 = forward(yaw + 0.35 * twist), leftward(yaw + 0.35 * twist)
    f1, l1 = forward(yaw + twist), leftward(yaw + twist)
    spine_mid = root + d.lumbar * _bone_dir(0.55 * flex, f0, 0.5 * lean, l0)
    up = _bone_dir(flex, f1, lean, l1)
    spine_shoulder = spine_mid + d.thorax * up
    fwd = _perp(f1, up, -UP)
    return Trunk(spine_mid, spine_shoulder, up, fwd, np.cross(up, fwd))


def shoulder(d: BodyDims, t: Trunk, side: float, hand_target: np.ndarray | None):
    """Shoulder joint: the clavicle elevates for targets above and protracts for far
    targets in front, which also lengthens the reach a little. side +1 left, -1 right."""
    base_dir = unit(side * np.cos(d.clavicle_drop) * t.left - np.sin(d.clavicle_drop) * t.up)
    base = t.spine_shoulder + d.clavicle * base_dir
    if hand_target is None:
        return base, base
    v = hand_target - base
    dist = np.linalg.norm(v, axis=-1, keepdims=True)
    vh = v / np.maximum(dist, 1e-9)
    extension = np.clip((dist / (d.arm + d.wrist_hand) - 0.55) / 0.4, 0.0, 1.0)
    elevate = 0.45 * np.clip(_dot(vh, t.up), 0.0, 1.0) * extension
    protract = 0.40 * np.clip(_dot(vh, t.fwd), 0.0, 1.0) * extension
    direction = unit(base_dir + elevate * t.up + protract * t.fwd)
    return t.spine_shoulder + d.clavicle * direction, base


def hang_target(d: BodyDims, shoulder_base, t: Trunk, side: float):
    """Where a relaxed hand hangs: below the shoulder, a little out and forward."""
    return (shoulder_base - UP * (0.93 * (d.arm + d.wrist_hand))
            + side * 0.05 * t.left + 0.035 * t.fwd)


def _arm(d: BodyDims, s, target, t: Trunk, side: float, grip, p: Pose):
    """Elbow, wrist, hand, hand tip and thumb for one arm reaching `target` from shoulder s."""
    down = np.broadcast_to(-UP, s.shape)
    outward = side * t.left
    reach_dir = unit(target - s)
    # Natural elbow: swivelled down and outward; back when the arm hangs, out and forward
    # when it is raised.
    hanging = np.clip(-reach_dir[:, 1:2], 0.0, 1.0)
    raised = np.clip(reach_dir[:, 1:2], 0.0, 1.0)
    # A dangling arm of a bent trunk points its elbow back towards the thighs.
    level_fwd = unit(t.fwd * [1.0, 0.0, 1.0] + 1e-6)
    back = (0.35 + 0.9 * hanging) * (0.5 * t.fwd + 0.5 * level_fwd)
    pole = down + (p.elbow_out + 1.2 * raised) * outward + 0.6 * raised * t.fwd - back
    e0, w0 = two_bone_ik(s, target - d.wrist_hand * reach_dir, d.upper_arm, d.forearm, pole)
    fore0 = unit(w0 - e0)
    # The hand continues the forearm, turned partly towards the target, drooping a little.
    hand_dir = unit(0.55 * fore0 + 0.45 * reach_dir + p.wrist_flex * down)
    elbow, wrist = two_bone_ik(s, target - d.wrist_hand * hand_dir, d.upper_arm, d.forearm, pole)
    hand = wrist + d.wrist_hand * hand_dir
    # Palm faces the body's midline when the forearm is neutral; the thumb is on the
    # front side of a hanging hand and on top of a hand reaching forward.
    medial = -side * t.left
    palm = _perp(medial, hand_dir, t.fwd)
    thumb_axis = -side * np.cross(hand_dir, palm)
    c, s_ = np.cos(p.pronation), np.sin(p.pronation)
    palm, thumb_axis = c * palm + s_ * thumb_axis, c * thumb_axis - s_ * palm
    g = grip[:, None]
    curl = 0.15 + 1.15 * g
    tip = hand + d.hand_tip * unit(np.cos(curl) * hand_dir + np.sin(curl) * palm)
    thumb = wrist + d.thumb * unit(0.8 * hand_dir + (0.6 - 0.25 * g) * thumb_axis + (0.1 + 0.35 * g) * palm)
    return elbow, wrist, hand, tip, thumb


def _ankle(d: BodyDims, foot, foot_yaw, heel):
    a = d.foot_angle + heel
    return foot - d.foot * (np.cos(a)[:, None] * forward(foot_yaw) - np.sin(a)[:, None] * UP)


def _softmin(values: list[np.ndarray], k: float = 0.015) -> np.ndarray:
    v = np.stack(values)
    m = v.min(0)
    return m - k * np.log(np.exp(-(v - m) / k).sum(0))


def pelvis_height(d: BodyDims, floor_y: float, root_xz, yaw, knee_drop, rise, ankle_l, ankle_r):
    """SpineBase height: standing height less the knee drop (plus any rise onto the toes),
    and never higher than either leg can reach (soft minimum, so the pelvis moves smoothly;
    it dips in a long stride as a walker's does)."""
    desired = floor_y + d.stand_pelvis_height - knee_drop + rise
    limits = [desired]
    lmax = d.leg * LEG_REACH
    left = leftward(yaw)
    for side, ankle in ((1.0, ankle_l), (-1.0, ankle_r)):
        hip_xz = root_xz + side * d.hip_half * left[:, [0, 2]]
        dh = np.linalg.norm(hip_xz - ankle[:, [0, 2]], axis=-1)
        limits.append(ankle[:, 1] + np.sqrt(np.maximum(lmax ** 2 - dh ** 2, 1e-6)))
    # Smooth only what the legs take away from the posture's height, so a still posture
    # stays still and the pelvis stays level through a step instead of bobbing with the
    # swing foot.
    return desired - _smooth_above(desired - _softmin(limits))


def _smooth_above(y: np.ndarray, half: int = 4) -> np.ndarray:
    """A smooth curve never below y: the maximum over +-half frames, then averaged with a
    kernel of the same half-width (each average only sees maxima that include its own
    frame)."""
    if len(y) < 2 * half + 1:
        return y
    padded = np.pad(y, half, mode="edge")
    high = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1).max(-1)
    k = np.hanning(2 * half + 3)[1:-1]
    k /= k.sum()
    return np.convolve(np.pad(high, half, mode="edge"), k, mode="valid")


# The head's yaw (forward_kinematics): poses are sampled at the sensor's frames (KINECT_FPS).
GAZE_FORWARD_M = 0.05
# rad/s: above the fastest turn the timeline plans (the whole 2.4 rad between the neck's limits
# in its shortest gaze shift, 0.25 s, peaks at 1.875 x 2.4 / 0.25 = 18 rad/s on a minimum-jerk
# profile), so only a gaze point swinging round close to the eyes is slowed.
HEAD_YAW_RATE = 20.0


def rate_limited(a, max_step: float) -> np.ndarray:
    """a (T,) followed with steps of at most max_step: each value moves towards the input by
    no more than max_step from the one before (the first is the input's)."""
    a = np.asarray(a, float)
    out = a.copy()
    for i in range(1, len(a)):
        out[i] = out[i - 1] + min(max(a[i] - out[i - 1], -max_step), max_step)
    return out


def continuous_angle(a) -> np.ndarray:
    """Angles (T,) as one continuous curve: the first in (-pi, pi], each later one within pi of
    the one before (so a curve that passes +-pi goes on past it instead of jumping by 2 pi)."""
    a = np.angle(np.exp(1j * np.asarray(a, float)))
    return np.unwrap(a) if a.ndim and len(a) else a


def forward_kinematics(d: BodyDims, p: Pose) -> np.ndarray:
    """Joints (T, 25, 3) of pose p, in the level world frame."""
    n = len(p)
    out = np.empty((n, N_JOINTS, 3))
    J = JOINT
    ankle_l = _ankle(d, p.foot_l, p.foot_yaw_l, p.heel_l)
    ankle_r = _ankle(d, p.foot_r, p.foot_yaw_r, p.heel_r)
    y = pelvis_height(d, p.floor_y, p.root_xz, p.yaw, p.knee_drop, p.rise, ankle_l, ankle_r)
    root = np.column_stack([p.root_xz[:, 0], y, p.root_xz[:, 1]])
    out[:, J["SpineBase"]] = root
    t = trunk(d, root, p.yaw, p.twist, p.flex, p.lean)
    out[:, J["SpineMid"]] = t.spine_mid
    out[:, J["SpineShoulder"]] = t.spine_shoulder

    # Head: the neck follows most of the trunk's flexion; the head turns and pitches
    # towards the gaze point, within the neck's range.
    eye = t.spine_shoulder + (d.neck + d.head) * UP
    g = p.gaze - eye
    gaze_pitch = np.arctan2(-g[:, 1], np.hypot(g[:, 0], g[:, 2]))  # down positive
    trunk_yaw = p.yaw + p.twist
    # The head's yaw relative to the trunk, three ways kept from jumping (each once flipped the
    # head 20-24 cm in one frame, a jump no neck makes):
    # - the direction is taken GAZE_FORWARD_M ahead of the gaze point along the trunk's
    #   forward, so a point almost straight below the eyes (looking down at the hands) turns
    #   the head little instead of swinging it with every centimetre the point moves;
    # - the angle is unwrapped over time before the neck's limit clips it, so a gaze passing
    #   behind the actor holds the head at one limit instead of flipping it to the other;
    # - it turns at most HEAD_YAW_RATE.
    h = g[:, [0, 2]] + GAZE_FORWARD_M * forward(trunk_yaw)[:, [0, 2]]
    gaze_yaw = np.arctan2(-h[:, 0], -h[:, 1])
    rel = rate_limited(np.clip(continuous_angle(gaze_yaw - trunk_yaw), -1.2, 1.2), HEAD_YAW_RATE / KINECT_FPS)
    head_yaw = trunk_yaw + rel
    pitch = np.clip(gaze_pitch, -0.7, 1.2)
    neck_dir = _bone_dir(
        0.75 * p.flex + 0.15 * pitch, forward(trunk_yaw + 0.3 * rel), 0.6 * p.lean, leftward(trunk_yaw)
    )
    neck = t.spine_shoulder + d.neck * neck_dir
    head_tilt = np.clip(0.35 * p.flex + 0.55 * pitch, -0.6, 1.6) + 0.12
    head = neck + d.head * _bone_dir(head_tilt, forward(head_yaw), 0.4 * p.lean, leftward(head_yaw))
    out[:, J["Neck"]] = neck
    out[:, J["Head"]] = head

    zero = np.zeros((n, 3))
    for side, name, target, hang, grip, offset in (
        (1.0, "Left", p.hand_l, p.hang_l, p.grip_l, p.offset_l),
        (-1.0, "Right", p.hand_r, p.hang_r, p.grip_r, p.offset_r),
    ):
        _, base = shoulder(d, t, side, None)
        w = hang[:, None]
        goal = (1 - w) * target + w * hang_target(d, base, t, side) + (zero if offset is None else offset)
        s, _ = shoulder(d, t, side, goal)
        elbow, wrist, hand, tip, thumb = _arm(d, s, goal, t, side, grip, p)
        out[:, J["Shoulder" + name]] = s
        out[:, J["Elbow" + name]] = elbow
        out[:, J["Wrist" + name]] = wrist
        out[:, J["Hand" + name]] = hand
        out[:, J["HandTip" + name]] = tip
        out[:, J["Thumb" + name]] = thumb

    left = leftward(p.yaw)
    for side, name, ankle, foot, fyaw in (
        (1.0, "Left", ankle_l, p.foot_l, p.foot_yaw_l),
        (-1.0, "Right", ankle_r, p.foot_r, p.foot_yaw_r),
    ):
        hip = root + side * d.hip_half * left
        pole = forward(fyaw) + 0.12 * side * leftward(fyaw)
        knee, ankle_reached = two_bone_ik(hip, ankle, d.thigh, d.shank, pole)
        out[:, J["Hip" + name]] = hip
        out[:, J["Knee" + name]] = knee
        out[:, J["Ankle" + name]] = ankle_reached
        # The foot keeps its length even if the leg fell short of the planned ankle.
        out[:, J["Foot" + name]] = ankle_reached + (foot - ankle)
    return out
