"""The quality measures on constructed motions whose answers are known."""

from __future__ import annotations

import numpy as np
import pytest

from reach.core.skeleton import FEET, HAND_LEFT, HAND_RIGHT, JOINT, PARENTS, TOPOLOGICAL_ORDER, bone_lengths
from reach.model import measures

# Offsets of each joint from its parent in a standing pose, metres (facing -z, left at -x).
_OFFSETS = {
    "SpineMid": (0, 0.30, 0), "SpineShoulder": (0, 0.20, 0), "Neck": (0, 0.10, 0),
    "Head": (0, 0.12, 0), "ShoulderLeft": (-0.18, 0, 0), "ElbowLeft": (0, -0.28, 0),
    "WristLeft": (0, -0.25, 0), "HandLeft": (0, -0.08, 0), "HandTipLeft": (0, -0.08, 0),
    "ThumbLeft": (0.03, -0.06, 0), "ShoulderRight": (0.18, 0, 0), "ElbowRight": (0, -0.28, 0),
    "WristRight": (0, -0.25, 0), "HandRight": (0, -0.08, 0), "HandTipRight": (0, -0.08, 0),
    "ThumbRight": (-0.03, -0.06, 0), "HipLeft": (-0.08, -0.05, 0), "KneeLeft": (0, -0.42, 0),
    "AnkleLeft": (0, -0.40, 0), "FootLeft": (0, -0.05, -0.10), "HipRight": (0.08, -0.05, 0),
    "KneeRight": (0, -0.42, 0), "AnkleRight": (0, -0.40, 0), "FootRight": (0, -0.05, -0.10),
}


def rest_pose() -> np.ndarray:
    pose = np.zeros((25, 3))
    for j in TOPOLOGICAL_ORDER[1:]:
        pose[j] = pose[PARENTS[j]] + _OFFSETS[_name(j)]
    return pose


def _name(j):
    return next(n for n, i in JOINT.items() if i == j)


def still(frames=32, n=1) -> np.ndarray:
    return np.broadcast_to(rest_pose(), (n, frames, 25, 3)).copy()


# --- goal error ----------------------------------------------------------------------------
def test_goal_error_zero_when_hand_passes_through_goals():
    m = still(20)
    path = np.linspace([0.0, 0.0, -0.6], [0.6, 0.6, -0.6], 20)
    m[0, :, HAND_RIGHT] = path
    pick, place = path[5], path[15]
    err = measures.goal_errors(m, pick, place)
    assert err.pick[0] == pytest.approx(0.0, abs=1e-12)
    assert err.place[0] == pytest.approx(0.0, abs=1e-12)
    assert err.pick_frame[0] == 5 and err.place_frame[0] == 15
    s = measures.goal_summary(err)
    assert s["success_10cm"] == {"pick": 1.0, "place": 1.0, "both": 1.0}
    assert s["goal_error_cm"]["pick"] == pytest.approx(0.0, abs=1e-9)


def test_place_counts_only_after_the_pick():
    m = still(30)
    place, pick = np.array([0.5, 0.2, -0.5]), np.array([-0.5, 0.2, -0.5])
    # The right hand visits the place goal first (frame 5), then the pick goal (frame 20).
    m[0, :, [HAND_LEFT, HAND_RIGHT]] = [0.0, 0.0, -2.0]
    m[0, 5, HAND_RIGHT] = place
    m[0, 20, HAND_RIGHT] = pick
    err = measures.goal_errors(m, pick, place)
    assert err.pick[0] == pytest.approx(0.0)
    assert err.place[0] == pytest.approx(np.linalg.norm(place - [0.0, 0.0, -2.0]))
    # Without the pick in between, the same visit counts.
    m[0, 20, HAND_RIGHT] = [0.0, 0.0, -2.0]
    m[0, 2, HAND_RIGHT] = pick
    assert measures.goal_errors(m, pick, place).place[0] == pytest.approx(0.0)


def test_two_handed_carry_uses_the_midpoint():
    m = still(10)
    goal = np.array([0.1, 0.3, -0.5])
    m[0, :, HAND_LEFT] = goal - [0.2, 0, 0]
    m[0, :, HAND_RIGHT] = goal + [0.2, 0, 0]
    err = measures.goal_errors(m, goal, goal)
    assert err.pick[0] == pytest.approx(0.0) and err.place[0] == pytest.approx(0.0)


def test_success_rates_and_medians_on_known_errors():
    err = measures.GoalErrors(pick=np.array([0.05, 0.08, 0.20, 0.30]),
                       place=np.array([0.09, 0.30, 0.05, 0.02]), pick_frame=np.zeros(4, int))
    s = measures.goal_summary(err)
    assert s["goal_error_cm"]["pick"] == pytest.approx(14.0)
    assert s["goal_error_cm"]["place"] == pytest.approx(7.0)
    assert s["success_10cm"] == {"pick": 0.5, "place": 0.75, "both": 0.25}


