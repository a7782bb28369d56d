"""Live sensor sources, driven by fake runtimes with the SDKs' surfaces."""

from types import SimpleNamespace

import numpy as np
import pytest

from reach.capture.azure import AZURE_TO_V2, AzureSource, azure_to_v2
from reach.capture.kinect2 import FRAME_TICKS, Kinect2Source
from reach.capture.recorder import record_take
from reach.capture.session import Session
from reach.core.frames import TakePlan
from reach.core.skeleton import JOINT_NAMES, N_JOINTS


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

    from reach.core.errors import ReachError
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
# Azure joint of the same name; SpineShoulder takes SPINE_CHEST (docs/reference/kinect.md).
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


# --- colour ------------------------------------------------------------------------------------

def _known_colour_camera():
    """A colour camera written out by hand (not the code's nominal one): intrinsics, OpenCV
    distortion, and a pose a few centimetres from the skeleton's origin, turned slightly."""
    import cv2

    rot, _ = cv2.Rodrigues(np.array([0.01, -0.02, 0.005]))
    colour_to_camera = np.eye(4)
    colour_to_camera[:3, :3] = np.diag([-1.0, -1.0, 1.0]) @ rot
    colour_to_camera[:3, 3] = (-0.052, 0.004, 0.002)
    return {"width": 1920, "height": 1080, "fx": 1051.0, "fy": 1053.5, "cx": 955.0, "cy": 544.0,
            "distortion": [0.04, -0.03, 0.0008, -0.0004, 0.01], "colour_to_camera": colour_to_camera}


class FakeKinectColourRuntime(FakeKinectRuntime):
    """Adds the colour reader (flat BGRA 1920x1080, only the latest frame, its RelativeTime)
    and the coordinate mapper (camera space -> colour pixels) of a known camera."""

    def __init__(self, joints, schedule, camera):
        super().__init__(joints, schedule)
        self.camera = camera
        self.colour_i = 0
        self._mapper = SimpleNamespace(MapCameraPointToColorSpace=self._map)

    def _map(self, p):
        import cv2

        t = np.asarray(self.camera["colour_to_camera"])
        inv = np.linalg.inv(t)
        x = inv[:3, :3] @ np.array([p.x, p.y, p.z]) + inv[:3, 3]
        if x[2] <= 0:
            return SimpleNamespace(x=-np.inf, y=-np.inf)
        k = np.array([[self.camera["fx"], 0, self.camera["cx"]], [0, self.camera["fy"], self.camera["cy"]],
                      [0, 0, 1]])
        uv, _ = cv2.projectPoints(x.reshape(1, 1, 3), np.zeros(3), np.zeros(3), k,
                                  np.array(self.camera["distortion"]))
        return SimpleNamespace(x=float(uv[0, 0, 0]), y=float(uv[0, 0, 1]))

    def has_new_color_frame(self):
        return self.i < len(self.schedule)

    def get_last_color_frame(self):
        self.colour_i += 1
        frame = np.empty((1080, 1920, 4), np.uint8)
        frame[...] = (10 * self.colour_i, 200 - 10 * self.colour_i, 77, 255)  # B, G, R, A
        return frame.reshape(-1)

    def get_last_color_frame_relative_time(self):
        return 5_000_000 + 120_000 + self.colour_i * FRAME_TICKS


def test_kinect2_colour_frames_and_camera_from_the_mapper(tmp_path):
    rng = np.random.default_rng(3)
    joints = rng.normal(size=(20, 25, 3)).astype(np.float32)
    schedule = [0, 1, 1, 2, 3, 4]  # one repeat: its colour frame is superseded by the next
    camera = _known_colour_camera()
    source = Kinect2Source(runtime=FakeKinectColourRuntime(joints, schedule, camera), poll_interval_s=0,
                           colour=True)
    session = Session.create_or_open(tmp_path / "S", consent_video="video form 12")
    result = record_take(session, source, TakePlan(1), colour=True)
    take = session.read_take(result.take_id)
    assert take.n_frames == 5 and take.sidecar["colour"] == {"frames": 5, "drops": 0}
    assert take.sidecar["colour_superseded"] == 1
    from reach.capture.colour import read_colour
    stream = read_colour(session.colour_path(result.take_id))
    assert stream.status == "complete" and stream.n_frames == 5
    # Colour frames 1, 2, (3 superseded by) 4, 5, 6 with their own RelativeTime.
    expected = [5_000_000 + 120_000 + c * FRAME_TICKS for c in (1, 2, 4, 5, 6)]
    np.testing.assert_array_equal(stream.device_timestamps, expected)
    image = stream.frame(2)
    assert image.shape == (720, 1280, 3)  # stored at the default --colour-size
    np.testing.assert_allclose(image.reshape(-1, 3).mean(0), [40, 160, 77], atol=2)
    # The camera model fitted to the mapper is the camera the mapper came from.
    fitted = take.metadata["colour_camera"]
    assert fitted == stream.camera
    for key, tol in (("fx", 1.0), ("fy", 1.0), ("cx", 1.0), ("cy", 1.0)):
        assert abs(fitted[key] - camera[key]) < tol, key
    np.testing.assert_allclose(np.array(fitted["colour_to_camera"]), camera["colour_to_camera"], atol=2e-3)


