"""Live Kinect v2 (Windows, Kinect SDK 2.0) through pykinect2 or a runtime of the same surface.

The SDK hands out only the latest body frame, so frames can be missed (the poll came late) or
seen twice (the poll came early): both are detected from the frame's RelativeTime and counted.
The runtime is imported only when this source is used; tests pass a fake runtime object.

Colour (`colour=True`): the SDK's colour reader gives 1920x1080 BGRA frames; each is handed on
with the next body frame, with its own RelativeTime. pykinect2 does not expose a colour
frame's RelativeTime, so the runtime must (`get_last_color_frame_relative_time()`, as a
kinect-next adapter does); without it colour is refused rather than given made-up times. The
colour camera model is fitted to the SDK's coordinate mapper (`camera_from_mapper`): the SDK
publishes no colour intrinsics, but it maps any camera-space point to colour pixels, and a
pinhole camera with distortion fitted to a grid of such points reproduces it.
"""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import numpy as np

from reach.capture.colour import CV_TO_KINECT, ColourError, check_camera
from reach.core.errors import ReachError
from reach.core.frames import TICKS_PER_FRAME, Body, ColourImage, SensorFrame, TakePlan
from reach.core.skeleton import N_JOINTS

FRAME_TICKS = TICKS_PER_FRAME  # one frame at 30 Hz in 100-ns ticks
COLOUR_SIZE = (1920, 1080)


def open_runtime(colour: bool = False):
    try:
        from pykinect2 import PyKinectRuntime, PyKinectV2  # type: ignore
    except ImportError:
        raise ReachError(
            "the kinect2 source needs a Kinect v2 runtime: on Windows with the Kinect SDK 2.0, "
            "pip install 'reach[kinect2]' (kinect-next) or pykinect2") from None
    kinds = PyKinectV2.FrameSourceTypes_Body
    if colour:
        kinds |= PyKinectV2.FrameSourceTypes_Color
    return PyKinectRuntime.PyKinectRuntime(kinds)


def _camera_point(x: float, y: float, z: float):
    """A CameraSpacePoint for the mapper: the SDK's struct where pykinect2 is installed."""
    try:
        from pykinect2.PyKinectV2 import _CameraSpacePoint  # type: ignore
    except ImportError:
        return SimpleNamespace(x=x, y=y, z=z)
    return _CameraSpacePoint(x, y, z)


def camera_from_mapper(map_point, width: int = COLOUR_SIZE[0], height: int = COLOUR_SIZE[1]) -> dict:
    """The colour camera model that reproduces `map_point(x, y, z) -> (u, v)` (camera space
    metres to colour pixels, the SDK's MapCameraPointToColorSpace): a grid of points 0.8 to
    4.5 m away is mapped, and OpenCV fits intrinsics, distortion and pose to it. A mapper that
    no pinhole camera reproduces to half a pixel is refused (it is not a camera's mapping)."""
    import cv2


    xs, ys, zs = np.linspace(-1.6, 1.6, 9), np.linspace(-1.0, 1.0, 7), np.linspace(0.8, 4.5, 6)
    grid = np.array([(x * z / 2.5, y * z / 2.5, z) for z in zs for y in ys for x in xs], np.float64)
    uv = np.array([_mapped(map_point, p) for p in grid], np.float64)
    keep = np.isfinite(uv).all(1) & (uv[:, 0] >= 0) & (uv[:, 0] < width) & (uv[:, 1] >= 0) & (uv[:, 1] < height)
    if keep.sum() < 40:
        raise ColourError(f"kinect2 coordinate mapper: only {int(keep.sum())} of {len(grid)} test points "
                          "map into the colour image; cannot fit the colour camera")
    obj, img = grid[keep].astype(np.float32), uv[keep].astype(np.float32)
    f0 = width / 2 / np.tan(np.radians(42.0))
    k0 = np.array([[f0, 0, width / 2], [0, f0, height / 2], [0, 0, 1]], np.float64)
    # Start from the nominal pose (colour camera looking along the skeleton's +Z, X and Y
    # flipped): a single non-planar view needs a good start.
    rvec0, _ = cv2.Rodrigues(CV_TO_KINECT.T)
    ok, rvec, tvec = cv2.solvePnP(obj, img, k0, None, rvec0, np.zeros((3, 1)), useExtrinsicGuess=True)
    rms, k, dist, rvecs, tvecs = cv2.calibrateCamera(
        [obj], [img], (width, height), k0, np.zeros(5), [rvec], [tvec],
        flags=cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_USE_EXTRINSIC_GUESS)
    if not ok or not np.isfinite(rms) or rms > 0.5:
        raise ColourError(f"kinect2 coordinate mapper: no pinhole camera reproduces it "
                          f"(fit error {rms:.2f} px)")
    r, _ = cv2.Rodrigues(rvecs[0])
    t = np.eye(4)
    t[:3, :3] = r.T  # skeleton -> colour is x = R X + t, so colour -> skeleton is R^T (x - t)
    t[:3, 3] = (-r.T @ tvecs[0]).ravel()
    return check_camera({"width": width, "height": height, "fx": k[0, 0], "fy": k[1, 1], "cx": k[0, 2],
                         "cy": k[1, 2], "distortion": dist.ravel()[:5].tolist(),
                         "colour_to_camera": t.tolist()}, "kinect2 coordinate mapper")


