"""The simulated actor: determinism, truth consistency, body mechanics and Kinect-like noise."""

from __future__ import annotations

import numpy as np
import pytest

from reach.capture.protocol import FLOOR_Y, WORKSPACE, make_protocol
from reach.capture.sim.actor import SimSource
from reach.capture.sim.params import ActorParams, SimParams, TimelineParams
from reach.capture.sim.timeline import minimum_jerk
from reach.core.frames import TICKS_PER_SECOND, TakePlan
from reach.core.skeleton import (
    HAND_CLOSED,
    HAND_OPEN,
    INFERRED,
    JOINT,
    N_JOINTS,
    TRACKED,
    bone_lengths,
)

SEED = 3


@pytest.fixture(scope="module")
def session():
    """A 20-take protocol session and the takes its actor records."""
    source = SimSource(seed=SEED)
    plans = make_protocol(20, seed=SEED)
    return source, plans, [source.simulate(p) for p in plans]


@pytest.fixture(scope="module")
def drawn():
    """Takes without planned goals or hands: the actor draws and chooses."""
    source = SimSource(seed=11)
    return [source.simulate(TakePlan(i)) for i in range(1, 13)]


def _actor_track(take):
    aid = take.truth["actor_tracking_id"]
    joints, states, hands = [], [], []
    for f in take.frames:
        (body,) = [b for b in f.bodies if b.tracking_id == aid]
        joints.append(body.joints)
        states.append(body.states)
        hands.append((body.hand_left_state, body.hand_left_confidence,
                      body.hand_right_state, body.hand_right_confidence))
    return np.array(joints), np.array(states), np.array(hands)


def _floor_height(take, points):
    nx, ny, nz, w = take.frames[0].floor
    return points @ np.array([nx, ny, nz]) + w


def _carried(truth):
    return {"left": [JOINT["HandLeft"]], "right": [JOINT["HandRight"]],
            "both": [JOINT["HandLeft"], JOINT["HandRight"]]}[truth["hands"]]


def test_same_seed_and_index_give_the_same_take():
    plan = TakePlan(4, (0.3, -0.4, 2.0), (-0.5, 0.5, 1.9))
    a, b = SimSource(seed=9).simulate(plan), SimSource(seed=9).simulate(plan)
    assert [f.timestamp for f in a.frames] == [f.timestamp for f in b.frames]
    for fa, fb in zip(a.frames, b.frames):
        assert [x.tracking_id for x in fa.bodies] == [x.tracking_id for x in fb.bodies]
        for x, y in zip(fa.bodies, fb.bodies):
            np.testing.assert_array_equal(x.joints, y.joints)
            np.testing.assert_array_equal(x.states, y.states)
    np.testing.assert_array_equal(a.truth["positions"], b.truth["positions"])
    other = SimSource(seed=9).simulate(TakePlan(5, plan.pick, plan.place))
    assert not np.array_equal(other.truth["positions"][:50], a.truth["positions"][:50])


def test_takes_last_60_to_200_frames(session, drawn):
    _, _, takes = session
    counts = [len(t.frames) for t in takes + drawn]
    assert all(60 <= n <= 200 for n in counts), counts
    assert 80 <= np.median(counts) <= 130, counts


def test_truth_is_one_rigid_body_at_the_recorded_frames(session):
    _, _, takes = session
    for take in takes:
        truth = take.truth
        pos = truth["positions"]
        assert pos.dtype == np.float32 and pos.shape == (len(take.frames), N_JOINTS, 3)
        np.testing.assert_array_equal(truth["timestamps"], [f.timestamp for f in take.frames])
        lengths = bone_lengths(pos.astype(np.float64))[:, 1:]
        assert np.abs(lengths - lengths[0]).max() < 2e-5  # float32 rounding only
        assert lengths.min() > 0.02


def test_truth_goals_are_the_carrying_hand_at_grasp_and_release(session, drawn):
    _, _, takes = session
    for take in takes + drawn:
        t = take.truth
        joints = _carried(t)
        pos = t["positions"].astype(np.float64)
        np.testing.assert_allclose(t["pick"], pos[t["pick_frame"], joints].mean(0), atol=1e-6)
        np.testing.assert_allclose(t["place"], pos[t["place_frame"], joints].mean(0), atol=1e-6)
        start, end = t["segment"]
        assert 0 <= start < t["pick_frame"] < t["place_frame"] < end <= len(take.frames) - 1
        # The carrying hand is still at the grasp: the goal is where it dwells.
        speed = np.linalg.norm(np.diff(pos[:, joints].mean(1), axis=0), axis=-1) * 30
        assert speed[t["pick_frame"] - 1: t["pick_frame"] + 1].max() < 0.15


