"""The evaluation run on a dataset written to the format contract and on models whose quality
is known by construction (a model that replays held-out takes, a frozen one, a noisy one)."""

from __future__ import annotations

import json
import logging

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from test_measures import rest_pose

from reach.core.errors import InputFormatError, ReachError
from reach.core.geometry import unit
from reach.core.skeleton import HAND_RIGHT, JOINT
from reach.dataset.representation import bone_vectors, reference_rotations, retarget
from reach.model.evaluation import evaluate

FRAMES = 32
REQUIRED = {"goal_error_cm", "success_10cm", "bone_length_error", "foot_skating_ratio", "jitter",
            "apd", "frechet", "precision", "recall", "data"}


def _min_jerk(a, b, n):
    tau = np.linspace(0, 1, n)[:, None]
    return a + (b - a) * (10 * tau ** 3 - 15 * tau ** 4 + 6 * tau ** 5)


def reach_motion(pick, place, rng) -> np.ndarray:
    """A crude right-arm reach: hand rest -> pick -> place -> rest on minimum-jerk segments,
    elbow between shoulder and hand, the hand's children riding along; a little sway."""
    pose = rest_pose()
    rest = pose[HAND_RIGHT]
    cut = sorted(rng.integers(6, 13, 2)) + [FRAMES]
    path = np.concatenate([_min_jerk(rest, pick, 11), _min_jerk(pick, place, 11)[1:],
                           _min_jerk(place, rest, FRAMES - 20)[1:]])[:FRAMES]
    m = np.broadcast_to(pose, (FRAMES, 25, 3)).copy()
    m += rng.normal(0, 0.01) * np.sin(np.linspace(0, np.pi, FRAMES))[:, None, None]
    shoulder = m[:, JOINT["ShoulderRight"]]
    hand = path + (m[:, 0] - pose[0])
    m[:, JOINT["ElbowRight"]] = (shoulder + hand) / 2 + [0.05, -0.1, 0.0]
    m[:, JOINT["WristRight"]] = hand + 0.3 * (m[:, JOINT["ElbowRight"]] - hand) / np.linalg.norm(
        m[:, JOINT["ElbowRight"]] - hand, axis=-1, keepdims=True) * 0.25
    for j in ("HandRight", "HandTipRight", "ThumbRight"):
        m[:, JOINT[j]] = hand + (pose[JOINT[j]] - pose[HAND_RIGHT])
    m[:, JOINT["HandRight"]] = hand
    del cut
    return m


def write_dataset(root, n_train=36, n_val=12, seed=0):
    """DATASET/takes.parquet and manifest.json per the format contract (docs/reference/dataset-format.md)."""
    rng = np.random.default_rng(seed)
    pose = rest_pose()
    directions = unit(bone_vectors(pose))
    directions[0] = [0, 0, 1]
    rot = reference_rotations(directions)
    lengths = np.linalg.norm(bone_vectors(pose), axis=-1)
    rows = []
    for i in range(n_train + n_val):
        pick = np.array([rng.uniform(-0.3, 0.5), rng.uniform(-0.5, 0.6), rng.uniform(-0.7, -0.3)])
        place = np.array([rng.uniform(-0.3, 0.5), rng.uniform(-0.5, 0.6), rng.uniform(-0.7, -0.3)])
        raw = reach_motion(pick, place, rng)
        pos = retarget(raw, lengths, rot)
        rows.append(dict(
            take_id=f"S1/{i:04d}", session="S1", split="train" if i < n_train else "val",
            mirrored=False, label_source="auto",
            pick=pos[10, HAND_RIGHT].astype(np.float32).tolist(),
            place=pos[20, HAND_RIGHT].astype(np.float32).tolist(),
            pick_raw=pick.astype(np.float32).tolist(), place_raw=place.astype(np.float32).tolist(),
            pick_frame=10, place_frame=20, hands="right", floor_y=np.float32(-0.97),
            duration_s=np.float32(rng.uniform(2.5, 4.0)), source_frames=100,
            inferred_fraction=np.float32(0.0), recovered=False,
            positions_raw=raw.astype(np.float32).ravel().tolist(),
            positions=pos.astype(np.float32).ravel().tolist(),
            relative=np.zeros(FRAMES * 75, np.float32).tolist(),
        ))
    root.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(rows), root / "takes.parquet")
    goals = np.array([r["pick"] + r["place"] for r in rows[:n_train]])
    manifest = dict(schema_version=1, frames=FRAMES, source_fps=30, bone_lengths=lengths.tolist(),
                    reference_rotations=rot.tolist(), goal_min=goals.min(0).tolist(),
                    goal_max=goals.max(0).tolist(), mean_duration_s=3.2,
                    splits={"train": n_train, "val": n_val}, inputs=[], seed=seed)
    (root / "manifest.json").write_text(json.dumps(manifest))
    return root