# --- bones and root ------------------------------------------------------------------------
def test_bone_length_error():
    m = still(8, 2)
    ref = bone_lengths(rest_pose())
    assert measures.bone_length_error(m, ref) == pytest.approx(0.0, abs=1e-12)
    assert measures.bone_length_error(m * 1.1, ref) == pytest.approx(0.1)


def test_root_drift_is_the_horizontal_path_length():
    m = still(11)
    m[0] += np.linspace(0, 1, 11)[:, None, None] * [[3.0, 5.0, 4.0]]   # y does not count
    assert measures.root_drift(m) == pytest.approx(5.0)
    assert measures.root_drift(still(11)) == 0.0


# --- feet ----------------------------------------------------------------------------------
def _sliding(speed_m_s, height_m, fps=30.0, frames=40):
    m = still(frames)
    floor = m[0, 0, list(FEET), 1].min()
    t = np.arange(frames) / fps
    for foot in FEET:
        m[0, :, foot, 0] += speed_m_s * t
        m[0, :, foot, 1] = floor + height_m
    return m, floor


def test_foot_sliding_at_floor_height_skates_every_frame():
    m, floor = _sliding(1.0, 0.0)
    assert measures.skating_frames(m, floor, 30.0).all()
    assert measures.foot_skating_ratio(m, floor, 30.0) == 1.0


def test_feet_do_not_skate_when_still_slow_or_lifted():
    m, floor = _sliding(0.0, 0.0)
    assert measures.foot_skating_ratio(m, floor, 30.0) == 0.0
    m, floor = _sliding(0.3, 0.0)
    assert measures.foot_skating_ratio(m, floor, 30.0) == 0.0
    m, floor = _sliding(1.0, 0.2)   # swinging through the air, not skating
    assert measures.foot_skating_ratio(m, floor, 30.0) == 0.0


def test_a_single_fast_step_is_filtered_by_the_moving_average():
    # One frame of 1 m/s among still frames: raw speed exceeds 0.5, its 5-frame mean (0.2) does not.
    m, floor = _sliding(0.0, 0.0)
    m[0, 10:, FEET[0], 0] += 1.0 / 30.0
    assert measures.foot_skating_ratio(m, floor, 30.0) == 0.0


def test_skating_counts_half_the_frames_when_half_slide():
    m, floor = _sliding(1.0, 0.0, frames=41)
    m[0, 20:, :, 0] = m[0, 20, :, 0]  # feet stop at frame 20
    frames = measures.skating_frames(m, floor, 30.0)[0]
    assert frames[:19].all() and not frames[22:].any()


def test_floor_estimate_is_where_the_feet_rest():
    m = still(50)
    rest = m[0, 0, list(FEET), 1].min()
    m[0, 30:40, FEET[0], 1] += 0.25   # one foot lifted for a step
    assert measures.estimate_floor(m) == pytest.approx(rest)


# --- jitter --------------------------------------------------------------------------------
def test_straight_line_motion_has_zero_jitter():
    m = still(32)
    m[0] += np.linspace(0, 1, 32)[:, None, None] * [[0.4, -0.1, 0.3]]
    assert measures.jitter(m, 10.0) == pytest.approx(0.0, abs=1e-9)


def test_cubic_motion_has_its_third_derivative_as_jitter():
    fps, c = 10.0, 0.7
    t = np.arange(32) / fps
    m = still(32, 2)
    m[:, :, :, 2] += c * t[:, None] ** 3        # x'''(t) = 6c everywhere, every joint
    assert measures.jitter_per_clip(m, fps) == pytest.approx([6 * c, 6 * c])
    # The clip's own fps matters: the same frames played twice as fast jerk 8x as hard.
    assert measures.jitter_per_clip(m, [fps, 2 * fps]) == pytest.approx([6 * c, 48 * c])


def test_high_frequency_energy_separates_smooth_from_noisy():
    rng = np.random.default_rng(0)
    t = np.arange(64)
    smooth = still(64)
    smooth[0, :, :, 0] += 0.3 * np.sin(2 * np.pi * t / 64)[:, None]
    noisy = still(64)
    noisy[0] += rng.normal(0, 0.01, noisy[0].shape).cumsum(0)  # random walk: white velocity
    assert measures.high_frequency_energy(smooth) < 1e-3
    assert 0.35 < measures.high_frequency_energy(noisy) < 0.65


# --- diversity -----------------------------------------------------------------------------
def test_apd_of_copies_is_zero_and_of_known_offsets_is_known():
    assert measures.apd(still(16, 5)) == pytest.approx(0.0, abs=1e-9)
    m = still(16, 3)
    m[1, 3, 7, 0] += 1.0    # sample 1 is 1 m from sample 0
    m[2, 3, 7, 0] += 3.0    # sample 2 is 3 m from sample 0, 2 m from sample 1
    assert measures.apd(m) == pytest.approx((1 + 3 + 2) * 2 / 6)