def test_hands_reach_planned_goals_within_a_few_cm(session):
    _, plans, takes = session
    for plan, take in zip(plans, takes):
        t = take.truth
        np.testing.assert_allclose(t["planned_pick"], plan.pick)
        np.testing.assert_allclose(t["planned_place"], plan.place)
        assert np.linalg.norm(t["pick"] - t["planned_pick"]) < 0.045
        assert np.linalg.norm(t["place"] - t["planned_place"]) < 0.045


@pytest.mark.parametrize("height", [1.55, 1.95])
def test_short_and_tall_actors_reach_the_whole_workspace(height):
    source = SimSource(seed=4, height_m=height, noise=False)
    assert source.take_metadata()["sim"]["height_m"] == height
    for plan in make_protocol(6, seed=21):
        t = source.simulate(plan).truth
        assert np.linalg.norm(t["pick"] - t["planned_pick"]) < 0.045
        assert np.linalg.norm(t["place"] - t["planned_place"]) < 0.045
        # Head height follows body height (the Head joint sits at the eyes, ~0.94 H).
        rest_head = t["positions"][0, JOINT["Head"], 1] - FLOOR_Y
        assert 0.88 * height < rest_head < 0.97 * height


def test_drawn_goals_lie_in_the_workspace_and_hands_vary(drawn):
    lo = np.array([WORKSPACE[a][0] for a in "xyz"]) - 1e-9
    hi = np.array([WORKSPACE[a][1] for a in "xyz"]) + 1e-9
    for take in drawn:
        t = take.truth
        for goal in (t["planned_pick"], t["planned_place"]):
            assert np.all(goal >= lo) and np.all(goal <= hi)
        assert np.linalg.norm(t["pick"] - t["planned_pick"]) < 0.045
    assert {t.truth["hands"] for t in drawn} >= {"both"}
    assert len({t.truth["hands"] for t in drawn}) >= 2


def test_planned_hands_are_used():
    source = SimSource(seed=2)
    for hands in ("left", "right", "both"):
        assert source.simulate(TakePlan(1, (0.2, 0.0, 2.0), (-0.2, 0.3, 2.1), hands)).truth["hands"] == hands


def test_hands_closed_exactly_while_holding(session):
    _, _, takes = session
    for take in takes:
        t = take.truth
        _, _, hands = _actor_track(take)
        holding = np.zeros(len(take.frames), bool)
        holding[t["pick_frame"]:t["place_frame"]] = True
        for side, (state, conf) in {"left": (0, 1), "right": (2, 3)}.items():
            carries = t["hands"] in (side, "both")
            expected = np.where(holding & carries, HAND_CLOSED, HAND_OPEN)
            np.testing.assert_array_equal(hands[:, state], expected)
            assert (hands[:, conf] == 1).all()


def test_feet_rest_on_the_floor_when_planted_and_steps_happen(session):
    _, _, takes = session
    stepped = 0
    for take in takes:
        pos = take.truth["positions"].astype(np.float64)
        for foot in (JOINT["FootLeft"], JOINT["FootRight"]):
            p = pos[:, foot]
            height = _floor_height(take, p)
            speed = np.r_[0, np.linalg.norm(np.diff(p, axis=0), axis=-1)] * 30
            planted = speed < 0.02
            assert planted.sum() > len(p) // 3
            assert np.abs(height[planted]).max() < 0.035
            # Off the floor only while moving: a foot never hovers.
            assert (speed[height > 0.04] > 0.02).all()
            stepped += np.linalg.norm(p[-1] - p).max() > 0.15
    assert stepped >= 5  # far goals make the actor step


