"""`reach info --quality`: simulated sessions against real Kinect figures, and the real files
measured exactly as their README states."""

from pathlib import Path

import numpy as np
import pytest
from cli_helpers import reach, reach_json

from reach.capture.kinectreader import parse_kinectreader_csv
from reach.capture.ntu import NtuRecording, format_ntu_skeleton

REAL = Path(__file__).resolve().parents[2] / "fixtures" / "real-kinect"
# file, frames, gaps > 50 ms, inferred joint samples (fixtures/real-kinect/README.md)
REAL_FIGURES = [("Laban_Ges03_drawlines.csv", 213, 5, 17), ("Laban_Ges04_comehere.csv", 172, 5, 9),
                ("Laban_Ges05_demopoint.csv", 190, 2, 3)]


def test_simulated_session_looks_like_real_captures(tmp_path):
    s = tmp_path / "S"
    reach("capture", s, "--source", "sim", "--takes", 20, "--seed", 0, "--yes", "--speed", "max")
    out = reach_json("info", s, "--quality", "--json")
    q = out["session"]
    assert q["takes"] == 20 and len(out["takes"]) == 20
    # Each group inside the range over all 9 real recordings (docs/reference/kinect.md).
    ranges = {"spine_head": (0.3, 6.5), "arms": (0.6, 29), "hands": (3.7, 44), "legs": (0.4, 45), "feet": (0.5, 62)}
    for group, (lo, hi) in ranges.items():
        assert lo <= q["jitter_mm"][group] <= hi, (group, q["jitter_mm"][group])
    assert 0.0005 <= q["inferred_fraction"] <= 0.2
    assert 0 <= q["not_tracked_fraction"] < 0.05
    assert q["gaps_over_50ms"] > 0
    cv = q["bone_length_cv"]
    assert 0.005 <= cv["SpineMid"] <= 0.04 and 0.01 <= cv["ElbowLeft"] <= 0.2 and 0.1 <= cv["HandRight"] <= 0.5
    assert q["multi_body_frames"] == sum(t["multi_body_frames"] for t in out["takes"])
    for take in out["takes"]:
        assert set(take["jitter_mm"]) == set(ranges)


def test_real_recordings_measure_as_their_readme_says(tmp_path):
    s = tmp_path / "R"
    reach("import", s, *[REAL / f for f, *_ in REAL_FIGURES], "--format", "kinectreader")
    out = reach_json("info", s, "--quality", "--json")
    for take, (_name, frames, gaps, inferred) in zip(out["takes"], REAL_FIGURES):
        assert take["frames"] == frames
        assert take["gaps_over_50ms"] == gaps
        assert take["inferred_fraction"] == pytest.approx(inferred / (frames * 25), abs=1e-6)
        assert take["not_tracked_fraction"] == 0
        assert take["median_gap_ms"] == pytest.approx(33.0, abs=0.05)
        # Per-joint jitter of standing captures (README: each group's range over its joints).
        j = take["jitter_mm"]
        assert 0.3 <= j["spine_head"] <= 4.8 and 0.9 <= j["arms"] <= 12.8 and 4.0 <= j["hands"] <= 27.9
        assert 0.5 <= j["legs"] <= 2.1 and 0.5 <= j["feet"] <= 16
        assert take["bone_length_cv"]["SpineMid"] < 0.03
        assert 0.14 <= take["bone_length_cv"]["HandLeft"] <= 0.43
    assert out["session"]["gaps_over_50ms"] == 12


def _ntu_with_second_body(path, second_body_frames):
    """An NTU file of 60 frames of a real captured person, with a second person (the same
    motion 1.2 m to the side) present in the frames listed."""
    csv = REAL / REAL_FIGURES[0][0]
    real = parse_kinectreader_csv(csv.read_bytes(), csv)
    frame, ids, joints, states = [], [], [], []
    for f in range(60):
        frame.append(f), ids.append(1001), joints.append(real.joints[f]), states.append(real.states[f])
        if f in second_body_frames:
            frame.append(f), ids.append(1002), joints.append(real.joints[f] + np.float32([1.2, 0, 0]))
            states.append(real.states[f])
    rec = NtuRecording(path, 60, np.array(frame, np.int32), np.array(ids, np.int64), np.array(joints),
                       np.array(states, np.int8), np.zeros((len(ids), 4), np.int8))
    path.write_bytes(format_ntu_skeleton(rec))
    return path


def test_multi_body_frames_are_counted_exactly(tmp_path):
    # Two stretches of a second body (frames 10-16 and 40-44: 7 + 5 frames), and a take alone.
    two = _ntu_with_second_body(tmp_path / "S001C001P001R001A006.skeleton", set(range(10, 17)) | set(range(40, 45)))
    alone = _ntu_with_second_body(tmp_path / "S001C001P001R002A006.skeleton", set())
    s = tmp_path / "S"
    reach("import", s, two, alone, "--format", "ntu")
    out = reach_json("info", s, "--quality", "--json")
    assert [t["multi_body_frames"] for t in out["takes"]] == [12, 0]
    assert out["session"]["multi_body_frames"] == 12
