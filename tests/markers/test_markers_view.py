"""The colour camera's view of the goals: which boxes lie wholly in the Kinect v2 colour frame
(its edges worked out here from the published 84-degree field of view), simulated colour
sessions drawing only goals the camera sees while sessions without colour draw as they always
did, and the capture-time warning for planned goals outside the frame."""

import logging
import math

import numpy as np
import pytest

from reach.bench.markers import in_view
from reach.capture.colour import nominal_kinect2_camera
from reach.capture.protocol import FLOOR_Y, WORKSPACE, check_colour_view
from reach.capture.sim.actor import SimSource, solve_reach
from reach.core.box import ObjectDescription, held_box_in_frame
from reach.core.camera import CameraModel, box_in_frame
from reach.core.frames import TakePlan

CAM = CameraModel.from_metadata(nominal_kinect2_camera())
OBJ = ObjectDescription()  # a 20 cm cube
F_PX = 960 / math.tan(math.radians(42.0))  # 84 degrees across 1920 px
TOP = 539.5 / F_PX  # tan of the half-angle up to the frame's top edge (row 0)


def top_limit(z: float, half_depth: float, half_height: float = 0.1) -> float:
    """The highest box centre (skeleton y) at depth z whose top near corners stay in frame:
    the colour camera sits level with the depth camera, so a corner at (y, z) is in frame
    while y <= TOP * z."""
    return TOP * (z - half_depth) - half_height


def test_box_at_the_frames_top_edge_is_in_just_below_and_out_just_above():
    z = 2.0
    square = top_limit(z, 0.1)  # faces square to the sensor: the near face 10 cm in front
    assert box_in_frame(CAM, OBJ.size, [0.0, square - 0.005, z], np.eye(3))
    assert not box_in_frame(CAM, OBJ.size, [0.0, square + 0.005, z], np.eye(3))
    # Any turn: a corner can come as near as the half-diagonal, 14.1 cm.
    turned = top_limit(z, 0.1 * math.sqrt(2))
    assert turned < square - 0.005
    between = 0.5 * (turned + square)
    assert box_in_frame(CAM, OBJ.size, [0.0, between, z], np.eye(3))
    assert not box_in_frame(CAM, OBJ.size, [0.0, between, z])
    assert box_in_frame(CAM, OBJ.size, [0.0, turned - 0.005, z])
    # Padding grows the box: 2 cm all round moves the limit down by more than 2 cm.
    assert not box_in_frame(CAM, OBJ.size, [0.0, square - 0.005, z], np.eye(3), pad_m=0.02)
    # Behind the camera or beside the frame: out.
    assert not box_in_frame(CAM, OBJ.size, [0.0, 0.0, -2.0], np.eye(3))
    assert not box_in_frame(CAM, OBJ.size, [2.5, 0.0, 2.0], np.eye(3))  # 51 degrees to the side


def test_simcheck_in_view_turns_the_box_by_its_yaw():
    z = 2.0
    y = top_limit(z, 0.1) - 0.003
    assert in_view(CAM, OBJ, [0.0, y, z], 0.0)
    assert not in_view(CAM, OBJ, [0.0, y, z], math.pi / 4)  # a corner now points at the lens


def test_held_box_hangs_below_the_grasp_point_by_its_grip():
    z = 2.0
    limit = top_limit(z, 0.1)
    # One hand grips the top: the centre 10 + 3.5 cm below the hand; both hands: 3 cm below.
    goal = [0.0, limit + 0.135 - 0.01, z]
    assert held_box_in_frame(CAM, OBJ, goal, "right", rotation=np.eye(3))
    assert held_box_in_frame(CAM, OBJ, goal, "left", rotation=np.eye(3))
    assert not held_box_in_frame(CAM, OBJ, goal, "both", rotation=np.eye(3))
    assert not held_box_in_frame(CAM, OBJ, goal, None, rotation=np.eye(3))  # either grip must be seen
    low = [0.0, limit + 0.03 - 0.01, z]
    assert held_box_in_frame(CAM, OBJ, low, None, rotation=np.eye(3))


def _sim_draws(seed: int, colour: bool, n: int) -> list[dict]:
    sim = SimSource(seed=seed, colour=colour)
    return [sim.simulate(TakePlan(k)).truth for k in range(1, n + 1)]


def test_colour_sessions_draw_goals_the_colour_camera_sees():
    on, off = _sim_draws(0, True, 16), _sim_draws(0, False, 16)

    def seen(t):
        return all(in_view(CAM, OBJ, t[f"object_{name}"], t["object_yaw"][i])
                   for i, name in enumerate(("pick", "place")))

    assert all(seen(t) for t in on)
    assert sum(not seen(t) for t in off) >= 2  # without the check the workspace reaches past the frame
    lo = [WORKSPACE[a][0] for a in "xyz"]
    hi = [WORKSPACE[a][1] for a in "xyz"]
    for t in on:
        for g in (t["planned_pick"], t["planned_place"]):
            assert np.all(g >= lo) and np.all(g <= hi)
            assert held_box_in_frame(CAM, OBJ, g, None)
    # Not one fixed pair: the draws still spread over the workspace.
    picks = np.array([t["planned_pick"] for t in on])
    assert np.ptp(picks[:, 0]) > 0.8 and np.ptp(picks[:, 1]) > 0.6


