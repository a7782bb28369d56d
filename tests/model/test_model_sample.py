"""Sampling: the Python API, `reach sample` in every format, and the BVH in Blender."""

from __future__ import annotations

import shutil

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest
from cli_helpers import reach, reach_json

from reach.core.skeleton import JOINT_NAMES, PARENTS, bone_lengths
from reach.model import bvh
from reach.model.export import export_samples, sample_pairs
from reach.model.generate import load_model

PICK, PLACE = "0.2,-0.2,-0.4", "-0.2,0.4,-0.45"


@pytest.fixture(scope="module")
def model(tiny_run):  # noqa: F811
    return load_model(tiny_run / "model.pt")


def test_api_samples_are_seeded_and_independent_of_n(model):
    a = model.sample([0.2, -0.2, -0.4], [-0.2, 0.4, -0.45], n=8, seed=0)
    assert a.shape == (8, model.frames, 25, 3) and a.dtype == np.float32
    np.testing.assert_array_equal(a, model.sample([0.2, -0.2, -0.4], [-0.2, 0.4, -0.45], n=8, seed=0))
    np.testing.assert_allclose(a[:3], model.sample([0.2, -0.2, -0.4], [-0.2, 0.4, -0.45], n=3, seed=0), atol=1e-6)
    assert np.abs(a - model.sample([0.2, -0.2, -0.4], [-0.2, 0.4, -0.45], n=8, seed=1)).max() > 1e-3
    assert model.fps == pytest.approx(model.frames / model.mean_duration_s)
    assert model.joint_names == list(JOINT_NAMES) and model.parents == list(PARENTS)
    assert model.goal_min.shape == (6,) and np.all(model.goal_max > model.goal_min)
    # Per-sample goals: row i of (n, 3) goals conditions sample i.
    picks = np.array([[0.2, -0.2, -0.4], [0.0, 0.3, -0.3]])
    both = model.sample(picks, [-0.2, 0.4, -0.45], n=2, seed=0)
    np.testing.assert_allclose(both[0], a[0], atol=1e-6)


def _still(frames, left, right):
    """A motion (frames, 25, 3) standing still except for two hand tracks (frames, 3)."""
    from reach.core.skeleton import JOINT
    m = np.zeros((frames, 25, 3))
    m[:, JOINT["HandLeft"]], m[:, JOINT["HandRight"]] = left, right
    return m


def test_goal_selection_prefers_one_hand_that_carries():
    """Three candidates for pick (0.3, 0, -0.4) and place (-0.3, 0, -0.4): A picks with the
    left hand and places with the right (strict score large, though both goals are touched);
    B carries with the right hand but stops 6 cm short of the place; C carries with the left
    hand to within 1 cm. The strict score is the larger error of the best effector."""
    from reach.model.generate import select_by_goals
    from reach.model.measures import strict_goal_score
    pick, place, far = np.array([0.3, 0, -0.4]), np.array([-0.3, 0, -0.4]), np.array([0.0, -0.8, 0.0])
    t = np.linspace(0, 1, 20)[:, None]
    a = _still(20, np.where(t < 0.5, pick, far), np.where(t < 0.5, far, place))
    b = _still(20, np.tile(far, (20, 1)), pick + t * (place + [0.06, 0, 0] - pick))
    c = _still(20, pick + t * (place + [0, 0.01, 0] - pick), np.tile(far, (20, 1)))
    drawn = np.stack([a, b, c])[None]
    score = strict_goal_score(drawn[0], np.tile(pick, (3, 1)), np.tile(place, (3, 1)))
    # A's best effector is the hands' midpoint, halfway between a goal and `far`.
    assert score[0] > 0.3
    np.testing.assert_allclose(score[1:], [0.06, 0.01], atol=1e-9)
    assert select_by_goals(drawn, pick[None], place[None]).tolist() == [2]


