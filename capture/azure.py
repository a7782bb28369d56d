"""Live Azure Kinect or Orbbec Femto through pykinect_azure, mapped to Kinect v2 joints and space.

The body tracking SDK gives 32 joints in millimetres in the depth camera's frame (+X right,
+Y down, +Z forward, the camera tilted about 6 degrees down). Each Kinect v2 joint takes the
Azure joint of the same name (kinect.md's table; SpineShoulder comes from SPINE_CHEST, which
sits lower), and positions become v2 camera space (+X to the sensor's left, +Y up, metres) by
negating X and Y, scaling by 1/1000 and undoing the tilt. The mapping has not been checked on a
device: a take's metadata says so.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from ..errors import ReachError
from .frames import Body, BodyFrame, TakePlan
from .skeleton import INFERRED, N_JOINTS, NOT_TRACKED, TRACKED

AZURE_TO_V2 = (0, 1, 3, 26, 5, 6, 7, 8, 12, 13, 14, 15, 18, 19, 20, 21,
               22, 23, 24, 25, 2, 9, 10, 16, 17)
# K4ABT confidence levels: NONE, LOW, MEDIUM, HIGH.
CONFIDENCE_TO_STATE = {0: NOT_TRACKED, 1: INFERRED, 2: TRACKED, 3: TRACKED}
DEFAULT_TILT_DEG = 6.0


def azure_to_v2(joints_mm: np.ndarray, tilt_deg: float = DEFAULT_TILT_DEG) -> np.ndarray:
    """(32, 3) Azure joints in mm -> (25, 3) Kinect v2 camera space in metres."""
    p = np.asarray(joints_mm, np.float64)[list(AZURE_TO_V2)] / 1000.0
    p = p * np.array([-1.0, -1.0, 1.0])
    a = math.radians(tilt_deg)
    # The camera looks down by `tilt`: rotate about X by the same angle to level it.
    rot = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    return (p @ rot.T).astype(np.float32)


def open_tracker():
    try:
        import pykinect_azure as pykinect  # type: ignore
    except ImportError:
        raise ReachError("the azure source needs pykinect_azure and the Azure Kinect body "
                         "tracking SDK: pip install 'reach[azure]'") from None
    pykinect.initialize_libraries(track_body=True)
    config = pykinect.default_configuration
    device = pykinect.start_device(config=config)
    return device, device.start_body_tracker()


class AzureSource:
    kind = "azure"
    paced = False

    def __init__(self, device=None, body_tracker=None, tilt_deg: float = DEFAULT_TILT_DEG):
        if device is None or body_tracker is None:
            device, body_tracker = open_tracker()
        self.device, self.tracker, self.tilt_deg = device, body_tracker, tilt_deg
        self._stop = threading.Event()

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
            bodies = []
            for i in range(body_frame.get_num_bodies()):
                body = body_frame.get_body(i)
                mm = np.array([[j.position.x, j.position.y, j.position.z] for j in body.joints])
                conf = [CONFIDENCE_TO_STATE.get(int(j.confidence_level), NOT_TRACKED) for j in body.joints]
                states = np.array([conf[a] for a in AZURE_TO_V2], np.int8)
                bodies.append(Body(int(body.id), azure_to_v2(mm, self.tilt_deg), states))
            yield BodyFrame(usec * 10, bodies, None)

    def stop(self) -> None:
        self._stop.set()

    def take_metadata(self) -> dict:
        return {"sensor": {"kind": "azure"}, "joint_mapping": "azure-to-kinect2, unchecked on a device",
                "tilt_deg": self.tilt_deg}


assert len(AZURE_TO_V2) == N_JOINTS