def test_kinect2_colour_needs_a_runtime_with_colour_times():
    from reach.core.errors import ReachError
    runtime = FakeKinectRuntime(np.zeros((2, 25, 3)), [0, 1])
    with pytest.raises(ReachError, match="RelativeTime"):
        Kinect2Source(runtime=runtime, colour=True)


def _k4a_calibration(camera, tilt_free_extrinsics_mm):
    """A k4a_calibration_t as pykinect_azure exposes it: colour intrinsics and the colour ->
    depth extrinsics (rotation row-major, translation in mm)."""
    rot, trans = tilt_free_extrinsics_mm
    param = SimpleNamespace(cx=camera["cx"], cy=camera["cy"], fx=camera["fx"], fy=camera["fy"],
                            k1=camera["distortion"][0], k2=camera["distortion"][1], k3=camera["distortion"][4],
                            k4=0.0, k5=0.0, k6=0.0, p1=camera["distortion"][2], p2=camera["distortion"][3])
    cc = SimpleNamespace(intrinsics=SimpleNamespace(parameters=SimpleNamespace(param=param)),
                         resolution_width=camera["width"], resolution_height=camera["height"])
    colour_to_depth = SimpleNamespace(rotation=list(np.asarray(rot).ravel()), translation=list(trans))
    extrinsics = [[None, None], [colour_to_depth, None]]
    return SimpleNamespace(_handle=SimpleNamespace(color_camera_calibration=cc, extrinsics=extrinsics))


def test_azure_colour_frames_and_camera_from_the_calibration(tmp_path):
    camera = _known_colour_camera()
    rot = np.array([[1, 0, 0], [0, 0.99452, 0.10453], [0, -0.10453, 0.99452]])  # ~6 deg about X
    trans_mm = [-32.0, -2.1, 4.0]
    bodies_mm = np.random.default_rng(4).uniform(-500, 2500, size=(3, 32, 3))
    frames = []
    for t in range(3):
        joints = [SimpleNamespace(position=SimpleNamespace(x=p[0], y=p[1], z=p[2]), confidence_level=2)
                  for p in bodies_mm[t]]
        frames.append((2_000_000 + t * 33_333, [SimpleNamespace(id=3, joints=joints)]))
    fake = FakeAzure(frames)
    fake.calibration = _k4a_calibration(camera, (rot, trans_mm))

    def capture():
        k = fake.i
        usec = 2_000_000 + k * 33_333 + 150
        bgra = np.zeros((1080, 1920, 4), np.uint8)
        bgra[..., 2] = 60 + 50 * k  # red rises frame by frame
        return SimpleNamespace(get_color_image=lambda: (True, bgra),
                               get_color_image_object=lambda: SimpleNamespace(get_device_timestamp_usec=lambda: usec))

    device_update = fake.update
    fake.update = lambda: None if device_update() is None else capture()
    source = AzureSource(device=fake, body_tracker=SimpleNamespace(update=fake.tracker_update), tilt_deg=0.0,
                         colour=True)
    session = Session.create_or_open(tmp_path / "S", consent_video="V-1")
    take = session.read_take(record_take(session, source, TakePlan(1), colour=True).take_id)
    from reach.capture.colour import read_colour
    stream = read_colour(session.colour_path(take.take_id))
    np.testing.assert_array_equal(stream.device_timestamps, [(2_000_000 + t * 33_333 + 150) * 10 for t in range(3)])
    assert [round(float(stream.frame(t)[..., 2].mean())) for t in range(3)] == [60, 110, 160]
    model = take.metadata["colour_camera"]
    assert (model["fx"], model["cy"], model["distortion"]) == (camera["fx"], camera["cy"], camera["distortion"])
    # A point 1 m in front of the colour camera: in depth-camera mm it is R (0, 0, 1000) + t,
    # and in v2 space (tilt 0) X and Y flip sign and mm become m.
    in_depth = rot @ np.array([0, 0, 1000.0]) + trans_mm
    expected = np.array([-in_depth[0], -in_depth[1], in_depth[2]]) / 1000
    got = np.array(model["colour_to_camera"]) @ [0, 0, 1, 1]
    np.testing.assert_allclose(got[:3], expected, atol=1e-9)


def test_azure_malformed_calibration_is_one_line(tmp_path):
    from reach.capture.colour import ColourError
    fake = FakeAzure([])
    fake.calibration = SimpleNamespace(_handle=SimpleNamespace())
    source = AzureSource(device=fake, body_tracker=SimpleNamespace(update=fake.tracker_update), colour=True)
    session = Session.create_or_open(tmp_path / "S", consent_video="V-1")
    with pytest.raises(ColourError, match="azure device calibration: malformed"):
        record_take(session, source, TakePlan(1), colour=True)
    assert list((tmp_path / "S" / "takes").iterdir()) == []  # nothing half-written