def test_rest_faces_the_sensor_mirrored(session):
    _, _, takes = session
    for take in takes:
        rest = take.truth["positions"][0]
        assert rest[JOINT["ShoulderLeft"], 0] < rest[JOINT["ShoulderRight"], 0]
        assert rest[JOINT["HipLeft"], 0] < rest[JOINT["HipRight"], 0]
        assert rest[JOINT["FootLeft"], 2] < rest[JOINT["AnkleLeft"], 2]  # toes point at the sensor
        assert 2.0 < rest[JOINT["SpineBase"], 2] < 3.0
        # Before the motion starts the actor only sways (millimetres).
        start = take.truth["segment"][0]
        still = take.truth["positions"][: start + 1]
        assert np.abs(still - still[0]).max() < 0.015


def test_head_leads_the_hand(session):
    _, _, takes = session
    rest_gaze = np.array([0.0, -np.sin(np.radians(10)), -np.cos(np.radians(10))])  # ahead, a little down
    checked = 0
    for take in takes:
        t = take.truth
        pos = t["positions"].astype(np.float64)
        to_goal = t["planned_pick"] - pos[0, JOINT["Head"]]
        if np.degrees(np.arccos(to_goal @ rest_gaze / np.linalg.norm(to_goal))) < 20:
            continue  # the goal is where the actor already looks: nothing to turn to
        checked += 1
        hand = pos[:, _carried(t)].mean(1)
        head = pos[:, JOINT["Head"]] - pos[:, JOINT["Neck"]]
        head /= np.linalg.norm(head, axis=-1, keepdims=True)
        head_turned = np.flatnonzero(np.degrees(np.arccos(np.clip(head @ head[0], -1, 1))) > 2)
        hand_moved = np.flatnonzero(np.linalg.norm(hand - hand[0], axis=-1) > 0.02)  # sway: < 1 cm
        assert head_turned[0] < hand_moved[0]
    assert checked >= 10


def test_trunk_bends_for_low_goals_and_turns_for_wide_ones():
    source = SimSource(seed=6, noise=False)
    low = source.simulate(TakePlan(1, (0.0, FLOOR_Y + 0.08, 2.0), (0.0, 0.2, 2.0), "right")).truth
    spine = low["positions"][:, JOINT["SpineShoulder"]] - low["positions"][:, JOINT["SpineBase"]]
    tilt = np.degrees(np.arccos(spine[:, 1] / np.linalg.norm(spine, axis=1)))
    assert tilt[low["pick_frame"]] > 35 and tilt[0] < 10
    knee = low["positions"][low["pick_frame"], JOINT["KneeRight"], 1] - low["positions"][0, JOINT["KneeRight"], 1]
    assert knee < -0.03  # the knees flex: they come down
    wide = source.simulate(TakePlan(2, (-0.95, 0.0, 2.2), (0.95, 0.0, 2.2), "both")).truth
    sh = wide["positions"][:, JOINT["ShoulderRight"]] - wide["positions"][:, JOINT["ShoulderLeft"]]
    yaw = np.degrees(np.arctan2(sh[:, 2], sh[:, 0]))  # 0 when the shoulders face the sensor
    assert abs(yaw[0]) < 10 and abs(yaw[wide["pick_frame"]]) > 30 and abs(yaw[wide["place_frame"]]) > 30
    assert np.sign(yaw[wide["pick_frame"]]) != np.sign(yaw[wide["place_frame"]])


def test_noise_free_source_reports_the_truth_exactly():
    source = SimSource(seed=5, noise=False)
    for plan in make_protocol(3, seed=5):
        take = source.simulate(plan)
        assert all(len(f.bodies) == 1 for f in take.frames)
        joints, states, _ = _actor_track(take)
        np.testing.assert_array_equal(joints, take.truth["positions"])
        assert (states == TRACKED).all()
        gaps = np.diff([f.timestamp for f in take.frames])
        assert (gaps == 333_333).all()


def test_timestamps_increase_with_dropped_frames(session):
    _, _, takes = session
    gaps_over_50 = 0
    all_gaps = []
    for take in takes:
        ts = np.array([f.timestamp for f in take.frames], np.int64)
        gaps = np.diff(ts)
        assert (gaps > 0).all()
        all_gaps.append(gaps)
        gaps_over_50 += int((gaps > 0.05 * TICKS_PER_SECOND).sum())
        long_gaps = gaps[gaps > 0.05 * TICKS_PER_SECOND] / TICKS_PER_SECOND
        assert ((long_gaps > 0.06) & (long_gaps < 0.07)).all()  # one frame dropped: ~66 ms
    all_gaps = np.concatenate(all_gaps) / TICKS_PER_SECOND
    assert 0.0325 < np.median(all_gaps) < 0.0345
    # About 2-5 per 6-12 s clip in real recordings: ~1 per 3-4 s take.
    assert 5 <= gaps_over_50 <= 60


