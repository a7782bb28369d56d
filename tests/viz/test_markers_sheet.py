"""`reach markers sheet`: the markers printed at true size for the stated DPI."""

import json
import re
import struct
import zlib

import cv2
import numpy as np
import pytest
from cli_helpers import reach


def png_dpi(data: bytes) -> float:
    """The pixels per inch a PNG's pHYs chunk states (read from the chunk list)."""
    pos = 8
    while pos < len(data):
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        if kind == b"pHYs":
            x, y, unit = struct.unpack(">IIB", data[pos + 8:pos + 17])
            assert unit == 1 and x == y
            return x * 0.0254
        pos += 12 + length
    raise AssertionError("no pHYs chunk")


def dark_blobs(grey: np.ndarray) -> list[tuple[int, int, int, int, int]]:
    """(x, y, w, h, area) of each connected dark region."""
    dark = (grey < 128).astype(np.uint8)
    n, _, stats, _ = cv2.connectedComponentsWithStats(dark, connectivity=8)
    return [tuple(int(v) for v in stats[k]) for k in range(1, n)]


def black_squares(grey: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Bounding boxes of the markers' black squares: large, square, mostly filled."""
    return [(x, y, w, h) for x, y, w, h, a in dark_blobs(grey)
            if a > 5000 and abs(w - h) <= 2 and a > 0.4 * w * h]


def rulers(grey: np.ndarray) -> list[int]:
    """Widths of the rulers (a long thin blob: the baseline with its ticks)."""
    return [w for x, y, w, h, a in dark_blobs(grey) if w > 200 and h < w / 5]


@pytest.mark.parametrize("dpi", [150, 300])
def test_png_markers_measure_their_printed_size(tmp_path, dpi):
    out = tmp_path / "sheet.png"
    proc = reach("markers", "sheet", "--out", out, "--dpi", dpi)
    assert "wrote" in proc.stdout and f"{dpi} DPI" in proc.stdout
    data = out.read_bytes()
    assert png_dpi(data) == pytest.approx(dpi, abs=0.03)  # whole pixels per metre
    grey = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
    squares = black_squares(grey)
    assert len(squares) == 5  # the default box: markers on five faces
    want_px = 0.15 / 0.0254 * dpi  # a 15 cm square at this DPI
    for _x, _y, w, h in squares:
        assert abs(w - want_px) <= 1 and abs(h - want_px) <= 1, (w, h, want_px)
    # The rulers: 10 cm from the first tick's left edge to the last tick's right edge, less
    # one line width (0.2 mm, at least a pixel).
    line = max(1, round(0.0002 / 0.0254 * dpi))
    ruler_px = [w - line for w in rulers(grey)]
    assert len(ruler_px) == 5
    assert all(abs(w - 0.10 / 0.0254 * dpi) <= 1 for w in ruler_px), ruler_px
    # Each marker decodes as the id the object description puts on its face.
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    _, ids, _ = det.detectMarkers(cv2.resize(grey, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA))
    assert sorted(ids.ravel().tolist()) == [0, 1, 2, 3, 4]


def test_pdf_pages_are_drawn_at_physical_size(tmp_path):
    out = tmp_path / "sheet.pdf"
    reach("markers", "sheet", "--out", out, "--dpi", 100)
    data = out.read_bytes()
    assert data.startswith(b"%PDF-") and data.rstrip().endswith(b"%%EOF")
    boxes = re.findall(rb"/MediaBox \[0 0 ([\d.]+) ([\d.]+)\]", data)
    assert len(boxes) == 5
    for w, h in boxes:  # A4 in points: 210 x 297 mm at 72 points an inch
        assert float(w) == pytest.approx(210 / 25.4 * 72, abs=1.0)
        assert float(h) == pytest.approx(297 / 25.4 * 72, abs=1.0)
    # The first page's image: decoded, its black square spans 15 cm of the page's width.
    m = re.search(rb"/Width (\d+) /Height (\d+) .*?/Length (\d+) >>\nstream\n", data, re.S)
    w, h, n = (int(v) for v in m.groups())
    img = np.frombuffer(zlib.decompress(data[m.end():m.end() + n]), np.uint8).reshape(h, w)
    page_w_in = float(boxes[0][0]) / 72
    (x, y, sw, sh), = black_squares(img)
    assert sw / w * page_w_in * 2.54 == pytest.approx(15.0, abs=0.05)


def test_sheet_for_a_session_object_and_bad_requests(tmp_path):
    session = tmp_path / "s"
    reach("capture", session, "--source", "sim", "--takes", 1, "--yes", "--speed", "max",
          "--subject", "P01", "--operator", "lab")
    info = json.loads((session / "session.json").read_text())
    info["object"] = {"size_m": [0.3, 0.2, 0.2], "marker_size_m": 0.1, "markers": {"front": 7, "top": 9}}
    (session / "session.json").write_text(json.dumps(info))
    out = tmp_path / "s.png"
    reach("markers", "sheet", "--out", out, "--session", session, "--dpi", 150)
    grey = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    squares = black_squares(grey)
    assert len(squares) == 2
    assert all(abs(w - 0.1 / 0.0254 * 150) <= 1 for _, _, w, _ in squares)
    bad = reach("markers", "sheet", "--out", tmp_path / "s.jpg", check=False)
    assert bad.returncode != 0 and "png or .pdf" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    link = tmp_path / "link.png"
    link.symlink_to(session / "session.json")
    before = (session / "session.json").read_bytes()
    same = reach("markers", "sheet", "--out", link, "--session", session, check=False)
    assert same.returncode != 0 and "one of the inputs" in same.stderr
    assert (session / "session.json").read_bytes() == before
