"""Typed records of what a body-tracking source yields: one SensorFrame per sensor frame (the
bodies it tracked at one instant). Not to be confused with the body frame of reference,
reach.core.bodyframe.BodyFrame."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from reach.core.skeleton import HAND_UNKNOWN, KINECT_FPS, N_JOINTS

TICKS_PER_SECOND = 10_000_000  # Kinect RelativeTime is in 100-ns ticks.
# One frame at the sensor's nominal rate, in those ticks (333 333 at 30 Hz).
TICKS_PER_FRAME = round(TICKS_PER_SECOND / KINECT_FPS)


@dataclass
class Body:
    """One tracked body in one frame: camera space, metres."""

    tracking_id: int
    joints: np.ndarray  # (25, 3) float32
    states: np.ndarray  # (25,) int8: 0 NotTracked, 1 Inferred, 2 Tracked
    hand_left_state: int = HAND_UNKNOWN
    hand_left_confidence: int = 0
    hand_right_state: int = HAND_UNKNOWN
    hand_right_confidence: int = 0

    def __post_init__(self):
        self.tracking_id = int(self.tracking_id)
        self.joints = np.asarray(self.joints, dtype=np.float32).reshape(N_JOINTS, 3)
        self.states = np.asarray(self.states, dtype=np.int8).reshape(N_JOINTS)


@dataclass
class ColourImage:
    """One colour camera frame as the source delivered it, at full sensor resolution.

    The colour camera runs on its own clock: `device_timestamp` is its time in 100-ns ticks
    (the same unit as SensorFrame.timestamp, not necessarily the same instant), `host_time_ns`
    when the host received it, for lining the two streams up. A replayed frame also carries
    the JPEG and detections it was stored with, so replaying stores it unchanged."""

    device_timestamp: int
    host_time_ns: int
    image: np.ndarray  # (H, W, 3) uint8, BGR
    jpeg: bytes | None = None
    detections: dict | None = None


@dataclass
class SensorFrame:
    """One sensor frame: its RelativeTime (100-ns ticks), bodies, and floor plane if known.
    `colour`: the colour frame that arrived with it, when the source delivers colour."""

    timestamp: int
    bodies: list[Body] = field(default_factory=list)
    floor: tuple[float, float, float, float] | None = None  # unit normal x, y, z and w (m)
    colour: ColourImage | None = None

    @property
    def time_s(self) -> float:
        return self.timestamp / TICKS_PER_SECOND


@dataclass
class TakePlan:
    """What the operator is asked to record: a take's planned goals (or none)."""

    index: int  # 1-based position in the protocol, for "take k of N"
    pick: tuple[float, float, float] | None = None
    place: tuple[float, float, float] | None = None
    hands: str | None = None  # "left", "right", "both" or None (the actor chooses)


class Source(Protocol):
    """A source of body frames. `frames(plan)` yields one take's frames in order.

    Live sources yield until `stop()` is called; sim and replay sources end by themselves.
    `pace` tells the recorder whether frames should be delivered at their own timestamps
    (sim and replay under --speed) or arrive in real time already (live sensors).
    """

    kind: str

    def frames(self, plan: TakePlan) -> Iterator[SensorFrame]: ...

    def stop(self) -> None: ...

    def take_metadata(self) -> dict: ...