def test_second_bodies_pass_behind_with_their_own_ids(session):
    _, _, takes = session
    crowded = SimSource(seed=8, second_body_probability=1.0)
    extra = [crowded.simulate(p) for p in make_protocol(5, seed=8)]
    seen = 0
    for take in takes + extra:
        aid = take.truth["actor_tracking_id"]
        assert aid > 2 ** 56
        for f in take.frames:
            ids = [b.tracking_id for b in f.bodies]
            assert ids.count(aid) == 1 and len(set(ids)) == len(ids)
            actor_z = next(b for b in f.bodies if b.tracking_id == aid).joints[JOINT["SpineBase"], 2]
            for b in f.bodies:
                if b.tracking_id != aid:
                    seen += 1
                    assert b.tracking_id > 2 ** 56
                    assert b.joints[JOINT["SpineBase"], 2] > actor_z + 0.5
    assert seen > 0
    assert sum(any(len(f.bodies) > 1 for f in t.frames) for t in extra) >= 3
    alone = SimSource(seed=8, second_body_probability=0.0)
    assert all(len(f.bodies) == 1 for p in make_protocol(3, seed=8) for f in alone.simulate(p).frames)


def test_floor_plane_matches_the_feet(session):
    _, _, takes = session
    for take in takes:
        nx, ny, nz, w = take.frames[0].floor
        assert abs(np.linalg.norm([nx, ny, nz]) - 1) < 1e-6 and ny > np.cos(np.radians(2))
        assert w == pytest.approx(0.8)
        assert all(f.floor == take.frames[0].floor for f in take.frames)
        feet = take.truth["positions"][0, [JOINT["FootLeft"], JOINT["FootRight"]]].astype(np.float64)
        assert np.abs(_floor_height(take, feet)).max() < 0.035


def _session_quality(takes, tmp_path):
    """The session's tracking-quality figures, measured as `reach info --quality` does."""
    from reach.capture.quality import session_quality, take_quality
    from reach.capture.takefile import TakeWriter, read_take

    figures = []
    for i, take in enumerate(takes, start=1):
        path = tmp_path / f"{i:04d}.arrows"
        writer = TakeWriter(path, {"take_id": f"{i:04d}", "source": "sim"})
        for frame in take.frames:
            writer.write(frame)
        writer.close()
        figures.append(take_quality(read_take(path)))
    return session_quality(figures)


def test_noise_figures_match_real_kinect_ranges(session, tmp_path):
    _, _, takes = session
    q = _session_quality(takes, tmp_path)
    print("simulated session quality:", {k: q[k] for k in ("jitter_mm", "inferred_fraction", "gaps_over_50ms")})
    jitter = q["jitter_mm"]
    # Ranges over 9 real recordings (docs/reference/kinect.md); spine and head also within standing captures.
    for group, (lo, hi) in {"spine_head": (0.3, 4.8), "arms": (0.6, 29), "hands": (3.7, 44),
                            "legs": (0.4, 45), "feet": (0.5, 62)}.items():
        assert lo <= jitter[group] <= hi, (group, jitter[group])
    assert jitter["spine_head"] < jitter["arms"] < jitter["hands"]
    assert 0.003 <= q["inferred_fraction"] <= 0.05
    assert q["gaps_over_50ms"] > 0
    cv = q["bone_length_cv"]
    for bone in ("SpineMid", "SpineShoulder"):
        assert 0.01 <= cv[bone] <= 0.03, (bone, cv[bone])
    for bone in ("ShoulderLeft", "ElbowLeft", "WristLeft", "ShoulderRight", "ElbowRight", "WristRight"):
        assert 0.02 <= cv[bone] <= 0.15, (bone, cv[bone])
    for bone in ("HandLeft", "HandRight"):
        assert 0.14 <= cv[bone] <= 0.43, (bone, cv[bone])


