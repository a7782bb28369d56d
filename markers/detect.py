"""Finding the box's ArUco markers in a colour frame.

Detection runs on the full-resolution frame with CORNER_REFINE_APRILTAG: OpenCV's default
refinement leaves corners 0.3-0.7 px inside the marker, which makes depth come out long, and
at 960x540 or with small markers no set-up met the accuracy goal (issue 13). AprilTag
refinement has its own bias on small markers: issue 13 measured it pushing corners outward by
about +0.45 px on markers under about 35 px wide, so corners of markers narrower than
SMALL_MARKER_PX are moved back towards the marker's centre by SMALL_MARKER_BIAS_PX. That
constant is a measurement, not the issue's figure: on this project's simulated camera (OpenCV
5.1, JPEG 90) the outward shift on 22-35 px markers measured +0.02..+0.05 px (n = 70 markers,
4-6 m), so it is set to 0.04 px (no test in the suite repeats that measurement, which renders
dozens of markers). A real camera's figure should be measured the same way (a marker sheet at
4-6 m) and set here. 15 cm markers at 1.5-3.5 m are 45-105 px wide, where no correction applies.
A further cornerSubPix pass (window half-size 2-4 px) on wider markers was tried and left out:
on still boxes at 1.5/2.5/3.5 m (8 placements each) it cut the 3.5 m 95th percentile from 4.66
to 1.57 cm with seed 0, but with seed 1 it did no better (median/p95 1.36/2.18 cm against
0.97/2.34 at 3.5 m): the gain was the placements', not the method's.
AprilTag's corners are also in another pixel convention from the rest of OpenCV: it puts a
pixel's centre at (0.5, 0.5), OpenCV (the camera matrix, solvePnP) at (0, 0), so every refined
corner comes out half a pixel right of and below where the camera model has it (measured on
this project's simulated camera: +0.54, +0.49 px mean over 56 markers at 1.5-3.5 m; none with
CORNER_REFINE_NONE, SUBPIX or CONTOUR). Detections subtract APRILTAG_CENTRE_PX from x and y and
say so (`centre_corrected`); stored detections without that key are corrected as they are
read (check_detection).
The result is a plain dict (JSON-able) so the colour writer can store it beside each frame.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..errors import ReachError
from .object import DICTIONARY

REFINE = "apriltag"
SMALL_MARKER_PX = 35.0
SMALL_MARKER_BIAS_PX = 0.04
APRILTAG_CENTRE_PX = 0.5  # AprilTag's pixel centre (0.5, 0.5) against OpenCV's (0, 0)


class DetectionError(ReachError):
    """Stored detections that cannot be used (an unknown dictionary, malformed corners)."""


def make_detector() -> "cv2.aruco.ArucoDetector":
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


class Detector:
    """A reusable detector (building one per frame costs more than detecting)."""

    def __init__(self, correct: bool = True):
        self._detector = make_detector()
        self.correct = correct

    def __call__(self, image_bgr: np.ndarray) -> dict:
        if image_bgr is None or image_bgr.ndim not in (2, 3) or image_bgr.dtype != np.uint8:
            raise ValueError("a detector needs an 8-bit image")
        grey = image_bgr if image_bgr.ndim == 2 else cv2.cvtColor(image_bgr, cv2.COLOR_BGR2GRAY)
        corners, ids, _ = self._detector.detectMarkers(grey)
        out_ids, out_corners = [], []
        if ids is not None:
            for mid, c in sorted(zip(ids.ravel().tolist(), corners), key=lambda t: t[0]):
                c = c.reshape(4, 2).astype(float) - APRILTAG_CENTRE_PX
                if self.correct:
                    c = correct_bias(c)
                out_ids.append(int(mid))
                out_corners.append([[round(float(x), 3), round(float(y), 3)] for x, y in c])
        return {"ids": out_ids, "corners": out_corners, "dictionary": DICTIONARY,
                "refine": REFINE, "bias_corrected": self.correct, "centre_corrected": True,
                "width": int(grey.shape[1]), "height": int(grey.shape[0])}


_shared: Detector | None = None


def detect_markers(image_bgr: np.ndarray) -> dict:
    """The colour writer's detector: {"ids", "corners" ([[x, y] x 4] per marker, ArUco's
    corner order, full-resolution pixels, OpenCV's pixel centres), "dictionary", "refine",
    "bias_corrected", "centre_corrected", "width", "height"}."""
    global _shared
    if _shared is None:
        _shared = Detector()
    return _shared(image_bgr)


def check_detection(det, where: str) -> tuple[list[int], np.ndarray]:
    """The ids and corners (N, 4, 2) of a stored detection, refusing what cannot be used."""
    if not isinstance(det, dict):
        raise DetectionError(f"{where}: a detection must be an object, not {type(det).__name__}")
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
    if det.get("refine") == "apriltag" and not det.get("centre_corrected"):
        arr = arr - APRILTAG_CENTRE_PX  # stored before the correction was made at detection
    return ids, arr
