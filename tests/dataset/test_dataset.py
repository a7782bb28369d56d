"""`reach build-dataset` on real simulated sessions: the format contract, the representation
invariants, goals the hands reach, left-out takes and exit codes, determinism, mirroring, the
PyTorch Dataset."""

import hashlib
import json
import os

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from cli_helpers import reach, reach_json

from reach.capture.session import Session
from reach.capture.takefile import read_take, sidecar_path
from reach.core.errors import TakeDamagedError
from reach.core.outcome import Outcome
from reach.core.skeleton import HAND_LEFT, HAND_RIGHT, JOINT_NAMES, PARENTS, bone_lengths
from reach.dataset.build import BuildOptions, build_dataset
from reach.label.store import Label, LabelStore
from reach.model.measures import goal_errors

FRAMES = 32


def capture(path, takes, seed):
    reach("capture", path, "--source", "sim", "--takes", takes, "--seed", seed, "--yes",
          "--speed", "max", "--subject", f"P{seed:02d}", "--operator", "lab")
    reach("label", "auto", path)
    return path


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    """Two labelled simulated sessions of actors of different heights."""
    root = tmp_path_factory.mktemp("ds")
    return [capture(root / "S1", 10, 1), capture(root / "S2", 8, 2)]


@pytest.fixture(scope="module")
def dataset(sessions, tmp_path_factory):
    out = tmp_path_factory.mktemp("out") / "D"
    proc = reach("build-dataset", *sessions, "--out", out, "--frames", FRAMES)
    assert proc.returncode == 0 and "Building" in proc.stderr
    return out


def load(out):
    manifest = json.loads((out / "manifest.json").read_text())
    table = pq.read_table(out / "takes.parquet")
    return manifest, table


def arr(table, name, shape):
    return np.array(table.column(name).to_pylist(), np.float64).reshape(len(table), *shape)


def sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def fk_from_manifest(relative, manifest):
    """Positions from `relative` with nothing but the manifest (an independent rToA)."""
    lengths = np.array(manifest["bone_lengths"])
    rot = np.array(manifest["reference_rotations"])
    parents = manifest["parents"]
    out = np.zeros_like(relative)
    out[:, :, 0] = np.cumsum(relative[:, :, 0], axis=1)
    placed = {0}
    while len(placed) < len(parents):
        for j, p in enumerate(parents):
            if j not in placed and p in placed:
                # relative = R_j @ direction, so direction = R_j^T @ relative.
                out[:, :, j] = out[:, :, p] + lengths[j] * relative[:, :, j] @ rot[j]
                placed.add(j)
    return out


def test_writes_the_three_files_in_the_contract_format(dataset):
    assert sorted(p.name for p in dataset.iterdir()) == ["README.md", "manifest.json", "takes.parquet"]
    m, t = load(dataset)
    assert m["schema_version"] == 2 and m["frames"] == FRAMES and m["source_fps"] == 30
    assert m["joint_names"] == list(JOINT_NAMES) and m["parents"] == list(PARENTS)
    assert m["units"] == "metres" and "SpineBase" in m["frame"] and "-Z" in m["frame"]
    assert len(m["bone_lengths"]) == 25 and m["bone_lengths"][0] == 0
    assert np.allclose(np.linalg.norm(m["reference_directions"], axis=1), 1)
    for key in ("relative", "positions"):
        assert len(m["normalisation"][key]["mean"]) == 75 and min(m["normalisation"][key]["std"]) >= 1e-6
    assert len(m["goal_min"]) == 6 and all(a < b for a, b in zip(m["goal_min"], m["goal_max"]))
    assert m["splits"] == {"train": 14, "val": 2, "test": 2} and m["mean_duration_s"] > 1
    assert len(m["inputs"]) == 18 and all(len(i["sha256"]) == 64 for i in m["inputs"])
    assert m["left_out"] == [] and m["cleaning"]["frames"] > 18 * 60
    assert m["outputs"]["takes.parquet"] == sha(dataset / "takes.parquet")
    assert m["outputs"]["README.md"] == sha(dataset / "README.md")
    schema = t.schema
    assert schema.field("pick").type == pa.list_(pa.float32(), 3)
    assert schema.field("positions").type == pa.list_(pa.float32(), FRAMES * 75)
    assert schema.field("pick_frame").type == pa.int32() and schema.field("floor_y").type == pa.float32()
    for name in ("take_id", "session", "split", "mirrored", "label_source", "pick", "place",
                 "pick_raw", "place_raw", "pick_frame", "place_frame", "hands", "floor_y",
                 "duration_s", "source_frames", "inferred_fraction", "recovered",
                 "positions_raw", "positions", "relative"):
        assert name in schema.names
    ids = t.column("take_id").to_pylist()
    assert len(set(ids)) == 18 and ids[0] == "S1/0001" and ids[-1] == "S2/0008"
    card = (dataset / "README.md").read_text()
    for word in ("P01", "P02", "train: 14, val: 2, test: 2", "SpineBase", "Left out", "swapped frames repaired"):
        assert word in card