def test_nearest_goal_groups():
    pool = np.array([[0.0] * 6, [1.0] * 6, [0.1] * 6, [5.0] * 6])
    groups = measures.nearest_goal_groups(np.array([[0.0] * 6, [4.0] * 6]), pool, 2)
    assert groups.tolist() == [[0, 2], [3, 1]]


# --- Frechet -------------------------------------------------------------------------------
def test_frechet_of_identical_sets_is_zero_and_of_a_shift_is_its_square():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(200, 8))
    assert measures.frechet_distance(a, a) == pytest.approx(0.0, abs=1e-8)
    d = np.array([1.0, -2.0, 0.5, 0, 0, 0, 0, 3.0])
    assert measures.frechet_distance(a, a + d) == pytest.approx(d @ d, rel=1e-8)


def test_frechet_of_scaled_whitened_set():
    rng = np.random.default_rng(2)
    a = rng.normal(size=(500, 2))
    a -= a.mean(0)
    a = a @ np.linalg.inv(np.linalg.cholesky(np.cov(a, rowvar=False))).T  # sample cov = I
    b = a * [2.0, 3.0]
    assert measures.frechet_distance(a, b) == pytest.approx((2 - 1) ** 2 + (3 - 1) ** 2, rel=1e-8)


def test_frechet_handles_singular_covariance():
    a = np.zeros((10, 4))
    a[:, 0] = np.arange(10)
    assert measures.frechet_distance(a, a) == pytest.approx(0.0, abs=1e-6)


def test_bootstrap_interval_brackets_the_distance():
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(80, 4)), rng.normal(size=(80, 4)) + 1.0
    value = measures.frechet_distance(a, b)
    low, high = measures.bootstrap_frechet(a, b, n_boot=100, seed=0)
    assert low < value < high
    assert (low, high) == measures.bootstrap_frechet(a, b, n_boot=100, seed=0)


def test_frechet_of_several_draws_is_their_mean_and_tighter_than_one():
    """Four draws at the same rows: the statistic is the mean of their distances (for Gaussians
    of unit covariance shifted by 1 in each of 4 dimensions, about 4 each), and its interval is
    narrower than a single draw's since the draws' own noise averages out."""
    rng = np.random.default_rng(5)
    b = rng.normal(size=(60, 4))
    draws = rng.normal(size=(4, 60, 4)) + 1.0
    singles = [measures.frechet_distance(d, b) for d in draws]
    assert measures.mean_frechet(draws, b) == pytest.approx(np.mean(singles), rel=1e-12)
    assert measures.mean_frechet(draws[0], b) == pytest.approx(singles[0], rel=1e-12)
    assert 2.5 < measures.mean_frechet(draws, b) < 6.0
    low4, high4 = measures.bootstrap_frechet(draws, b, n_boot=200, seed=1)
    low1, high1 = measures.bootstrap_frechet(draws[0], b, n_boot=200, seed=1)
    assert low4 < measures.mean_frechet(draws, b) < high4
    assert high4 - low4 < high1 - low1
    # Identical draws measure as one draw does, interval and all.
    same = np.repeat(draws[:1], 3, axis=0)
    assert measures.bootstrap_frechet(same, b, n_boot=50, seed=2) == pytest.approx(
        measures.bootstrap_frechet(draws[0], b, n_boot=50, seed=2), rel=1e-9)


def test_feature_space_has_at_most_16_fixed_features():
    rng = np.random.default_rng(4)
    train = still(8, 40) + rng.normal(0, 0.05, (40, 8, 25, 3))
    fs = measures.FeatureSpace.fit(train, 16)
    f = fs.transform(train)
    assert f.shape == (40, 16)
    assert np.allclose(f.mean(0), 0, atol=1e-9)
    assert np.allclose(fs.components @ fs.components.T, np.eye(16), atol=1e-9)
    var = f.var(0)
    assert np.all(np.diff(var) <= 1e-9)   # principal axes in order of variance
    assert np.array_equal(f, measures.FeatureSpace.fit(train, 16).transform(train))
    with pytest.raises(ValueError):
        measures.FeatureSpace.fit(train, 17)


# --- precision / recall --------------------------------------------------------------------
def test_precision_recall_of_identical_sets_is_one():
    a = np.random.default_rng(5).normal(size=(100, 16))
    assert measures.precision_recall(a, a, k=3) == (1.0, 1.0)


def test_precision_recall_of_disjoint_sets_is_zero():
    rng = np.random.default_rng(6)
    a = rng.normal(size=(100, 16))
    assert measures.precision_recall(a + 100.0, a, k=3) == (0.0, 0.0)


def test_mode_collapse_keeps_precision_and_loses_recall():
    rng = np.random.default_rng(7)
    real = np.concatenate([rng.normal(size=(100, 2)), rng.normal(size=(100, 2)) + 50.0])
    generated = rng.normal(size=(200, 2)) * 0.5   # all in the first mode
    precision, recall = measures.precision_recall(generated, real, k=3)
    assert precision > 0.95
    assert 0.3 < recall <= 0.5