class ReplayModel:
    """Returns, for each goal pair, the take of the pool with the nearest goals, plus seeded
    Gaussian noise: as good as the data, up to `noise` metres per joint and frame."""

    def __init__(self, data: evaluate.EvalData, noise: float = 0.0):
        self.pool = np.concatenate([data.train.positions, data.val.positions])
        self.goals = np.concatenate([data.train.goals, data.val.goals])
        self.noise, self.frames, self.fps = noise, data.frames, 10.0

    def sample(self, pick, place, n, seed):
        rng = np.random.default_rng(seed)
        goals = np.concatenate([np.broadcast_to(pick, (n, 3)), np.broadcast_to(place, (n, 3))], 1)
        idx = np.linalg.norm(goals[:, None] - self.goals[None], axis=-1).argmin(1)
        return self.pool[idx] + rng.normal(0, self.noise, (n, self.frames, 25, 3)) * (self.noise > 0)


class FrozenModel:
    """Collapsed: the rest pose in every frame, whatever the goals and the latent."""

    frames, fps = FRAMES, 10.0

    def sample(self, pick, place, n, seed):
        return np.broadcast_to(rest_pose(), (n, FRAMES, 25, 3)).copy()


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return evaluate.read_dataset(write_dataset(tmp_path_factory.mktemp("ds") / "DS"))


FAST = evaluate.EvalConfig(bootstrap=40, floor_draws=3, diversity_goals=4, diversity_k=5)


def test_reads_the_contract(data):
    assert len(data.train) == 36 and len(data.val) == 12
    assert data.val.positions.shape == (12, FRAMES, 25, 3)
    assert np.all((data.val.fps > 8) & (data.val.fps < 13))
    assert data.kind == "unknown"   # no input sessions listed


def test_a_model_that_replays_the_data_scores_like_the_data(data):
    r = evaluate.evaluate(ReplayModel(data), data, FAST).report
    assert REQUIRED <= set(r)
    assert r["success_10cm"] == {"pick": 1.0, "place": 1.0, "both": 1.0}
    assert r["goal_error_cm"]["pick"] == pytest.approx(0.0, abs=1e-4)
    assert r["bone_length_error"] < 1e-6
    assert r["precision"] == 1.0 and r["recall"] == 1.0
    assert r["frechet"]["value"] < 1e-4 * r["frechet"]["floor"]  # eps I on singular covariances
    assert r["frechet"]["value"] < r["frechet"]["floor"]
    assert r["frechet"]["low"] <= r["frechet"]["high"]
    # The generated set is the held-out set played back at 10 fps instead of each take's own rate.
    assert r["jitter"]["generated"] > 0 and r["jitter"]["real"] > 0
    assert r["apd"]["generated"] == 0.0 and r["apd"]["real"] > 0
    assert r["extra"]["real_takes"]["success_10cm"]["both"] == 1.0
    assert r["data"]["kind"] == "unknown" and "cannot say" in r["data"]["statement"]


def test_noise_shows_as_jitter_and_bone_error_not_as_goal_failure(data):
    clean = evaluate.evaluate(ReplayModel(data), data, FAST).report
    noisy = evaluate.evaluate(ReplayModel(data, noise=0.01), data, FAST).report
    assert noisy["jitter"]["generated"] > 5 * clean["jitter"]["generated"]
    assert (
        noisy["extra"]["high_frequency_energy"]["generated"] > 2 * clean["extra"]["high_frequency_energy"]["generated"]
    )
    assert 0.01 < noisy["bone_length_error"] < 0.2
    assert noisy["success_10cm"]["both"] == 1.0
    assert noisy["apd"]["generated"] > 0


