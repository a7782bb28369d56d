"""Finding the box's ArUco markers in a colour frame.

Detection runs on the full-resolution frame with CORNER_REFINE_APRILTAG (OpenCV's default
refinement leaves corners inside the marker, which makes depth come out long), then:

1. corners of markers narrower than SMALL_MARKER_PX are moved back towards the marker's centre
   by SMALL_MARKER_BIAS_PX, AprilTag's outward bias on small markers. The constant is this
   project's simulated camera's; measure a real camera's the same way (a marker sheet at 4-6 m)
   and set it here. 15 cm markers at 1.5-3.5 m are wider than SMALL_MARKER_PX;
2. AprilTag puts a pixel's centre at (0.5, 0.5), OpenCV (the camera matrix, solvePnP) at (0, 0):
   detections subtract APRILTAG_CENTRE_PX from x and y and say so (`centre_corrected`); stored
   detections without that key are corrected as they are read (check_detection);
3. each marker's four sides are measured again from the image itself (`edge_corners`): a
   straight line fitted to the side's edge, black border against white margin, located on many
   profiles across it, and the corners taken where adjacent lines meet. Corners where the sides
   cannot be measured keep AprilTag's (with the small-marker correction).

What was measured and why each step is there: docs/decisions/0003-marker-edge-fit.md; the
accuracy figures: docs/benchmarks/markers.md.
The result is a plain dict (JSON-able) so the colour writer can store it beside each frame.
"""

from __future__ import annotations

import numpy as np

from reach.core.box import DICTIONARY
from reach.core.errors import ReachError
from reach.core.lazy import lazy_module

cv2 = lazy_module("cv2")

# The layout of a stored detection (the dict detect_markers returns, kept per colour frame):
# 2 since versions were recorded; older ones read through upgrade_detection.
DETECTION_VERSION = 2
REFINE = "apriltag"
SMALL_MARKER_PX = 35.0
SMALL_MARKER_BIAS_PX = 0.04
APRILTAG_CENTRE_PX = 0.5  # AprilTag's pixel centre (0.5, 0.5) against OpenCV's (0, 0)
EDGE_STEP_PX = 0.5  # profiles across a side, this far apart along it
EDGE_SAMPLE_PX = 0.25  # samples along a profile, this far apart
EDGE_CLEAR_PX = 1.5  # how near a profile's samples may come to the neighbouring sides
EDGE_MIN_CONTRAST = 20.0  # grey levels between border and margin below which a side is not refitted


class DetectionError(ReachError):
    """Stored detections that cannot be used (an unknown dictionary, malformed corners)."""


def make_detector() -> cv2.aruco.ArucoDetector:
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_APRILTAG
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    return cv2.aruco.ArucoDetector(dictionary, params)


def marker_width_px(corners: np.ndarray) -> float:
    """A marker's apparent width: the mean length of its four sides (px)."""
    c = np.asarray(corners, float)
    return float(np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1).mean())


def correct_bias(corners: np.ndarray, bias_px: float = SMALL_MARKER_BIAS_PX,
                 below_px: float = SMALL_MARKER_PX) -> np.ndarray:
    """Corners (4, 2) of a marker narrower than `below_px` moved `bias_px` towards its centre
    along each corner's diagonal; wider markers unchanged."""
    c = np.asarray(corners, float)
    if marker_width_px(c) >= below_px:
        return c
    centre = c.mean(axis=0)
    d = c - centre
    return c - bias_px * d / np.linalg.norm(d, axis=1, keepdims=True)


