"""`reach info --quality`: simulated sessions against real Kinect figures, and the real files
measured exactly as their README states."""

from pathlib import Path

import pytest

from cli_helpers import reach, reach_json

REAL = Path(__file__).resolve().parents[1] / "fixtures" / "real-kinect"
# file, frames, gaps > 50 ms, inferred joint samples (fixtures/real-kinect/README.md)
REAL_FIGURES = [("Laban_Ges03_drawlines.csv", 213, 5, 17), ("Laban_Ges04_comehere.csv", 172, 5, 9),
                ("Laban_Ges05_demopoint.csv", 190, 2, 3)]


def test_simulated_session_looks_like_real_captures(tmp_path):
    s = tmp_path / "S"
    reach("capture", s, "--source", "sim", "--takes", 20, "--seed", 0, "--yes", "--speed", "max")
    out = reach_json("info", s, "--quality", "--json")
    q = out["session"]
    assert q["takes"] == 20 and len(out["takes"]) == 20
    # Each group inside the range over all 9 real recordings (kinect.md).
    ranges = {"spine_head": (0.3, 6.5), "arms": (0.6, 29), "hands": (3.7, 44), "legs": (0.4, 45), "feet": (0.5, 62)}
    for group, (lo, hi) in ranges.items():
        assert lo <= q["jitter_mm"][group] <= hi, (group, q["jitter_mm"][group])
    assert 0.0005 <= q["inferred_fraction"] <= 0.2
    assert 0 <= q["not_tracked_fraction"] < 0.05
    assert q["gaps_over_50ms"] > 0
    cv = q["bone_length_cv"]
    assert 0.005 <= cv["SpineMid"] <= 0.04 and 0.01 <= cv["ElbowLeft"] <= 0.2 and 0.1 <= cv["HandRight"] <= 0.5
    assert q["multi_body_frames"] >= 0
    for take in out["takes"]:
        assert set(take["jitter_mm"]) == set(ranges)


def test_real_recordings_measure_as_their_readme_says(tmp_path):
    s = tmp_path / "R"
    reach("import", s, *[REAL / f for f, *_ in REAL_FIGURES], "--format", "kinectreader")
    out = reach_json("info", s, "--quality", "--json")
    for take, (name, frames, gaps, inferred) in zip(out["takes"], REAL_FIGURES):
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
