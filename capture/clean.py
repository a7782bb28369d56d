"""Choosing a take's actor and cleaning their joints: gaps, swapped limbs and gross jumps.

Kinect v2 output has three kinds of damage that matter for a dataset (docs/reference/kinect.md): joints the
sensor did not track (NotTracked; positions meaningless), left and right limbs exchanged for a
stretch of frames, and limbs recorded in a wrong place for a few frames. Inferred joints carry a
usable, noisier position and are kept (and counted), unless the sensor put them where no body
can be (capture/plausibility.py: behind the sensor, absurdly far): such a joint is treated
exactly like a NotTracked one, filled from its neighbours in time. Everything here is vectorised over frames:
the dataset builder runs it on 60,000 frames in well under a second.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from reach.capture.actor import select_actor
from reach.capture.plausibility import implausible_joints
from reach.capture.takefile import Take
from reach.core.errors import ReachError
from reach.core.skeleton import INFERRED, JOINT, JOINT_NAMES, LEFT_RIGHT, NOT_TRACKED


class UnusableTake(ReachError):
    """A take that cleaning cannot repair; the message is the reason it is left out."""


@dataclass(frozen=True)
class CleanConfig:
    # A joint further than this from the median of its neighbours in time (a 13-frame window,
    # 0.43 s, so a glitch of up to 6 frames is outvoted) has jumped faster than a body moves:
    # the median of a monotonic path is its middle sample, and where a reaching hand turns
    # back it is slow, so smooth motion departs from that median by a few centimetres at most.
    jump_threshold_m: float = 0.12
    jump_window: int = 13
    # A left/right exchange is a frame where both joints of a pair land near where the other
    # was: the crossed distance must be under this fraction of the straight one, and the
    # straight jump must exceed `swap_min_jump_m` (sensor jitter alone never does).
    swap_ratio: float = 0.5
    swap_min_jump_m: float = 0.10
    # Beyond these the take is left out rather than repaired.
    max_missing_fraction: float = 0.5  # of one joint's samples NotTracked, implausible or absent
    max_jump_fraction: float = 0.2  # of one joint's samples repaired as jumps
    max_swapped_fraction: float = 0.35  # of frames with a pair exchanged


@dataclass
class CleanTrack:
    """One actor's joints after cleaning, on the take's own recorded frames."""

    tracking_id: int
    positions: np.ndarray  # (F, 25, 3) float64, camera space, metres
    inferred: np.ndarray  # (F, 25) bool: positions the sensor inferred (kept)
    repaired: np.ndarray  # (F, 25) bool: positions filled or repaired here
    hand_states: np.ndarray  # (F, 2) int8: left, right HandState (0 where absent)
    hand_confidence: np.ndarray  # (F, 2) int8
    present: np.ndarray  # (F,) bool: the body was in the frame
    counts: dict = field(default_factory=dict)


def fill_gaps(times: np.ndarray, positions: np.ndarray, bad: np.ndarray) -> np.ndarray:
    """Positions (F, J, 3) with `bad` samples (F, J) replaced by linear interpolation in time
    between the nearest good ones (held constant beyond the first and last good sample)."""
    out = positions.copy()
    for j in np.flatnonzero(bad.any(axis=0)):
        good = ~bad[:, j]
        if not good.any():
            continue
        for c in range(positions.shape[2]):
            out[bad[:, j], j, c] = np.interp(times[bad[:, j]], times[good], positions[good, j, c])
    return out


# Left/right exchanges happen to whole limbs (the tracker fits each limb as one chain), so
# they are detected per chain: the summed jumps of a chain's joints are far more telling than
# any one joint's, whose crossing can hide in its jitter.
SWAP_CHAINS: tuple[tuple[str, ...], ...] = (
    ("Shoulder",), ("Elbow", "Wrist", "Hand", "HandTip", "Thumb"), ("Hip",), ("Knee", "Ankle", "Foot"),
)
_PAIR_OF = {left_joint: p for p, (left_joint, _) in enumerate(LEFT_RIGHT)}
_CHAIN_PAIRS = [[_PAIR_OF[JOINT[b + "Left"]] for b in chain] for chain in SWAP_CHAINS]


def find_swaps(positions: np.ndarray, config: CleanConfig) -> np.ndarray:
    """(F, P) bool: frames in which left/right pair p of skeleton.LEFT_RIGHT is exchanged.

    An exchange starts or ends where a limb's left and right joints all jump onto each
    other's previous places; the parity of those events over time marks the exchanged
    stretches, and the labelling held in most frames is taken to be the right one.
    """
    left = positions[:, [left_joint for left_joint, _ in LEFT_RIGHT]]
    right = positions[:, [right_joint for _, right_joint in LEFT_RIGHT]]
    straight = (np.linalg.norm(left[1:] - left[:-1], axis=-1)
                + np.linalg.norm(right[1:] - right[:-1], axis=-1))
    crossed = (np.linalg.norm(left[1:] - right[:-1], axis=-1)
               + np.linalg.norm(right[1:] - left[:-1], axis=-1))
    swapped = np.zeros((positions.shape[0], len(LEFT_RIGHT)), bool)
    for pairs in _CHAIN_PAIRS:
        s, c = straight[:, pairs].sum(axis=1), crossed[:, pairs].sum(axis=1)
        event = (s > config.swap_min_jump_m * len(pairs)) & (c < config.swap_ratio * s)
        parity = np.zeros(positions.shape[0], bool)
        parity[1:] = np.cumsum(event) % 2 == 1
        if parity.mean() > 0.5:
            parity = ~parity
        swapped[:, pairs] = parity[:, None]
    return swapped


def apply_swaps(positions: np.ndarray, swapped: np.ndarray) -> np.ndarray:
    out = positions.copy()
    for p, (left_joint, right_joint) in enumerate(LEFT_RIGHT):
        rows = swapped[:, p]
        out[rows, left_joint], out[rows, right_joint] = positions[rows, right_joint], positions[rows, left_joint]
    return out


def find_jumps(positions: np.ndarray, config: CleanConfig) -> np.ndarray:
    """(F, 25) bool: samples further than the threshold from their running temporal median."""
    k = config.jump_window // 2
    n = positions.shape[0]
    out = np.zeros(positions.shape[:2], bool)
    if n < 3:
        return out
    # A jump away and back shows as a frame-to-frame step of at least half the threshold, so
    # only samples within a window of such a step can have jumped: the median (the costly
    # part) is taken for those alone.
    step = np.linalg.norm(np.diff(positions, axis=0), axis=-1) > 0.5 * config.jump_threshold_m
    near = np.zeros(positions.shape[:2], bool)
    for off in range(-k, k + 2):
        lo, hi = max(0, off), min(n, n - 1 + off)
        near[lo:hi] |= step[lo - off: hi - off]
    frames, joints = np.nonzero(near)
    if not len(frames):
        return out
    window = np.clip(frames[:, None] + np.arange(-k, k + 1), 0, n - 1)
    median = np.median(positions[window, joints[:, None]], axis=1)
    out[frames, joints] = np.linalg.norm(positions[frames, joints] - median, axis=-1) > config.jump_threshold_m
    return out


def clean_track(take: Take, tracking_id: int | None = None,
                config: CleanConfig = CleanConfig()) -> CleanTrack:
    """The actor's joints with gaps filled, exchanged limbs put back and jumps repaired.

    Raises UnusableTake (the message says why) when the damage is beyond repair.
    """
    tid = select_actor(take) if tracking_id is None else tracking_id
    if tid is None:
        raise UnusableTake("no body tracked in any frame")
    joints, states, hands, present = take.track(tid)
    times = take.times_s
    joints = joints.astype(np.float64)
    implausible = implausible_joints(joints, states)
    missing = ((states == NOT_TRACKED) | implausible | ~present[:, None]
               | ~np.isfinite(joints).all(axis=-1))
    missing_fraction = missing.mean(axis=0)
    worst = int(np.argmax(missing_fraction))
    if missing_fraction[worst] > config.max_missing_fraction:
        raise UnusableTake(f"{JOINT_NAMES[worst]} not tracked in "
                           f"{missing_fraction[worst]:.0%} of frames")
    filled = fill_gaps(times, np.where(missing[..., None], 0.0, joints), missing)

    swapped = find_swaps(filled, config)
    swapped_frames = swapped.any(axis=1)
    if swapped_frames.mean() > config.max_swapped_fraction:
        raise UnusableTake(f"left and right limbs exchanged in {swapped_frames.mean():.0%} "
                           "of frames, cannot tell which side is which")
    unswapped = apply_swaps(filled, swapped)
    # The tracking states and hand states travel with the joints they describe.
    inferred = states == INFERRED
    was_missing = missing.copy()
    hand_states = np.stack([hands[:, 0], hands[:, 2]], axis=1)
    hand_conf = np.stack([hands[:, 1], hands[:, 3]], axis=1)
    for p, (left_joint, right_joint) in enumerate(LEFT_RIGHT):
        rows = swapped[:, p]
        for flags in (inferred, was_missing):
            flags[rows, left_joint], flags[rows, right_joint] = flags[rows, right_joint], flags[rows, left_joint]
        if (left_joint, right_joint) == (JOINT["HandLeft"], JOINT["HandRight"]):
            hand_states[rows] = hand_states[rows][:, ::-1]
            hand_conf[rows] = hand_conf[rows][:, ::-1]

    jumps = find_jumps(unswapped, config) & ~was_missing
    jump_fraction = jumps.mean(axis=0)
    worst = int(np.argmax(jump_fraction))
    if jump_fraction[worst] > config.max_jump_fraction:
        raise UnusableTake(f"{JOINT_NAMES[worst]} jumps implausibly in "
                           f"{jump_fraction[worst]:.0%} of frames")
    bad = was_missing | jumps
    positions = fill_gaps(times, np.where(bad[..., None], 0.0, unswapped), bad)

    counts = {
        "frames": int(len(times)),
        "absent_frames": int((~present).sum()),
        "not_tracked_filled": int(((states == NOT_TRACKED) & present[:, None]).sum()),
        "implausible_filled": int(implausible.sum()),
        "inferred_kept": int((inferred & ~bad).sum()),
        "swapped_frames_repaired": int(swapped_frames.sum()),
        "jumps_repaired": int(jumps.sum()),
    }
    repaired = bad.copy()
    for p, (left_joint, right_joint) in enumerate(LEFT_RIGHT):
        repaired[:, left_joint] |= swapped[:, p]
        repaired[:, right_joint] |= swapped[:, p]
    return CleanTrack(tid, positions, inferred & ~bad, repaired, hand_states, hand_conf,
                      present, counts)
