"""The studio under hostile input (issue 23): bad sidecars, changed take bytes, the token kept
out of cookies, the Host header, JSON that is too deep or too long."""

from __future__ import annotations

import hashlib
import json
import socket
import subprocess
import sys
import time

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


def client_for(*sessions, by="tester", base_url="http://127.0.0.1"):
    app, token, _ = build(list(sessions), by=by, token=TOKEN)
    return TestClient(app, base_url=base_url)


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


# --- the token stays out of cookies (item 8) ------------------------------------------------

def test_the_token_is_never_put_in_a_cookie_and_the_shell_needs_none(session):
    c = client_for(session)
    page = c.get(f"/?token={TOKEN}")
    assert page.status_code == 200 and "reach studio" in page.text
    assert "set-cookie" not in page.headers and not c.cookies
    assert TOKEN not in page.text
    # The shell and the static files hold no data: served without the token ...
    c.cookies.clear()
    assert c.get("/").status_code == 200
    assert c.get("/static/studio.js").status_code == 200
    assert c.get("/static/vendor/three/three.module.js").status_code == 200
    assert c.get("/static/../app.py").status_code == 404
    # ... while every data route still needs the Bearer header, a cookie never counts.
    c.cookies.set("reach_studio_token", TOKEN)
    for route in ("/api/info", "/api/takes", "/api/takes/lab1%2F0001", "/api/takes/lab1%2F0001/frames",
                  "/api/dataset"):
        assert c.get(route).status_code == 403, route
        assert c.get(route, headers={"Authorization": TOKEN}).status_code == 403, route
    assert c.post("/api/takes/lab1%2F0001/label", json={"version": 0, "status": "confirmed"}).status_code == 403
    assert c.get("/api/takes", headers=auth()).status_code == 200


def test_the_page_keeps_the_token_in_session_storage_and_out_of_the_address_bar(session):
    js = client_for(session).get("/static/studio.js").text
    assert "sessionStorage.setItem" in js and "history.replaceState" in js
    assert "document.cookie" not in js


def test_every_response_says_no_referrer(session):
    c = client_for(session)
    for response in (c.get(f"/?token={TOKEN}"), c.get("/static/studio.js"), c.get("/static/nope.js"),
                     c.get("/api/takes", headers=auth()), c.get("/api/takes"),
                     c.get("/api/takes/lab1%2F9999", headers=auth()),
                     c.post("/api/takes/lab1%2F0001/label", headers=auth(), content=b"[")):
        assert response.headers.get("referrer-policy") == "no-referrer", response.request.url


# --- weak spots -----------------------------------------------------------------------------

@pytest.mark.parametrize("host", ["evil.example", "evil.example:8123", "localhost.evil.example",
                                  "127.0.0.1.nip.io:80"])
def test_a_host_the_studio_does_not_serve_is_refused(session, host):
    log = session / "labels.log.jsonl"
    before = log.read_bytes() if log.exists() else None
    c = client_for(session, base_url=f"http://{host}")
    assert c.get("/api/takes", headers=auth()).status_code == 421
    assert c.get("/").status_code == 421
    r = c.post("/api/takes/lab1%2F0002/label", headers=auth(), json={"version": 0, "status": "confirmed"})
    assert r.status_code == 421 and r.headers["referrer-policy"] == "no-referrer"
    assert (log.read_bytes() if log.exists() else None) == before


@pytest.mark.parametrize("host", ["localhost", "localhost:8123", "127.0.0.1:9", "[::1]:8123"])
def test_the_loopback_names_are_served(session, host):
    assert client_for(session, base_url=f"http://{host}").get("/api/takes", headers=auth()).status_code == 200


@pytest.mark.parametrize("body", [b"[" * 20000 + b"]" * 20000, b'{"a":' * 10000 + b"1" + b"}" * 10000,
                                  b'{"version": 1' + b"0" * 5000 + b', "status": "confirmed"}',
                                  b'{"version": 0, "pick_frame": 1' + b"0" * 5000 + b"}"])
def test_deep_or_huge_json_is_a_400(session, body):
    r = client_for(session).post("/api/takes/lab1%2F0002/label", headers={**auth(), "Content-Type": "application/json"},
                                 content=body)
    assert r.status_code == 400, r.text
    assert "JSON" in r.json()["error"]


def test_an_empty_host_is_refused(session):
    proc = subprocess.run([sys.executable, "-m", "reach.cli.main", "studio", str(session), "--host", "",
                           "--no-browser", "--json"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1 and proc.stdout == ""
    assert len(proc.stderr.strip().splitlines()) == 1 and "--host" in proc.stderr, proc.stderr


def _read_to_close(sock) -> bytes:
    """Everything the server sends until it closes the connection (socket.timeout if it never does)."""
    out = b""
    while True:
        try:
            chunk = sock.recv(65536)
        except ConnectionResetError:
            return out
        if not chunk:
            return out
        out += chunk


def test_idle_and_half_sent_connections_are_closed(session):
    from reach.studio.server import REQUEST_TIMEOUT_S

    proc = subprocess.Popen([sys.executable, "-m", "reach.cli.main", "studio", str(session), "--no-browser", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        info = json.loads(proc.stdout.readline())
        bearer = b"Authorization: Bearer " + info["token"].encode() + b"\r\n"

        def connect():
            return socket.create_connection(("127.0.0.1", info["port"]), timeout=REQUEST_TIMEOUT_S + 15)

        idle, trickle, body = connect(), connect(), connect()
        trickle.sendall(b"GET /api/takes HTTP/1.1\r\nHost: 127.0.0.1\r\n")
        body.sendall(b"POST /api/takes/lab1%2F0001/label HTTP/1.1\r\nHost: 127.0.0.1\r\n" + bearer
                     + b"Content-Length: 100\r\n\r\n{")
        t0 = time.monotonic()
        closed_at = None
        for _ in range(int(REQUEST_TIMEOUT_S) + 10):  # a byte a second: no idle timer would ever fire
            try:
                trickle.sendall(b"X")
            except OSError:
                closed_at = time.monotonic() - t0
                break
            time.sleep(1)
        for sock in (idle, trickle, body):
            assert b"200" not in _read_to_close(sock)[:20]
            sock.close()
        assert time.monotonic() - t0 < REQUEST_TIMEOUT_S + 15
        assert closed_at is not None and closed_at <= REQUEST_TIMEOUT_S + 3
        # The server still answers a whole request, as ever.
        ok = connect()
        ok.sendall(b"GET /api/info HTTP/1.1\r\nHost: 127.0.0.1\r\n" + bearer + b"Connection: close\r\n\r\n")
        assert _read_to_close(ok).startswith(b"HTTP/1.1 200")
    finally:
        proc.terminate()
        proc.wait(timeout=30)
