"""The studio's JSON API through Starlette's test client, on copies of the fixture session."""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest

pytest.importorskip("starlette")
pytest.importorskip("httpx2", reason="Starlette's test client needs httpx2 (a test dependency)")
from cli_helpers import labelled_fixture_copy, reach  # noqa: E402
from starlette.testclient import TestClient  # noqa: E402

from reach.capture.takefile import read_take  # noqa: E402
from reach.studio.app import MAX_BODY_BYTES  # noqa: E402
from reach.studio.catalogue import decode_frames  # noqa: E402
from reach.studio.server import build  # noqa: E402

TOKEN = "test-token-0123456789"


@pytest.fixture
def session(tmp_path):
    return labelled_fixture_copy(tmp_path)


def client_for(*sessions, by="tester"):
    app, token, _ = build(list(sessions), by=by, token=TOKEN)
    return TestClient(app, base_url="http://127.0.0.1")  # a Host the studio serves


def auth(token=TOKEN):
    return {"Authorization": f"Bearer {token}"}


def test_every_request_needs_the_token(session):
    c = client_for(session)
    assert c.get("/api/takes").status_code == 403
    assert c.get("/api/takes", headers=auth("wrong")).status_code == 403
    assert c.get("/api/takes", headers={"Authorization": TOKEN}).status_code == 403  # not Bearer
    # A cookie alone never reaches the API (another site could send it).
    c.cookies.set("reach_studio_token", TOKEN)
    assert c.get("/api/takes").status_code == 403
    c.cookies.clear()
    # The page shell and its static files hold no data: served without the token, which the
    # page reads from its address and never puts in a cookie (issue 23 item 8).
    page = c.get(f"/?token={TOKEN}")
    assert page.status_code == 200 and "reach studio" in page.text
    assert "script-src 'self' 'sha256-" in page.headers["content-security-policy"]
    assert "set-cookie" not in page.headers
    assert c.get("/").status_code == 200
    assert c.get("/static/studio.js").status_code == 200
    assert c.get("/static/vendor/three/three.module.js").status_code == 200
    assert c.get("/static/../app.py").status_code == 404


def test_list_takes(session):
    rows = client_for(session).get("/api/takes", headers=auth()).json()["takes"]
    ids = [r["id"] for r in rows]
    assert ids == [f"lab1/{i:04d}" for i in range(1, 8)]
    by_id = {r["id"]: r for r in rows}
    assert by_id["lab1/0007"]["status"] == "recovered"
    assert by_id["lab1/0007"]["frames"] == 55
    for r in rows:
        assert isinstance(r["version"], int)
        assert r["frames"] == read_take(session / "takes" / f"{r['take']}.arrows").n_frames
    assert 0 <= by_id["lab1/0001"]["quality"]["inferred_fraction"] < 0.2


def test_take_ids_are_unique_across_sessions(session, tmp_path):
    other = tmp_path / "b" / "lab1"
    shutil.copytree(session, other)
    rows = client_for(session, other).get("/api/takes", headers=auth()).json()["takes"]
    assert len({r["id"] for r in rows}) == 14
    assert "lab1~2/0001" in {r["id"] for r in rows}


def test_frames_are_compact_and_exact(session):
    c = client_for(session)
    r = c.get("/api/takes/lab1%2F0004/frames", headers=auth())
    assert r.status_code == 200 and r.headers["content-type"] == "application/octet-stream"
    header, times, joints, states = decode_frames(r.content)
    take = read_take(session / "takes" / "0004.arrows")
    n_bodies = len(take.body_ids())
    assert header["frames"] == take.n_frames and header["bodies"] == n_bodies >= 2
    np.testing.assert_allclose(times, take.times_s, atol=1e-6)
    actor = int(header["tracking_ids"][0])
    rows = np.flatnonzero(take.tracking_id == actor)
    np.testing.assert_array_equal(joints[take.row_frame[rows], 0], take.joints[rows])
    # 4 bytes a coordinate, 1 a state, a small header: no JSON numbers per joint.
    assert len(r.content) < take.n_frames * n_bodies * 25 * 13 + 2048
    tail = decode_frames(c.get("/api/takes/lab1%2F0004/frames?start=50", headers=auth()).content)
    assert tail[0]["start"] == 50 and tail[0]["frames"] == take.n_frames - 50
    np.testing.assert_array_equal(tail[2], joints[50:])


@pytest.mark.parametrize("key", ["lab1%2F9999", "lab1%2F..%2F..%2Fetc", "nope%2F0001", "lab1%2F0001.json",
                                 "..%2Flab1%2F0001"])
def test_bad_take_ids_are_refused(session, key):
    c = client_for(session)
    assert c.get(f"/api/takes/{key}/frames", headers=auth()).status_code == 404
    r = c.post(f"/api/takes/{key}/label", headers=auth(), json={"version": 0, "status": "confirmed"})
    assert r.status_code == 404


def _labels_csv(session):
    with open(session / "labels.csv", newline="") as f:
        return {row["take"]: row for row in csv.DictReader(f)}