def test_goal_checked_sampling_returns_the_best_of_its_own_draws(model):
    from reach.model.measures import strict_goal_score
    picks = np.array([[0.2, -0.2, -0.4], [0.0, 0.3, -0.3], [-0.1, 0.0, -0.45]])
    places = np.array([[-0.2, 0.4, -0.45], [0.2, -0.1, -0.35], [0.25, 0.2, -0.4]])
    chosen = model.sample(picks, places, n=3, seed=4, candidates=5)
    assert chosen.shape == (3, model.frames, 25, 3)
    drawn = model.sample(np.repeat(picks, 5, 0), np.repeat(places, 5, 0), n=15, seed=4).reshape(
        3, 5, model.frames, 25, 3
    )
    for i in range(3):
        scores = strict_goal_score(drawn[i], np.tile(picks[i], (5, 1)), np.tile(places[i], (5, 1)))
        best = int(np.argmin(scores))
        np.testing.assert_allclose(chosen[i], drawn[i, best], atol=1e-6)
    # One candidate is the plain generator.
    np.testing.assert_array_equal(model.sample(picks, places, n=3, seed=4, candidates=1),
                                  model.sample(picks, places, n=3, seed=4))
    with pytest.raises(Exception, match="candidates"):
        model.sample(picks, places, n=3, seed=4, candidates=0)


def test_sample_command_candidates(tiny_run, tmp_path, model):  # noqa: F811
    out = tmp_path / "c.npz"
    reach("sample", tiny_run, "--pick", PICK, "--place", PLACE, "--n", "4", "--seed", "2",
          "--candidates", "3", "--out", out)
    z = np.load(out)
    expected = model.sample([0.2, -0.2, -0.4], [-0.2, 0.4, -0.45], n=4, seed=2, candidates=3)
    np.testing.assert_allclose(z["positions"], expected, atol=1e-6)
    assert int(z["candidates"]) == 3
    proc = reach("sample", tiny_run, "--pick", PICK, "--place", PLACE, "--interpolate", "--candidates", "2",
                 "--out", tmp_path / "i.npz", check=False)
    assert proc.returncode == 2 and "--candidates" in proc.stderr and not (tmp_path / "i.npz").exists()


def test_sample_pairs_draws_n_per_pair_from_one_seed_and_exports_them(model, tmp_path):
    a = [0.2, -0.2, -0.4, -0.2, 0.4, -0.45]
    b = [0.0, 0.3, -0.3, 0.1, 0.2, -0.5]
    samples = sample_pairs(model, [a, b], 2, seed=7)
    assert samples.positions.shape == (4, model.frames, 25, 3) and len(samples) == 4
    assert samples.goal_index.tolist() == [0, 0, 1, 1]
    np.testing.assert_array_equal(samples.goals, [a, a, b, b])
    # Sample i uses latent code i of the seed: the first pair's two are the seed's first two codes,
    # the second pair's come after them.
    np.testing.assert_allclose(samples.positions[:2], model.sample(a[:3], a[3:], n=2, seed=7), atol=1e-6)
    np.testing.assert_allclose(samples.positions[2:], model.sample(
        np.array([a[:3], a[:3], b[:3], b[:3]]), np.array([a[3:], a[3:], b[3:], b[3:]]), n=4, seed=7)[2:], atol=1e-6)
    # One pair given as a flat (6,) row is the same as a list of one.
    np.testing.assert_array_equal(sample_pairs(model, a, 3, seed=1).positions,
                                  sample_pairs(model, [a], 3, seed=1).positions)
    files = export_samples(tmp_path / "s.npz", samples, model)
    z = np.load(files[0])
    np.testing.assert_array_equal(z["positions"], samples.positions)
    assert z["goal_index"].tolist() == [0, 0, 1, 1] and int(z["seed"]) == 7 and int(z["candidates"]) == 1
    np.testing.assert_allclose(z["pick"], [a[:3], a[:3], b[:3], b[:3]], atol=1e-6)


