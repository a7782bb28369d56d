"""The Kinect v2 skeleton: the one definition every part of reach imports.

Joint order is the SDK's JointType order. Parents follow the 24 bones the SDK's body sample
draws, rooted at SpineBase. The hands use the SDK layout (Wrist->Thumb and Hand->HandTip),
not the Hand->Thumb->HandTip layout some NTU RGB+D graph models draw, because the SDK is what
recorded the data.
"""

from __future__ import annotations

import numpy as np

JOINT_NAMES: tuple[str, ...] = (
    "SpineBase", "SpineMid", "Neck", "Head",
    "ShoulderLeft", "ElbowLeft", "WristLeft", "HandLeft",
    "ShoulderRight", "ElbowRight", "WristRight", "HandRight",
    "HipLeft", "KneeLeft", "AnkleLeft", "FootLeft",
    "HipRight", "KneeRight", "AnkleRight", "FootRight",
    "SpineShoulder", "HandTipLeft", "ThumbLeft", "HandTipRight", "ThumbRight",
)
N_JOINTS = len(JOINT_NAMES)
JOINT = {name: i for i, name in enumerate(JOINT_NAMES)}

PARENTS: tuple[int, ...] = (
    -1, 0, 20, 2,
    20, 4, 5, 6,
    20, 8, 9, 10,
    0, 12, 13, 14,
    0, 16, 17, 18,
    1, 7, 6, 11, 10,
)
ROOT = 0

# (child, parent) for the 24 bones; a bone is named by its child joint.
BONES: tuple[tuple[int, int], ...] = tuple((j, p) for j, p in enumerate(PARENTS) if p >= 0)


def _topological_order() -> tuple[int, ...]:
    order, placed = [ROOT], {ROOT}
    while len(order) < N_JOINTS:
        for j, p in enumerate(PARENTS):
            if j not in placed and p in placed:
                order.append(j)
                placed.add(j)
    return tuple(order)


# Joints ordered so that every parent comes before its children (for forward kinematics).
TOPOLOGICAL_ORDER: tuple[int, ...] = _topological_order()

CHILDREN: tuple[tuple[int, ...], ...] = tuple(
    tuple(c for c, p in enumerate(PARENTS) if p == j) for j in range(N_JOINTS)
)

# Left/right pairs, for mirroring and swap detection.
LEFT_RIGHT: tuple[tuple[int, int], ...] = tuple(
    (JOINT[n], JOINT[n.replace("Left", "Right")]) for n in JOINT_NAMES if "Left" in n
)


def mirror_index() -> np.ndarray:
    """Permutation mapping each joint to its left/right counterpart (itself on the midline)."""
    perm = np.arange(N_JOINTS)
    for left, right in LEFT_RIGHT:
        perm[left], perm[right] = right, left
    return perm


# Joint groups used by the tracking-quality figures (docs/reference/kinect.md's jitter table).
JOINT_GROUPS: dict[str, tuple[int, ...]] = {
    "spine_head": tuple(JOINT[n] for n in ("SpineBase", "SpineMid", "Neck", "Head", "SpineShoulder")),
    "arms": tuple(JOINT[n] for n in ("ShoulderLeft", "ShoulderRight", "ElbowLeft", "ElbowRight")),
    "hands": tuple(JOINT[n] for n in (
        "WristLeft", "WristRight", "HandLeft", "HandRight",
        "HandTipLeft", "HandTipRight", "ThumbLeft", "ThumbRight")),
    "legs": tuple(JOINT[n] for n in ("HipLeft", "HipRight", "KneeLeft", "KneeRight")),
    "feet": tuple(JOINT[n] for n in ("AnkleLeft", "AnkleRight", "FootLeft", "FootRight")),
}

# TrackingState values.
NOT_TRACKED, INFERRED, TRACKED = 0, 1, 2
# HandState values.
HAND_UNKNOWN, HAND_NOT_TRACKED, HAND_OPEN, HAND_CLOSED, HAND_LASSO = 0, 1, 2, 3, 4

MAX_BODIES = 6
# The sensor's frame rate (Hz): the Kinect v2's depth, infrared and body streams run at 30
# frames per second (Microsoft's Kinect for Windows v2 sensor specification; the colour camera
# runs at 30, or 15 in low light). The one definition of it: what a recording really ran at is
# measured from its timestamps (capture.takefile.Take.fps).
KINECT_FPS = 30.0
HAND_LEFT, HAND_RIGHT = JOINT["HandLeft"], JOINT["HandRight"]
FEET = (JOINT["FootLeft"], JOINT["FootRight"])
# Which hand carries the object: the left, the right, or both (their midpoint is the carried point).
HANDS = ("left", "right", "both")


def bone_lengths(positions: np.ndarray) -> np.ndarray:
    """Bone lengths (..., 25) of positions (..., 25, 3); 0 for the root."""
    parents = np.array([p if p >= 0 else 0 for p in PARENTS])
    return np.linalg.norm(positions - positions[..., parents, :], axis=-1)


def hand_point(positions, hands: str):
    """The carrying hand's position (..., 3): HandLeft, HandRight, or their midpoint for
    two-handed carries ("both")."""
    if hands == "left":
        return positions[..., HAND_LEFT, :]
    if hands == "right":
        return positions[..., HAND_RIGHT, :]
    return 0.5 * (positions[..., HAND_LEFT, :] + positions[..., HAND_RIGHT, :])