def test_edit_confirm_reject_and_stale_edit_refused(session):
    c = client_for(session, by="ana")
    row = c.get("/api/takes/lab1%2F0002", headers=auth()).json()
    v = row["version"]
    r = c.post("/api/takes/lab1%2F0002/label", headers=auth(), json={"version": v, "status": "confirmed"})
    assert r.status_code == 200, r.text
    assert r.json()["label_status"] == "confirmed" and r.json()["version"] == v + 1
    # A second client made its edit on the old version: refused, the first kept.
    stale = c.post("/api/takes/lab1%2F0002/label", headers=auth(),
                   json={"version": v, "status": "rejected", "reason": "blurred"})
    assert stale.status_code == 409
    assert stale.json()["current"]["status"] == "confirmed"
    assert _labels_csv(session)["0002"]["status"] == "confirmed"
    r = c.post("/api/takes/lab1%2F0003/label", headers=auth(),
               json={"version": c.get("/api/takes/lab1%2F0003", headers=auth()).json()["version"],
                     "status": "rejected", "reason": "dropped the object"})
    assert r.status_code == 200
    rows = _labels_csv(session)
    assert rows["0003"]["status"] == "rejected" and rows["0003"]["reason"] == "dropped the object"
    log = [json.loads(line) for line in (session / "labels.log.jsonl").read_text().splitlines()]
    studio = [rec for rec in log if rec["action"] == "studio"]
    assert [(rec["take"], rec["new"]["status"], rec["by"]) for rec in studio] == \
        [("0002", "confirmed", "ana"), ("0003", "rejected", "ana")]


def test_frames_edit_recomputes_goals_like_label_set(session, tmp_path):
    twin = tmp_path / "twin"
    shutil.copytree(session, twin)
    c = client_for(session)
    v = c.get("/api/takes/lab1%2F0001", headers=auth()).json()["version"]
    r = c.post("/api/takes/lab1%2F0001/label", headers=auth(),
               json={"version": v, "pick_frame": 40, "place_frame": 80})
    assert r.status_code == 200, r.text
    reach("label", "set", twin, "1", "--pick-frame", "40", "--place-frame", "80")
    mine, theirs = _labels_csv(session)["0001"], _labels_csv(twin)["0001"]
    for key in ("pick_frame", "place_frame", "pick_x", "pick_y", "pick_z", "place_x", "place_y", "place_z",
                "segment_start", "segment_end", "hands", "status"):
        assert mine[key] == theirs[key], key


@pytest.mark.parametrize("body, status", [
    (b"[1, 2]", 400), (b"not json", 400), (json.dumps({"status": "confirmed"}).encode(), 400),
    (json.dumps({"version": 0, "colour": "red"}).encode(), 400),
    (json.dumps({"version": 0, "status": "rejected"}).encode(), 400),
    (json.dumps({"version": 0, "pick_frame": 10}).encode(), 400),
])
def test_bad_edits_are_refused(session, body, status):
    c = client_for(session)
    before = (session / "labels.csv").read_bytes()
    r = c.post("/api/takes/lab1%2F0002/label", headers={**auth(), "Content-Type": "application/json"}, content=body)
    assert r.status_code == status, r.text
    assert (session / "labels.csv").read_bytes() == before


def test_oversized_body_is_refused(session):
    c = client_for(session)
    big = json.dumps({"version": 0, "notes": "x" * (MAX_BODY_BYTES + 10)})
    r = c.post("/api/takes/lab1%2F0002/label", headers={**auth(), "Content-Type": "application/json"}, content=big)
    assert r.status_code == 413


