"""The printable marker sheet: the session's markers at true size, each with its id, the face
it goes on, which edge points up, a cut line one marker cell outside it, and a 10 cm ruler to
check the printer kept the scale.

Pixels map to length through a stated DPI. A PNG carries it in its pHYs chunk and in the
caption; a PDF places each page at its physical size (points are 1/72 inch), so a PDF printed
at 100 % ("actual size", not "fit to page") gives true-size markers. The PDF is written here
(a page image per marker, Flate-compressed), so it needs no PDF library.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np

from reach.core.box import DICTIONARY, ObjectDescription
from reach.core.errors import ReachError
from reach.core.lazy import lazy_module

cv2 = lazy_module("cv2")

INCH_M = 0.0254
A4_M = (0.210, 0.297)
RULER_M = 0.10
DEFAULT_DPI = 300
# A sheet's pixels in all (one byte each; drawing, stacking and encoding hold about three copies):
# the default box's sheet at 1200 DPI is about 740 million, a 1 m marker's at 300 DPI 1.6 billion.
MAX_SHEET_PIXELS = 1_000_000_000
_INK, _PAPER, _GREY = 0, 255, 150


def _px(length_m: float, dpi: float) -> int:
    return int(round(length_m / INCH_M * dpi))


def _up_towards(face: str) -> str:
    """Which way a face's marker's top edge points once stuck on (object.py's box frame)."""
    return {"top": "the box's back", "bottom": "the box's front"}.get(face, "the box's top")


def _text(img, text, x, y, height_px) -> None:
    scale = height_px / 22.0
    cv2.putText(img, text, (int(x), int(y)), cv2.FONT_HERSHEY_SIMPLEX, scale, _INK,
                max(1, int(round(scale * 1.6))), cv2.LINE_AA)


def _ruler_shape(dpi: float) -> tuple[int, int]:
    length, pad = _px(RULER_M, dpi), _px(0.004, dpi)
    return _px(0.012, dpi) + _px(0.006, dpi), length + 3 * pad + 1  # room for "10"


def ruler(dpi: float) -> np.ndarray:
    """A 10 cm ruler: a tick every millimetre, longer every 5 mm and 1 cm, numbered in cm."""
    length, pad = _px(RULER_M, dpi), _px(0.004, dpi)
    tall = _px(0.012, dpi)
    img = np.full(_ruler_shape(dpi), _PAPER, np.uint8)
    line = max(1, _px(0.0002, dpi))
    for mm in range(101):
        x = pad + int(round(mm * length / 100))
        h = tall if mm % 10 == 0 else int(tall * (0.7 if mm % 5 == 0 else 0.45))
        img[:h, x:x + line] = _INK
        if mm % 10 == 0:
            _text(img, str(mm // 10), x - _px(0.001, dpi), tall + _px(0.005, dpi), _px(0.004, dpi))
    img[:line, pad:pad + length + line] = _INK
    return img


def _cell_shape(obj: ObjectDescription, dpi: float) -> tuple[int, int]:
    """(height, width) of marker_cell's picture, worked out without drawing it."""
    side, quiet = _px(obj.marker_size, dpi), _px(obj.marker_size / 6, dpi)
    rule_h, rule_w = _ruler_shape(dpi)
    text_h, gap, side_gap = _px(0.0035, dpi), _px(0.006, dpi), _px(0.002, dpi)
    return (3 * (text_h + gap) + side + 2 * quiet + gap + rule_h + gap,
            max(side + 2 * quiet, rule_w) + 2 * side_gap)


def _caption_height(dpi: float) -> int:
    text_h, gap = _px(0.0035, dpi), _px(0.006, dpi)
    return 2 * (text_h + gap) + gap


def picture_size(obj: ObjectDescription, dpi: float, kind: str, columns: int = 3) -> tuple[int, int, int]:
    """(width, height, pixels in all) of the sheet sheet_png ("png": one picture) or sheet_pdf
    ("pdf": a page per marker, all held until written) would draw, worked out first."""
    ch, cw = _cell_shape(obj, dpi)
    n = max(len(obj.markers), 1)
    if kind == "png":
        cols = max(1, min(columns, n))
        w, h = cols * cw, -(-n // cols) * ch + _caption_height(dpi)
        return w, h, w * h
    w, h = max(_px(A4_M[0], dpi), cw), max(_px(A4_M[1], dpi), ch + _caption_height(dpi))
    return w, h, n * w * h


def check_picture_size(obj: ObjectDescription, dpi: float, kind: str, columns: int = 3) -> None:
    """Refuse (ReachError, before anything is drawn) a sheet whose pixels would pass
    MAX_SHEET_PIXELS: one byte each, drawn, stacked and encoded, a few copies of it are held
    at once, so a 1 m marker at 1200 DPI would need tens of gigabytes."""
    w, h, total = picture_size(obj, dpi, kind, columns)
    if total > MAX_SHEET_PIXELS:
        what = "a picture of" if kind == "png" else f"{len(obj.markers)} pages of"
        raise ReachError(f"a marker sheet of {obj.marker_size * 100:g} cm markers at {dpi:g} DPI would be "
                         f"{what} {w}x{h} pixels ({total / 1e6:.0f} million), over the "
                         f"{MAX_SHEET_PIXELS / 1e6:.0f} million (about {3 * MAX_SHEET_PIXELS / 1e9:.0f} GB of memory) "
                         "a sheet may take; lower --dpi" + (" or write a .pdf (a page per marker)"
                                                             if kind == "png" else ""))


def marker_cell(obj: ObjectDescription, face: str, dpi: float) -> np.ndarray:
    """One marker at true size (the black square is obj.marker_size across), its quiet zone
    of one marker cell bounded by a grey cut line, a caption above and the ruler below."""
    mid = obj.markers[face]
    side = _px(obj.marker_size, dpi)
    quiet = _px(obj.marker_size / 6, dpi)  # 4x4 data cells + a border cell each side = 6
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    marker = cv2.aruco.generateImageMarker(dictionary, int(mid), side, borderBits=1)
    rule = ruler(dpi)
    text_h = _px(0.0035, dpi)
    gap, side_gap = _px(0.006, dpi), _px(0.002, dpi)  # 15 cm markers with their quiet zone: 20 cm
    height, width = _cell_shape(obj, dpi)
    img = np.full((height, width), _PAPER, np.uint8)
    y = gap + text_h
    _text(img, f"marker {mid} ({DICTIONARY}): box face {face}", side_gap, y, text_h)
    y += text_h + gap
    _text(img, f"black square {obj.marker_size * 100:g} cm; this edge up, towards "
          f"{_up_towards(face)}", side_gap, y, text_h)
    y += gap
    x0 = (width - side - 2 * quiet) // 2
    cv2.rectangle(img, (x0, y), (x0 + side + 2 * quiet - 1, y + side + 2 * quiet - 1), _GREY,
                  max(1, _px(0.0002, dpi)))
    img[y + quiet:y + quiet + side, x0 + quiet:x0 + quiet + side] = marker
    y += side + 2 * quiet + gap
    _text(img, "10 cm ruler (check it measures 10 cm):", side_gap, y + text_h, text_h)
    y += text_h + gap
    img[y:y + rule.shape[0], side_gap:side_gap + rule.shape[1]] = rule
    return img


def _caption(dpi: float, obj: ObjectDescription, width: int) -> np.ndarray:
    text_h, gap, left = _px(0.0035, dpi), _px(0.006, dpi), _px(0.002, dpi)
    img = np.full((2 * (text_h + gap) + gap, width), _PAPER, np.uint8)
    _text(img, f"reach marker sheet, {dpi:g} DPI: print at 100 % (actual size, not fit to page)",
          left, gap + text_h, text_h)
    w, h, d = (v * 100 for v in obj.size)
    _text(img, f"box {w:g} x {h:g} x {d:g} cm; stick each marker centred on its face", left,
          2 * (gap + text_h), text_h)
    return img


def pages(obj: ObjectDescription, dpi: float = DEFAULT_DPI) -> list[np.ndarray]:
    """One page image per marker: A4 at `dpi`, or larger where the marker does not fit."""
    out = []
    for face in obj.markers:
        cell = marker_cell(obj, face, dpi)
        cap = _caption(dpi, obj, cell.shape[1])
        body = np.vstack([cap, cell])
        w, h = max(_px(A4_M[0], dpi), body.shape[1]), max(_px(A4_M[1], dpi), body.shape[0])
        page = np.full((h, w), _PAPER, np.uint8)
        x = (w - body.shape[1]) // 2
        page[:body.shape[0], x:x + body.shape[1]] = body
        out.append(page)
    return out


def sheet_png(obj: ObjectDescription, dpi: float = DEFAULT_DPI, columns: int = 3) -> bytes:
    """Every marker on one picture, side by side at true size, its DPI in the pHYs chunk."""
    check_picture_size(obj, dpi, "png", columns)
    cells = [marker_cell(obj, face, dpi) for face in obj.markers]
    cw = max(c.shape[1] for c in cells)
    ch = max(c.shape[0] for c in cells)
    cols = min(columns, len(cells))
    rows = -(-len(cells) // cols)
    grid = np.full((rows * ch, cols * cw), _PAPER, np.uint8)
    for k, c in enumerate(cells):
        r, q = divmod(k, cols)
        grid[r * ch:r * ch + c.shape[0], q * cw:q * cw + c.shape[1]] = c
    img = np.vstack([_caption(dpi, obj, grid.shape[1]), grid])
    ok, png = cv2.imencode(".png", img)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return with_dpi(png.tobytes(), dpi)


def with_dpi(png: bytes, dpi: float) -> bytes:
    """`png` with a pHYs chunk (pixels per metre) after its IHDR, so viewers and printers
    know its physical size."""
    ppm = int(round(dpi / INCH_M))
    data = struct.pack(">IIB", ppm, ppm, 1)
    chunk = struct.pack(">I", len(data)) + b"pHYs" + data + struct.pack(">I", zlib.crc32(b"pHYs" + data))
    ihdr_end = 8 + 4 + 4 + 13 + 4  # signature, then IHDR's length, type, 13 bytes, CRC
    return png[:ihdr_end] + chunk + png[ihdr_end:]


def sheet_pdf(obj: ObjectDescription, dpi: float = DEFAULT_DPI) -> bytes:
    """The pages as a PDF, each page image drawn at its physical size in points."""
    check_picture_size(obj, dpi, "pdf")
    images = pages(obj, dpi)
    objects: list[bytes] = []  # object k + 1 is objects[k]
    n = len(images)
    page_ids = [3 + 3 * k for k in range(n)]
    objects.append(b"<< /Type /Catalog /Pages 2 0 R >>")
    objects.append(b"<< /Type /Pages /Kids [" + b" ".join(b"%d 0 R" % p for p in page_ids)
                   + b"] /Count %d >>" % n)
    for k, img in enumerate(images):
        h, w = img.shape
        wpt, hpt = w / dpi * 72, h / dpi * 72
        content = b"q %.4f 0 0 %.4f 0 0 cm /Im0 Do Q" % (wpt, hpt)
        pixels = zlib.compress(img.tobytes(), 9)
        pid = page_ids[k]
        objects.append(b"<< /Type /Page /Parent 2 0 R /MediaBox [0 0 %.4f %.4f] "
                       b"/Resources << /XObject << /Im0 %d 0 R >> >> /Contents %d 0 R >>"
                       % (wpt, hpt, pid + 2, pid + 1))
        objects.append(b"<< /Length %d >>\nstream\n" % len(content) + content + b"\nendstream")
        objects.append(b"<< /Type /XObject /Subtype /Image /Width %d /Height %d "
                       b"/ColorSpace /DeviceGray /BitsPerComponent 8 /Filter /FlateDecode "
                       b"/Length %d >>\nstream\n" % (w, h, len(pixels)) + pixels + b"\nendstream")
    out = bytearray(b"%PDF-1.4\n%\xe2\xe3\xcf\xd3\n")
    offsets = []
    for k, body in enumerate(objects, 1):
        offsets.append(len(out))
        out += b"%d 0 obj\n" % k + body + b"\nendobj\n"
    xref = len(out)
    out += b"xref\n0 %d\n0000000000 65535 f \n" % (len(objects) + 1)
    out += b"".join(b"%010d 00000 n \n" % o for o in offsets)
    out += b"trailer\n<< /Size %d /Root 1 0 R >>\nstartxref\n%d\n%%%%EOF\n" % (len(objects) + 1, xref)
    return bytes(out)
