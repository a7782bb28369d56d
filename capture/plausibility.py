"""Joint positions no body can have: imported and kept, but flagged wherever they are used.

A Kinect v2 reports a position for every joint in every frame, including joints it only
inferred or did not track at all. Those positions can be physically impossible: a real
KinectReader capture of a seated person had an inferred foot at z = -0.03 m, behind the
sensor. Such a file is still a genuine recording, so the importers keep it; what they refuse is
a file that is not what it claims to be (its structure, field counts, unparseable or
non-finite numbers, or numbers too large for the float32 a sensor writes).

How the flag travels: it is not stored. `implausible_joints` derives it from a take's joint
positions and tracking states whenever they are read, so takes keep their file format, takes
recorded before this rule get the flag too, and the rule can only ever be applied one way.
Quality counts flagged samples; cleaning (and so labelling and the dataset, which read cleaned
tracks) treats a flagged joint as missing and fills it from its neighbours in time.
"""

from __future__ import annotations

import numpy as np

from reach.core.skeleton import NOT_TRACKED

# Where a Kinect v2 can see a body: about 0.5-4.5 m deep (8 m at most), some 70 degrees across.
# Outside these bounds a position is an artefact, not a far-away person.
CAMERA_XY_LIMIT_M = 10.0
CAMERA_Z_RANGE_M = (0.0, 10.0)
# A coordinate beyond this does not fit the float32 the SDK writes: no sensor produced it.
FLOAT32_MAX = float(np.finfo(np.float32).max)


def outside_view(xyz: np.ndarray) -> np.ndarray:
    """(..., 3) positions -> (...,) bool: outside what a Kinect v2 can see (behind the sensor,
    or further than CAMERA_XY_LIMIT_M / CAMERA_Z_RANGE_M)."""
    xyz = np.asarray(xyz)
    lo, hi = CAMERA_Z_RANGE_M
    return ((np.abs(xyz[..., 0]) > CAMERA_XY_LIMIT_M) | (np.abs(xyz[..., 1]) > CAMERA_XY_LIMIT_M)
            | (xyz[..., 2] < lo) | (xyz[..., 2] > hi))


def implausible_joints(joints: np.ndarray, states: np.ndarray) -> np.ndarray:
    """(..., 25, 3) positions and (..., 25) tracking states -> (..., 25) bool: joints the sensor
    reported (Tracked or Inferred) at a place no body can be. NotTracked joints are not flagged:
    their positions mean nothing and every consumer already treats them as missing. Absent
    bodies (NaN rows from Take.track) are not flagged either."""
    joints = np.asarray(joints)
    with np.errstate(invalid="ignore"):
        odd = outside_view(joints) & np.isfinite(joints).all(axis=-1)
    return odd & (np.asarray(states) != NOT_TRACKED)


def too_large_for_float32(values: np.ndarray) -> np.ndarray:
    """Elementwise: finite numbers that would become infinite when stored as float32."""
    return np.abs(np.asarray(values, np.float64)) > FLOAT32_MAX
