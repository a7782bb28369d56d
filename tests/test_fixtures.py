"""Conformance: each fixture recording read back gives exactly its expected output."""

import json

from cli_helpers import FIXTURES, reach_json


def test_sim_fixture_session_reads_as_recorded():
    expected = json.loads((FIXTURES / "sim" / "lab1.info.json").read_text())
    got = reach_json("info", FIXTURES / "sim" / "lab1", "--json")
    assert got == expected
    statuses = [t["status"] for t in got["takes"]]
    assert statuses == ["complete"] * 6 + ["recovered"]
    assert got["takes"][3]["bodies"] == 3


def test_fixtures_stay_small():
    total = sum(p.stat().st_size for p in FIXTURES.rglob("*") if p.is_file())
    assert total < 2_000_000