def _side_line(grey: np.ndarray, a: np.ndarray, b: np.ndarray, before: np.ndarray,
               after: np.ndarray, outward: np.ndarray, cell_px: float
               ) -> tuple[np.ndarray, np.ndarray] | None:
    """The edge of the marker side from corner `a` to `b` as a line (a point, a unit
    direction), or None where it cannot be measured (too short, too little contrast).
    `before`, `after`: the corners before `a` and after `b`, whose sides the profiles keep
    clear of."""
    length = float(np.linalg.norm(b - a))
    t = (b - a) / length
    n = np.array([-t[1], t[0]])
    if n @ outward < 0:
        n = -n
    # Profiles stay inside the border cell on the inside and the margin cell on the outside
    # (beyond them lie the code's cells and the face), and clear of the corners.
    r = float(np.clip(0.45 * cell_px, 1.5, 6.0))
    ends = []
    for corner, nxt in ((a, before), (b, after)):
        # The nearest a profile may start to this corner and keep every sample EDGE_CLEAR_PX
        # off the neighbouring side (far from the corner on a marker seen at a slant).
        u = (nxt - corner) / max(float(np.linalg.norm(nxt - corner)), 1e-9)
        sin = abs(float(t[0] * u[1] - t[1] * u[0]))
        ends.append((EDGE_CLEAR_PX + r * abs(float(n[0] * u[1] - n[1] * u[0]))) / max(sin, 1e-3))
    s = np.arange(ends[0], length - ends[1] + 1e-9, EDGE_STEP_PX)
    if len(s) < 8:
        return None
    o = np.arange(-r, r + 1e-9, EDGE_SAMPLE_PX)
    pts = (a + s[:, None, None] * t + o[None, :, None] * n).astype(np.float32)
    prof = cv2.remap(grey, pts[..., 0], pts[..., 1], cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE).astype(np.float64)
    k = max(2, int(round(0.5 / EDGE_SAMPLE_PX)))
    black, white = float(np.median(prof[:, :k])), float(np.median(prof[:, -k:]))
    if white - black < EDGE_MIN_CONTRAST:
        return None
    # The step edge with the same area under the profile: for a profile that rises from the
    # black level to the white across [o0, o1], the edge sits at o1 - integral of the
    # normalised profile. It uses every sample of the transition and, unlike a corner
    # detector or a gradient peak, has no inward or outward bias under any symmetric blur.
    v = (prof - black) / (white - black)
    e = o[-1] - np.trapezoid(v, o, axis=1)
    A = np.stack([np.ones_like(s), s], 1)
    keep = np.ones(len(s), bool)
    for _ in range(2):  # profiles crossed by something else (an arm, a fold) are dropped
        coef = np.linalg.lstsq(A[keep], e[keep], rcond=None)[0]
        res = np.abs(e - A @ coef)
        keep = res < max(4 * 1.4826 * float(np.median(res[keep])), 0.1)
        if keep.sum() < 4:
            return None
    d = t + coef[1] * n
    return a + coef[0] * n, d / np.linalg.norm(d)


def edge_corners(grey: np.ndarray, corners: np.ndarray, max_move_px: float = 1.5) -> np.ndarray | None:
    """A marker's corners (4, 2), OpenCV's pixel convention, measured again from its sides:
    each side's edge (the black border against the white margin) is located on profiles
    across it every EDGE_STEP_PX, a straight line is fitted through those locations, and each
    corner is where its two sides' lines meet. The given corners (a detector's) only say
    where to look. None where a side cannot be measured (too short, too little contrast) or
    a corner would move more than `max_move_px` (something other than the marker's edge was
    measured: an arm across it, a fold)."""
    c = np.asarray(corners, float).reshape(4, 2)
    grey = np.asarray(grey, np.float32)
    sides = np.linalg.norm(np.roll(c, -1, axis=0) - c, axis=1)
    if sides.min() < 8:
        return None
    centre = c.mean(axis=0)
    lines = []
    for i in range(4):
        a, b = c[i], c[(i + 1) % 4]
        # A 4x4 marker with its border is six cells wide: across this side (foreshortened on
        # a turned face) a sixth of its distance to the opposite side's nearer end.
        t = (b - a) / sides[i]
        across = min(abs(t[0] * (p[1] - a[1]) - t[1] * (p[0] - a[0])) for p in (c[i - 2], c[i - 1]))
        line = _side_line(grey, a, b, c[i - 1], c[(i + 2) % 4], (a + b) / 2 - centre, across / 6)
        if line is None:
            return None
        lines.append(line)
    out = np.empty_like(c)
    for i in range(4):
        (p, u), (q, w) = lines[i - 1], lines[i]
        m = np.array([u, -w]).T
        if abs(np.linalg.det(m)) < 1e-3:
            return None
        out[i] = p + np.linalg.solve(m, q - p)[0] * u
    if not np.isfinite(out).all() or np.abs(out - c).max() > max_move_px:
        return None
    return out


