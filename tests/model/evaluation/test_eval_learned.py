"""Issue 11's done-when tests: the verdict on constructed models through the real evaluate code
path, the test split never read by training, the same-effector rule, and the jitter rule."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest
from model_fixtures import draw_hands, make_takes, simulate_take, write_dataset

from reach.core.skeleton import JOINT
from reach.dataset.representation import retarget
from reach.dataset.segment import resample
from reach.model import measures
from reach.model.evaluation import evaluate

# 30 test takes, 8 samples and 8 fresh takes at each, 8 at each of 8 diversity pairs: with fresh
# takes choosing their own hands, fewer leave the verdict on the fresh-sample model to chance
# (with 16 test takes and 4 of each it failed 2 of 6 evaluation seeds; these pass 6 of 6).
N_TAKES, N_TEST, FRAMES, SEED = 120, 30, 32, 5


def with_test_split(folder, n_test):
    """Relabel the first n_test training rows as test (the builder's split column)."""
    table = pq.read_table(folder / "takes.parquet")
    split = table.column("split").to_pylist()
    rows = [i for i, s in enumerate(split) if s == "train"][:n_test]
    for i in rows:
        split[i] = "test"
    import pyarrow as pa
    table = table.set_column(table.schema.get_field_index("split"), "split", pa.array(split, pa.string()))
    pq.write_table(table, folder / "takes.parquet")
    return folder


class FreshSimulator:
    """Fresh takes of the fixture's simulator at a held-out take's planned goals, new seeds,
    retargeted to the dataset's shape as write_dataset does: the true floor. Each chooses its
    own hands by the fixture's rule, as eval_fresh's do: the goals leave them open."""

    def __init__(self, data):
        _, self.planned, self.hands, _, _ = make_takes(N_TAKES, FRAMES, SEED)
        self.lengths = data.bone_lengths
        self.rotations = data.manifest.reference_rotations

    def takes(self, take_id: str, k: int, seed: int) -> np.ndarray:
        i = int(take_id.split("/")[1]) - 1
        rng = np.random.default_rng([seed, i, 7])
        out = []
        for _ in range(k):
            hands = draw_hands(rng, self.planned[i, :3])
            p, _, _ = simulate_take(rng, FRAMES, self.planned[i, :3], self.planned[i, 3:], hands)
            p = p + rng.normal(0, 0.004, p.shape)
            out.append(retarget(p - p[:1, :1], self.lengths, self.rotations))
        return np.stack(out)

    def __call__(self, held, k, seed):
        return np.stack([self.takes(t, k, seed) for t in held.take_ids])


class FreshModel:
    """A 'model' whose samples are fresh simulated takes at the held-out take with those goals."""

    def __init__(self, data, simulator):
        self.held, self.sim, self.frames, self.fps = data.held_out, simulator, FRAMES, data.fps

    def sample(self, pick, place, n, seed):
        goals = np.concatenate([pick, place], 1)
        idx = measures.nearest_goal_groups(goals, self.held.goals, 1)[:, 0]
        return np.stack([self.sim.takes(self.held.take_ids[i], 1, seed * 100003 + j)[0] for j, i in enumerate(idx)])


class CollapsedModel:
    """The mean of the 10 training takes with the nearest goals: one motion per goal pair."""

    def __init__(self, data):
        self.train, self.frames, self.fps = data.train, FRAMES, data.fps

    def sample(self, pick, place, n, seed):
        goals = np.concatenate([pick, place], 1)
        groups = measures.nearest_goal_groups(goals, self.train.goals, 10)
        return self.train.positions[groups].mean(axis=1)


class AsModel:
    def __init__(self, baseline):
        self.baseline, self.frames, self.fps = baseline, baseline.frames, baseline.fps

    def sample(self, pick, place, n, seed):
        return self.baseline.sample(pick, place, n, seed)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    folder = write_dataset(tmp_path_factory.mktemp("learned") / "DS", N_TAKES, FRAMES, SEED, val_fraction=0.1)
    return evaluate.read_dataset(with_test_split(folder, N_TEST))


CONFIG = evaluate.EvalConfig(bootstrap=60, floor_draws=3, diversity_goals=8, diversity_k=8, n_features=6,
                             fresh_k=8, samples=8 * N_TEST)


def test_constructed_models_get_the_verdict_fresh_data_alone_passes(data):
    from reach.model.evaluation.baselines import baselines

    assert data.split == "test" and len(data.held_out) == N_TEST
    fresh = FreshSimulator(data)
    models = {name: AsModel(b) for name, b in baselines(data.train, data.fps).items()}
    models["collapsed"] = CollapsedModel(data)
    models["fresh"] = FreshModel(data, fresh)
    verdicts = {}
    for name, model in models.items():
        r = evaluate.evaluate(model, data, CONFIG, fresh=fresh).report
        verdicts[name] = r["learned"]
        assert r["split"] == "test" and r["fresh"] is not None and r["frechet"]["floor_matched"] > 0
        assert set(r["baselines"]) == {"lookup", "knn", "shift"}
    summary = {k: (v["verdict"], v["checks"]) for k, v in verdicts.items()}
    assert [verdicts[k]["verdict"] for k in ("lookup", "knn", "shift", "collapsed", "fresh")] == \
        [False, False, False, False, True], summary


def test_without_fresh_data_the_verdict_uses_the_baselines_and_seeds_give_a_spread(data):
    from reach.model.evaluation.baselines import KnnBaseline

    knn = AsModel(KnnBaseline(data.train, data.fps))
    r = evaluate.evaluate(knn, data, evaluate.EvalConfig(**{**CONFIG.__dict__, "seeds": 3})).report
    assert r["fresh"] is None and r["frechet"]["floor_matched"] is None
    assert r["learned"]["reference"] == "baselines" and r["learned"]["verdict"] is False
    assert not r["learned"]["checks"]["strict_success"]   # the nearest takes miss the goals
    spread = r["spread"]["success_10cm_strict.both"]
    assert len(spread["values"]) == 3 and spread["values"][0] == r["success_10cm_strict"]["both"]
    assert spread["std"] == pytest.approx(np.std(spread["values"], ddof=1))
    # A different random pick among the nearest takes for each sampling seed: APD moves.
    assert len(set(r["spread"]["apd"]["values"])) == 3


def test_training_never_reads_the_test_split(tmp_path, monkeypatch):
    from reach.model import data as model_data
    from reach.model.config import resolve
    from reach.model.train import train

    folder = with_test_split(write_dataset(tmp_path / "DS", 24, FRAMES, 1, val_fraction=0.2), 4)
    test_ids = {t for t, s in zip(pq.read_table(folder / "takes.parquet").column("take_id").to_pylist(),
                                  pq.read_table(folder / "takes.parquet").column("split").to_pylist()) if s == "test"}
    asked, loaded = [], []
    real_split_rows, real_load = model_data.split_rows, model_data.load

    def counting_split_rows(takes, split):
        asked.append(split)
        return real_split_rows(takes, split)

    def recording_load(*args, **kwargs):
        loaded.append(real_load(*args, **kwargs))
        return loaded[-1]

    monkeypatch.setattr(model_data, "split_rows", counting_split_rows)
    monkeypatch.setattr("reach.model.train.load", recording_load)
    train(folder, tmp_path / "RUN", resolve(overrides=dict(iterations=2, batch_size=8, eval_every=1,
                                                           checkpoint_every=2, threads=1)))
    assert len(test_ids) == 4 and loaded and set(asked) == {"train", "val"}
    seen = {t for d in loaded for ids in d.take_ids.values() for t in ids}
    assert seen and not (seen & test_ids)


def _two_hands(pick, place):
    """Left hand at the pick goal at frame 10, right hand at the place goal at frame 20, each far
    from the other goal and from each other all along."""
    m = np.zeros((FRAMES, 25, 3))
    m[:, JOINT["HandLeft"]] = [0.6, 0.0, 0.0]
    m[:, JOINT["HandRight"]] = [-0.6, 0.0, 0.0]
    m[10, JOINT["HandLeft"]] = pick
    m[20, JOINT["HandRight"]] = place
    return m


def test_a_pick_with_one_hand_and_a_place_with_the_other_fails_strict_success():
    pick, place = np.array([0.3, 0.2, -0.4]), np.array([-0.3, 0.2, -0.4])
    m = _two_hands(pick, place)
    lenient = measures.goal_summary(measures.goal_errors(m, pick, place))["success_10cm"]
    assert lenient == {"pick": 1.0, "place": 1.0, "both": 1.0}
    assert measures.strict_success(m, pick, place)["both"] == 0.0
    # The fast preset's goal loss learns the strict rule: its soft minimum over one effector's
    # pick then place stays at the distance the carrying hand would still have to cover.
    import torch

    from reach.model.goals import hard_goal_loss, soft_goal_loss
    goals = torch.tensor(np.concatenate([pick, place])[None])
    hard = float(hard_goal_loss(m[None], goals)[0])
    soft = float(soft_goal_loss(torch.tensor(m[None]), goals, temperature=1e-4)[0])
    assert hard > 0.3 and soft == pytest.approx(hard, abs=1e-3)
    # The same hand carrying it from pick to place passes both, and costs nothing.
    m[20, JOINT["HandLeft"]] = place
    assert measures.strict_success(m, pick, place)["both"] == 1.0
    assert float(soft_goal_loss(torch.tensor(m[None]), goals, temperature=1e-4)[0]) == pytest.approx(0, abs=1e-3)


def test_jitter_of_a_clip_and_of_it_resampled_by_the_rule_agree():
    """A smooth 30 Hz take lasting the dataset's mean action duration, and the same take put
    through the build's rule (linear resampling to the dataset's frames over the action),
    measured at the one rate (frames / mean duration): the same jitter."""
    duration, sensor_fps = 3.2, 30.0
    t = np.arange(0, duration + 1e-9, 1 / sensor_fps)
    clip = np.zeros((len(t), 25, 3))
    clip[:, :, 0] = 0.3 * np.sin(2 * np.pi * t / duration)[:, None]
    clip[:, :, 1] = 0.1 * np.sin(2 * np.pi * 0.6 * t)[:, None]
    own = measures.jitter(clip, sensor_fps)
    resampled = resample(t, clip, np.linspace(t[0], t[-1], FRAMES))
    rule = measures.jitter(resampled, (FRAMES - 1) / duration)
    analytic = np.mean(np.linalg.norm(np.stack([0.3 * (2 * np.pi / duration) ** 3 * np.cos(2 * np.pi * t / duration),
                                                0.1 * (2 * np.pi * 0.6) ** 3 * np.cos(2 * np.pi * 0.6 * t)], -1),
                                      axis=-1))
    assert rule == pytest.approx(own, rel=0.1) and own == pytest.approx(analytic, rel=0.1)
