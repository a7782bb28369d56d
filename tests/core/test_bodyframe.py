"""core/bodyframe.py: the floor plane, the levelling and the camera <-> body transform."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from reach.core.bodyframe import BodyFrame, floor_plane
from reach.core.skeleton import FEET, N_JOINTS


def _tilted_take(degrees: float, height: float = 0.8, frames: int = 5):
    """A take whose floor clip plane is the floor `height` m below a sensor pitched down by
    `degrees` about X: in camera space the floor's normal is (0, cos a, sin a)."""
    a = np.radians(degrees)
    plane = np.array([0.0, np.cos(a), np.sin(a), height], np.float32)
    return SimpleNamespace(floor=np.tile(plane, (frames, 1)))


def test_round_trip_is_the_identity():
    rng = np.random.default_rng(7)
    frame = BodyFrame.of(_tilted_take(17.0), rng.normal(size=3))
    x = rng.normal(size=(40, N_JOINTS, 3))
    np.testing.assert_allclose(frame.to_camera(frame.to_body(x)), x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(frame.to_body(frame.to_camera(x)), x, rtol=0, atol=1e-12)


def test_a_tilted_floor_is_levelled_to_y_up():
    """A floor tilted by 20 degrees about X: its normal goes to +y, and a point on the floor
    ends up at the plane's height below the origin."""
    a = np.radians(20.0)
    frame = BodyFrame.of(_tilted_take(20.0, height=0.8), np.zeros(3))
    normal = np.array([0.0, np.cos(a), np.sin(a)])
    np.testing.assert_allclose(frame.rotation @ normal, [0.0, 1.0, 0.0], atol=1e-7)
    # The levelling is the 20-degree turn about X back, nothing more.
    c, s = np.cos(a), np.sin(a)
    np.testing.assert_allclose(frame.rotation, [[1, 0, 0], [0, c, s], [0, -s, c]], atol=1e-7)
    # Points on the floor (n.x + 0.8 = 0) all sit at body y = -0.8, the floor's height.
    on_floor = np.array([[0.3, -0.8 * c + 2.0 * s, -0.8 * s - 2.0 * c], [-1.0, -0.8 * c, -0.8 * s]])
    np.testing.assert_allclose(on_floor @ normal, -0.8, atol=1e-12)
    np.testing.assert_allclose(frame.to_body(on_floor)[:, 1], -0.8, atol=1e-7)
    assert abs(frame.floor_y(np.zeros((1, N_JOINTS, 3))) - (-0.8)) < 1e-7


def test_a_known_stance_gives_known_body_coordinates():
    """Level sensor (normal +y), the actor's root at (0.2, -0.1, 2.5): the origin is that
    root; a hand 0.4 m to its right and 0.3 m up is (0.4, 0.3, 0) in the body frame."""
    take = SimpleNamespace(floor=np.tile([0.0, 1.0, 0.0, 1.1], (3, 1)))
    root = np.array([0.2, -0.1, 2.5])
    frame = BodyFrame.of(take, root)
    np.testing.assert_allclose(frame.rotation, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(frame.origin, root, atol=1e-12)
    np.testing.assert_allclose(frame.to_body(root), [0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(frame.to_body([0.6, 0.2, 2.5]), [0.4, 0.3, 0.0], atol=1e-12)
    np.testing.assert_allclose(frame.to_camera([0.4, 0.3, 0.0]), [0.6, 0.2, 2.5], atol=1e-12)
    # The floor y = -1.1 in camera space is 1.0 m below the root.
    assert abs(frame.floor_y(np.zeros((1, N_JOINTS, 3))) - (-1.0)) < 1e-12


def test_a_take_without_a_trusted_floor_is_not_levelled():
    """No plane (NaN), or a normal far from up (a glitch): identity rotation, the floor from
    the feet's 5th percentile."""
    for floor in (np.full((4, 4), np.nan), np.tile([1.0, 0.2, 0.0, 1.0], (4, 1))):
        assert floor_plane(floor) is None
        frame = BodyFrame.of(SimpleNamespace(floor=floor), [0.1, 0.0, 2.0])
        np.testing.assert_array_equal(frame.rotation, np.eye(3))
        body = np.zeros((100, N_JOINTS, 3))
        body[:, FEET[0], 1] = np.linspace(-1.0, -0.9, 100)
        body[:, FEET[1], 1] = np.linspace(-1.0, -0.9, 100)
        assert abs(frame.floor_y(body) - np.percentile(np.linspace(-1.0, -0.9, 100), 5)) < 1e-12


def test_floor_plane_is_the_median_unit_plane_over_frames_that_have_one():
    floor = np.array([[0, 2.0, 0, 2.0], [np.nan] * 4, [0, 1.0, 0, 1.2], [0, 1.0, 0, 0.8]])
    np.testing.assert_allclose(floor_plane(floor), [0.0, 1.0, 0.0, 1.2], atol=1e-12)
