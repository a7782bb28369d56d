"""Live sensor sources, driven by fake runtimes with the SDKs' surfaces."""

from types import SimpleNamespace

import numpy as np
import pytest

from reach.capture.azure import AZURE_TO_V2, AzureSource, azure_to_v2
from reach.capture.frames import TakePlan
from reach.capture.kinect2 import FRAME_TICKS, Kinect2Source
from reach.capture.recorder import record_take
from reach.capture.session import Session
from reach.capture.skeleton import JOINT_NAMES, N_JOINTS


def _sdk_body(tracking_id, joints, states, tracked=True):
    sdk_joints = [SimpleNamespace(Position=SimpleNamespace(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                                  TrackingState=int(s))
                  for p, s in zip(joints, states)]
    return SimpleNamespace(is_tracked=tracked, tracking_id=tracking_id, joints=sdk_joints,
                           hand_left_state=3, hand_left_confidence=1, hand_right_state=2, hand_right_confidence=0)


class FakeKinectRuntime:
    """pykinect2's PyKinectRuntime surface: only the latest frame is ever available, so a
    fast poll sees frames twice and a slow one misses some. `schedule` says, per poll, which
    sensor frame is the latest."""

    def __init__(self, joints, schedule):
        self.joints, self.schedule, self.i = joints, schedule, 0
        self.finished = False

    def has_new_body_frame(self):
        if self.i >= len(self.schedule):
            self.finished = True
            return False
        return True

    def get_last_body_frame(self):
        k = self.schedule[self.i]
        self.i += 1
        bodies = [_sdk_body(0, np.zeros((25, 3)), np.zeros(25), tracked=False)] * 5
        bodies.append(_sdk_body(72057594037931101, self.joints[k], np.full(25, 2)))
        return SimpleNamespace(bodies=bodies, relative_time=5_000_000 + k * FRAME_TICKS,
                  floor_clip_plane=SimpleNamespace(x=0.0, y=0.99, z=0.1, w=0.8))


def test_kinect2_detects_missed_and_repeated_frames(tmp_path):
    rng = np.random.default_rng(0)
    joints = rng.normal(size=(20, 25, 3)).astype(np.float32)
    schedule = [0, 1, 1, 2, 4, 5, 5, 5, 6, 9, 10]  # repeats of 1 and 5; 3, 7 and 8 missed
    source = Kinect2Source(runtime=FakeKinectRuntime(joints, schedule), poll_interval_s=0)
    session = Session.create_or_open(tmp_path / "S")
    result = record_take(session, source, TakePlan(1))
    take = session.read_take(result.take_id)
    assert take.n_frames == 8 and take.status == "complete"
    assert take.sidecar["missed_frames"] == 3 and take.sidecar["repeated_frames"] == 3
    assert take.body_ids() == [72057594037931101]  # untracked slots are not bodies
    np.testing.assert_array_equal(take.joints[4], joints[5])
    assert take.floor[0] == pytest.approx([0.0, 0.99, 0.1, 0.8])
    assert take.metadata["source"] == "kinect2"


def test_kinect2_without_runtime_says_what_to_install(monkeypatch):
    import builtins

    from reach.errors import ReachError
    real_import = builtins.__import__

    def no_pykinect(name, *a, **k):
        if name.startswith("pykinect2"):
            raise ImportError(name)
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_pykinect)
    with pytest.raises(ReachError, match="kinect2"):
        Kinect2Source()


class FakeAzure:
    """pykinect_azure's device and body tracker surface, replaying 32-joint bodies in mm."""

    def __init__(self, frames):
        self.frames, self.i, self.finished = frames, -1, False

    # device
    def update(self):
        self.i += 1
        if self.i >= len(self.frames):
            self.finished = True
            return None
        return object()

    # tracker
    def tracker_update(self):
        usec, bodies = self.frames[self.i]
        return SimpleNamespace(get_device_timestamp_usec=lambda: usec, get_num_bodies=lambda: len(bodies),
                  get_body=lambda k: bodies[k])


