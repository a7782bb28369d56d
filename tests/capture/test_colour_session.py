"""Colour across a session: info --quality figures, strip-colour, and datasets that hold none."""

from __future__ import annotations

import json
import os
import time

import numpy as np
from cli_helpers import reach, reach_json

from reach.capture.colour import ColourWriter, nominal_kinect2_camera
from reach.capture.recorder import record_take
from reach.capture.session import Session
from reach.core.frames import Body, ColourImage, SensorFrame, TakePlan

OFFSET_TICKS = 400_000  # the test camera's clock runs 40 ms ahead of the skeleton's


class OffsetColourSource:
    """Body frames at 30 Hz, each with a small colour frame whose own clock is OFFSET_TICKS
    ahead: a live source as the recorder sees it, with known figures."""

    kind = "kinect2"
    paced = False

    def __init__(self, n, every=1):
        self.n, self.every = n, every

    def frames(self, plan):
        rng = np.random.default_rng(0)
        for i in range(self.n):
            ts = 1_000_000 + i * 333_333
            colour = None
            if i % self.every == 0:
                colour = ColourImage(ts + OFFSET_TICKS, time.time_ns(), np.full((90, 160, 3), i, np.uint8))
            body = Body(5, rng.normal(size=(25, 3)) + [0, 0, 2.5], np.full(25, 2))
            yield SensorFrame(ts, [body], None, colour)
            time.sleep(0.002)

    def stop(self):
        pass

    def take_metadata(self):
        return {}

    def colour_camera(self):
        return {**nominal_kinect2_camera(), "width": 160, "height": 90}


def _session_with_colour(tmp_path, name="S"):
    session = Session.create_or_open(tmp_path / name, consent_video="V-2")
    a = record_take(session, OffsetColourSource(40), TakePlan(1), colour=True, colour_size=(160, 90),
                    flush_interval_s=0.02)  # several batches, so a cut leaves some whole
    b = record_take(session, OffsetColourSource(30, every=3), TakePlan(2), colour=True, colour_size=(160, 90))
    c = record_take(session, OffsetColourSource(20), TakePlan(3))  # no colour
    return session, (a, b, c)


def test_info_quality_reports_colour_frames_drops_and_offset(tmp_path):
    session, _ = _session_with_colour(tmp_path)
    doc = reach_json("info", session.root, "--quality", "--json")
    colour = {t["id"]: t["colour"] for t in doc["takes"]}
    assert colour["0001"] == {"status": "complete", "frames": 40, "drops": 0, "offset_s": 0.04}
    assert colour["0002"] == {"status": "complete", "frames": 10, "drops": 0, "offset_s": 0.04}
    assert colour["0003"] is None
    assert doc["session"]["colour"] == {"takes": 2, "frames": 50, "drops": 0}
    text = reach("info", session.root, "--quality").stdout
    assert "colour 0001: 40 frames, 0 dropped, complete, colour - skeleton timestamp offset +40.0 ms" in text
    # A colour stream cut short: recovered, its drops unknown; the skeleton take unaffected.
    path = session.colour_path("0001")
    path.with_name("0001.colour.json").unlink()
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - 100])
    doc = reach_json("info", session.root, "--quality", "--json")
    c = {t["id"]: t for t in doc["takes"]}["0001"]
    assert c["status"] == "complete" and c["colour"]["status"] == "recovered"
    assert c["colour"]["drops"] is None and 0 < c["colour"]["frames"] < 40


def test_strip_colour_removes_only_this_sessions_colour_streams(tmp_path):
    session, _ = _session_with_colour(tmp_path)
    takes = session.takes_dir
    (session.root / "labels.csv").write_text("take,marker_goals\n1,kept\n")
    labels_before = (session.root / "labels.csv").read_bytes()
    (takes / "0003.colour.arrows").write_bytes(b"not a colour stream")  # named like one, is not
    outside = tmp_path / "elsewhere.colour.arrows"
    outside.write_bytes(session.colour_path("0001").read_bytes())
    os.symlink(outside, takes / "0004.colour.arrows")
    other, _ = _session_with_colour(tmp_path, "Other")
    os.link(other.colour_path("0002"), takes / "0009.colour.arrows")  # another take's stream
    skeleton = {p.name: p.read_bytes() for p in takes.glob("000[123].arrows")}

    proc = reach("strip-colour", session.root, input="n\n", check=False)  # asks first; "n" keeps all
    assert proc.returncode == 130 and "Remove 5 colour stream(s)" in proc.stderr
    assert session.colour_path("0001").exists()

    doc = reach_json("strip-colour", session.root, "--yes", "--json", "--force")  # it keeps 3 files
    assert doc["removed"] == ["0001", "0002"]
    assert {k["file"]: k["reason"] for k in doc["kept"]} == {
        "0003.colour.arrows": "not a readable reach colour stream",
        "0004.colour.arrows": "not a regular file",
        "0009.colour.arrows": "no take 0009 beside it",
    }
    names = sorted(p.name for p in takes.iterdir() if not p.name.startswith("."))
    assert names == ["0001.arrows", "0001.json", "0002.arrows", "0002.json", "0003.arrows",
                     "0003.colour.arrows", "0003.json", "0004.colour.arrows", "0009.colour.arrows"]
    assert outside.exists() and other.colour_path("0002").exists()
    assert (session.root / "labels.csv").read_bytes() == labels_before
    assert {p.name: p.read_bytes() for p in takes.glob("000[123].arrows")} == skeleton
    info = json.loads((session.root / "session.json").read_text())
    assert info["colour_stripped"][0]["takes"] == ["0001", "0002"]
    assert info["consent"]["consent_video"] == "V-2"
    assert reach("info", session.root, "--verify").returncode == 0


def test_datasets_hold_no_colour_and_the_card_says_whether_sessions_held_video(tmp_path):
    s = tmp_path / "S"
    reach("capture", s, "--source", "sim", "--takes", 3, "--seed", 4, "--yes", "--speed", "max",
          "--video-consent", "V-9")
    reach("label", "auto", s)
    session = Session.open(s)
    for take_id in ("0001", "0002"):  # colour beside two of the takes
        w = ColourWriter(session.colour_path(take_id), nominal_kinect2_camera(), size=(160, 90), take_id=take_id)
        w.submit(ColourImage(1, 2, np.full((1080, 1920, 3), 30, np.uint8)))
        w.close()
    out = tmp_path / "D"
    reach("build-dataset", s, "--out", out, "--frames", 16, "--val-fraction", 0)
    files = [p for p in out.rglob("*") if p.is_file()]
    assert not [p for p in files if "colour" in p.name]
    assert not [p for p in files if b"\xff\xd8\xff" in p.read_bytes()]  # no JPEG inside anything
    card = (out / "README.md").read_text()
    assert "This dataset holds no colour video" in card
    assert "S: 2 take(s) with colour, video consent recorded" in card
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["sessions"][0]["video"] == {"colour_takes": 2, "colour_takes_stripped": 0,
                                               "video_consent_recorded": True}
    reach("strip-colour", s, "--yes")
    again = tmp_path / "D2"
    reach("build-dataset", s, "--out", again, "--frames", 16, "--val-fraction", 0)
    assert "S: 0 take(s) with colour, 2 take(s) stripped of colour" in (again / "README.md").read_text()
