"""Colour streams under hostile input (issue 23): strip-colour through a linked takes/ folder,
JPEG frames that declare a picture far larger than their camera's."""

from __future__ import annotations

import json
import os
import shutil
import struct
import time
import tracemalloc

import cv2
import numpy as np
import pytest
from cli_helpers import reach
from test_colour_session import _session_with_colour

from reach.capture.colour import ColourError, ColourWriter, jpeg_size, nominal_kinect2_camera, read_colour
from reach.core.frames import ColourImage


@pytest.mark.parametrize("how", ["link", "inside-link"])
def test_strip_colour_refuses_a_linked_takes_folder(tmp_path, how):
    victim, _ = _session_with_colour(tmp_path, "Victim")
    streams = {p.name: p.read_bytes() for p in victim.takes_dir.glob("*.colour.*")}
    assert len(streams) >= 2
    sharer, _ = _session_with_colour(tmp_path, "Sharer")
    shutil.rmtree(sharer.takes_dir)
    if how == "link":  # takes/ is a link into another session
        os.symlink(victim.takes_dir, sharer.takes_dir)
    else:  # a link inside the session whose target is the other session's folder
        os.symlink(victim.takes_dir, sharer.root / "elsewhere")
        os.symlink(sharer.root / "elsewhere", sharer.takes_dir)
    proc = reach("strip-colour", sharer.root, "--yes", check=False)
    assert proc.returncode != 0
    assert "takes" in proc.stderr and "link" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert {p.name: p.read_bytes() for p in victim.takes_dir.glob("*.colour.*")} == streams
    assert "colour_stripped" not in victim.info and "colour_stripped" not in sharer.info


def jpeg_declaring(width, height, real=(320, 180)):
    """A small real JPEG (`real` pixels) whose start-of-frame header declares width x height:
    a few hundred bytes that would decode to width * height * 3 bytes."""
    ok, data = cv2.imencode(".jpg", np.full((real[1], real[0], 3), 90, np.uint8))
    data = bytearray(data.tobytes())
    sof = data.index(b"\xff\xc0")
    data[sof + 5:sof + 9] = struct.pack(">HH", height, width)
    return bytes(data)


def test_jpeg_size_reads_the_header_alone():
    for w, h in ((320, 180), (1920, 1080), (17, 5)):
        ok, data = cv2.imencode(".jpg", np.zeros((h, w, 3), np.uint8))
        assert jpeg_size(data.tobytes()) == (w, h)
        ok, prog = cv2.imencode(".jpg", np.zeros((h, w, 3), np.uint8), [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])
        assert jpeg_size(prog.tobytes()) == (w, h)
    assert jpeg_size(jpeg_declaring(30000, 30000)) == (30000, 30000)
    ok, png = cv2.imencode(".png", np.zeros((4, 4, 3), np.uint8))
    for bad in (b"", b"\xff\xd8", b"\xff\xd8 not a jpeg", png.tobytes(), jpeg_declaring(0, 10),
                jpeg_declaring(320, 180)[:20]):
        assert jpeg_size(bad) is None, bad[:12]


@pytest.mark.parametrize("declared", [(2000, 2000), (321, 180), (30000, 30000), (8000, 8000), (8192, 60000)])
def test_a_frame_declaring_more_than_its_camera_is_refused_before_decoding(tmp_path, declared):
    path = tmp_path / "0001.colour.arrows"
    camera = {**nominal_kinect2_camera(), "width": 320, "height": 180}
    writer = ColourWriter(path, camera, size=(320, 180), flush_interval_s=0.0)
    image = np.full((180, 320, 3), 90, np.uint8)
    writer.submit(ColourImage(10, 20, image))
    writer.submit(ColourImage(11, 21, image, jpeg=jpeg_declaring(*declared)))
    writer.submit(ColourImage(12, 22, image))
    writer.close()
    stream = read_colour(path)
    assert stream.frame(0).shape == (180, 320, 3)
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        with pytest.raises(ColourError) as exc:
            stream.frame(1)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert time.perf_counter() - t0 < 1.0 and peak < 10_000_000
    message = str(exc.value)
    assert "colour frame 1" in message and f"{declared[0]}x{declared[1]}" in message and "320x180" in message
    assert "\n" not in message
    assert stream.frame(2).shape == (180, 320, 3)


def test_strip_colour_lists_what_it_could_not_remove_and_exits_non_zero_unless_forced(tmp_path):
    session, _ = _session_with_colour(tmp_path)
    takes = session.takes_dir
    (takes / "0003.colour.arrows").write_bytes(b"not a colour stream")  # named like one, unmatched
    (takes / "0001.colour.arrows.bak").write_bytes(session.colour_path("0001").read_bytes())
    (session.root / "exports").mkdir()
    (session.root / "exports" / "take1.mp4").write_bytes(b"video made by export-video")
    (session.root / "show.png").write_bytes(b"a picture made by label show")
    proc = reach("strip-colour", session.root, "--yes", "--json", check=False)
    assert proc.returncode == 3, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["removed"] == ["0001", "0002"]
    left = {k["file"] for k in doc["kept"]}
    assert left == {"0003.colour.arrows", "0001.colour.arrows.bak", "exports/take1.mp4", "show.png"}
    for name in left:
        assert name in proc.stderr
    assert "--force" in proc.stderr
    # Nothing of it was removed: strip-colour only removes what it proves is colour.
    assert (session.root / "exports" / "take1.mp4").exists() and (takes / "0001.colour.arrows.bak").exists()
    forced = reach("strip-colour", session.root, "--yes", "--force", check=False)
    assert forced.returncode == 0 and "take1.mp4" in forced.stderr


def test_strip_colour_records_a_take_in_session_json_before_removing_it(tmp_path, monkeypatch):
    from reach.capture import colour
    session, _ = _session_with_colour(tmp_path)
    seen = []
    real_unlink = os.unlink

    def unlink(path, *a, **kw):
        if str(path).endswith(".colour.arrows"):
            info = json.loads((session.root / "session.json").read_text())
            seen.append([t for e in info.get("colour_stripped", []) for t in e["takes"]])
            if len(seen) == 2:
                raise KeyboardInterrupt  # killed while removing the second take
        return real_unlink(path, *a, **kw)

    monkeypatch.setattr(colour.os, "unlink", unlink)
    with pytest.raises(KeyboardInterrupt):
        colour.strip_colour(session)
    monkeypatch.undo()
    assert seen == [["0001"], ["0001", "0002"]]
    info = json.loads((session.root / "session.json").read_text())
    [entry] = info["colour_stripped"]
    assert entry["takes"] == ["0001", "0002"] and entry["complete"] is False
    assert not session.colour_path("0001").exists() and session.colour_path("0002").exists()
    # The next run finishes the job and says so.
    assert colour.strip_colour(session)["removed"] == ["0002"]
    entries = json.loads((session.root / "session.json").read_text())["colour_stripped"]
    assert [e["complete"] for e in entries] == [False, True] and entries[1]["takes"] == ["0002"]