def test_noise_has_inferred_hands_more_than_torso(session):
    _, _, takes = session
    states = np.concatenate([_actor_track(t)[1] for t in takes])
    inferred = (states == INFERRED).mean(0)
    extremities = [JOINT[n] for n in ("HandLeft", "HandRight", "ThumbLeft", "ThumbRight", "FootLeft", "FootRight")]
    torso = [JOINT[n] for n in ("SpineBase", "SpineMid", "SpineShoulder", "Neck")]
    assert inferred[extremities].mean() > 5 * max(inferred[torso].mean(), 1e-4)


def test_frames_stops_early_and_keeps_the_truth():
    source = SimSource(seed=1)
    plan = TakePlan(2, (0.2, 0.0, 2.0), (-0.2, 0.3, 2.1))
    got = []
    for frame in source.frames(plan):
        got.append(frame)
        if len(got) == 10:
            source.stop()
    assert len(got) == 10
    assert source.last_truth["positions"].shape[0] > 10
    assert len(list(source.frames(plan))) == source.last_truth["positions"].shape[0]


def test_take_metadata_describes_the_actor():
    meta = SimSource(seed=12, height_m=1.8).take_metadata()
    assert meta["source"] == "sim"
    sim = meta["sim"]
    assert sim["seed"] == 12 and sim["height_m"] == 1.8 and sim["body"]["height"] == 1.8
    assert sim["actor_tracking_id"] > 2 ** 56
    auto = SimSource(seed=12).take_metadata()["sim"]["height_m"]
    assert 1.55 <= auto <= 1.95


def test_sim_params_drive_the_simulator_and_are_recorded():
    # Rest until exactly 1.2 s, then the gaze moves: the truth's action segment starts there.
    late = SimParams(timeline=TimelineParams(onset=(1.2, 1.2)))
    take = SimSource(seed=3, params=late).simulate(TakePlan(1, (0.3, -0.4, 2.0), (-0.5, 0.5, 1.9)))
    t = (take.truth["timestamps"] - take.truth["timestamps"][0]) / TICKS_PER_SECOND
    start = take.truth["segment"][0]
    assert t[start] <= 1.2 < t[start + 1]
    default = SimSource(seed=3).simulate(TakePlan(1, (0.3, -0.4, 2.0), (-0.5, 0.5, 1.9)))
    t0 = (default.truth["timestamps"] - default.truth["timestamps"][0]) / TICKS_PER_SECOND
    assert 0.18 - 0.04 <= t0[default.truth["segment"][0]] <= 0.4  # the default onset range
    # Every seed gives a left-handed actor when none is right-handed.
    lefties = ActorParams(right_handed_probability=0.0)
    assert {SimSource(seed=s, params=SimParams(actor=lefties)).actor.handedness for s in range(8)} == {"left"}
    recorded = SimSource(seed=3, params=late).take_metadata()["sim"]["params"]
    assert recorded["timeline"]["onset"] == (1.2, 1.2)
    assert recorded["style"]["speed"] == (0.78, 1.08) and recorded["actor"]["right_handed_probability"] == 0.88


def test_minimum_jerk_profile():
    tau = np.linspace(0, 1, 101)
    x = minimum_jerk(tau)
    assert x[0] == 0 and x[-1] == 1 and x[50] == pytest.approx(0.5)
    v = np.gradient(x, tau)
    assert v.argmax() == 50 and v[0] == pytest.approx(0, abs=1e-3)  # bell-shaped, symmetric
    np.testing.assert_allclose(v, v[::-1], atol=1e-9)



def test_a_given_height_changes_only_the_height():
    drawn = SimSource(seed=9).actor
    given = SimSource(seed=9, height_m=1.9).actor
    assert given.body.height == 1.9 and drawn.body.height != 1.9
    np.testing.assert_array_equal(given.spot, drawn.spot)
    assert (given.handedness, given.tilt_deg, given.cadence, given.tracking_id) == \
        (drawn.handedness, drawn.tilt_deg, drawn.cadence, drawn.tracking_id)


def test_a_session_rebuilt_from_its_metadata_is_the_same_subject():
    """Fresh takes for the evaluation re-simulate a session from its recorded settings: a take
    re-simulated that way under its own plan index is the recorded take (the recorded height is
    rounded to 0.1 mm, so positions agree to well under a millimetre)."""
    from reach.model.evaluation.fresh import session_source

    source = SimSource(seed=23)
    plan = TakePlan(6, (0.25, -0.3, 2.1), (-0.4, 0.35, 1.95), "left")
    recorded = source.simulate(plan).truth["positions"]
    again = session_source(source.take_metadata()["sim"]).simulate(plan).truth["positions"]
    assert recorded.shape == again.shape
    assert np.abs(recorded - again).max() < 5e-4