class Detector:
    """A reusable detector (building one per frame costs more than detecting). `edges`:
    corners measured again from the marker's sides (edge_corners), AprilTag's kept
    (with correct_bias) where a side cannot be measured."""

    def __init__(self, correct: bool = True, edges: bool = True):
        self._detector = make_detector()
        self.correct = correct
        self.edges = edges

    def __call__(self, image_bgr: np.ndarray) -> dict:
        if image_bgr is None or image_bgr.ndim not in (2, 3) or image_bgr.dtype != np.uint8:
            raise ValueError("a detector needs an 8-bit image")
        grey = image_bgr if image_bgr.ndim == 2 else cv2.cvtColor(image_bgr, cv2.COLOR_BGR2GRAY)
        corners, ids, _ = self._detector.detectMarkers(grey)
        out_ids, out_corners = [], []
        if ids is not None:
            for mid, c in sorted(zip(ids.ravel().tolist(), corners), key=lambda t: t[0]):
                c = c.reshape(4, 2).astype(float) - APRILTAG_CENTRE_PX
                refined = edge_corners(grey, c) if self.edges else None
                if refined is not None:
                    c = refined  # measured from the sides: AprilTag's bias is gone with its corners
                elif self.correct:
                    c = correct_bias(c)
                out_ids.append(int(mid))
                out_corners.append([[round(float(x), 3), round(float(y), 3)] for x, y in c])
        return {"version": DETECTION_VERSION, "ids": out_ids, "corners": out_corners, "dictionary": DICTIONARY,
                "refine": REFINE, "bias_corrected": self.correct, "centre_corrected": True, "edges": self.edges,
                "width": int(grey.shape[1]), "height": int(grey.shape[0])}


_shared: Detector | None = None


def detect_markers(image_bgr: np.ndarray) -> dict:
    """The colour writer's detector: {"ids", "corners" ([[x, y] x 4] per marker, ArUco's
    corner order, full-resolution pixels, OpenCV's pixel centres), "dictionary", "refine",
    "bias_corrected", "centre_corrected", "edges", "width", "height"}."""
    global _shared
    if _shared is None:
        _shared = Detector()
    return _shared(image_bgr)


def upgrade_detection(det: dict, where: str) -> dict:
    """A stored detection in the current layout (DETECTION_VERSION): the one place older
    layouts are read. Version 1 (no "version" key: every detection written before versions
    were recorded) may hold AprilTag corners from before the half-pixel centre correction, marked
    by a missing "centre_corrected"; they are corrected here. A detection from a newer reach is
    refused rather than misread."""
    if not isinstance(det, dict):
        raise DetectionError(f"{where}: a detection must be an object, not {type(det).__name__}")
    version = det.get("version", 1)
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise DetectionError(f"{where}: version must be a whole number from 1, not {version!r}")
    if version > DETECTION_VERSION:
        raise DetectionError(f"{where}: a detection of version {version}, written by a newer reach; this "
                             f"reach reads versions up to {DETECTION_VERSION} (update reach)")
    if version == 1:
        det = dict(det)
        if det.get("refine") == "apriltag" and not det.get("centre_corrected"):
            try:
                corners = np.asarray(det.get("corners", []), float) - APRILTAG_CENTRE_PX
            except (TypeError, ValueError):
                raise DetectionError(f"{where}: corners must be four [x, y] per marker id") from None
            det["corners"] = corners.tolist()
            det["centre_corrected"] = True
        det["version"] = 2
    return det


def check_detection(det, where: str) -> tuple[list[int], np.ndarray]:
    """The ids and corners (N, 4, 2) of a stored detection (of any version, upgraded first),
    refusing what cannot be used."""
    det = upgrade_detection(det, where)
    dictionary = det.get("dictionary", DICTIONARY)
    if dictionary != DICTIONARY:
        raise DetectionError(f"{where}: markers of dictionary {dictionary!r}; only {DICTIONARY} "
                             "is known")
    ids, corners = det.get("ids", []), det.get("corners", [])
    try:
        arr = np.asarray(corners, float).reshape(len(ids), 4, 2)
        ids = [int(i) for i in ids]
    except (TypeError, ValueError):
        raise DetectionError(f"{where}: corners must be four [x, y] per marker id") from None
    if not np.isfinite(arr).all():
        raise DetectionError(f"{where}: corners must be finite numbers")
    return ids, arr
