"""Colour streams: capture from the simulator, replay identity, consent, drops, damage, kill -9."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from cli_helpers import reach, reach_json

from reach.capture.colour import (
    ColourError,
    ColourWriter,
    check_camera,
    colour_sidecar_path,
    nominal_kinect2_camera,
    read_colour,
)
from reach.capture.recorder import record_take
from reach.capture.session import Session
from reach.capture.sim.actor import SimSource
from reach.capture.takefile import read_take
from reach.core.errors import ReachError, TakeDamagedError
from reach.core.frames import ColourImage, TakePlan


def frame_colour(frame: int) -> tuple[int, int, int]:
    """What the test renderer paints frame `frame` (B, G, R): written out, not the code's."""
    return (frame * 7) % 256, 255 - (frame * 3) % 256, 90


def render(pose, camera, truth, frame):
    """A stand-in for the simulated camera: a flat frame whose colour says which frame it is."""
    image = np.empty((camera["height"], camera["width"], 3), np.uint8)
    image[...] = frame_colour(frame)
    return image


def _sim_session(tmp_path, name="S", takes=1, speed=None):
    session = Session.create_or_open(tmp_path / name, consent_video="video consent form 3")
    source = SimSource(seed=1, colour=True, renderer=render)
    results = [record_take(session, source, TakePlan(i + 1), speed=speed, colour=True) for i in range(takes)]
    return session, results