def test_head_turns_smoothly_when_the_gaze_passes_behind_the_actor():
    """A gaze point circling the actor once (2 s, 30 Hz): the neck's yaw limit holds the head
    at one side while the point is behind, and the head never jumps. Before the relative angle
    was unwrapped, the point crossing straight behind flipped the head from +1.2 to -1.2 rad in
    one frame (4.2 cm at the Head joint in this pose, against 0.2 cm a frame now)."""
    from reach.capture.sim.body import draw_body, forward_kinematics
    from reach.capture.sim.walker import walker_pose

    rng = np.random.default_rng(0)
    d = draw_body(rng, 1.75)
    t = np.arange(60) / 30.0
    pose = walker_pose(rng, d, t, x_c=0.0, t_mid=1.0, direction=1.0, z=-2.5, speed=1.0)
    # Stand still, feet planted: only the gaze moves.
    for track in (pose.root_xz, pose.foot_l, pose.foot_r, pose.foot_yaw_l, pose.foot_yaw_r,
                  pose.heel_l, pose.heel_r, pose.knee_drop, pose.twist):
        track[:] = track[0]
    root = np.array([pose.root_xz[0, 0], 0.0, pose.root_xz[0, 1]])
    angle = np.linspace(0, 2 * np.pi, 60)
    pose.gaze = root + 2.0 * np.column_stack([np.sin(angle), np.full(60, 0.3), np.cos(angle)])
    head = forward_kinematics(d, pose)[:, JOINT["Head"]]
    step = np.linalg.norm(np.diff(head, axis=0), axis=1)
    # Turning at the gaze's 3.1 rad/s, the Head joint (a few cm in front of the neck's axis)
    # moves well under 1 cm a frame; the flip between the limits moved it 4.2 cm.
    assert step.max() < 0.01, step.max()

    # A gaze point sliding sideways 35 cm below the eyes, straight under them at mid-take
    # (looking down at the hands): its horizontal direction swings half a turn within a few
    # frames there, which turned the head by about 2.5 rad in one frame (16 cm at the Head
    # joint in this pose, 18-24 cm in simulated takes). Now the head barely turns.
    joints = forward_kinematics(d, pose)
    eye = joints[:, JOINT["SpineShoulder"]] + (d.neck + d.head) * np.array([0, 1.0, 0])
    left = joints[0, JOINT["ShoulderLeft"]] - joints[0, JOINT["ShoulderRight"]]
    left = np.array([left[0], 0.0, left[2]]) / np.hypot(left[0], left[2])
    pose.gaze = eye + np.linspace(-0.3, 0.3, 60)[:, None] * left + [0, -0.35, 0]
    head = forward_kinematics(d, pose)[:, JOINT["Head"]]
    step = np.linalg.norm(np.diff(head, axis=0), axis=1)
    assert step.max() < 0.02, step.max()


def test_fresh_takes_keep_the_plan_but_choose_their_own_hands():
    """Fresh takes for the evaluation carry what the protocol planned, not what the recorded take
    was seen to do: the model is given the goals alone. With the hands left open, the actor
    chooses them afresh for each fresh take (the recorded take's were one draw); planned hands
    are kept."""
    from reach.model.evaluation.fresh import fresh_plan, session_source

    source = SimSource(seed=31)
    meta = {"planned": {"pick": [0.55, -0.2, 2.0], "place": [-0.5, 0.3, 2.1]}, "hands_planned": None,
            "sim": source.take_metadata()["sim"]}
    again = session_source(meta["sim"])
    plans = [fresh_plan(meta, 1_000_000 + j) for j in range(24)]
    assert {p.hands for p in plans} == {None}
    assert plans[0].pick == (0.55, -0.2, 2.0) and plans[0].place == (-0.5, 0.3, 2.1)
    chosen = {again.simulate(p).truth["hands"] for p in plans}
    assert len(chosen) >= 2, chosen  # 'both' a quarter of the time, else a side's hand
    planned = fresh_plan({**meta, "hands_planned": "left"}, 7)
    assert planned.hands == "left" and again.simulate(planned).truth["hands"] == "left"
