"""Charts drawn with OpenCV for the evaluation report: bar charts with optional intervals and
a reference line, error histograms with a threshold, and a two-axis scatter. Each returns a
BGR image (uint8, height x width x 3); write_png stores one atomically.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reach.core.errors import ReachError
from reach.core.fileio import atomic_write_bytes

GENERATED_BGR = (0, 130, 245)   # orange
REAL_BGR = (180, 110, 30)       # blue
TRUTH_BGR = (60, 160, 60)       # green
INK = (40, 40, 40)
GRID = (225, 225, 225)


def fmt(x, digits: int = 3) -> str:
    """A number for a label or table: `digits` figures, exponent form when very large or small."""
    if x is None:
        return "-"
    x = float(x)
    if x != 0 and (abs(x) >= 1e4 or abs(x) < 1e-3):
        return f"{x:.{digits - 1}e}"
    return f"{x:.{digits}g}" if abs(x) >= 100 else f"{x:.{digits}f}".rstrip("0").rstrip(".") or "0"


def write_png(path: Path, image: np.ndarray) -> None:
    import cv2

    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise ReachError(f"{path}: could not encode the PNG")
    atomic_write_bytes(path, buf.tobytes())


class _Chart:
    """A white canvas with a title and a plot area, y axis from 0 (or ymin) to ymax."""

    def __init__(self, title: str, ymax: float, unit: str = "", ymin: float = 0.0,
                 size: tuple[int, int] = (640, 420)):
        self.w, self.h = size
        self.img = np.full((self.h, self.w, 3), 255, np.uint8)
        self.left, self.right, self.top, self.bottom = 78, self.w - 20, 56, self.h - 64
        self.ymin, self.ymax = ymin, ymax if ymax > ymin else ymin + 1.0
        self.text(title, (14, 30), 0.62, INK, 2)
        step = _nice_step(self.ymax - self.ymin)
        for i in range(int(np.ceil(self.ymin / step)), int(np.floor(self.ymax / step + 1e-9)) + 1):
            tick = i * step
            y = self.y(tick)
            self._line((self.left, y), (self.right, y), GRID, 1)
            label = fmt(tick)
            self.text(label, (self.left - 10 - 9 * len(label), y + 5), 0.45, INK)
        self._line((self.left, self.top), (self.left, self.bottom), INK, 1)
        self._line((self.left, self.bottom), (self.right, self.bottom), INK, 1)
        if unit:
            self.text(unit, (8, self.top - 12), 0.45, INK)

    def y(self, v: float) -> int:
        frac = (min(max(v, self.ymin), self.ymax) - self.ymin) / (self.ymax - self.ymin)
        return int(round(self.bottom - frac * (self.bottom - self.top)))

    def text(self, s: str, xy, scale: float = 0.5, colour=INK, thickness: int = 1):
        import cv2
        cv2.putText(self.img, s, (int(xy[0]), int(xy[1])), cv2.FONT_HERSHEY_SIMPLEX, scale,
                    colour, thickness, cv2.LINE_AA)

    def centred(self, s: str, x: float, y: float, scale: float = 0.45, colour=INK):
        import cv2
        (tw, _), _ = cv2.getTextSize(s, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
        self.text(s, (x - tw / 2, y), scale, colour)

    def _line(self, a, b, colour, thickness=1):
        import cv2
        cv2.line(self.img, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), colour, thickness, cv2.LINE_AA)

    def hline(self, v: float, label: str, colour=(90, 90, 90)):
        y = self.y(v)
        for x in range(self.left, self.right, 14):
            self._line((x, y), (min(x + 7, self.right), y), colour, 2)
        self.text(label, (self.right - 9 * len(label) - 4, y - 6), 0.45, colour)

    def bars(self, labels, values, colours, errors=None):
        import cv2
        n = len(values)
        slot = (self.right - self.left) / n
        width = min(90, slot * 0.6)
        for i, (label, v, c) in enumerate(zip(labels, values, colours)):
            cx = self.left + slot * (i + 0.5)
            if v is None or not np.isfinite(v):
                self.centred("n/a", cx, self.bottom - 8)
            else:
                cv2.rectangle(self.img, (int(cx - width / 2), self.y(v)), (int(cx + width / 2), self.bottom),
                              c, -1)
                top = self.y(v)
                if errors is not None and errors[i] is not None:
                    lo, hi = errors[i]
                    self._line((cx, self.y(lo)), (cx, self.y(hi)), INK, 2)
                    for e in (lo, hi):
                        self._line((cx - 10, self.y(e)), (cx + 10, self.y(e)), INK, 2)
                    top = min(top, self.y(hi))
                self.centred(fmt(v), cx, top - 8)
            for k, part in enumerate(_wrap(label, max(8, int(slot / 9)))):
                self.centred(part, cx, self.bottom + 22 + 18 * k)


def _wrap(s: str, width: int) -> list[str]:
    words, lines = s.split(), [""]
    for w in words:
        if lines[-1] and len(lines[-1]) + 1 + len(w) > width:
            lines.append(w)
        else:
            lines[-1] = f"{lines[-1]} {w}".strip()
    return lines[:2]


def _nice_step(span: float) -> float:
    raw = span / 5
    mag = 10 ** np.floor(np.log10(raw))
    for m in (1, 2, 2.5, 5, 10):
        if m * mag >= raw:
            return float(m * mag)
    return float(10 * mag)


def headroom(*values) -> float:
    """An axis top 15 % above the largest finite value."""
    finite = [float(v) for v in values if v is not None and np.isfinite(v)]
    return 1.15 * max(finite + [1e-9])


def bar_chart(title: str, labels, values, colours, unit: str = "", errors=None, line=None,
              ymax: float | None = None) -> np.ndarray:
    extra = [e[1] for e in errors if e is not None] if errors else []
    top = ymax if ymax is not None else headroom(*values, *extra, line[0] if line else None)
    chart = _Chart(title, top, unit)
    if line:
        chart.hline(*line)
    chart.bars(labels, values, colours, errors)
    return chart.img


def histogram_chart(title: str, values_cm: np.ndarray, threshold_cm: float, max_cm: float = 60.0) -> np.ndarray:
    """Counts of errors per 2.5 cm bin up to max_cm (the last bin holds everything beyond)."""
    import cv2

    edges = np.arange(0, max_cm + 2.5, 2.5)
    counts, _ = np.histogram(np.clip(values_cm, 0, max_cm - 1e-9), edges)
    share = counts / max(len(values_cm), 1)
    chart = _Chart(title, headroom(*share), "share of samples", size=(520, 380))
    span = chart.right - chart.left
    for i, s in enumerate(share):
        x0 = chart.left + span * edges[i] / max_cm
        x1 = chart.left + span * edges[i + 1] / max_cm
        cv2.rectangle(chart.img, (int(x0) + 1, chart.y(s)), (int(x1) - 1, chart.bottom), GENERATED_BGR, -1)
    for cm in range(0, int(max_cm) + 1, 10):
        x = chart.left + span * cm / max_cm
        chart.centred(f"{cm}" + ("+" if cm == max_cm else ""), x, chart.bottom + 20)
    chart.centred("error (cm)", (chart.left + chart.right) / 2, chart.bottom + 44)
    x = chart.left + span * threshold_cm / max_cm
    for y in range(chart.top, chart.bottom, 12):
        chart._line((x, y), (x, min(y + 6, chart.bottom)), (40, 40, 200), 2)
    within = float((values_cm <= threshold_cm).mean()) if len(values_cm) else 0.0
    chart.text(f"{within:.0%} within {threshold_cm:g} cm", (x + 8, chart.top + 18), 0.5, (40, 40, 200))
    return chart.img


def scatter_chart(title: str, generated: np.ndarray, real: np.ndarray) -> np.ndarray:
    """The first two feature axes: generated (orange) over held-out real (blue)."""
    import cv2

    both = np.concatenate([generated[:, :2], real[:, :2]])
    lo, hi = both.min(0), both.max(0)
    pad = 0.08 * np.maximum(hi - lo, 1e-9)
    lo, hi = lo - pad, hi + pad
    chart = _Chart(title, float(hi[1]), "feature 2", ymin=float(lo[1]), size=(560, 460))
    span = chart.right - chart.left

    def px(p):
        return (int(chart.left + span * (p[0] - lo[0]) / (hi[0] - lo[0])), chart.y(p[1]))

    for p in real[:, :2]:
        cv2.circle(chart.img, px(p), 5, REAL_BGR, -1, cv2.LINE_AA)
    for p in generated[:, :2]:
        cv2.circle(chart.img, px(p), 4, GENERATED_BGR, 2, cv2.LINE_AA)
    chart.centred("feature 1", (chart.left + chart.right) / 2, chart.bottom + 40)
    cv2.circle(chart.img, (chart.left + 10, chart.h - 14), 5, REAL_BGR, -1, cv2.LINE_AA)
    chart.text("held-out real", (chart.left + 20, chart.h - 9), 0.45)
    cv2.circle(chart.img, (chart.left + 170, chart.h - 14), 4, GENERATED_BGR, 2, cv2.LINE_AA)
    chart.text("generated", (chart.left + 180, chart.h - 9), 0.45)
    return chart.img


__all__ = ["GENERATED_BGR", "REAL_BGR", "TRUTH_BGR", "INK", "GRID", "fmt", "write_png", "headroom", "bar_chart",
           "histogram_chart", "scatter_chart"]
