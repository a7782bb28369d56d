"""Conformance: each fixture recording read back gives exactly its expected output.

A snapshot (lab1.info.json) catches change, not error: a wrong reading recorded into it would
pass for ever. So beside the snapshot, the reading is checked against what the raw files say,
read here by other means (pyarrow's stream reader, hashlib, the truth files).
"""

import hashlib
import json

import numpy as np
import pyarrow as pa
import pyarrow.ipc as ipc
from cli_helpers import FIXTURES, reach_json

LAB1 = FIXTURES / "sim" / "lab1"
TICKS_PER_SECOND = 10_000_000  # Kinect v2 RelativeTime counts 100 ns ticks (docs/reference/kinect.md)


def _stream(path) -> tuple[pa.Table, dict, bool]:
    """The whole record batches of a take stream, its take metadata, and whether it was cut."""
    with open(path, "rb") as f:
        reader = ipc.open_stream(f)
        batches, cut = [], False
        try:
            for batch in reader:
                batches.append(batch)
        except OSError:  # a batch cut short: what a crash part way through a take leaves
            cut = True
        return (pa.Table.from_batches(batches, reader.schema),
                json.loads(reader.schema.metadata[b"reach.take"]), cut)


def test_sim_fixture_session_reads_as_recorded():
    expected = json.loads((FIXTURES / "sim" / "lab1.info.json").read_text())
    got = reach_json("info", LAB1, "--json")
    assert got == expected
    statuses = [t["status"] for t in got["takes"]]
    assert statuses == ["complete"] * 6 + ["recovered"]
    assert got["takes"][3]["bodies"] == 3


def test_sim_fixture_reading_agrees_with_the_raw_files():
    got = reach_json("info", LAB1, "--json")
    streams = sorted((LAB1 / "takes").glob("*.arrows"))
    assert [t["id"] for t in got["takes"]] == [p.stem for p in streams]
    statuses = [t["status"] for t in got["takes"]]
    assert statuses.count("complete") + statuses.count("recovered") == len(streams)
    for take, path in zip(got["takes"], streams):
        table, meta, cut = _stream(path)
        frame_ids = table["frame"].to_numpy()
        stamps = table["timestamp"].to_numpy()
        where = take["id"]
        # One frame per distinct frame index (a row per body seen in it).
        assert take["frames"] == len(np.unique(frame_ids)), where
        assert round((stamps.max() - stamps.min()) / TICKS_PER_SECOND, 3) == take["duration_s"], where
        assert take["bodies"] == len(set(table["tracking_id"].drop_null().to_pylist())), where
        assert take["planned"] == meta["planned"], where
        truth = np.load(path.with_suffix(".truth.npz"))
        np.testing.assert_allclose(take["truth"]["pick"], truth["pick"], atol=1e-5, err_msg=where)
        np.testing.assert_allclose(take["truth"]["place"], truth["place"], atol=1e-5, err_msg=where)
        sidecar = path.with_suffix(".json")
        if cut:
            # A crash's leftover: no sidecar, read as recovered, its frames a prefix of the take
            # (the first frames of the noise-free truth, which covers the whole take).
            assert take["status"] == "recovered" and not sidecar.exists(), where
            frames = np.unique(stamps)
            assert 0 < len(frames) < len(truth["timestamps"]), where
            np.testing.assert_array_equal(frames, truth["timestamps"][:len(frames)], err_msg=where)
            continue
        side = json.loads(sidecar.read_text())
        assert take["status"] == side["status"] == "complete", where
        assert side["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest(), where
        assert side["frames"] == take["frames"], where
        assert abs(side["duration_s"] - (stamps.max() - stamps.min()) / TICKS_PER_SECOND) < 1e-9, where
    assert statuses.count("recovered") == 1  # take 0007, cut as fixtures/sim/README.md says


def test_fixtures_stay_small():
    total = sum(p.stat().st_size for p in FIXTURES.rglob("*") if p.is_file())
    assert total < 2_000_000