def test_sim_colour_capture_stores_frames_with_their_timestamps(tmp_path):
    session, (result,) = _sim_session(tmp_path, speed=2.0)
    take = session.read_take(result.take_id)
    stream = read_colour(session.colour_path(result.take_id))
    assert stream.status == "complete" and stream.n_frames == take.sidecar["colour"]["frames"]
    # Every frame delivered is stored or counted as dropped (a loaded machine drops some).
    assert stream.n_frames + stream.drops == take.n_frames and stream.n_frames > take.n_frames // 3
    # The simulator's colour camera shares the skeleton's clock: each stored frame carries the
    # timestamp of the skeleton frame it was drawn for, in order, and shows that frame.
    index = np.searchsorted(take.timestamps, stream.device_timestamps)
    np.testing.assert_array_equal(take.timestamps[index], stream.device_timestamps)
    assert (np.diff(index) > 0).all()
    for k in (0, stream.n_frames // 2, stream.n_frames - 1):
        image = stream.frame(k)
        assert image.shape == (720, 1280, 3)
        np.testing.assert_allclose(image.reshape(-1, 3).mean(0), frame_colour(int(index[k])), atol=1.5)
    assert take.metadata["colour_camera"]["width"] == 1920 and stream.camera == take.metadata["colour_camera"]
    assert stream.sidecar["sha256"] and stream.sidecar["drops"] == result.colour["drops"]


def test_replay_gives_identical_colour_frames(tmp_path):
    session, _ = _sim_session(tmp_path)
    out = tmp_path / "R"
    reach("capture", out, "--source", "replay", "--from", session.root, "--yes", "--speed", "max",
          "--video-consent", "form 3")
    for take_id in ("0001",):
        a = read_colour(session.colour_path(take_id))
        b = read_colour(Session.open(out).colour_path(take_id))
        assert b.status == "complete" and b.n_frames == a.n_frames
        np.testing.assert_array_equal(b.device_timestamps, a.device_timestamps)
        for i in range(a.n_frames):
            assert b.jpeg_bytes(i) == a.jpeg_bytes(i)
        np.testing.assert_array_equal(b.frame(a.n_frames - 1), a.frame(a.n_frames - 1))


def test_colour_needs_video_consent(tmp_path):
    proc = reach("capture", tmp_path / "S", "--source", "sim", "--colour", "--takes", 1, "--yes", check=False)
    assert proc.returncode == 2 and "video consent" in proc.stderr
    assert not (tmp_path / "S").exists()  # refused before anything was written
    session = Session.create_or_open(tmp_path / "L")
    with pytest.raises(ReachError, match="needs their consent"):
        record_take(session, SimSource(seed=0, colour=True, renderer=render), TakePlan(1), colour=True)
    assert session.take_paths() == []
    # A replay of colour takes without consent (colour on by default): skeleton only, said so.
    src, _ = _sim_session(tmp_path, "V")
    proc = reach("capture", tmp_path / "R", "--source", "replay", "--from", src.root, "--yes", "--speed", "max")
    assert "without colour" in proc.stderr
    assert sorted(p.name for p in (tmp_path / "R" / "takes").iterdir()) == ["0001.arrows", "0001.json"]


def test_video_consent_is_recorded_and_never_replaced(tmp_path):
    session = Session.create_or_open(tmp_path / "S", consent_video="V-7")
    assert session.info["consent"]["consent_video"] == "V-7"
    session.record_video_consent("V-7")
    with pytest.raises(ReachError, match="refusing to replace"):
        session.record_video_consent("V-8")
    assert Session.open(tmp_path / "S").video_consent() == "V-7"


def _image(value=128, size=(1080, 1920)):
    return np.full((*size, 3), value, np.uint8)


def test_a_slow_encoder_drops_frames_and_counts_them_never_blocking(tmp_path):
    def slow_detector(image):
        time.sleep(0.05)
        return {"ids": [], "corners": []}

    writer = ColourWriter(tmp_path / "0001.colour.arrows", nominal_kinect2_camera(), detector=slow_detector,
                          take_id="0001")
    image = _image()
    waits = []
    for i in range(60):
        t0 = time.perf_counter()
        writer.submit(ColourImage(i * 333_333, time.time_ns(), image))
        waits.append(time.perf_counter() - t0)
        time.sleep(0.005)
    sidecar = writer.close()
    assert sidecar["drops"] > 20 and sidecar["frames"] + sidecar["drops"] == 60
    assert max(waits) < 0.01  # submit never waits for the worker (it sleeps 50 ms a frame)
    stream = read_colour(tmp_path / "0001.colour.arrows")
    assert stream.n_frames == sidecar["frames"] and stream.drops == sidecar["drops"]
    assert stream.detections(0) == {"ids": [], "corners": []}


def test_detections_are_made_on_the_full_frame_and_stored(tmp_path):
    seen = []

    def detector(image):
        seen.append(image.shape)
        return {"ids": [7], "corners": [[[1.5, 2.0], [3, 4], [5, 6], [7, 8]]]}

    writer = ColourWriter(tmp_path / "0001.colour.arrows", nominal_kinect2_camera(), detector=detector)
    writer.submit(ColourImage(1, 2, _image()))
    writer.close()
    assert seen == [(1080, 1920, 3)]
    assert read_colour(tmp_path / "0001.colour.arrows").detections(0)["ids"] == [7]


def test_bad_colour_input_is_one_line_and_nothing_is_rewritten(tmp_path):
    path = tmp_path / "0001.colour.arrows"
    writer = ColourWriter(path, nominal_kinect2_camera(), size=(320, 180), flush_interval_s=0.0)
    writer.submit(ColourImage(10, 20, _image(40, (180, 320))))
    writer.submit(ColourImage(11, 21, _image(50, (180, 320)), jpeg=b"\xff\xd8 not a jpeg"))
    for i in range(40):
        writer.submit(ColourImage(100 + i, 200 + i, _image(60, (180, 320))))
        time.sleep(0.002)
    writer.close()
    stream = read_colour(path)
    assert stream.frame(0).shape == (180, 320, 3)
    with pytest.raises(ColourError) as exc:
        stream.frame(1)
    assert "colour frame 1: not a decodable JPEG" in str(exc.value) and "\n" not in str(exc.value)
    with pytest.raises(ColourError, match="no colour frame 99"):
        stream.frame(99)

    # Cut short: the complete batches before the cut read back, as recovered.
    data = path.read_bytes()
    cut = tmp_path / "0002.colour.arrows"
    cut.write_bytes(data[: len(data) * 2 // 3])
    recovered = read_colour(cut)
    assert recovered.status == "recovered" and 0 < recovered.n_frames < stream.n_frames
    assert any("cut short" in n for n in recovered.notes)
    np.testing.assert_array_equal(recovered.device_timestamps, stream.device_timestamps[: recovered.n_frames])
    assert cut.read_bytes() == data[: len(data) * 2 // 3]  # reading never rewrites

    # Changed on disk after it was recorded: damage, not silently read.
    flipped = bytearray(data)
    flipped[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(flipped))
    with pytest.raises(TakeDamagedError, match="no longer match the sha256"):
        read_colour(path)
    # Without its sidecar the same bytes read back as recovered.
    colour_sidecar_path(path).unlink()
    path.write_bytes(data)
    assert read_colour(path).status == "recovered"

    with pytest.raises(ColourError, match="recorded without colour"):
        read_colour(tmp_path / "0009.colour.arrows")
    not_colour = tmp_path / "0003.colour.arrows"
    not_colour.write_bytes(b"garbage")
    with pytest.raises(TakeDamagedError, match="no readable header"):
        read_colour(not_colour)


@pytest.mark.parametrize("change, message", [
    ({"distortion": [0.1, 0.2]}, "distortion: expected five"),
    ({"fx": float("nan")}, "fx: expected a finite number"),
    ({"fy": -3.0}, "fy: must be positive"),
    ({"colour_to_camera": [[1, 0, 0, 52], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}, "millimetres"),
    ({"colour_to_camera": [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}, "not a rigid"),
    ({"width": None}, "width: expected a finite number"),
])
def test_malformed_calibration_is_refused(change, message):
    camera = {**nominal_kinect2_camera(), **change}
    with pytest.raises(ColourError, match=message):
        check_camera(camera, "device X")
    with pytest.raises(ColourError, match="missing"):
        check_camera(None, "device X")


def test_kill_9_loses_at_most_half_a_second_of_colour(tmp_path):
    script = tmp_path / "record.py"
    script.write_text(textwrap.dedent(f"""
        import sys
        sys.path[:0] = [{str(os.path.dirname(__file__))!r}, {str(os.path.dirname(os.path.dirname(__file__)))!r}]
        from test_colour import render
        from reach.core.frames import TakePlan
        from reach.capture.recorder import record_take
        from reach.capture.session import Session
        from reach.capture.sim.actor import SimSource
        session = Session.create_or_open(sys.argv[1], consent_video="form 1")
        source = SimSource(seed=2, colour=True, renderer=render)
        for i in range(1, 4):
            record_take(session, source, TakePlan(i), speed=1.0, colour=True)
    """))
    s = tmp_path / "S"
    proc = subprocess.Popen([sys.executable, str(script), str(s)], stderr=subprocess.PIPE)
    second = s / "takes" / "0002.colour.arrows"
    deadline = time.monotonic() + 60
    while not second.exists() and time.monotonic() < deadline:
        time.sleep(0.02)
    assert second.exists(), proc.stderr.read().decode()[-2000:] if proc.poll() is not None else "no take 2"
    time.sleep(1.5)
    kill_ns = time.time_ns()
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert read_colour(s / "takes" / "0001.colour.arrows").status == "complete"
    stream = read_colour(second)
    assert stream.status == "recovered" and not colour_sidecar_path(second).exists()
    planned = [f.timestamp for f in SimSource(seed=2).simulate(TakePlan(2)).frames]
    n = stream.n_frames
    assert 0 < n < len(planned)
    np.testing.assert_array_equal(stream.device_timestamps, planned[:n])  # nothing missing before the cut
    # The first colour frame missing was handed to the colour writer less than half a second
    # before the kill: beside skeleton frame n, whose arrival the skeleton stream records
    # (or, past its end, the skeleton's last arrival plus the frames' own spacing at speed 1,
    # which a lagging recorder only makes later).
    skeleton = read_take(s / "takes" / "0002.arrows")
    if n < skeleton.n_frames:
        first_missing_ns = skeleton.wall_time_ns[n]
    else:
        last = skeleton.n_frames - 1
        first_missing_ns = skeleton.wall_time_ns[last] + (planned[n] - planned[last]) * 100
    assert kill_ns - first_missing_ns < 0.5e9
    np.testing.assert_allclose(stream.frame(n - 1).reshape(-1, 3).mean(0), frame_colour(n - 1), atol=1.5)
    info = reach_json("info", s, "--json")
    assert {t["id"]: t["status"] for t in info["takes"]}["0002"] == "recovered"


def test_bench_colour_accounts_for_every_delivered_frame(tmp_path):
    from reach.bench.capture import bench_colour

    out = bench_colour(frames=300, paced_s=1.0, workdir=tmp_path)
    assert out["recorder_colour_ms_per_frame"] > 0
    assert 29 < out["colour_delivered_per_s"] < 32  # 30 frames over 29 frame gaps of 1/30 s
    delivered = round(out["colour_delivered_per_s"] * 29 / 30)
    written = round(out["colour_written_per_s"] * 29 / 30)
    assert written + out["colour_dropped"] == delivered == 30
    assert out["colour_written_fraction"] == pytest.approx(written / 30, abs=1e-4)
    assert list(tmp_path.iterdir()) == []


def test_the_readme_example_reads_a_colour_stream(tmp_path):
    """The capture guide's plain pyarrow + cv2.imdecode example, run as written on a real stream."""
    from cli_helpers import REPO

    readme = (REPO / "docs" / "guide" / "capture.md").read_text()
    block = readme.split("Read a stream with plain pyarrow and OpenCV:\n\n```python\n", 1)[1].split("```", 1)[0]
    assert len(block.strip().splitlines()) == 5
    (tmp_path / "takes").mkdir()
    writer = ColourWriter(tmp_path / "takes" / "0001.colour.arrows", nominal_kinect2_camera(), size=(320, 180))
    writer.submit(ColourImage(123, 456, _image(200)))
    writer.close()
    scope: dict = {}
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        exec(block, scope)
    finally:
        os.chdir(cwd)
    assert scope["ts"] == [123] and scope["frame"].shape == (180, 320, 3)
    assert abs(int(scope["frame"].mean()) - 200) <= 1


def test_capture_colour_options_are_checked_before_anything_is_written(tmp_path):
    proc = reach("capture", tmp_path / "S", "--source", "sim", "--colour-size", "big", "--yes", check=False)
    assert proc.returncode == 2 and "WIDTHxHEIGHT" in proc.stderr
    proc = reach("capture", tmp_path / "S", "--source", "sim", "--colour-size", "8x8", "--yes", check=False)
    assert proc.returncode == 2 and "--colour-size" in proc.stderr
    assert not (tmp_path / "S").exists()
    # sim without --colour stays skeleton-only, whatever the consent.
    reach("capture", tmp_path / "S", "--source", "sim", "--takes", 1, "--yes", "--speed", "max",
          "--video-consent", "V-1")
    assert not list((tmp_path / "S" / "takes").glob("*.colour.*"))
    assert Session.open(tmp_path / "S").video_consent() == "V-1"