def test_a_collapsed_model_fails_goals_diversity_and_recall(data):
    r = evaluate.evaluate(FrozenModel(), data, FAST).report
    assert r["apd"]["generated"] == 0.0
    assert r["jitter"]["generated"] == 0.0
    assert r["success_10cm"]["both"] < 0.2
    assert r["recall"] <= 1 / 12
    assert r["frechet"]["value"] > 3 * r["frechet"]["floor"]
    assert r["bone_length_error"] < 1e-9   # a frozen rest pose keeps its bones


def test_deterministic_for_a_seed(data):
    model = ReplayModel(data, noise=0.01)
    a = evaluate.evaluate(model, data, FAST).report
    b = evaluate.evaluate(model, data, FAST).report
    assert json.dumps(a) == json.dumps(b)
    c = evaluate.evaluate(model, data, evaluate.EvalConfig(**{**FAST.__dict__, "seed": 5})).report
    assert c["jitter"]["generated"] != a["jitter"]["generated"]
    assert c["seeds"]["samples"] == 5


def test_sample_counts(data):
    r = evaluate.evaluate(ReplayModel(data), data, evaluate.EvalConfig(**{**FAST.__dict__, "samples": 30})).report
    assert r["extra"]["sizes"]["generated"] == 30
    assert r["extra"]["sizes"]["distribution_sets"] == 12
    assert r["extra"]["sizes"]["diversity_goal_pairs"] == 4


def test_report_files(data, tmp_path):
    import cv2

    result = evaluate.evaluate(ReplayModel(data, noise=0.005), data, FAST)
    files = evaluate.write_report(result, data, tmp_path / "out")
    names = {p.name for p in files}
    assert {"report.json", "report.md", "goal_error.png", "jitter.png", "frechet.png",
            "apd.png", "precision_recall.png", "foot_skating.png", "bone_length_error.png"} <= names
    saved = json.loads((tmp_path / "out" / "report.json").read_text())
    assert saved == json.loads(json.dumps(result.report))
    md = (tmp_path / "out" / "report.md").read_text()
    assert "| Jitter (m/s^3) |" in md and "Frechet" in md
    for p in files:
        if p.suffix == ".png":
            img = cv2.imread(str(p))
            assert img is not None and img.shape[0] > 200 and img.std() > 10
    assert not list((tmp_path / "out").glob(".*"))   # no temporary files left behind