def test_a_take_being_recorded_shows_as_recording_and_refuses_edits(session):
    """`reach capture` at real time into the open session: the new take is listed as
    recording, its frames grow while it is written, edits wait until it ends."""
    import subprocess
    import sys
    import time

    c = client_for(session)
    proc = subprocess.Popen([sys.executable, "-m", "reach.cli.main", "capture", str(session), "--source", "sim",
                             "--takes", "1", "--seed", "5", "--yes", "--speed", "1"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        key, seen, sizes = "lab1/0008", None, []
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            rows = {r["id"]: r for r in c.get("/api/takes", headers=auth()).json()["takes"]}
            if key in rows and rows[key]["status"] == "recording":
                seen = rows[key]
                header = decode_frames(c.get(f"/api/takes/{key.replace('/', '%2F')}/frames",
                                             headers=auth()).content)[0]
                sizes.append(header["frames"])
                if len(sizes) == 1:
                    r = c.post(f"/api/takes/{key.replace('/', '%2F')}/label", headers=auth(),
                               json={"version": seen["version"], "status": "rejected", "reason": "x"})
                    assert r.status_code == 423, r.text
                if len(sizes) >= 3 and sizes[-1] > sizes[0]:
                    break
            time.sleep(0.3)
        assert seen is not None, "the take being recorded was never listed as recording"
        assert sizes[-1] > sizes[0], f"the frames did not grow while recording: {sizes}"
    finally:
        assert proc.wait(timeout=60) == 0, proc.stderr.read()
    row = c.get("/api/takes/lab1%2F0008", headers=auth()).json()
    assert row["status"] != "recording" and row["take_status"] == "complete"
    assert not (session / "labels.csv").read_text().count("0008,rejected")


# --- with a model and a dataset -----------------------------------------------------------




def test_dataset_browsing_by_split(session, model_dataset):
    app, _, _ = build([session], dataset_path=model_dataset, by="t", token=TOKEN)
    c = TestClient(app, base_url="http://127.0.0.1")
    index = c.get("/api/dataset", headers=auth()).json()
    assert index["splits"] == {"train": 8, "val": 2, "test": 2}  # 6 takes and their mirrors: 4+1+1 takes
    assert sum(t["mirrored"] for t in index["takes"]) == 6
    assert "# " in index["card"]  # the dataset card (markdown) comes along
    header, times, joints, states = decode_frames(c.get("/api/dataset/takes/3/frames", headers=auth()).content)
    assert header["frames"] == 32 and header["bodies"] == 1 and header["frame_space"] == "body"
    from reach.dataset.reader import read_takes
    positions = read_takes(model_dataset, ["positions"], 32)["positions"][3]
    np.testing.assert_allclose(joints[:, 0], positions, atol=1e-6)
    assert c.get("/api/dataset/takes/99/frames", headers=auth()).status_code == 400
    assert client_for(session).get("/api/dataset", headers=auth()).status_code == 404


def test_generate_samples_beside_the_nearest_real_takes(session, tiny_run, model_dataset):
    app, _, _ = build([session], model_path=tiny_run, by="t", token=TOKEN)  # dataset from the run's config
    c = TestClient(app, base_url="http://127.0.0.1")
    r = c.post("/api/generate", headers=auth(), json={"pick": [0.3, -0.6, -0.4], "place": [-0.3, 0.4, -0.5], "n": 3})
    assert r.status_code == 200, r.text
    header, times, joints, states = decode_frames(r.content)
    assert header["kinds"] == ["sample"] * 3 + ["real"] * 2 and header["bodies"] == 5
    from reach.model.generate import load_model
    expected = load_model(tiny_run).sample([0.3, -0.6, -0.4], [-0.3, 0.4, -0.5], n=3, seed=0)
    np.testing.assert_allclose(np.moveaxis(joints[:, :3], 1, 0), expected, atol=1e-5)
    from reach.dataset.reader import read_takes
    goals = read_takes(model_dataset, ["pick", "place"], 32)
    d = (np.linalg.norm(goals["pick"] - [0.3, -0.6, -0.4], axis=1)
         + np.linalg.norm(goals["place"] - [-0.3, 0.4, -0.5], axis=1))
    assert [t["index"] for t in header["nearest"]] == list(np.argsort(d, kind="stable")[:2])
    for bad in ({"pick": [float("nan"), 0, 0], "place": [0, 0, 0]}, {"pick": [0, 0], "place": [0, 0, 0]},
                {"pick": [0, 50, 0], "place": [0, 0, 0]}, {"pick": [0, 0, 0], "place": [0, 0, 0], "n": 1000}):
        body = json.dumps(bad).replace("NaN", "1e999")
        assert c.post("/api/generate", headers={**auth(), "Content-Type": "application/json"},
                      content=body).status_code == 400, bad


def test_only_loopback_counts_as_local():
    from reach.studio.server import is_loopback

    assert all(map(is_loopback, ["127.0.0.1", "localhost", "::1", "127.5.0.1"]))
    assert not any(map(is_loopback, ["0.0.0.0", "192.168.1.4", "::", "example.org"]))



def test_the_studio_tells_its_address_and_warns_when_reachable_from_elsewhere(session, caplog):
    import logging

    from reach.studio.server import open_studio

    caplog.set_level(logging.INFO, logger="reach")
    for host, warned in (("127.0.0.1", False), ("0.0.0.0", True)):
        caplog.clear()
        studio = open_studio([session], host=host)
        try:
            port = studio.sock.getsockname()[1]
            shown = "localhost" if host == "127.0.0.1" else host
            assert studio.port == port and studio.url == f"http://{shown}:{port}/?token={studio.token}"
            told = [(r.levelno, r.getMessage()) for r in caplog.records if r.name == "reach.studio.server"]
            warning = (logging.WARNING, f"serving on {host}, reachable from other machines; anyone with "
                                        "the token can edit labels")
            assert told == [warning, (logging.INFO, studio.url)] if warned else told == [(logging.INFO, studio.url)]
        finally:
            studio.sock.close()

def test_ctrl_c_stops_the_server_cleanly(session):
    import signal
    import subprocess
    import sys
    import urllib.request

    proc = subprocess.Popen([sys.executable, "-m", "reach.cli.main", "studio", str(session), "--no-browser", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    info = json.loads(proc.stdout.readline())
    assert info["url"] == f"http://localhost:{info['port']}/?token={info['token']}"
    req = urllib.request.Request(f"http://127.0.0.1:{info['port']}/api/takes",
                                 headers={"Authorization": f"Bearer {info['token']}"})
    assert len(json.loads(urllib.request.urlopen(req, timeout=30).read())["takes"]) == 7
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=30) == 0
    err = proc.stderr.read().splitlines()
    assert err[0] == info["url"] and err[-1] == "studio stopped"
