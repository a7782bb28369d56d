"""The simulated truth's one writer and reader: a simulated take's truth round-trips, and a
garbage, NaN or incomplete file is refused with one line naming it."""

from __future__ import annotations

import numpy as np
import pytest

from reach.capture.sim.actor import SimSource
from reach.capture.truth import SimTruth, read_truth, write_truth
from reach.core.errors import InputFormatError
from reach.core.frames import TakePlan


@pytest.fixture(scope="module")
def simulated() -> dict:
    return SimSource(seed=3).simulate(TakePlan(1)).truth


def test_a_simulated_truth_round_trips(simulated, tmp_path):
    path = tmp_path / "0001.truth.npz"
    write_truth(path, SimTruth.from_arrays(simulated, "the simulator"))
    back = read_truth(path)
    # Against the simulator's own dict and np.load of the file, not the reader.
    assert back.hands == simulated["hands"] and back.segment == tuple(simulated["segment"])
    assert (back.pick_frame, back.place_frame) == (simulated["pick_frame"], simulated["place_frame"])
    assert back.actor_tracking_id == simulated["actor_tracking_id"] and back.frames == len(simulated["positions"])
    with np.load(path) as z:
        assert sorted(z.files) == sorted(simulated)
        for key, value in simulated.items():
            np.testing.assert_array_equal(z[key], np.asarray(value))
            assert z[key].dtype == np.asarray(value).dtype  # written as the simulator made it
    for key in ("positions", "timestamps", "pick", "place", "planned_pick", "object_pick", "object_yaw"):
        np.testing.assert_array_equal(getattr(back, key), np.asarray(simulated[key]))
    # Written again from what was read: the same arrays.
    write_truth(tmp_path / "again.npz", back)
    with np.load(tmp_path / "again.npz") as a, np.load(path) as b:
        assert all(np.array_equal(a[k], b[k]) for k in b.files) and sorted(a.files) == sorted(b.files)


def test_an_older_truth_without_the_box_reads_with_none(simulated, tmp_path):
    path = tmp_path / "old.npz"
    np.savez(path, **{k: np.asarray(v) for k, v in simulated.items() if not k.startswith("object_")})
    old = read_truth(path)
    assert old.object_pick is None and old.object_yaw is None and old.pick_frame == simulated["pick_frame"]


def _refused(path) -> str:
    with pytest.raises(InputFormatError) as caught:
        read_truth(path)
    text = str(caught.value)
    assert "\n" not in text and text.startswith(str(path))
    return text


def test_garbage_nan_and_incomplete_files_are_refused_with_their_name(simulated, tmp_path):
    garbage = tmp_path / "garbage.truth.npz"
    garbage.write_bytes(b"not a zip archive at all")
    assert "not a readable truth file" in _refused(garbage)
    assert _refused(tmp_path / "absent.truth.npz").endswith("no such file")

    arrays = {k: np.asarray(v) for k, v in simulated.items()}
    nan = dict(arrays, positions=arrays["positions"].copy())
    nan["positions"][3, 7, 1] = np.nan
    np.savez(tmp_path / "nan.npz", **nan)
    assert _refused(tmp_path / "nan.npz") == f"{tmp_path / 'nan.npz'}: positions: holds a non-finite number"

    np.savez(tmp_path / "inf.npz", **dict(arrays, pick=np.array([0.0, np.inf, 1.0])))
    assert "pick: holds a non-finite number" in _refused(tmp_path / "inf.npz")

    np.savez(tmp_path / "far.npz", **dict(arrays, place=np.array([0.0, 0.0, 50.0])))
    assert "place" in _refused(tmp_path / "far.npz")

    np.savez(tmp_path / "short.npz", **{k: v for k, v in arrays.items() if k != "timestamps"})
    assert _refused(tmp_path / "short.npz").endswith("timestamps: missing")

    np.savez(tmp_path / "frame.npz", **dict(arrays, place_frame=np.array(10 ** 6)))
    assert "place_frame: frame 1000000 is not in the take's" in _refused(tmp_path / "frame.npz")

    np.savez(tmp_path / "hands.npz", **dict(arrays, hands=np.array("feet")))
    assert "hands: expected one of left, right, both" in _refused(tmp_path / "hands.npz")

    np.savez(tmp_path / "pickled.npz", **dict(arrays, hands=np.array([{"a": 1}], dtype=object)))
    assert "not a readable truth file" in _refused(tmp_path / "pickled.npz")


def test_the_writer_refuses_what_the_reader_would(simulated, tmp_path):
    bad = dict(simulated, positions=np.full_like(np.asarray(simulated["positions"]), np.nan))
    with pytest.raises(InputFormatError, match="the simulator: positions: holds a non-finite number"):
        SimTruth.from_arrays(bad, "the simulator")


def test_truth_goals_for_listings(simulated, tmp_path):
    from reach.capture.truth import truth_goals

    path = tmp_path / "0001.truth.npz"
    assert truth_goals(path) is None  # no truth file
    write_truth(path, SimTruth.from_arrays(simulated, "the simulator"))
    goals = truth_goals(path)
    assert goals["pick"] == [round(float(v), 5) for v in simulated["pick"]]
    assert set(goals) >= {"pick", "place"}
    path.write_bytes(b"not a zip")
    assert truth_goals(path) is None  # unreadable: shown as no truth, not a damaged take
