"""The body frame: the one definition of the floor plane, the levelling rotation and the
camera <-> body transform that the dataset, the denoiser, the studio and the previews use.

Camera space is the Kinect's: metres, the sensor at the origin, y up as the sensor is mounted
(a tilted sensor tilts the floor). The body frame of a take is camera space levelled, so the
floor's normal is +y (the smallest rotation, no turn about the vertical), and then shifted so
the actor's root at the first frame of the action (the stance) is the origin:

    body = camera @ rotation.T - origin          camera = (body + origin) @ rotation

`origin` is the stance's root in levelled coordinates. A take with no trustworthy floor plane
is not levelled (rotation = identity).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reach.core.geometry import rotation_between
from reach.core.skeleton import FEET

UP = np.array([0.0, 1.0, 0.0])
# A floor normal whose y part is under this fraction of its length is a sensor glitch.
MIN_UPRIGHTNESS = 0.7
# Without a floor plane, the floor is this low percentile of the feet's heights, which sits a
# few cm above the floor.
FEET_PERCENTILE = 5.0


def levelling_rotation(normal) -> np.ndarray:
    """The smallest rotation taking the floor's normal to +y (no turn about the vertical):
    geometry.rotation_between, the one definition of it."""
    return rotation_between(normal, UP)


def floor_plane(floor) -> np.ndarray | None:
    """The take's floor clip plane (nx, ny, nz, w), unit normal, as the median over the frames
    (F, 4) that have one, or None: no frame has one, or the normal is not roughly up."""
    floor = np.asarray(floor)
    rows = floor[np.isfinite(floor).all(axis=1)]
    if not len(rows):
        return None
    plane = np.median(rows.astype(np.float64), axis=0)
    norm = np.linalg.norm(plane[:3])
    if norm < 1e-6 or plane[1] / norm < MIN_UPRIGHTNESS:
        return None
    return plane / norm


@dataclass(frozen=True)
class BodyFrame:
    """A take's body frame: `rotation` (3, 3) levels camera space, `origin` (3,) is the
    stance's root in levelled coordinates, `plane` the floor plane it was levelled by (None:
    not levelled)."""

    rotation: np.ndarray
    origin: np.ndarray
    plane: np.ndarray | None = None

    @classmethod
    def of(cls, take, stance_root) -> BodyFrame:
        """The body frame of `take` (anything with a `floor` array (F, 4), NaN where absent):
        levelled by its floor plane (floor_plane), with `stance_root`, the actor's root joint
        (camera space) at the first frame of the action, as the origin."""
        plane = floor_plane(take.floor)
        rotation = levelling_rotation(plane[:3]) if plane is not None else np.eye(3)
        origin = np.asarray(stance_root, np.float64) @ rotation.T
        return cls(rotation, origin.copy(), plane)

    def to_body(self, camera) -> np.ndarray:
        """Camera-space points (..., 3) in the body frame."""
        return np.asarray(camera, np.float64) @ self.rotation.T - self.origin

    def to_camera(self, body) -> np.ndarray:
        """Body-frame points (..., 3) in camera space: to_body's inverse."""
        return (np.asarray(body, np.float64) + self.origin) @ self.rotation

    def floor_y(self, body_positions) -> float:
        """The floor's height in the body frame: the floor plane's where there is one, else the
        low percentile of the feet's heights in `body_positions` (F, 25, 3), body frame."""
        if self.plane is not None:
            # Levelled, the plane n.x + w = 0 is y = -w.
            return float(-self.plane[3] - self.origin[1])
        return float(np.percentile(np.asarray(body_positions)[:, list(FEET), 1], FEET_PERCENTILE))


__all__ = ["BodyFrame", "floor_plane", "levelling_rotation", "UP"]
