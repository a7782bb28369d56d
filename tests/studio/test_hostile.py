"""The studio under hostile input (issue 23): bad sidecars, changed take bytes, the token kept
out of cookies, the Host header, JSON that is too deep or too long."""

from __future__ import annotations

import hashlib
import json

import pytest

pytest.importorskip("starlette")
pytest.importorskip("httpx2", reason="Starlette's test client needs httpx2 (a test dependency)")
from cli_helpers import labelled_fixture_copy  # noqa: E402
from starlette.testclient import TestClient  # noqa: E402

from reach.studio.server import build  # noqa: E402

TOKEN = "test-token-0123456789"


@pytest.fixture
def session(tmp_path):
    return labelled_fixture_copy(tmp_path)


def client_for(*sessions, by="tester"):
    app, token, _ = build(list(sessions), by=by, token=TOKEN)
    return TestClient(app)


def auth(token=TOKEN):
    return {"Authorization": f"Bearer {token}"}


@pytest.mark.parametrize("sidecar", ['{"frames": 5, "duration_s": "NaN"}', '{"frames": 5, "duration_s": 1e999}',
                                     '{"frames": 5, "duration_s": [1, 2]}', '[1, 2, 3]',
                                     '{"frames": 5, "duration_s": -Infinity}', '{"frames": "5"}',
                                     '{"frames": 5, "duration_s": 2.0, "status": ["complete"]}'])
def test_a_bad_sidecar_is_one_damaged_take_not_an_empty_list(session, sidecar):
    (session / "takes" / "0001.json").write_text(sidecar)
    r = client_for(session).get("/api/takes", headers=auth())
    assert r.status_code == 200, r.text
    rows = {row["take"]: row for row in r.json()["takes"]}
    assert sorted(rows) == [f"{i:04d}" for i in range(1, 8)]
    assert rows["0001"]["status"] == "damaged" and rows["0001"]["take_status"] == "damaged"
    assert "0001.json" in rows["0001"]["error"]
    assert rows["0002"]["status"] != "damaged" and rows["0002"]["error"] is None
    one = client_for(session).get("/api/takes/lab1%2F0001", headers=auth())
    assert one.status_code == 200 and one.json()["status"] == "damaged"


def test_a_take_whose_bytes_changed_since_its_sidecar_is_damaged(session):
    path = session / "takes" / "0002.arrows"
    side = json.loads((session / "takes" / "0002.json").read_text())
    assert side["status"] == "complete" and side["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01  # one flipped bit, same size
    path.write_bytes(bytes(data))
    rows = {row["take"]: row for row in client_for(session).get("/api/takes", headers=auth()).json()["takes"]}
    assert rows["0002"]["status"] == "damaged"
    assert "sha256" in rows["0002"]["error"]
    assert rows["0003"]["status"] != "damaged"