def check_invariants(out):
    """Done when 2 and 6: bones equal the manifest's, root at the origin at frame 0, unit
    directions, rToA from the manifest alone gives the positions back, and the goal error
    measure of docs/reference/model.md is 0 at the labelled frames. Returns (manifest, table)."""
    m, t = load(out)
    frames = m["frames"]
    pos = arr(t, "positions", (frames, 25, 3))
    rel = arr(t, "relative", (frames, 25, 3))
    raw = arr(t, "positions_raw", (frames, 25, 3))
    lengths = np.array(m["bone_lengths"])
    assert np.abs(bone_lengths(pos) - lengths).max() < 1e-4
    assert np.abs(pos[:, 0, 0]).max() < 1e-6 and np.abs(raw[:, 0, 0]).max() < 1e-6
    assert np.abs(np.linalg.norm(rel[:, :, 1:], axis=-1) - 1).max() < 1e-5
    assert np.abs(rel[:, 0, 0]).max() == 0
    assert np.abs(fk_from_manifest(rel, m) - pos).max() < 1e-4
    err = goal_errors(pos, arr(t, "pick", (3,)), arr(t, "place", (3,)))
    assert err.pick.max() < 1e-6 and err.place.max() < 1e-6
    # The shape is the training split's mean bone lengths of the cleaned takes.
    train = np.array(t.column("split").to_pylist()) == "train"
    assert np.allclose(bone_lengths(raw[train]).mean(axis=(0, 1))[1:], lengths[1:], atol=1e-5)
    return m, t


def test_representation_invariants(dataset):
    m, t = check_invariants(dataset)
    raw = arr(t, "positions_raw", (FRAMES, 25, 3))
    # Raw bones vary (sensor noise), retargeted ones do not.
    assert bone_lengths(raw)[..., 1:].std(axis=1).mean() > 1e-3


def test_builds_from_the_import_fixtures(tmp_path):
    """The bundled NTU and KinectReader fixtures (8 and 12 frames: too short to label
    automatically) labelled by hand build into a dataset that keeps every invariant."""
    from cli_helpers import FIXTURES
    s = tmp_path / "FX"
    reach("import", s, FIXTURES / "ntu" / "S099C001P001R001A006.skeleton", "--format", "ntu")
    reach("import", s, FIXTURES / "kinectreader" / "synthetic_reach.csv", "--format", "kinectreader")
    reach("label", "set", s, "1", "--pick-frame", 1, "--place-frame", 6, "--hands", "right")
    reach("label", "set", s, "2", "--pick-frame", 2, "--place-frame", 9)
    out = tmp_path / "D"
    reach("build-dataset", s, "--out", out, "--frames", 16, "--val-fraction", 0,
          "--test-fraction", 0)
    m, t = check_invariants(out)
    assert t.num_rows == 2 and m["splits"] == {"train": 2, "val": 0, "test": 0}
    assert t.column("label_source").to_pylist() == ["confirmed", "confirmed"]
    assert m["cleaning"]["absent_frames"] >= 1 and m["cleaning"]["inferred_kept"] > 0
    assert all(f > 0 for f in t.column("inferred_fraction").to_pylist())


def test_hands_reach_the_dataset_goals_whatever_the_body_height(sessions, dataset):
    """Done when 6: the goal error measure is 0 at the labelled frames in every take."""
    heights = {read_take(Session(s).take_paths()[0]).metadata["sim"]["height_m"] for s in sessions}
    assert len(heights) == 2
    m, t = check_invariants(dataset)
    pos = arr(t, "positions", (FRAMES, 25, 3))
    pick = arr(t, "pick", (3,))
    hands = t.column("hands").to_pylist()
    for i, h in enumerate(hands):
        f = t.column("pick_frame")[i].as_py()
        hand = {"left": pos[i, f, HAND_LEFT], "right": pos[i, f, HAND_RIGHT],
                "both": (pos[i, f, HAND_LEFT] + pos[i, f, HAND_RIGHT]) / 2}[h]
        assert np.abs(hand - pick[i]).max() < 1e-6
    # The labelled goals, moved to the body frame, are where the raw hands were.
    raw = arr(t, "positions_raw", (FRAMES, 25, 3))
    raw_err = goal_errors(raw, arr(t, "pick_raw", (3,)), arr(t, "place_raw", (3,)))
    assert np.median(raw_err.pick) < 0.03 and np.median(raw_err.place) < 0.03
    # Body frame: facing -Z, Y up, the floor below the feet.
    floor = np.array(t.column("floor_y").to_pylist())
    assert np.all(floor < -0.8) and np.all(floor > -1.2)
    feet = raw[:, :, [15, 19], 1].min(axis=(1, 2))
    assert np.all(np.abs(feet - floor) < 0.08)
    shoulders = raw[:, 0, 8, 0] - raw[:, 0, 4, 0]
    assert np.all(shoulders > 0)  # ShoulderLeft.x < ShoulderRight.x, as in a mirror