def test_interpolation_ends_at_the_two_seeds(model):
    pick, place = [0.2, -0.2, -0.4], [-0.2, 0.4, -0.45]
    walk = model.interpolate(pick, place, seed_a=3, seed_b=4, n=5)
    assert walk.shape == (5, model.frames, 25, 3)
    np.testing.assert_allclose(walk[0], model.sample(pick, place, n=1, seed=3)[0], atol=1e-5)
    np.testing.assert_allclose(walk[-1], model.sample(pick, place, n=1, seed=4)[0], atol=1e-5)


def test_sample_writes_every_format(tiny_run, tmp_path, model):  # noqa: F811
    out = tmp_path / "out"
    for ext in ("npz", "csv", "parquet", "bvh", "mp4", "gif", "webm", "png"):
        reach(
            "sample", tiny_run, "--pick", PICK, "--place", PLACE, "--n", "3", "--seed", "5", "--out", out / f"s.{ext}"
        )
    z = np.load(out / "s.npz")
    pos = z["positions"]
    assert pos.shape == (3, model.frames, 25, 3)
    assert list(z["joint_names"]) == list(JOINT_NAMES) and list(z["parents"]) == list(PARENTS)
    np.testing.assert_allclose(z["pick"], [[0.2, -0.2, -0.4]] * 3, atol=1e-6)
    np.testing.assert_allclose(z["place"], [[-0.2, 0.4, -0.45]] * 3, atol=1e-6)
    assert float(z["fps"]) == pytest.approx(model.fps)
    # Every sample's bones have the dataset's lengths in every frame; frame 0's root is the origin.
    assert np.abs(bone_lengths(pos) - model.bone_lengths).max() < 1e-4
    assert np.abs(pos[:, 0, 0]).max() == 0
    np.testing.assert_allclose(pos, model.sample([0.2, -0.2, -0.4], [-0.2, 0.4, -0.45], n=3, seed=5), atol=1e-6)

    table = pq.read_table(out / "s.parquet").to_pandas()
    assert list(table.columns) == ["sample", "frame", "joint", "x", "y", "z"] and len(table) == 3 * model.frames * 25
    row = table[(table["sample"] == 2) & (table["frame"] == 7) & (table["joint"] == "HandRight")].iloc[0]
    np.testing.assert_allclose(row[["x", "y", "z"]].to_numpy(float), pos[2, 7, 11], atol=1e-6)
    csv_lines = (out / "s.csv").read_text().splitlines()
    assert csv_lines[0] == "sample,frame,joint,x,y,z" and len(csv_lines) == 1 + 3 * model.frames * 25
    s, f, j, *xyz = csv_lines[1 + 2 * model.frames * 25 + 7 * 25 + 11].split(",")
    assert (s, f, j) == ("2", "7", "HandRight")
    np.testing.assert_allclose(np.array(xyz, float), pos[2, 7, 11], atol=1e-6)

    bvhs = sorted(out.glob("s_*.bvh"))
    assert [p.name for p in bvhs] == ["s_001.bvh", "s_002.bvh", "s_003.bvh"]
    for i, p in enumerate(bvhs):
        b = bvh.read_bvh(p)
        assert b.frames == model.frames and b.frame_time == pytest.approx(1 / model.fps, rel=1e-6)
        fk = b.positions()[:, [b.names.index(n) for n in JOINT_NAMES]] / bvh.UNITS_PER_METRE
        assert np.abs(fk - pos[i]).max() < 1e-4

    for ext in ("mp4", "webm", "gif"):
        video = cv2.VideoCapture(str(out / f"s.{ext}"))
        ok, frame = video.read()
        assert ok and frame.shape[1] >= 3 * 2 * 100, ext  # three samples side by side, two views each
    strip = cv2.imread(str(out / "s.png"))
    assert strip is not None and strip.shape[0] > strip.shape[1] / 4


def test_goals_outside_the_training_range_warn_with_the_range(tiny_run, tmp_path, model):  # noqa: F811
    proc = reach("sample", tiny_run, "--pick", "0.2,-0.2,-0.4", "--place", "-0.2,3.0,-0.45", "--n", "1",
                 "--out", tmp_path / "far.npz")
    assert (
        f"place y +3.000 m is outside the training range [{model.goal_min[4]:+.3f}, {model.goal_max[4]:+.3f}] m"
        in proc.stderr
    )
    assert proc.stdout.strip() == str(tmp_path / "far.npz")


