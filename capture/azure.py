"""Live Azure Kinect or Orbbec Femto through pykinect_azure, mapped to Kinect v2 joints and space.

The body tracking SDK gives 32 joints in millimetres in the depth camera's frame (+X right,
+Y down, +Z forward, the camera tilted about 6 degrees down). Each Kinect v2 joint takes the
Azure joint of the same name (docs/reference/kinect.md's table; SpineShoulder comes from SPINE_CHEST, which
sits lower), and positions become v2 camera space (+X to the sensor's left, +Y up, metres) by
negating X and Y, scaling by 1/1000 and undoing the tilt. The mapping has not been checked on a
device: a take's metadata says so.

Colour (`colour=True`): each capture's colour image (BGRA, 1080p) with its device timestamp,
and the colour camera model from the device calibration: the colour camera's intrinsics and
its extrinsics to the depth camera, carried into v2 camera space by the same flip and tilt as
the joints. The SDK's rational distortion (k1..k6, p1, p2) is stored as OpenCV's five
coefficients [k1, k2, p1, p2, k3]; k4..k6 are left out, which the metadata says when they
are not zero.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from reach.capture.colour import ColourError, check_camera
from reach.core.errors import ReachError
from reach.core.frames import Body, ColourImage, SensorFrame, TakePlan
from reach.core.skeleton import INFERRED, N_JOINTS, NOT_TRACKED, TRACKED

AZURE_TO_V2 = (0, 1, 3, 26, 5, 6, 7, 8, 12, 13, 14, 15, 18, 19, 20, 21,
               22, 23, 24, 25, 2, 9, 10, 16, 17)
# K4ABT confidence levels: NONE, LOW, MEDIUM, HIGH.
CONFIDENCE_TO_STATE = {0: NOT_TRACKED, 1: INFERRED, 2: TRACKED, 3: TRACKED}
DEFAULT_TILT_DEG = 6.0


def azure_to_v2(joints_mm: np.ndarray, tilt_deg: float = DEFAULT_TILT_DEG) -> np.ndarray:
    """(32, 3) Azure joints in mm -> (25, 3) Kinect v2 camera space in metres."""
    p = np.asarray(joints_mm, np.float64)[list(AZURE_TO_V2)] / 1000.0
    p = p * np.array([-1.0, -1.0, 1.0])
    # The camera looks down by `tilt`: rotate about X by the same angle to level it.
    return (p @ _tilt(tilt_deg).T).astype(np.float32)


def _tilt(tilt_deg: float) -> np.ndarray:
    a = math.radians(tilt_deg)
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def camera_from_calibration(calibration, tilt_deg: float = DEFAULT_TILT_DEG) -> tuple[dict, list[str]]:
    """The colour camera model from a k4a calibration (pykinect_azure's Calibration: its
    `_handle` is k4a_calibration_t), and notes on what it could not carry. Colour camera
    coordinates -> depth camera (extrinsics[COLOR][DEPTH], mm) -> v2 camera space (m)."""

    try:
        cal = calibration._handle
        cc = cal.color_camera_calibration
        p = cc.intrinsics.parameters.param
        ext = cal.extrinsics[1][0]  # K4A_CALIBRATION_TYPE_COLOR -> K4A_CALIBRATION_TYPE_DEPTH
        rot = np.array(list(ext.rotation), np.float64).reshape(3, 3)
        trans = np.array(list(ext.translation), np.float64) / 1000.0
        camera = {"width": cc.resolution_width, "height": cc.resolution_height, "fx": p.fx, "fy": p.fy,
                  "cx": p.cx, "cy": p.cy, "distortion": [p.k1, p.k2, p.p1, p.p2, p.k3]}
        extra = [float(p.k4), float(p.k5), float(p.k6)]
    except (AttributeError, IndexError, TypeError, ValueError) as exc:
        raise ColourError(f"azure device calibration: malformed or missing ({exc})") from None
    to_v2 = _tilt(tilt_deg) @ np.diag([-1.0, -1.0, 1.0])
    t = np.eye(4)
    t[:3, :3] = to_v2 @ rot
    t[:3, 3] = to_v2 @ trans
    camera["colour_to_camera"] = t.tolist()
    notes = []
    if any(v != 0 for v in extra):
        notes.append(f"rational distortion k4..k6 {extra} left out of the 5-coefficient model")
    return check_camera(camera, "azure device calibration"), notes


def open_tracker(colour: bool = False):
    try:
        import pykinect_azure as pykinect  # type: ignore
    except ImportError:
        raise ReachError("the azure source needs pykinect_azure and the Azure Kinect body "
                         "tracking SDK: pip install 'reach[azure]'") from None
    pykinect.initialize_libraries(track_body=True)
    config = pykinect.default_configuration
    if colour:
        config.color_resolution = pykinect.K4A_COLOR_RESOLUTION_1080P
        config.color_format = pykinect.K4A_IMAGE_FORMAT_COLOR_BGRA32
    device = pykinect.start_device(config=config)
    return device, device.start_body_tracker()


class AzureSource:
    kind = "azure"
    paced = False

    def __init__(self, device=None, body_tracker=None, tilt_deg: float = DEFAULT_TILT_DEG,
                 colour: bool = False):
        if device is None or body_tracker is None:
            device, body_tracker = open_tracker(colour)
        self.device, self.tracker, self.tilt_deg = device, body_tracker, tilt_deg
        self.colour = bool(colour)
        self._camera = None
        self._camera_notes: list[str] = []
        self._stop = threading.Event()

    def colour_camera(self) -> dict | None:
        if not self.colour:
            return None
        if self._camera is None:
            self._camera, self._camera_notes = camera_from_calibration(self.device.calibration, self.tilt_deg)
        return self._camera

    @staticmethod
    def _colour_of(capture):
        """The capture's colour image as a ColourImage, or None when it carries none."""
        image = capture.get_color_image_object()
        ok, bgra = capture.get_color_image()
        if not ok or bgra is None or image is None:
            return None
        usec = int(image.get_device_timestamp_usec())
        return ColourImage(usec * 10, time.time_ns(), np.asarray(bgra, np.uint8)[:, :, :3])

    def frames(self, plan: TakePlan):
        self._stop.clear()
        return self._poll()

    def _poll(self):
        last = None
        while not self._stop.is_set():
            capture = self.device.update()
            if capture is None:
                if getattr(self.device, "finished", False):
                    return
                time.sleep(0.002)
                continue
            body_frame = self.tracker.update()
            usec = int(body_frame.get_device_timestamp_usec())
            if last is not None and usec <= last:
                continue
            last = usec
            colour = self._colour_of(capture) if self.colour else None
            bodies = []
            for i in range(body_frame.get_num_bodies()):
                body = body_frame.get_body(i)
                mm = np.array([[j.position.x, j.position.y, j.position.z] for j in body.joints])
                conf = [CONFIDENCE_TO_STATE.get(int(j.confidence_level), NOT_TRACKED) for j in body.joints]
                states = np.array([conf[a] for a in AZURE_TO_V2], np.int8)
                bodies.append(Body(int(body.id), azure_to_v2(mm, self.tilt_deg), states))
            yield SensorFrame(usec * 10, bodies, None, colour)

    def stop(self) -> None:
        self._stop.set()

    def take_metadata(self) -> dict:
        out = {"sensor": {"kind": "azure"}, "joint_mapping": "azure-to-kinect2, unchecked on a device",
               "tilt_deg": self.tilt_deg}
        if self._camera_notes:
            out["colour_camera_notes"] = list(self._camera_notes)
        return out


assert len(AZURE_TO_V2) == N_JOINTS