def test_left_out_takes_exit_3_and_strict_writes_nothing(tmp_path):
    """Done when 3: damaged, unlabeled and rejected takes are left out with their reasons."""
    s = capture(tmp_path / "S", 6, 5)
    paths = Session(s).take_paths()
    # 0001: cut before its first complete record batch, as a crash leaves it (no sidecar).
    reader = pa.ipc.open_stream(pa.OSFile(str(paths[0])))
    header = reader.schema.serialize().size
    with open(paths[0], "r+b") as f:
        f.truncate(header + 40)
    os.unlink(sidecar_path(paths[0]))
    with pytest.raises(TakeDamagedError):
        read_take(paths[0])
    # 0002: unlabeled; 0003: rejected; 0004: recovered (no sidecar), still used.
    store = LabelStore(s)
    store.apply([Label("0002")], "set", "test")
    reach("label", "set", s, "3", "--reject", "object slipped")
    os.unlink(sidecar_path(paths[3]))

    out = tmp_path / "D"
    proc = reach("build-dataset", s, "--out", out, check=False)
    assert proc.returncode == 3, proc.stderr
    m, t = load(out)
    reasons = {lo["take"]: lo["reason"] for lo in m["left_out"]}
    assert set(reasons) == {"0001", "0002", "0003"}
    assert reasons["0001"].startswith("damaged") and reasons["0002"] == "unlabeled"
    assert "object slipped" in reasons["0003"]
    assert all(lo["session"] == "S" for lo in m["left_out"])
    for tid in ("0001", "0002", "0003"):
        assert f"left out: S/{tid}" in proc.stderr
    assert t.num_rows == 3
    rec = dict(zip(t.column("take_id").to_pylist(), t.column("recovered").to_pylist()))
    assert rec == {"S/0004": True, "S/0005": False, "S/0006": False}
    assert {i["take"]: i["status"] for i in m["inputs"]}["0001"] == "damaged"

    strict = tmp_path / "D_strict"
    proc = reach("build-dataset", s, "--out", strict, "--strict", check=False)
    assert proc.returncode == 1 and "--strict" in proc.stderr
    # Nothing but the lock file that serialises replacing D, left by D's build.
    assert not strict.exists() and [p.name for p in tmp_path.iterdir()
                                    if p.name.startswith(".")] == [".D.lock"]
    # A strict rebuild over the earlier dataset leaves it as it was.
    before = sha(out / "takes.parquet")
    assert reach("build-dataset", s, "--out", out, "--strict", check=False).returncode == 1
    assert sha(out / "takes.parquet") == before

    for tid in ("0004", "0005", "0006"):
        reach("label", "set", s, tid, "--reject", "not wanted")
    proc = reach("build-dataset", s, "--out", tmp_path / "none", check=False)
    assert proc.returncode == 1 and "no usable takes" in proc.stderr
    assert not (tmp_path / "none").exists()


def test_builds_are_deterministic_and_replace_only_previous_builds(sessions, dataset, tmp_path):
    """Done when 4: two builds from the same sessions give the same takes.parquet."""
    again = tmp_path / "again"
    reach("build-dataset", *reversed(sessions), "--out", again, "--frames", FRAMES)
    assert sha(again / "takes.parquet") == sha(dataset / "takes.parquet")
    # Rebuilding into a previous build replaces it whole.
    reach("build-dataset", sessions[0], "--out", again, "--frames", FRAMES)
    assert load(again)[1].num_rows == 10
    # Anything else is refused and left alone.
    other = tmp_path / "notes"
    other.mkdir()
    (other / "mine.txt").write_text("keep me")
    proc = reach("build-dataset", sessions[0], "--out", other, check=False)
    assert proc.returncode == 1 and "not a dataset" in proc.stderr
    assert (other / "mine.txt").read_text() == "keep me" and len(list(other.iterdir())) == 1
    proc = reach("build-dataset", sessions[0], "--out", tmp_path / "x", "--frames", 30, check=False)
    assert proc.returncode == 1 and "multiple of 8" in proc.stderr


