"""What a Kinect v2 makes of a noise-free body: jitter, bone-length wobble, inferred and
not-tracked joints, flipped limbs, left/right swaps, irregular and dropped frames.

Magnitudes are calibrated against the real figures in the project's Kinect notes (jitter as
RMS distance from a centred 5-frame moving average, per joint group; inferred fraction of
joint samples; bone-length coefficient of variation; 66 ms gaps) and checked by
tests/capture/test_sim.py through the same quality figures `reach info --quality` prints.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from reach.core.frames import TICKS_PER_FRAME
from reach.core.geometry import rotate_about
from reach.core.skeleton import INFERRED, JOINT, JOINT_NAMES, KINECT_FPS, N_JOINTS, NOT_TRACKED, PARENTS, TRACKED

REFERENCE_DEPTH_M = 2.5  # the distance the per-joint figures below hold at

# Jitter per axis (mm, white) at the reference depth for a still joint: small on the torso,
# large at the extremities, which the sensor resolves from few depth pixels.
_JITTER_MM = {
    "SpineBase": 0.9, "SpineMid": 0.8, "Neck": 1.0, "Head": 1.2, "SpineShoulder": 0.8,
    "Shoulder": 2.0, "Elbow": 3.0, "Wrist": 4.5, "Hand": 6.0, "HandTip": 7.5, "Thumb": 7.5,
    "Hip": 0.6, "Knee": 0.8, "Ankle": 2.0, "Foot": 3.0,
}
# Bone-length variation (coefficient of variation of the joint's own bone), mostly slow:
# the tracker's fitted skeleton breathes rather than shakes. Wrist-to-hand is the worst bone.
_BONE_CV = {
    "SpineMid": 0.015, "SpineShoulder": 0.012, "Neck": 0.01, "Head": 0.04,
    "Shoulder": 0.035, "Elbow": 0.04, "Wrist": 0.03, "Hand": 0.22, "HandTip": 0.12, "Thumb": 0.14,
    "Hip": 0.02, "Knee": 0.02, "Ankle": 0.015, "Foot": 0.05,
}


# Hand-end bones also shake from frame to frame: the hand joint slides along the palm.
_QUICK_SHARE = np.array([0.5 if any(k in n for k in ("Hand", "Thumb")) else 0.0 for n in JOINT_NAMES])


def _per_joint(table: dict[str, float], default: float = 0.0) -> np.ndarray:
    out = np.full(N_JOINTS, default)
    for j, name in enumerate(JOINT_NAMES):
        base = name.replace("Left", "").replace("Right", "")
        out[j] = table.get(name, table.get(base, default))
    return out


def _ids(*names: str) -> tuple[int, ...]:
    return tuple(JOINT[n] for n in names)


def _sides(*bases: str) -> list[tuple[int, ...]]:
    return [_ids(*(b + s for b in bases)) for s in ("Left", "Right")]


# Joint sets that go "inferred" together, and each set's hazard of starting an episode per
# frame when in plain view. Occluded joints are far likelier to be inferred.
_INFERRED_SETS: list[tuple[tuple[int, ...], float]] = (
    [(s, 0.0030) for s in _sides("Hand", "HandTip", "Thumb")]
    + [(s, 0.0050) for s in _sides("Thumb")]
    + [(s, 0.0037) for s in _sides("HandTip")]
    + [(s, 0.0025) for s in _sides("Ankle", "Foot")]
    + [(s, 0.0037) for s in _sides("Foot")]
    + [(s, 0.0010) for s in _sides("Wrist", "Hand", "HandTip", "Thumb")]
    + [(s, 0.0007) for s in _sides("Elbow")]
    + [(s, 0.0005) for s in _sides("Knee")]
)
_NOT_TRACKED_SETS = _sides("Thumb") + _sides("HandTip") + _sides("Foot") + _sides("Hand", "HandTip", "Thumb")
_ARM_CHAIN = _sides("Elbow", "Wrist", "Hand", "HandTip", "Thumb")
_LEG_CHAIN = _sides("Knee", "Ankle", "Foot")
_TORSO = _ids("SpineBase", "SpineMid", "SpineShoulder")


@dataclass(frozen=True)
class KinectNoise:
    """Noise settings. `scale` multiplies every positional magnitude, `event_scale` every
    rate of discrete glitches (inferred runs, flips, swaps)."""

    jitter_mm: np.ndarray = field(default_factory=lambda: _per_joint(_JITTER_MM, 1.0))
    bone_cv: np.ndarray = field(default_factory=lambda: _per_joint(_BONE_CV))
    depth_axis_factor: float = 1.4  # depth (z) error exceeds the lateral error
    speed_mm_per_mps: float = 1.0  # moving joints blur
    occluded_factor: float = 1.6  # occluded joints are noisier
    occluded_hazard_factor: float = 25.0
    inferred_offset_m: float = 0.025
    not_tracked_probability: float = 0.12  # per take
    flip_probability: float = 0.06  # per take
    swap_probability: float = 0.01  # per take, plus up to `swap_turned` when side-on
    swap_turned: float = 0.10
    drop_rate_per_s: float = 0.38  # 2 to 5 dropped frames in 6-12 s of real capture
    scale: float = 1.0
    event_scale: float = 1.0


def smooth_noise(rng: np.random.Generator, n: int, shape: tuple, sigma_frames: float) -> np.ndarray:
    """Unit-variance Gaussian noise low-passed with a Gaussian kernel of `sigma_frames`
    (along axis 0), for slowly wandering errors."""
    if sigma_frames <= 0.5:
        return rng.standard_normal((n, *shape))
    half = int(np.ceil(3 * sigma_frames))
    k = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma_frames) ** 2)
    k /= np.sqrt((k ** 2).sum())
    white = rng.standard_normal((n + 2 * half, int(np.prod(shape)) if shape else 1))
    out = np.stack([np.convolve(white[:, i], k, mode="valid") for i in range(white.shape[1])], -1)
    return out.reshape(n, *shape)


def frame_times(rng: np.random.Generator, n: int, offset_ticks: int, noise: bool) -> np.ndarray:
    """RelativeTime of n consecutive sensor frames (100-ns ticks). Real v2 frame intervals
    are not uniform: they alternate near 32.9 and 34.1 ms around a 33.3 ms mean."""
    if not noise:
        return offset_ticks + TICKS_PER_FRAME * np.arange(n, dtype=np.int64)
    long_ = rng.random(n - 1) < 1 / 3
    gaps = np.where(long_, rng.normal(340_720, 60, n - 1), rng.normal(329_800, 300, n - 1))
    return offset_ticks + np.concatenate([[0], np.cumsum(np.round(gaps).astype(np.int64))])


def dropped_frames(rng: np.random.Generator, n: int, cfg: KinectNoise) -> np.ndarray:
    """Mask of frames the sensor never delivered: isolated, never the first or last three."""
    p = cfg.drop_rate_per_s / KINECT_FPS * cfg.event_scale
    drop = rng.random(n) < p
    drop[:3] = drop[-3:] = False
    drop[1:] &= ~drop[:-1]
    return drop


def self_occlusion(positions: np.ndarray) -> np.ndarray:
    """(T, 25) True where a joint is hidden behind the torso as the sensor sees it."""
    torso = positions[:, list(_TORSO)]  # (T, 3, 3)
    d = positions[:, :, None, :] - torso[:, None, :, :]
    hidden = (np.abs(d[..., 0]) < 0.16) & (np.abs(d[..., 1]) < 0.28) & (d[..., 2] > 0.07)
    out = hidden.any(-1)
    out[:, list(_TORSO)] = False
    return out


def _runs(rng, hazard: np.ndarray, mean_length: float, max_length: int) -> list[tuple[int, int]]:
    starts = np.flatnonzero(rng.random(len(hazard)) < hazard)
    runs, end = [], -1
    for s in starts:
        if s <= end:
            continue
        length = min(1 + rng.geometric(1 / mean_length), max_length)
        end = min(s + length, len(hazard))
        runs.append((int(s), int(end)))
    return runs


def _limb_flip(rng, out: np.ndarray, frames: slice, chain: tuple[int, ...]) -> None:
    """Record a limb in a wrong orientation: the middle joint mirrored across the limb's
    axis (elbow up, knee out), or the whole limb swung about its root."""
    root = PARENTS[chain[0]]
    seg = out[frames]
    base = seg[:, root]
    if rng.random() < 0.6:
        end = seg[:, chain[1]]
        axis = end - base
        axis /= np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), 1e-9)
        v = seg[:, chain[0]] - base
        seg[:, chain[0]] = base + 2 * np.sum(v * axis, -1, keepdims=True) * axis - v
    else:
        axis = np.cross(seg[:, chain[0]].mean(0) - base.mean(0), rng.standard_normal(3))
        angle = rng.uniform(0.4, 1.0) * rng.choice([-1, 1])
        for j in chain:
            seg[:, j] = base + rotate_about(seg[:, j] - base, axis, angle)
    out[frames] = seg


def sensor_view(rng: np.random.Generator, truth: np.ndarray, cfg: KinectNoise | None = None,
                hazard_scale: float = 1.0, turned: np.ndarray | None = None,
                quiet: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The joints (T, 25, 3) float32 and TrackingStates (T, 25) int8 a Kinect reports for
    the noise-free camera-space `truth`. `turned` (T,) in [0, 1]: how side-on the body is
    (swaps likelier); `quiet` (T,): frames of a still body, which the tracker follows
    without gross errors and rarely infers."""
    cfg = cfg or KinectNoise()
    t_len = len(truth)
    out = truth.astype(np.float64).copy()
    states = np.full((t_len, N_JOINTS), TRACKED, np.int8)
    turned = np.zeros(t_len) if turned is None else turned
    occluded = self_occlusion(truth)
    parents = np.array([max(p, 0) for p in PARENTS])

    # Bone-length wobble: each joint slides along its own bone, mostly slowly.
    bone = truth - truth[:, parents]
    length = np.linalg.norm(bone, axis=-1, keepdims=True)
    direction = bone / np.maximum(length, 1e-9)
    slow = smooth_noise(rng, t_len, (N_JOINTS,), 8.0)
    quick = smooth_noise(rng, t_len, (N_JOINTS,), 1.2)
    share = _QUICK_SHARE[None] if t_len else 0.0
    wobble = (np.sqrt(1 - share ** 2) * slow + share * quick) * cfg.bone_cv * cfg.scale
    out += wobble[..., None] * length * direction

    quiet = np.zeros(t_len, bool) if quiet is None else np.asarray(quiet, bool)
    inner = np.flatnonzero(~quiet)
    # Gross errors: a limb in a wrong orientation, or left and right limbs exchanged.
    if len(inner) > 8 and rng.random() < cfg.flip_probability * cfg.event_scale:
        start = int(rng.choice(inner[:-6]))
        chain = (_ARM_CHAIN if rng.random() < 0.8 else _LEG_CHAIN)[rng.integers(2)]
        _limb_flip(rng, out, slice(start, start + int(rng.integers(1, 4))), chain)
    swap_p = (cfg.swap_probability + cfg.swap_turned * float(turned.max(initial=0.0))) * cfg.event_scale
    if len(inner) > 8 and rng.random() < swap_p:
        weights = turned[inner[:-6]] ** 2 + 0.02
        start = int(rng.choice(inner[:-6], p=weights / weights.sum()))
        frames = slice(start, start + int(rng.integers(1, 4)))
        chains = [[_ARM_CHAIN], [_LEG_CHAIN], [_ARM_CHAIN, _LEG_CHAIN]][rng.choice(3, p=[0.6, 0.25, 0.15])]
        for left, right in chains:
            li, ri = list(left), list(right)
            out[frames, li + ri] = out[frames, ri + li]

    # Inferred runs: the tracker guesses, and the guess wanders off the truth.
    for joints, rate in _INFERRED_SETS:
        joints = list(joints)
        h = rate * hazard_scale * cfg.event_scale * (1 + cfg.occluded_hazard_factor * occluded[:, joints].mean(1))
        h[quiet] *= 0.2
        for s, e in _runs(rng, h, 4.0, 12):
            states[s:e, joints] = np.minimum(states[s:e, joints], INFERRED)
            shape = np.sin(np.pi * (np.arange(e - s) + 0.5) / (e - s))[:, None, None]
            out[s:e, joints] += shape * rng.normal(0, cfg.inferred_offset_m * cfg.scale, (1, len(joints), 3))
    if len(inner) > 6 and rng.random() < cfg.not_tracked_probability * cfg.event_scale:
        joints = list(_NOT_TRACKED_SETS[rng.integers(len(_NOT_TRACKED_SETS))])
        s = int(rng.choice(inner[:-4]))
        e = s + int(rng.integers(1, 4))
        states[s:e, joints] = NOT_TRACKED
        out[s:e, joints] += rng.normal(0, 2 * cfg.inferred_offset_m * cfg.scale, (1, len(joints), 3))

    # Jitter: white, larger with depth (Kinect's depth error grows with distance squared),
    # along the viewing axis, for occluded and inferred joints and for moving joints.
    speed = np.zeros((t_len, N_JOINTS))
    if t_len > 1:
        speed[1:] = np.linalg.norm(np.diff(truth, axis=0), axis=-1) * KINECT_FPS
    depth = np.clip(truth[..., 2] / REFERENCE_DEPTH_M, 0.4, 2.0) ** 2
    sigma = (cfg.jitter_mm[None] * depth + cfg.speed_mm_per_mps * speed) / 1000.0 * cfg.scale
    sigma = sigma * np.where(occluded | (states < TRACKED), cfg.occluded_factor, 1.0)
    axis = np.array([1.0, 1.0, cfg.depth_axis_factor])
    out += rng.standard_normal(out.shape) * sigma[..., None] * axis
    return out.astype(np.float32), states
