"""`reach markers sheet` refuses a sheet whose picture would pass its stated memory bound
(issue 23 weak spot), before drawing anything."""

import json
import time
import tracemalloc

import cv2
import numpy as np
import pytest
from cli_helpers import reach

from reach.capture.session import Session
from reach.core.box import ObjectDescription
from reach.core.errors import ReachError
from reach.viz import sheet


def test_the_sizes_worked_out_first_are_the_sizes_drawn():
    for obj in (ObjectDescription(), ObjectDescription(marker_size=0.1, size=(0.3, 0.2, 0.2),
                                                       markers={"front": 7, "top": 9})):
        for dpi in (72, 150):
            w, h, total = sheet.picture_size(obj, dpi, "png")
            img = cv2.imdecode(np.frombuffer(sheet.sheet_png(obj, dpi), np.uint8), cv2.IMREAD_GRAYSCALE)
            assert img.shape == (h, w) and total == w * h
            pages = sheet.pages(obj, dpi)
            w, h, total = sheet.picture_size(obj, dpi, "pdf")
            assert {p.shape for p in pages} == {(h, w)} and total == sum(p.size for p in pages)


@pytest.mark.parametrize("kind", ["png", "pdf"])
def test_a_sheet_over_the_bound_is_refused_before_drawing(monkeypatch, kind):
    monkeypatch.setattr(sheet, "MAX_SHEET_PIXELS", 10_000_000)
    draw = sheet.sheet_png if kind == "png" else sheet.sheet_pdf
    assert draw(ObjectDescription(), 100)  # about 5 million pixels: drawn
    tracemalloc.start()
    try:
        with pytest.raises(ReachError, match="lower --dpi"):
            draw(ObjectDescription(), 300)  # about 46 million
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 1_000_000


def test_a_huge_marker_at_a_high_dpi_is_one_line_and_writes_nothing(tmp_path):
    session = tmp_path / "s"
    Session.create_or_open(session, subject="P01")
    info = json.loads((session / "session.json").read_text())
    info["object"] = {"size_m": [2.0, 2.0, 2.0], "marker_size_m": 1.0}
    (session / "session.json").write_text(json.dumps(info))
    for out in (tmp_path / "s.png", tmp_path / "s.pdf"):
        t0 = time.perf_counter()
        proc = reach("markers", "sheet", "--out", out, "--session", session, "--dpi", 1200, check=False)
        assert time.perf_counter() - t0 < 10
        assert proc.returncode == 1 and not out.exists()
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "--dpi" in lines[0] and "GB" in lines[0], proc.stderr