def test_mirror_doubles_the_takes_within_their_split(sessions, tmp_path):
    out = tmp_path / "M"
    summary = reach_json("build-dataset", sessions[0], "--out", out, "--mirror", "--json")
    assert summary["exit_code"] == 0 and summary["splits"] == {"train": 16, "val": 2, "test": 2}
    m, t = load(out)
    ids = t.column("take_id").to_pylist()
    split = dict(zip(ids, t.column("split").to_pylist()))
    mirrored = dict(zip(ids, t.column("mirrored").to_pylist()))
    hands = dict(zip(ids, t.column("hands").to_pylist()))
    raw = dict(zip(ids, arr(t, "positions_raw", (FRAMES, 25, 3))))
    from reach.core.skeleton import mirror_index
    perm = mirror_index()
    for tid in [i for i in ids if not mirrored[i]]:
        twin = f"{tid}-mirror"
        assert mirrored[twin] and split[twin] == split[tid]
        assert {hands[tid], hands[twin]} in ({"left", "right"}, {"both"})
        np.testing.assert_allclose(raw[twin], raw[tid][:, perm] * [-1, 1, 1], atol=1e-6)
    lengths = np.array(m["bone_lengths"])
    left = [j for j, n in enumerate(JOINT_NAMES) if "Left" in n]
    assert np.allclose(lengths[left], lengths[perm[left]])  # a mirrored dataset is symmetric


def test_reader_gives_the_splits_and_the_representations_agree(dataset, tmp_path):
    from reach.core.errors import InputFormatError
    from reach.dataset.manifest import Manifest
    from reach.dataset.reader import read_takes, split_rows
    from reach.dataset.representation import normalise, r_to_a, scale_goals

    m = Manifest.read(dataset, ("bone_lengths", "reference_rotations", "goal_min", "goal_max"))
    takes = read_takes(dataset, ("take_id", "split", "pick", "place", "positions", "relative"), FRAMES)
    train, val, test = split_rows(takes, "train"), split_rows(takes, "val"), split_rows(takes, "test")
    assert len(train) == 14 and len(val) == 2 and len(test) == 2 and len(takes["take_id"]) == 18
    assert takes["positions"].shape == (18, FRAMES, 25, 3) and takes["pick"].shape == (18, 3)
    lengths, rotations = m.bone_lengths, m.reference_rotations
    assert lengths.shape == (25,) and rotations.shape == (25, 3, 3)
    # The training goals span the goal range exactly: scaled, they fill [-1, 1].
    goals = np.concatenate([takes["pick"], takes["place"]], 1)
    scaled = scale_goals(goals[train], m.goal_min, m.goal_max)
    assert scaled.min() == pytest.approx(-1, abs=1e-5) and scaled.max() == pytest.approx(1, abs=1e-5)
    # The relative representation rebuilds the positions, and its statistics are the training split's.
    rebuilt = r_to_a(takes["relative"], lengths, rotations)
    assert np.abs(rebuilt - takes["positions"]).max() < 1e-4
    stats = m.normalisation
    z = normalise(takes["relative"][train].reshape(-1, 75), stats.relative_mean, stats.relative_std)
    assert np.abs(z.mean(0)).max() < 1e-4
    # A manifest without a key the caller needs is a one-line error naming the file and the key.
    (tmp_path / "manifest.json").write_text(json.dumps({k: v for k, v in m.to_json().items() if k != "goal_min"}))
    with pytest.raises(InputFormatError, match=r"manifest.json: goal_min: missing"):
        Manifest.read(tmp_path, ("goal_min",))


def test_library_build_reports_without_writing(sessions, tmp_path):
    result = build_dataset([sessions[1]], tmp_path / "L", BuildOptions(frames=16, val_fraction=0.25, seed=3))
    assert result.outcome is Outcome.COMPLETE and result.manifest["splits"] == {"train": 5, "val": 2, "test": 1}
    assert result.manifest["frames"] == 16 and len(result.used) == 8


def test_label_and_dataset_commands_do_not_import_torch():
    import subprocess
    import sys
    code = ("import sys, reach.cli.label_cmd, reach.cli.dataset_cmd, reach.dataset.build, "
            "reach.label.propose, reach.dataset.reader; "
            "print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