def _old_draw_goals(sim: SimSource, rng, home, style):
    """_draw_goals as it was before colour sessions kept their goals in view, word for word."""
    lo = np.array([WORKSPACE[a][0] for a in "xyz"])
    hi = np.array([WORKSPACE[a][1] for a in "xyz"])
    best = None
    for _ in range(40):
        pick, place = lo + rng.random(3) * (hi - lo), lo + rng.random(3) * (hi - lo)
        if np.linalg.norm(pick - place) < 0.25:
            continue
        p1 = solve_reach(sim.actor.body, sim._to_level(pick), "right", 0.12, home, style, FLOOR_Y)
        p2 = solve_reach(sim.actor.body, sim._to_level(place), "right", 0.12, p1.stance, style, FLOOR_Y,
                         neutral_yaw=home.yaw)
        short = p1.shortfall + p2.shortfall
        if best is None or short < best[0]:
            best = (short, pick, place)
        if short < 0.005:
            break
    return best[1], best[2]


@pytest.mark.parametrize("seed", [0, 3])
def test_sessions_without_colour_draw_exactly_the_old_goals(seed, monkeypatch):
    import reach.core.box as markers_object

    def never(*args, **kwargs):
        raise AssertionError("the colour view was consulted without colour")

    monkeypatch.setattr(markers_object, "held_box_in_frame", never)
    sim = SimSource(seed=seed)
    for k in range(1, 9):
        rng_new, rng_old = (np.random.default_rng([seed, k]) for _ in range(2))
        home, style = sim._home(rng_new)
        sim._home(rng_old)
        new = sim._draw_goals(rng_new, home, style)
        old = _old_draw_goals(sim, rng_old, home, style)
        assert np.array_equal(new[0], old[0]) and np.array_equal(new[1], old[1])
        assert rng_new.random() == rng_old.random()  # the generator is left where it was
        truth = sim.simulate(TakePlan(k)).truth
        assert np.array_equal(truth["planned_pick"], new[0])


def _warned(caplog, *args, **kwargs) -> list[str]:
    """The warnings check_colour_view logs, after checking that it counts them."""
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="reach.capture.protocol"):
        n = check_colour_view(*args, **kwargs)
    lines = [r.getMessage() for r in caplog.records
             if r.name == "reach.capture.protocol" and r.levelno == logging.WARNING]
    assert n == len(lines)
    return lines


def test_planned_goals_outside_the_colour_frame_are_warned_about_by_take(caplog):
    z = 2.0
    limit = top_limit(z, 0.1)
    seen = (0.0, 0.2, z)
    one_hand_only = (0.0, limit + 0.135 - 0.01, z)  # both hands hold the box too high
    floor = (0.0, FLOOR_Y + 0.05, 1.65)  # at the workspace's near floor: below the frame
    plans = [TakePlan(1, seen, (0.3, 0.0, 2.1)),
             TakePlan(2, seen, one_hand_only),
             TakePlan(3, floor, seen, "right"),
             TakePlan(4, one_hand_only, seen, "left")]
    lines = _warned(caplog, plans, nominal_kinect2_camera(), path="goals.csv")
    assert len(lines) == 2, lines
    assert lines[0].startswith("goals.csv: take 2: the place goal") and "in both hands" in lines[0]
    assert "in one hand" not in lines[0]
    assert lines[1].startswith("goals.csv: take 3: the pick goal") and "in the right hand" in lines[1]
    assert all("hand goals" in s and "\n" not in s for s in lines)
    # Without a path the lines start at the take; a camera model works as its metadata does.
    assert _warned(caplog, plans[1:2], CAM)[0].startswith("take 2: ")


def test_capture_with_colour_warns_of_planned_goals_the_camera_cannot_see(tmp_path):
    from cli_helpers import reach

    from reach.capture.protocol import write_protocol

    protocol = tmp_path / "goals.csv"
    write_protocol(protocol, [TakePlan(1, (0.0, 0.2, 2.0), (0.0, FLOOR_Y + 0.05, 1.65), "right"),
                              TakePlan(2, (0.2, 0.1, 2.0), (-0.3, 0.3, 2.1), "right")])
    common = ("--source", "sim", "--protocol", protocol, "--yes", "--speed", "max", "--duration", "0.2",
              "--subject", "P01", "--operator", "lab")
    proc = reach("capture", tmp_path / "s", *common, "--colour", "--video-consent", "V1")
    warned = [s for s in proc.stderr.splitlines() if s.startswith("warning:")]
    assert len(warned) == 1, proc.stderr
    assert f"{protocol}: take 1: the place goal" in warned[0] and "hand goals" in warned[0]
    assert "Recorded 2 take(s)" in proc.stderr  # a warning, not a refusal
    # Without colour there is nothing for markers to measure, so nothing to warn about.
    plain = reach("capture", tmp_path / "t", *common, "--no-colour")
    assert "warning:" not in plain.stderr