def _mapped(map_point, p) -> tuple[float, float]:
    u, v = map_point(float(p[0]), float(p[1]), float(p[2]))
    return float(u), float(v)


def _body_from_sdk(b) -> Body:
    joints = np.empty((N_JOINTS, 3), np.float32)
    states = np.empty(N_JOINTS, np.int8)
    for j in range(N_JOINTS):
        joint = b.joints[j]
        joints[j] = (joint.Position.x, joint.Position.y, joint.Position.z)
        states[j] = joint.TrackingState
    return Body(
        int(b.tracking_id), joints, states,
        int(getattr(b, "hand_left_state", 0)), int(getattr(b, "hand_left_confidence", 0)),
        int(getattr(b, "hand_right_state", 0)), int(getattr(b, "hand_right_confidence", 0)),
    )


class Kinect2Source:
    kind = "kinect2"
    paced = False  # frames arrive in real time

    def __init__(self, runtime=None, poll_interval_s: float = 0.002, serial: str | None = None,
                 colour: bool = False):
        self.runtime = runtime if runtime is not None else open_runtime(colour)
        self.poll_interval_s = poll_interval_s
        self.serial = serial
        self.colour = bool(colour)
        if self.colour and not hasattr(self.runtime, "get_last_color_frame_relative_time"):
            raise ReachError("this Kinect v2 runtime gives no colour frame RelativeTime "
                             "(pykinect2 does not): use kinect-next, or capture with --no-colour")
        self._camera = None
        self._stop = threading.Event()
        self.missed_frames = 0
        self.repeated_frames = 0
        self.colour_superseded = 0

    def colour_camera(self) -> dict | None:
        """The colour camera fitted to the coordinate mapper (once per source: it is fixed)."""
        if not self.colour:
            return None
        if self._camera is None:
            mapper = self.runtime._mapper

            def map_point(x, y, z):
                p = mapper.MapCameraPointToColorSpace(_camera_point(x, y, z))
                return p.x, p.y

            self._camera = camera_from_mapper(map_point)
        return self._camera

    def _colour_frame(self):
        """The newest colour frame as a ColourImage, or None when there is none new."""
        rt = self.runtime
        if not rt.has_new_color_frame():
            return None
        data = rt.get_last_color_frame()
        w, h = COLOUR_SIZE
        if data is None or np.size(data) != w * h * 4:
            return None
        bgra = np.asarray(data, np.uint8).reshape(h, w, 4)
        return ColourImage(int(rt.get_last_color_frame_relative_time()), time.time_ns(), bgra[:, :, :3])

    def frames(self, plan: TakePlan):
        self._stop.clear()
        self.missed_frames = self.repeated_frames = self.colour_superseded = 0
        return self._poll()

    def _poll(self):
        last_time = None
        colour = None  # the newest colour frame not yet handed on
        while not self._stop.is_set():
            if self.colour:
                newest = self._colour_frame()
                if newest is not None:
                    if colour is not None:  # two colour frames between body frames
                        self.colour_superseded += 1
                    colour = newest
            if not self.runtime.has_new_body_frame():
                if getattr(self.runtime, "finished", False):
                    return
                time.sleep(self.poll_interval_s)
                continue
            frame = self.runtime.get_last_body_frame()
            if frame is None:
                continue
            rel = int(frame.relative_time)
            if last_time is not None:
                if rel <= last_time:
                    self.repeated_frames += 1
                    continue
                step = round((rel - last_time) / FRAME_TICKS)
                if step > 1:
                    self.missed_frames += step - 1
            last_time = rel
            bodies = [_body_from_sdk(b) for b in frame.bodies if b.is_tracked]
            fcp = getattr(frame, "floor_clip_plane", None)
            floor = None
            if fcp is not None:
                floor = (float(fcp.x), float(fcp.y), float(fcp.z), float(fcp.w))
                if floor == (0.0, 0.0, 0.0, 0.0):
                    floor = None
            yield SensorFrame(rel, bodies, floor, colour)
            colour = None

    def stop(self) -> None:
        self._stop.set()

    def take_metadata(self) -> dict:
        return {"sensor": {"kind": "kinect2", "serial": self.serial}}

    def take_summary(self) -> dict:
        """Known once the take has ended: goes into the sidecar."""
        out = {"missed_frames": self.missed_frames, "repeated_frames": self.repeated_frames}
        if self.colour:  # colour frames replaced by a newer one before a body frame took them
            out["colour_superseded"] = self.colour_superseded
        return out
