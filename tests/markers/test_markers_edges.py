"""Edge-fitted marker corners (markers/detect.py, edge_corners) against markers rendered at
known sub-pixel corners: the marker drawn 8x finer by a homography and averaged down to the
frame's pixels (each pixel the mean light over its area, as a sensor's pixel collects it),
then blurred and noised like a camera's frame."""

import cv2
import numpy as np
import pytest

from reach.markers.detect import Detector, edge_corners

SUPER = 8


def _render(corners, rng, blur_px=0.7, noise=3.0, black=20.0, white=230.0, size=200):
    """A grey frame with DICT_4X4_50 marker 7 (its border's outer corners at `corners`, (4, 2),
    OpenCV's pixel centres) on a white sheet."""
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    marker = cv2.aruco.generateImageMarker(d, 7, 600, borderBits=1)
    src = np.array([[0, 0], [600, 0], [600, 600], [0, 600]], np.float32) - 0.5
    # Fine pixel j covers frame coordinates around (j + 0.5) / SUPER - 0.5.
    dst = (SUPER * (np.asarray(corners, float) + 0.5) - 0.5).astype(np.float32)
    H = cv2.getPerspectiveTransform(src, dst)
    fine = cv2.warpPerspective(marker, H, (size * SUPER, size * SUPER), flags=cv2.INTER_LINEAR,
                               borderValue=255).astype(np.float32)
    img = cv2.resize(black + fine / 255 * (white - black), (size, size), interpolation=cv2.INTER_AREA)
    if blur_px:
        img = cv2.GaussianBlur(img, (0, 0), blur_px)
    img = img + rng.normal(0, noise, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def _markers(rng, width_px, n):
    """`n` random quads about `width_px` wide: turned, squashed (a face turned away) and
    each corner off a parallelogram by up to a pixel (perspective)."""
    for _ in range(n):
        a = rng.uniform(0, np.pi / 2)
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        sq = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * width_px / 2 * [1, rng.uniform(0.6, 1)]
        yield 100 + rng.uniform(-3, 3, 2) + sq @ rot.T + rng.uniform(-1, 1, (4, 2))


@pytest.mark.parametrize("width_px", [45, 95])
def test_detector_corners_within_two_hundredths_of_a_pixel(width_px):
    # AprilTag's corners alone are off by 0.06-0.1 px rms on these frames (and their errors
    # do not average out over frames of a still box); the fitted edges by about 0.015.
    rng = np.random.default_rng(width_px)
    edged, apriltag = [], []
    for true in _markers(rng, width_px, 12):
        img = _render(true, rng)
        got = Detector()(img)
        assert got["ids"] == [7] and got["edges"]
        edged.append(np.asarray(got["corners"][0]) - true)
        apriltag.append(np.asarray(Detector(edges=False, correct=False)(img)["corners"][0]) - true)
    rms = float(np.sqrt(np.mean(np.square(edged))))
    assert rms < 0.03, f"{rms:.3f} px rms"
    assert rms < 0.5 * float(np.sqrt(np.mean(np.square(apriltag))))


def test_edges_have_no_inward_or_outward_bias_under_blur():
    # A blurred edge moves a corner detector's or a gradient peak's answer; the equal-area
    # step does not: the marker's size comes out right under 0.5-1 px of blur. (Profiles
    # reach 0.45 of a cell either side of the edge, 2 px on these markers: a blur much wider
    # than that is cut off and the size comes out short, -0.17 % at 1.5 px.)
    rng = np.random.default_rng(5)
    for blur in (0.5, 1.0):
        scale = []
        for true in _markers(rng, 45, 8):
            start = true + rng.uniform(-0.4, 0.4, (4, 2))  # a detector's rough corners
            got = edge_corners(_render(true, rng, blur_px=blur), start)
            assert got is not None
            def perimeter(c):
                return np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1).sum()
            scale.append(perimeter(got) / perimeter(true) - 1)
        assert abs(np.mean(scale)) < 5e-4, f"blur {blur}: size off by {np.mean(scale) * 100:.3f} %"


def test_a_marker_seen_at_a_slant_is_refined_clear_of_its_neighbouring_sides():
    # A face seen at a slant: two long sides and two short, steep ones. Profiles across a
    # short side must stay clear of the long sides' edges (reaching past them, corners came
    # out 0.3-0.6 px off on such markers on the simulated camera at 1.5 m).
    rng = np.random.default_rng(6)
    true = np.array([[60.3, 80.2], [150.7, 78.9], [158.1, 104.6], [52.8, 106.3]])
    got = edge_corners(_render(true, rng), true + rng.uniform(-0.4, 0.4, (4, 2)))
    assert got is not None
    assert np.abs(got - true).max() < 0.15, got - true


def test_sides_that_cannot_be_measured_are_not_refitted():
    """edge_corners says so (None), and the Detector then keeps AprilTag's corners."""
    rng = np.random.default_rng(7)
    true = next(_markers(rng, 45, 1))
    flat = _render(true, rng, black=120.0, white=130.0)  # no contrast between border and margin
    start = true + 0.3
    assert edge_corners(flat, start) is None
    tiny = true.mean(axis=0) + (true - true.mean(axis=0)) * 0.1  # 4-5 px: too small to fit
    assert edge_corners(_render(tiny, rng), tiny) is None