def test_bad_datasets_name_the_file(tmp_path, data):
    with pytest.raises(InputFormatError, match="manifest.json"):
        evaluate.read_dataset(tmp_path / "nothing")
    root = write_dataset(tmp_path / "short", n_train=8, n_val=4)
    manifest = json.loads((root / "manifest.json").read_text())
    manifest["frames"] = 16
    (root / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(
        InputFormatError, match=r"takes.parquet: row 0, column positions: expected 1200 values, got 2400"
    ):
        evaluate.read_dataset(root)
    pq.write_table(pq.read_table(root / "takes.parquet").drop(["floor_y"]), root / "takes.parquet")
    with pytest.raises(InputFormatError, match=r"takes.parquet"):
        evaluate.read_dataset(root)


# --- the ablation study, on fake training -------------------------------------------------
class SmoothedModel(ReplayModel):
    """Replays the data through a 9-frame moving average: a low-passed ('underwater') model."""

    def sample(self, pick, place, n, seed):
        m = super().sample(pick, place, n, seed)
        pad = np.concatenate([m[:, :1].repeat(4, 1), m, m[:, -1:].repeat(4, 1)], axis=1)
        return np.stack([pad[:, t:t + 9].mean(1) for t in range(m.shape[1])], axis=1)


class DriftingModel(ReplayModel):
    """Replays the data while the whole skeleton slides 1 m sideways over the clip."""

    def sample(self, pick, place, n, seed):
        m = super().sample(pick, place, n, seed)
        return m + np.linspace(0, 1, m.shape[1])[None, :, None, None] * np.array([1.0, 0, 0])


def _fake_study(data):
    from reach.model.evaluation import ablate

    models = {"default": ReplayModel(data), "paper": FrozenModel(), "no-coord": SmoothedModel(data),
              "absolute-root": DriftingModel(data), "absolute-positions": ReplayModel(data, noise=0.01)}
    trained = []

    def train_fn(dataset, run_dir, variant, iterations, seed, progress, settings):
        assert settings == {"smooth_weight": 0.0, "foot_weight": 0.0}  # the judged measures' losses off
        run_dir.mkdir(parents=True)
        (run_dir / "config.json").write_text(json.dumps(
            {"preset": variant.preset, "ablation": variant.ablation, "seed": seed, "iterations": iterations}))
        (run_dir / "model.pt").write_bytes(b"fake")
        trained.append((variant.name, seed))
        return 1.5

    return ablate, models, trained, train_fn


def test_ablation_study_measures_each_claim(data, tmp_path):
    ablate, models, trained, train_fn = _fake_study(data)
    out = tmp_path / "study"
    result = ablate.run_ablation(data.path, out, iterations=3, seed=0, eval_config=FAST, train_fn=train_fn,
                                 load_fn=lambda run_dir: models[run_dir.parent.name], seeds=2)
    names = ["default", "paper", "no-coord", "absolute-root", "absolute-positions"]
    assert trained == [(n, s) for n in names for s in (0, 1)]
    verdicts = {(c["variant"], c["measure"]): c["verdict"] for c in result.claims}
    assert verdicts == {
        ("no-coord", "jitter.generated"): "bears out",
        ("no-coord", "extra.high_frequency_energy.generated"): "bears out",
        ("no-coord", "foot_skating_ratio"): "no clear difference",   # these feet never move
        ("absolute-root", "extra.root_drift_m.generated"): "bears out",
        ("absolute-positions", "bone_length_error"): "bears out",
    }
    table = json.loads((out / "table.json").read_text())
    assert set(table["variants"]) == {"default", "paper", "no-coord", "absolute-root", "absolute-positions"}
    assert table["variants"]["default"]["success 10 cm both"] == 1.0
    assert table["variants"]["absolute-root"]["root drift (m)"] == pytest.approx(1.0, abs=0.05)
    assert table["variants"]["paper"]["APD generated (m)"] == 0.0
    report = (out / "report.md").read_text()
    assert "the entire skeleton drifts" in report and "**no clear difference**" in report
    # A model that replays the data (held-out takes included) has no diversity at fixed
    # goals: the verdict says it has not learned, and the report warns.
    assert not table["full_model_learned"] and "has not learned" in report
    assert "jerk and foot-sliding losses are switched off" in report
    assert table["settings"]["seeds"] == 2 and table["spread"]["default"]["jitter generated (m/s^3)"]["std"] >= 0
    assert (
        "| measure | default | paper | no-coord | absolute-root | absolute-positions |"
        in (out / "table.md").read_text()
    )
    for name in table["variants"]:
        assert (out / "strips" / f"{name}.png").stat().st_size > 1000
        assert (out / "runs" / name / "seed-1" / "evaluation" / "report.json").exists()
    # Run again: finished variants are evaluated, not retrained.
    ablate.run_ablation(data.path, out, iterations=3, seed=0, eval_config=FAST, train_fn=train_fn,
                        load_fn=lambda run_dir: models[run_dir.parent.name], seeds=1)
    assert len(trained) == 10
    # Other settings in the same folder are refused rather than mixed in.
    with pytest.raises(Exception, match="other settings"):
        ablate.run_ablation(data.path, out, iterations=4, seed=0, eval_config=FAST, train_fn=train_fn,
                            load_fn=lambda run_dir: models[run_dir.parent.name], seeds=1)


def test_ablation_study_of_named_variants_trains_only_those(data, tmp_path, caplog):
    ablate, models, trained, train_fn = _fake_study(data)
    out = tmp_path / "study"
    caplog.set_level(logging.INFO, logger="reach")
    progress = object()  # handed through to each variant's training untouched
    given = []

    def recording_train_fn(dataset, run_dir, variant, iterations, seed, progress, settings):
        given.append(progress)
        return train_fn(dataset, run_dir, variant, iterations, seed, progress, settings)
    result = ablate.run_ablation(data.path, out, iterations=3, seed=0, eval_config=FAST, train_fn=recording_train_fn,
                                 load_fn=lambda run_dir: models[run_dir.parent.name], seeds=1,
                                 names=["absolute-root", "default"], progress=progress)
    assert trained == [("default", 0), ("absolute-root", 0)]   # the study's order, not the caller's
    assert given == [progress, progress]
    # The study's own lines go to its logger, one per run's training and evaluation.
    assert [r.getMessage() for r in caplog.records if r.name == "reach.model.evaluation.ablate"] == [
        "[1/2] default, seed 0: training (preset fast, ablation none)", "[1/2] default, seed 0: evaluating",
        "[2/2] absolute-root, seed 0: training (preset fast, ablation absolute-root)",
        "[2/2] absolute-root, seed 0: evaluating"]
    assert [c["variant"] for c in result.claims] == ["absolute-root"]
    assert not (out / "runs" / "paper").exists()
    assert "not run in this study" in (out / "report.md").read_text()
    for names, message in (
        (["no-coord"], "must include default"),
        (["default", "sideways"], "unknown variant sideways"),
    ):
        with pytest.raises(ReachError, match=message):
            ablate.run_ablation(data.path, tmp_path / "other", iterations=3, train_fn=train_fn, names=names)
    assert not (tmp_path / "other").exists() and len(trained) == 2


def test_verdicts_say_plainly_when_the_measure_disagrees():
    from reach.model.evaluation.ablate import CLAIMS, verdict

    jitter = next(c for c in CLAIMS if c.measure == "jitter.generated")
    assert verdict(jitter, 10.0, 5.0)[0] == "bears out"
    word, sentence = verdict(jitter, 10.0, 15.0)
    assert word == "does not bear out" and "opposite" in sentence
    assert verdict(jitter, 10.0, 10.5)[0] == "no clear difference"
    bones = next(c for c in CLAIMS if c.measure == "bone_length_error")
    assert verdict(bones, 0.0, 0.04)[0] == "bears out"
    assert verdict(bones, None, 0.04)[0] == "not measured"
    # A difference within the spread over seeds is no clear difference, however large.
    assert verdict(jitter, 10.0, 5.0, spread=6.0)[0] == "no clear difference"
    assert verdict(jitter, 10.0, 5.0, spread=4.0)[0] == "bears out"


# --- simulated data: the noise-free truth -------------------------------------------------
@pytest.fixture(scope="module")
def sim_dataset(tmp_path_factory):
    from cli_helpers import reach

    root = tmp_path_factory.mktemp("sim")
    reach("capture", root / "S1", "--source", "sim", "--takes", 24, "--seed", 4, "--yes", "--speed", "max")
    reach("label", "auto", root / "S1")
    reach("build-dataset", root / "S1", "--out", root / "DS", "--val-fraction", 0.25, "--mirror")
    return root


# --- end to end: a real (tiny) trained run through the command line -------------------------
@pytest.fixture(scope="module")
def tiny_run(sim_dataset):
    """A run trained for 4 iterations on a dataset built by the real path from a simulated
    session (capture, label auto, build-dataset)."""
    from reach.model.config import resolve
    from reach.model.train import train

    train(sim_dataset / "DS", sim_dataset / "RUN", resolve(overrides={
        "iterations": 4, "batch_size": 16, "eval_every": 4, "checkpoint_every": 4, "eval_samples": 8}))
    return sim_dataset


def test_evaluate_command_on_a_trained_run(tiny_run, caplog):
    from cli_helpers import reach

    run, out = tiny_run / "RUN", tiny_run / "EVAL"
    proc = reach("evaluate", run, "--json", "--out", out, "--seed", "3", subprocess_run=True)
    report = json.loads(proc.stdout)            # the JSON alone on stdout
    assert REQUIRED <= set(report)
    numbers = [report["goal_error_cm"][k] for k in ("pick", "place")]
    numbers += [report["success_10cm"][k] for k in ("pick", "place", "both")]
    numbers += [report["bone_length_error"], report["foot_skating_ratio"], report["precision"], report["recall"]]
    numbers += list(report["jitter"].values()) + list(report["apd"].values())
    numbers += [v for k, v in report["frechet"].items() if k not in ("floor_matched", "vs_fresh", "draws")]
    sizes = report["extra"]["sizes"]  # every whole draw of one motion per held-out take is measured
    assert report["frechet"]["draws"] == sizes["generated"] // sizes["distribution_sets"] >= 1
    assert all(isinstance(v, float) and np.isfinite(v) for v in numbers)
    # Simulated data: fresh takes re-simulated at the test takes' goals give the matched floor,
    # and the verdict is against them; the baselines are measured like the model.
    assert report["split"] == "test" and report["fresh"]["jitter"] > 0
    assert report["frechet"]["floor_matched"] > 0 and report["learned"]["reference"] == "fresh"
    assert set(report["baselines"]) == {"lookup", "knn", "shift"} and report["learned"]["verdict"] is False
    assert all(0 <= report["success_10cm"][k] <= 1 for k in ("pick", "place", "both"))
    # The relative representation keeps the dataset's bones whatever the weights.
    assert report["bone_length_error"] < 1e-5
    assert report["frechet"]["floor"] > 0 and report["frechet"]["low"] <= report["frechet"]["high"]
    assert report["seeds"]["samples"] == 3 and report["dataset"].endswith("DS")
    assert report["data"]["kind"] == "simulated" and report["jitter"]["truth"] > 0
    assert json.loads((out / "report.json").read_text()) == report
    assert {"report.md", "samples.png", "jitter.png", "goal_error.png"} <= {p.name for p in out.iterdir()}
    # Deterministic for a seed: the library gives the same report again, each step told to its logger.
    caplog.set_level(logging.INFO, logger="reach")
    again = evaluate.evaluate_run(run, None, None, evaluate.EvalConfig(seed=3)).report
    told = [r.getMessage() for r in caplog.records if r.name == "reach.model.evaluation.evaluate"]
    assert told[0] == f"reading {report['dataset']}" and told[-1] == f"simulating {evaluate.EvalConfig().fresh_k} " \
        "fresh takes at each held-out take's goals"
    assert f"loading {run / 'model.pt'}" in told and "sampling and measuring (simulated data, " in told[-2]
    assert json.dumps(again, sort_keys=True) == json.dumps(
        {**report, "run": again["run"], "dataset": again["dataset"]}, sort_keys=True)


def test_goal_checked_evaluation_selects_the_model_and_never_the_baselines(tiny_run):
    from cli_helpers import reach

    run = tiny_run / "RUN"
    plain = json.loads(reach("evaluate", run, "--json", "--out", tiny_run / "E1", "--seed", "4").stdout)
    checked = json.loads(reach("evaluate", run, "--json", "--out", tiny_run / "E3", "--seed", "4",
                               "--candidates", "3").stdout)
    assert plain["config"]["candidates"] == 1 and checked["config"]["candidates"] == 3
    # The baselines and fresh data are measured exactly as without selection.
    assert checked["baselines"] == plain["baselines"] and checked["fresh"] == plain["fresh"]
    # The model's samples are other draws: some figure of them differs.
    assert checked["goal_error_cm"] != plain["goal_error_cm"]
    proc = reach("evaluate", run, "--candidates", "0", check=False)
    assert proc.returncode == 2 and "--candidates" in proc.stderr


def test_evaluate_command_errors_are_one_line(tiny_run, tmp_path):
    from cli_helpers import reach

    proc = reach("evaluate", tmp_path / "missing", check=False)
    assert proc.returncode == 1
    assert proc.stderr.strip().count("\n") == 0 and "model.pt" in proc.stderr
    proc = reach("evaluate", tiny_run / "RUN", "--dataset", tmp_path, check=False)
    assert proc.returncode == 1 and "manifest.json" in proc.stderr and proc.stdout == ""


def test_ablate_command_trains_and_compares_every_variant(tiny_run):
    from cli_helpers import reach

    out = tiny_run / "STUDY"
    proc = reach("ablate", tiny_run / "DS", "--out", out, "--iterations", "1", "--seed", "2", "--seeds", "1",
                 subprocess_run=True)
    table = json.loads((out / "table.json").read_text())
    assert list(table["variants"]) == ["default", "paper", "no-coord", "absolute-root", "absolute-positions"]
    for name, row in table["variants"].items():
        config = json.loads((out / "runs" / name / "seed-2" / "config.json").read_text())
        assert config["iterations"] == 1 and config["seed"] == 2
        assert (out / "strips" / f"{name}.png").exists()
        assert 0 <= row["success 10 cm both"] <= 1
    assert json.loads((out / "runs" / "paper" / "seed-2" / "config.json").read_text())["preset"] == "paper"
    # The fast preset's losses aimed at the judged measures are off in every variant.
    assert json.loads((out / "runs" / "default" / "seed-2" / "config.json").read_text())["smooth_weight"] == 0.0
    # Only the absolute-positions generator can stretch bones; the others keep the shape.
    bones = {n: r["bone-length error"] for n, r in table["variants"].items()}
    assert bones["absolute-positions"] > 100 * max(v for n, v in bones.items() if n != "absolute-positions")
    assert {c["verdict"] for c in table["claims"]} <= {"bears out", "does not bear out", "no clear difference"}
    assert "absolute-positions: bears out" in proc.stdout and "report:" in proc.stdout
    report = (out / "report.md").read_text()
    assert "What the paper saw" in report
    # One iteration teaches nothing, and the report says so before any verdict.
    assert not table["full_model_learned"]
    assert report.index("has not learned the task") < report.index("What the paper saw")


def test_simulated_data_is_said_so_and_its_truth_is_resampled_like_the_takes(sim_dataset):
    data = evaluate.read_dataset(sim_dataset / "DS")
    assert data.kind == "simulated" and data.split == "test"
    evaluate.add_simulated_truth(data)
    originals = [t for t, m in zip(data.held_out.take_ids, data.held_out.mirrored) if not m]
    assert data.truth_ids == originals and len(originals) == 2   # the test split, mirror images left out
    rows = [data.held_out.take_ids.index(t) for t in data.truth_ids]
    # Same frames, same timing, same shape: the truth sits within sensor noise of the takes
    # (up to the floor levelling, a rotation of a degree or two about the root).
    gap = np.linalg.norm(data.truth - data.held_out.positions[rows], axis=-1)
    assert np.median(gap) < 0.03
    assert bones_kept(data.truth, data.bone_lengths)
    assert np.allclose(data.truth_fps, data.held_out.fps[rows])
    # The sensor's noise shows as jitter the noise-free truth does not have.
    from reach.model import measures

    assert measures.jitter(data.truth, data.truth_fps) < measures.jitter(
        data.held_out.positions[rows], data.held_out.fps[rows]
    )
    report = evaluate.evaluate(ReplayModel(data), data, FAST).report
    assert set(report["jitter"]) == {"generated", "real", "truth"}
    assert report["data"]["kind"] == "simulated" and "simulator" in report["data"]["statement"]


def bones_kept(motions, lengths) -> bool:
    from reach.model import measures
    return measures.bone_length_error(motions, lengths) < 1e-6


def test_sessions_are_found_by_their_hashes_not_their_names(sim_dataset, tmp_path):
    import shutil

    moved = tmp_path / "elsewhere"
    shutil.copytree(sim_dataset / "DS", moved / "DS")
    data = evaluate.read_dataset(moved / "DS")
    assert data.kind == "simulated"          # from the manifest's sensor kind
    evaluate.add_simulated_truth(data)
    assert data.truth is None                # no session to read the truth from
    evaluate.add_simulated_truth(data, search=[sim_dataset])
    assert len(data.truth_ids) == 2     # the test split's takes, mirror images left out
    # A different session under the same name is not taken for it.
    shutil.copytree(sim_dataset / "S1", moved / "S1")
    take = sorted((moved / "S1" / "takes").glob("*.arrows"))[0]
    take.write_bytes(take.read_bytes() + b"\0")
    assert evaluate.find_sessions(data.manifest, moved / "DS") == {}


def test_the_runs_dataset_is_found_from_another_folder(tiny_run, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert evaluate.run_dataset(tiny_run / "RUN").resolve() == (tiny_run / "DS").resolve()
    config = json.loads((tiny_run / "RUN" / "config.json").read_text())
    broken = tmp_path / "RUN2"
    broken.mkdir()
    (broken / "config.json").write_text(json.dumps({**config, "dataset": "nowhere/DS"}))
    with pytest.raises(InputFormatError, match=r"config.json: dataset: nowhere/DS .*--dataset"):
        evaluate.run_dataset(broken)
