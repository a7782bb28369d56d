"""The colour camera model a take carries in its metadata (`colour_camera`): intrinsics,
distortion (OpenCV's k1, k2, p1, p2, k3) and `colour_to_camera`, the 4x4 row-major transform
from colour camera coordinates (OpenCV's: x right, y down, z forward, metres) to the
skeleton's camera space. A missing or malformed calibration is a one-line error."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reach.core.checks import ValueRangeError, finite_number
from reach.core.errors import ReachError


class CalibrationError(ReachError):
    """A take's colour camera calibration is missing or malformed."""


# Compared and hashed by identity (it holds an array): a camera is one object per take.
@dataclass(frozen=True, eq=False)
class CameraModel:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, float, float, float, float]
    colour_to_camera: np.ndarray  # (4, 4)

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1]], float)

    @property
    def dist(self) -> np.ndarray:
        return np.array(self.distortion, float)

    @property
    def camera_to_colour(self) -> np.ndarray:
        return np.linalg.inv(self.colour_to_camera)

    def to_colour(self, points) -> np.ndarray:
        """Skeleton camera-space points (..., 3) in colour camera coordinates."""
        m = self.camera_to_colour
        return np.asarray(points, float) @ m[:3, :3].T + m[:3, 3]

    def to_skeleton(self, points) -> np.ndarray:
        m = self.colour_to_camera
        return np.asarray(points, float) @ m[:3, :3].T + m[:3, 3]

    def project(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (..., 2) and depth (...,) of skeleton camera-space points (no distortion:
        for drawing; pose estimation goes through OpenCV with the distortion)."""
        c = self.to_colour(points)
        z = c[..., 2]
        safe = np.where(z > 1e-6, z, 1e-6)
        uv = np.stack([self.fx * c[..., 0] / safe + self.cx, self.fy * c[..., 1] / safe + self.cy], -1)
        return uv, z

    def scaled(self, width: int, height: int) -> CameraModel:
        """The same camera for frames stored at another size (intrinsics scale with it)."""
        sx, sy = width / self.width, height / self.height
        return CameraModel(width, height, self.fx * sx, self.fy * sy, (self.cx + 0.5) * sx - 0.5,
                           (self.cy + 0.5) * sy - 0.5, self.distortion, self.colour_to_camera)

    def as_metadata(self) -> dict:
        return {"width": self.width, "height": self.height, "fx": self.fx, "fy": self.fy,
                "cx": self.cx, "cy": self.cy, "distortion": list(self.distortion),
                "colour_to_camera": [[float(v) for v in row] for row in self.colour_to_camera]}

    @classmethod
    def from_metadata(cls, meta, where: str = "take") -> CameraModel:
        """The camera from a take's `colour_camera` metadata; CalibrationError naming `where`
        and the field when it is missing or malformed."""
        if meta is None:
            raise CalibrationError(f"{where}: no colour camera calibration (colour_camera)")
        if not isinstance(meta, dict):
            raise CalibrationError(f"{where}: colour_camera must be an object, not {type(meta).__name__}")
        try:
            w, h = meta["width"], meta["height"]
            if not all(isinstance(v, int) and not isinstance(v, bool) and 16 <= v <= 16384 for v in (w, h)):
                raise ValueRangeError(f"width and height must be whole numbers of pixels, not {w!r}, {h!r}")
            fx, fy = (finite_number(meta[k], f"colour_camera.{k}", low=1.0, high=1e5) for k in ("fx", "fy"))
            cx = finite_number(meta["cx"], "colour_camera.cx", low=0.0, high=float(w))
            cy = finite_number(meta["cy"], "colour_camera.cy", low=0.0, high=float(h))
            dist = meta.get("distortion", [0, 0, 0, 0, 0])
            if not isinstance(dist, list) or len(dist) != 5:
                raise ValueRangeError("colour_camera.distortion must be [k1, k2, p1, p2, k3]")
            dist = tuple(finite_number(v, "colour_camera.distortion", low=-100, high=100) for v in dist)
            m = meta["colour_to_camera"]
            if (not isinstance(m, list) or len(m) != 4
                    or not all(isinstance(r, list) and len(r) == 4 for r in m)):
                raise ValueRangeError("colour_camera.colour_to_camera must be a 4x4 list of rows")
            m = np.array([[finite_number(v, "colour_camera.colour_to_camera", low=-100, high=100)
                           for v in r] for r in m])
            r = m[:3, :3]
            if not np.allclose(r @ r.T, np.eye(3), atol=1e-3) or not np.allclose(m[3], [0, 0, 0, 1]):
                raise ValueRangeError("colour_camera.colour_to_camera is not a rigid transform")
        except KeyError as exc:
            raise CalibrationError(f"{where}: colour_camera lacks {exc.args[0]!r}") from None
        except ValueRangeError as exc:
            raise CalibrationError(f"{where}: {exc}") from None
        return cls(int(w), int(h), fx, fy, cx, cy, dist, m)


def box_in_frame(camera: CameraModel, size, centre, rotation=None, pad_m: float = 0.0) -> bool:
    """Whether a box of `size` (w, h, d metres), centred at `centre` (skeleton camera space),
    lies wholly inside the camera's frame: all eight corners in front of the lens and within
    the image. `rotation` (3x3, box frame -> camera space) turns it; without one, any turn
    about the up axis is allowed for (the box's footprint widened to its diagonal). `pad_m`
    grows the box on every side, for a box whose place is known only to a few centimetres."""
    half = 0.5 * np.asarray(size, float)
    if rotation is None:
        r = float(np.hypot(half[0], half[2]))
        half = np.array([r, half[1], r])
        rotation = np.eye(3)
    half = half + float(pad_m)
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * half
    uv, depth = camera.project(np.asarray(centre, float) + corners @ np.asarray(rotation, float).T)
    return bool((depth > 0.05).all() and (uv >= 0).all() and (uv[:, 0] <= camera.width - 1).all()
                and (uv[:, 1] <= camera.height - 1).all())