def test_goals_file_and_bad_input(tiny_run, tmp_path):  # noqa: F811
    goals = tmp_path / "goals.csv"
    goals.write_text("pick_x,pick_y,pick_z,place_x,place_y,place_z\n0.2,-0.2,-0.4,-0.2,0.4,-0.45\n0,0.1,-0.3,0.1,0.2,-0.4\n")
    summary = reach_json("sample", tiny_run, "--goals", goals, "--n", "2", "--out", tmp_path / "g.npz", "--json")
    assert summary["samples"] == 4
    z = np.load(tmp_path / "g.npz")
    np.testing.assert_allclose(z["pick"][2:], [[0, 0.1, -0.3]] * 2, atol=1e-6)
    assert list(z["goal_index"]) == [0, 0, 1, 1]
    goals.write_text("pick_x,pick_y,pick_z,place_x,place_y,place_z\n0.2,-0.2,oops,-0.2,0.4,-0.45\n")
    proc = reach("sample", tiny_run, "--goals", goals, "--out", tmp_path / "h.npz", check=False)
    assert (
        proc.returncode == 1 and f"Error: {goals}: line 2: pick_z (metres) must be a number, not 'oops'" in proc.stderr
    )
    assert not (tmp_path / "h.npz").exists()
    proc = reach("sample", tiny_run, "--pick", "1,2", "--place", PLACE, "--out", tmp_path / "x.npz", check=False)
    assert proc.returncode == 2 and "expected X,Y,Z" in proc.stderr
    proc = reach(
        "sample", tmp_path / "nothing", "--pick", PICK, "--place", PLACE, "--out", tmp_path / "x.npz", check=False
    )
    assert proc.returncode == 1 and "nothing: no such file" in proc.stderr


def test_interpolate_command(tiny_run, tmp_path, model):  # noqa: F811
    reach("sample", tiny_run, "--pick", PICK, "--place", PLACE, "--interpolate", "--seed", "3", "--seed-b", "4",
          "--n", "4", "--out", tmp_path / "walk.npz")
    walk = np.load(tmp_path / "walk.npz")["positions"]
    assert walk.shape[0] == 4
    np.testing.assert_allclose(walk[-1], model.sample([0.2, -0.2, -0.4], [-0.2, 0.4, -0.45], n=1, seed=4)[0], atol=1e-5)


@pytest.mark.skipif(shutil.which("blender") is None, reason="blender is not installed (apt-get install blender)")
def test_sampled_bvh_in_blender_matches_the_npz(tiny_run, tmp_path):  # noqa: F811
    from test_bvh import blender_positions

    reach("sample", tiny_run, "--pick", PICK, "--place", PLACE, "--n", "2", "--out", tmp_path / "m.npz")
    reach("sample", tiny_run, "--pick", PICK, "--place", PLACE, "--n", "2", "--out", tmp_path / "m.bvh")
    pos = np.load(tmp_path / "m.npz")["positions"]
    bones, world = blender_positions(tmp_path / "m_002.bvh", tmp_path)
    assert set(JOINT_NAMES) <= set(bones) and world.shape == pos[1].shape
    assert np.abs(world - pos[1]).max() < 0.01


def test_sampling_needs_no_dataset_code(tiny_run):  # noqa: F811
    import subprocess
    import sys

    code = ("import sys; from reach.model.generate import load_model; m = load_model(sys.argv[1]); "
            "m.sample([0, 0, -0.4], [0, 0.3, -0.4], n=2); "
            "print(sorted(k for k in sys.modules if k.startswith('reach.dataset') or k in ('pandas', 'pyarrow')))")
    out = subprocess.run([sys.executable, "-c", code, str(tiny_run / "model.pt")], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "['reach.dataset', 'reach.dataset.representation']"
