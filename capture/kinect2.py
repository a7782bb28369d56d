"""Live Kinect v2 (Windows, Kinect SDK 2.0) through pykinect2 or a runtime of the same surface.

The SDK hands out only the latest body frame, so frames can be missed (the poll came late) or
seen twice (the poll came early): both are detected from the frame's RelativeTime and counted.
The runtime is imported only when this source is used; tests pass a fake runtime object.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from ..errors import ReachError
from .frames import Body, BodyFrame, TakePlan
from .skeleton import N_JOINTS

FRAME_TICKS = 333_333  # 30 Hz in 100-ns ticks


def open_runtime():
    try:
        from pykinect2 import PyKinectRuntime, PyKinectV2  # type: ignore
    except ImportError:
        raise ReachError(
            "the kinect2 source needs a Kinect v2 runtime: on Windows with the Kinect SDK 2.0, "
            "pip install 'reach[kinect2]' (kinect-next) or pykinect2") from None
    return PyKinectRuntime.PyKinectRuntime(PyKinectV2.FrameSourceTypes_Body)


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

    def __init__(self, runtime=None, poll_interval_s: float = 0.002, serial: str | None = None):
        self.runtime = runtime if runtime is not None else open_runtime()
        self.poll_interval_s = poll_interval_s
        self.serial = serial
        self._stop = threading.Event()
        self.missed_frames = 0
        self.repeated_frames = 0

    def frames(self, plan: TakePlan):
        self._stop.clear()
        self.missed_frames = self.repeated_frames = 0
        return self._poll()

    def _poll(self):
        last_time = None
        while not self._stop.is_set():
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
            yield BodyFrame(rel, bodies, floor)

    def stop(self) -> None:
        self._stop.set()

    def take_metadata(self) -> dict:
        return {"sensor": {"kind": "kinect2", "serial": self.serial}}

    def take_summary(self) -> dict:
        """Known once the take has ended: goes into the sidecar."""
        return {"missed_frames": self.missed_frames, "repeated_frames": self.repeated_frames}