# Written out by hand, not taken from the table under test: (Kinect v2 JointType name and
# number, Azure Kinect body-tracking k4abt_joint_id_t name and number). Each v2 joint takes the
# Azure joint of the same name; SpineShoulder takes SPINE_CHEST (kinect.md).
V2_FROM_AZURE = [
    ("SpineBase", 0, "PELVIS", 0), ("SpineMid", 1, "SPINE_NAVEL", 1), ("Neck", 2, "NECK", 3),
    ("Head", 3, "HEAD", 26), ("ShoulderLeft", 4, "SHOULDER_LEFT", 5), ("ElbowLeft", 5, "ELBOW_LEFT", 6),
    ("WristLeft", 6, "WRIST_LEFT", 7), ("HandLeft", 7, "HAND_LEFT", 8),
    ("ShoulderRight", 8, "SHOULDER_RIGHT", 12), ("ElbowRight", 9, "ELBOW_RIGHT", 13),
    ("WristRight", 10, "WRIST_RIGHT", 14), ("HandRight", 11, "HAND_RIGHT", 15),
    ("HipLeft", 12, "HIP_LEFT", 18), ("KneeLeft", 13, "KNEE_LEFT", 19), ("AnkleLeft", 14, "ANKLE_LEFT", 20),
    ("FootLeft", 15, "FOOT_LEFT", 21), ("HipRight", 16, "HIP_RIGHT", 22), ("KneeRight", 17, "KNEE_RIGHT", 23),
    ("AnkleRight", 18, "ANKLE_RIGHT", 24), ("FootRight", 19, "FOOT_RIGHT", 25),
    ("SpineShoulder", 20, "SPINE_CHEST", 2), ("HandTipLeft", 21, "HANDTIP_LEFT", 9),
    ("ThumbLeft", 22, "THUMB_LEFT", 10), ("HandTipRight", 23, "HANDTIP_RIGHT", 16),
    ("ThumbRight", 24, "THUMB_RIGHT", 17),
]
# K4ABT confidence NONE, LOW, MEDIUM, HIGH -> v2 NotTracked, Inferred, Tracked, Tracked.
V2_STATE_OF_CONFIDENCE = {0: 0, 1: 1, 2: 2, 3: 2}


def test_azure_maps_joints_and_space(tmp_path):
    rng = np.random.default_rng(1)
    mm = rng.uniform(-800, 2500, size=(4, 32, 3))
    conf = rng.integers(0, 4, size=(4, 32))
    frames = []
    for t in range(4):
        azure_joints = [SimpleNamespace(position=SimpleNamespace(x=p[0], y=p[1], z=p[2]), confidence_level=c)
                        for p, c in zip(mm[t], conf[t])]
        body = SimpleNamespace(id=7, joints=azure_joints)
        frames.append((1_000_000 + t * 33_333, [body]))
    fake = FakeAzure(frames)
    tracker = SimpleNamespace(update=fake.tracker_update)
    source = AzureSource(device=fake, body_tracker=tracker, tilt_deg=0.0)
    session = Session.create_or_open(tmp_path / "S")
    take = session.read_take(record_take(session, source, TakePlan(1)).take_id)
    assert take.n_frames == 4
    assert len(V2_FROM_AZURE) == N_JOINTS == len(AZURE_TO_V2)
    assert [JOINT_NAMES[v2] for _, v2, _, _ in V2_FROM_AZURE] == [name for name, *_ in V2_FROM_AZURE]
    for v2_name, v2, azure_name, azure in V2_FROM_AZURE:
        # Azure mm, +X right, +Y down -> v2 metres, +X to the sensor's left, +Y up.
        x, y, z = mm[2][azure]
        np.testing.assert_allclose(take.joints[2][v2], [-x / 1000, -y / 1000, z / 1000], atol=1e-6,
                                   err_msg=f"v2 {v2_name} should be Azure {azure_name}")
        assert take.states[2][v2] == V2_STATE_OF_CONFIDENCE[int(conf[2][azure])], v2_name
    assert take.timestamps[1] - take.timestamps[0] == 333_330
    # The tilt correction is a rotation: it keeps bone lengths.
    tilted = azure_to_v2(mm[0], tilt_deg=6.0)
    flat = azure_to_v2(mm[0], tilt_deg=0.0)
    np.testing.assert_allclose(np.linalg.norm(tilted[1] - tilted[0]), np.linalg.norm(flat[1] - flat[0]), rtol=1e-5)
