"""Take files: round trips, truncation recovery, damaged takes, id rules."""

import json

import numpy as np
import pytest

from reach.capture.session import Session
from reach.capture.takefile import TakeWriter, read_take, sidecar_path
from reach.core.errors import ReachError, SessionError, TakeDamagedError
from reach.core.frames import TICKS_PER_SECOND, Body, SensorFrame
from reach.core.skeleton import BONES, CHILDREN, JOINT_NAMES, N_JOINTS, PARENTS, TOPOLOGICAL_ORDER, mirror_index

BIG_ID = 72057594037931101  # NTU-style ids differ only in their last digits


def _frames(n=60, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        bodies = [Body(BIG_ID + k, rng.normal(size=(25, 3)).astype(np.float32),
                       rng.integers(0, 3, 25), 3, 1, 2, 0) for k in range(i % 3)]
        out.append(SensorFrame(10_000_000 + i * 333_333, bodies, (0.01, 0.99, 0.0, 0.8) if i % 4 else None))
    return out


def _write(path, frames, flush_interval_s=0.0, close=True):
    w = TakeWriter(path, {"take_id": path.stem, "source": "test"}, flush_interval_s=flush_interval_s)
    for f in frames:
        w.write(f)
    if close:
        w.close()
    else:
        w.abandon()
    return w


def test_skeleton_is_a_tree_rooted_at_spinebase():
    assert N_JOINTS == 25 and len(BONES) == 24 and PARENTS[0] == -1
    seen = set()
    for j in TOPOLOGICAL_ORDER:
        assert PARENTS[j] in seen or j == 0
        seen.add(j)
    assert CHILDREN[0] == (1, 12, 16) and set(CHILDREN[20]) == {2, 4, 8}
    # SDK hand layout: Wrist->Thumb, Hand->HandTip.
    assert PARENTS[JOINT_NAMES.index("ThumbLeft")] == JOINT_NAMES.index("WristLeft")
    assert PARENTS[JOINT_NAMES.index("HandTipRight")] == JOINT_NAMES.index("HandRight")
    m = mirror_index()
    assert (m[m] == np.arange(25)).all() and JOINT_NAMES[m[4]] == "ShoulderRight"


def test_round_trip_keeps_every_field(tmp_path):
    frames = _frames()
    _write(tmp_path / "0001.arrows", frames)
    take = read_take(tmp_path / "0001.arrows")
    assert take.status == "complete" and take.n_frames == len(frames)
    back = list(take.iter_frames())
    for a, b in zip(frames, back):
        assert a.timestamp == b.timestamp
        if a.floor is None:
            assert b.floor is None
        else:
            assert b.floor == pytest.approx(a.floor, abs=1e-6)
        assert [x.tracking_id for x in a.bodies] == [x.tracking_id for x in b.bodies]
        for x, y in zip(a.bodies, b.bodies):
            np.testing.assert_array_equal(x.joints, y.joints)
            np.testing.assert_array_equal(x.states, y.states)
            assert (x.hand_left_state, x.hand_left_confidence, x.hand_right_state) == \
                   (y.hand_left_state, y.hand_left_confidence, y.hand_right_state)
    assert take.tracking_id.dtype == np.int64 and BIG_ID + 1 in take.body_ids()
    side = json.loads(sidecar_path(tmp_path / "0001.arrows").read_text())
    assert side["status"] == "complete" and side["frames"] == len(frames)
    assert side["duration_s"] == pytest.approx((len(frames) - 1) * 333_333 / 1e7)
    from reach.core.fileio import sha256_file
    assert side["sha256"] == sha256_file(tmp_path / "0001.arrows")


def test_block_writes_equal_frame_writes(tmp_path):
    frames = _frames(40)
    _write(tmp_path / "0001.arrows", frames)
    a = read_take(tmp_path / "0001.arrows")
    w = TakeWriter(tmp_path / "0002.arrows", {"take_id": "0002", "source": "test"})
    half = 17
    for lo, hi in ((0, half), (half, 40)):
        part = _frames(40)[lo:hi]
        rows = [(i, b) for i, f in enumerate(part) for b in f.bodies]
        w.write_block(
            [f.timestamp for f in part], [i for i, _ in rows],
            [b.tracking_id for _, b in rows],
            np.array([b.joints for _, b in rows]).reshape(-1, 25, 3),
            np.array([b.states for _, b in rows]).reshape(-1, 25),
            np.array([(b.hand_left_state, b.hand_left_confidence, b.hand_right_state,
                       b.hand_right_confidence) for _, b in rows]).reshape(-1, 4),
            floor=[f.floor if f.floor else (np.nan,) * 4 for f in part],
            wall_time_ns=[0] * len(part))
    w.close()
    b = read_take(tmp_path / "0002.arrows")
    assert b.n_frames == a.n_frames == 40 and b.status == "complete"
    for name in ("timestamps", "row_frame", "tracking_id", "joints", "states", "hands", "floor"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_import_command_does_not_import_pandas(tmp_path):
    import subprocess
    import sys
    fixture = __import__("pathlib").Path(__file__).resolve().parents[2] / "fixtures" / "ntu"
    files = [str(p) for p in fixture.glob("*.skeleton")]
    code = (
        "import sys; from reach.cli.main import main\n"
        f"sys.argv = ['reach', 'import', {str(tmp_path / 'S')!r}, *{files!r}, '--format', 'ntu']\n"
        "try:\n    main()\nexcept SystemExit:\n    pass\n"
        "print('pandas' in sys.modules, file=sys.stderr)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.stderr.strip().splitlines()[-1] == "False", out.stderr


def test_recording_does_not_import_pandas(tmp_path):
    import subprocess
    import sys
    code = (
        f"import sys; from reach.bench.capture import bench_capture; bench_capture(200, {str(tmp_path)!r});"
        "from reach.capture.session import Session; import glob;"
        "print('pandas' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_truncated_stream_recovers_every_whole_batch(tmp_path):
    frames = _frames(80)
    path = tmp_path / "0001.arrows"
    _write(path, frames, close=False)
    data = path.read_bytes()
    # Cutting 7 bytes takes only the end-of-stream marker (8 bytes): every frame remains.
    # Cutting a third or two thirds loses the batches past the cut, never more.
    for cut, whole in ((len(data) - 7, True), (len(data) * 2 // 3, False), (len(data) // 3, False)):
        p = tmp_path / f"cut{cut}.arrows"
        p.write_bytes(data[:cut])
        take = read_take(p)
        assert take.status == "recovered"
        if whole:
            assert take.n_frames == len(frames)
        else:
            assert 0 < take.n_frames < len(frames)
        # What is recovered is exactly a prefix of what was written.
        for a, b in zip(frames, take.iter_frames()):
            assert a.timestamp == b.timestamp and len(a.bodies) == len(b.bodies)


def test_nothing_recoverable_is_damaged(tmp_path):
    frames = _frames(20)
    path = tmp_path / "0001.arrows"
    _write(path, frames)
    data = path.read_bytes()
    (tmp_path / "head.arrows").write_bytes(data[:40])
    with pytest.raises(TakeDamagedError, match="head.arrows"):
        read_take(tmp_path / "head.arrows")
    (tmp_path / "junk.arrows").write_bytes(b"\x00garbage" * 10)
    with pytest.raises(TakeDamagedError, match="junk.arrows"):
        read_take(tmp_path / "junk.arrows")


def test_sidecar_hash_mismatch_marks_damaged(tmp_path):
    path = tmp_path / "0001.arrows"
    _write(path, _frames(30))
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle] ^= 0x01  # one bit in the middle: same length, same frames, another hash
    path.write_bytes(bytes(data))
    with pytest.raises(TakeDamagedError, match="sha256"):
        read_take(path)
    # Read without verifying, the same bytes still parse: the hash alone caught it.
    assert read_take(path, verify=False).n_frames == 30


def test_sidecar_frame_count_disagreeing_marks_recovered(tmp_path):
    path = tmp_path / "0001.arrows"
    _write(path, _frames(30))
    side = json.loads(sidecar_path(path).read_text())
    side["frames"] = 31
    sidecar_path(path).write_text(json.dumps(side))
    take = read_take(path)
    assert take.status == "recovered" and "sidecar says 31 frames" in take.notes[0]


def test_take_files_are_never_overwritten(tmp_path):
    path = tmp_path / "0001.arrows"
    _write(path, _frames(5))
    with pytest.raises(FileExistsError):
        TakeWriter(path, {"take_id": "0001"})


def test_session_ids_are_never_reused(tmp_path):
    s = Session.create_or_open(tmp_path / "S", subject="P01", consent=True, consent_reference="F-7")
    for expected in ("0001", "0002"):
        take_id, path = s.new_take_path()
        assert take_id == expected
        _write(path, _frames(5))
    # A take whose stream vanished still holds its id through its sidecar.
    (s.takes_dir / "0002.arrows").unlink()
    assert s.next_take_id() == "0003"
    assert s.info["consent"] == {"recorded": True, "form_reference": "F-7", "consent_video": None}
    with pytest.raises(SessionError):
        Session.open(tmp_path / "nothing")
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "x.txt").write_text("x")
    with pytest.raises(SessionError, match="not a reach session"):
        Session.create_or_open(tmp_path / "other")


def _take_at(tmp_path, ticks, name="0001"):
    """A take of one body whose frames carry the given timestamps (100-ns ticks)."""
    body = Body(BIG_ID, np.zeros((25, 3), np.float32), np.full(25, 2))
    _write(tmp_path / f"{name}.arrows", [SensorFrame(int(t), [body]) for t in ticks])
    return read_take(tmp_path / f"{name}.arrows")


def test_take_fps_is_one_over_the_median_frame_step(tmp_path):
    """25 Hz frames (400000 ticks apart) with a dropped frame, two late ones and a stall: the
    median step is still 400000 ticks, so the rate is exactly 25 Hz."""
    steps = [400_000] * 20 + [800_000, 400_020, 399_980, 0]
    take = _take_at(tmp_path, np.concatenate([[5_000_000], 5_000_000 + np.cumsum(steps)]))
    assert take.fps == pytest.approx(TICKS_PER_SECOND / 400_000, rel=1e-12)
    assert take.fps == pytest.approx(25.0, rel=1e-12)
    # Kinect-like steps of 333333 ticks: 30.0003 Hz.
    take = _take_at(tmp_path, 10_000_000 + np.arange(30) * 333_333, "0002")
    assert take.fps == pytest.approx(10_000_000 / 333_333, rel=1e-12)


@pytest.mark.parametrize("ticks, why", [([10_000_000], "only one frame recorded"),
                                        ([10_000_000, 10_000_000], "its timestamps never increase")])
def test_take_without_a_frame_step_has_no_fps(tmp_path, ticks, why):
    take = _take_at(tmp_path, ticks, "0007")
    with pytest.raises(ReachError, match=f"take 0007 .*0007.arrows.*no frame rate: {why}"):
        _ = take.fps
