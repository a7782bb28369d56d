"""What training, sampling and their commands refuse (issue 10): a second training in a run
folder, an output that is an input, numbers that are not numbers (options, goal CSV cells,
TOML, manifest fields, model files), a dataset whose bytes changed, a diverging loss, a model
file that carries code, a failed write; and the sample-goals file's body-frame columns."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest
import torch
from cli_helpers import popen_reach, reach

from reach.core.errors import ReachError
from reach.model import checkpoint as ckpt
from reach.model import train as train_module
from reach.model.config import resolve
from reach.model.export import export
from reach.model.generate import load_model
from reach.model.goals_file import read_goals_csv

PICK, PLACE = "0.2,-0.2,-0.4", "-0.2,0.4,-0.45"
SMALL = ["--batch-size", "8", "--threads", "1"]


def _one_line_error(proc, code=1):
    assert proc.returncode == code, (proc.returncode, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 or code == 2, proc.stderr  # click's usage errors add a usage line
    return proc.stderr


def _listing(folder):
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# --- one training per run folder ------------------------------------------------------------
def test_a_second_training_in_a_running_run_folder_fails_at_once_and_writes_nothing(model_dataset, tmp_path):  # noqa: F811
    run = tmp_path / "RUN"
    first = popen_reach("train", model_dataset, "--out", run, "--iterations", "100000", "--eval-every", "100000",
                        "--checkpoint-every", "100000", *SMALL)
    try:
        deadline = time.monotonic() + 180
        while not (run / "config.json").exists() and first.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert first.poll() is None and (run / "config.json").exists(), first.stderr.read() if first.poll() else ""
        before = _listing(run)
        for args in (["--iterations", "3", *SMALL], ["--resume"]):
            t0 = time.monotonic()
            second = reach("train", model_dataset, "--out", run, *args, check=False)
            err = _one_line_error(second)
            assert "in use by another `reach train`" in err and str(run.resolve()) in err, err
            assert time.monotonic() - t0 < 60  # fails at once: it does not wait for the lock
            assert _listing(run) == before  # neither config, metrics nor weights were touched
        assert first.poll() is None  # the first training goes on
    finally:
        first.kill()
        first.communicate(timeout=60)


# --- an output is never an input ------------------------------------------------------------
def test_sample_refuses_an_output_that_is_an_input(tiny_run, tmp_path):  # noqa: F811
    goals = tmp_path / "G.csv"
    text = "body_pick_x,body_pick_y,body_pick_z,body_place_x,body_place_y,body_place_z\n0.2,-0.2,-0.4,-0.2,0.4,-0.45\n"
    goals.write_text(text)
    link = tmp_path / "link.csv"
    link.symlink_to(goals)
    for out in (goals, link):
        proc = reach("sample", tiny_run, "--goals", goals, "--out", out, check=False)
        err = _one_line_error(proc)
        assert "would overwrite --goals" in err, err
        assert goals.read_text() == text and link.is_symlink()
    # the run's own files, given as an output through a link
    (tmp_path / "m.npz").symlink_to(tiny_run / "model.pt")
    before = (tiny_run / "model.pt").read_bytes()
    proc = reach("sample", tiny_run, "--pick", PICK, "--place", PLACE, "--out", tmp_path / "m.npz", check=False)
    assert "would overwrite the model" in _one_line_error(proc)
    assert (tiny_run / "model.pt").read_bytes() == before


def test_train_refuses_to_write_into_its_dataset_or_over_its_config(model_dataset, tmp_path):  # noqa: F811
    dataset = tmp_path / "DATASET"
    shutil.copytree(model_dataset, dataset)
    before = _listing(dataset)
    for out in (dataset, dataset / "runs" / "RUN"):
        proc = reach("train", dataset, "--out", out, "--iterations", "2", *SMALL, check=False)
        assert "the dataset" in _one_line_error(proc)
    assert _listing(dataset) == before
    run = tmp_path / "RUN"
    run.mkdir()
    (run / "config.json").write_text("lr = 0.001\n")
    proc = reach("train", dataset, "--out", run, "--config", run / "config.json", check=False)
    assert "would overwrite --config" in _one_line_error(proc)
    assert (run / "config.json").read_text() == "lr = 0.001\n"


def test_evaluate_refuses_a_report_folder_inside_the_dataset(tiny_run, model_dataset, tmp_path):  # noqa: F811
    proc = reach("evaluate", tiny_run, "--dataset", model_dataset, "--out", model_dataset / "evaluation", check=False)
    assert "lies inside the dataset" in _one_line_error(proc)
    assert not (model_dataset / "evaluation").exists()


# --- numbers that are not numbers -----------------------------------------------------------
@pytest.mark.parametrize("pick, expected", [("nan,0,-0.4", "must be finite within +-10"),
                                            ("0,inf,-0.4", "must be finite within +-10"),
                                            ("1e308,0,-0.4", "1e+308")])
def test_sample_refuses_non_finite_and_far_goals_from_options(tiny_run, tmp_path, pick, expected):  # noqa: F811
    proc = reach("sample", tiny_run, "--pick", pick, "--place", PLACE, "--out", tmp_path / "s.npz", check=False)
    assert proc.returncode == 2 and "--pick" in proc.stderr and expected in proc.stderr, proc.stderr
    assert not (tmp_path / "s.npz").exists()


@pytest.mark.parametrize("cell", ["nan", "inf", "-1e308", "12.5"])
def test_goal_csv_cells_are_finite_and_within_reach(tmp_path, cell):
    goals = tmp_path / "G.csv"
    goals.write_text("body_pick_x,body_pick_y,body_pick_z,body_place_x,body_place_y,body_place_z\n"
                     f"0.2,-0.2,-0.4,-0.2,0.4,-0.45\n0.1,0.1,-0.4,-0.2,{cell},-0.45\n")
    with pytest.raises(ReachError, match=rf"G.csv: line 3: body_place_y \(metres\) must be .*{cell[-3:]}"):
        read_goals_csv(goals)


def test_sample_with_a_bad_goal_cell_writes_nothing(tiny_run, tmp_path):  # noqa: F811
    goals = tmp_path / "G.csv"
    goals.write_text("pick_x,pick_y,pick_z,place_x,place_y,place_z\n0.2,-0.2,-0.4,-0.2,inf,-0.45\n")
    proc = reach("sample", tiny_run, "--goals", goals, "--out", tmp_path / "s.npz", check=False)
    assert f"{goals}: line 2: place_y (metres) must be a finite number" in _one_line_error(proc)
    assert not (tmp_path / "s.npz").exists()


@pytest.mark.parametrize("option, value, expected", [("--lr", "1e9", "lr must be <= 0.1"),
                                                     ("--lr", "nan", "lr must be a finite number"),
                                                     ("--goal-weight", "inf", "goal_weight must be a finite number"),
                                                     ("--goal-weight", "1e308", "goal_weight must be <= 1000"),
                                                     ("--minutes", "inf", "--minutes must be a finite number")])
def test_train_options_refuse_non_finite_and_impractical_values(model_dataset, tmp_path, option, value, expected):  # noqa: F811
    proc = reach("train", model_dataset, "--out", tmp_path / "RUN", option, value, check=False)
    assert proc.returncode == 2 and expected in proc.stderr, proc.stderr
    assert not (tmp_path / "RUN").exists()


def test_config_toml_refuses_nan_and_impractical_rates(tmp_path):
    from reach.model.config import load_toml

    for text, expected in (("lr = nan\n", "lr must be a finite number"), ("lr = 1e9\n", "lr must be <= 0.1"),
                           ("[train]\ngoal_weight = inf\n", "goal_weight must be a finite number")):
        (tmp_path / "t.toml").write_text(text)
        with pytest.raises(ReachError, match=f"t.toml: {expected}"):
            load_toml(tmp_path / "t.toml")


def test_manifest_fields_and_output_hashes_are_checked_before_training(model_dataset, tmp_path):  # noqa: F811
    manifest = json.loads((model_dataset / "manifest.json").read_text())
    assert set(manifest["outputs"]) == {"takes.parquet", "README.md"}  # what build-dataset lists

    infinite = tmp_path / "infinite"
    shutil.copytree(model_dataset, infinite)
    text = (infinite / "manifest.json").read_text()
    key = f'"mean_duration_s": {json.dumps(manifest["mean_duration_s"])}'
    assert key in text
    (infinite / "manifest.json").write_text(text.replace(key, '"mean_duration_s": 1e999'))  # JSON reads it as inf
    proc = reach("train", infinite, "--out", tmp_path / "R1", "--iterations", "2", *SMALL, check=False)
    assert "manifest.json: mean_duration_s (seconds) must be a finite number" in _one_line_error(proc)

    for name in ("takes.parquet", "README.md"):
        rotten = tmp_path / f"rotten-{name}"
        shutil.copytree(model_dataset, rotten)
        data = bytearray((rotten / name).read_bytes())
        data[len(data) // 2] ^= 0x01  # one flipped bit
        (rotten / name).write_bytes(bytes(data))
        proc = reach("train", rotten, "--out", tmp_path / f"R-{name}", "--iterations", "2", *SMALL, check=False)
        err = _one_line_error(proc)
        assert f"{rotten / name}: sha256" in err and "differs from" in err, err
        assert not (tmp_path / f"R-{name}").exists()


def test_a_diverging_loss_stops_training_and_keeps_the_last_good_checkpoint(model_dataset, tmp_path, monkeypatch):  # noqa: F811
    original = train_module.Stepper.iteration
    calls = {"n": 0}

    def poisoned(self, lr):
        losses = original(self, lr)
        calls["n"] += 1
        if calls["n"] == 7:  # the seventh update breaks a weight, as a too-large step would
            with torch.no_grad():
                next(self.generator.parameters()).fill_(float("nan"))
        return losses

    monkeypatch.setattr(train_module.Stepper, "iteration", poisoned)
    run = tmp_path / "RUN"
    config = resolve(overrides=dict(iterations=20, batch_size=8, eval_every=100, checkpoint_every=5, threads=1))
    with pytest.raises(
        train_module.TrainingDiverged, match=r"diverged at iteration 8: .*keeps iteration 5.*no model.pt"
    ):
        train_module.train(model_dataset, run, config)
    assert not (run / "model.pt").exists()
    kept = ckpt.load(run / "checkpoint.pt", ckpt.CHECKPOINT_FORMAT)  # loading checks every number is finite
    assert kept["iteration"] == 5
    assert ckpt.first_non_finite(kept) is None


# --- model files ----------------------------------------------------------------------------
def test_a_model_file_that_carries_code_is_refused_in_one_line(tmp_path, tiny_run):  # noqa: F811
    payload = torch.load(tiny_run / "model.pt", map_location="cpu", weights_only=True)
    payload["extra"] = _CarriesCode()
    torch.save(payload, tmp_path / "model.pt")
    proc = reach("sample", tmp_path / "model.pt", "--pick", PICK, "--place", PLACE, "--out", tmp_path / "s.npz",
                 check=False)
    err = _one_line_error(proc)
    assert "model.pt: model file refused: it carries code (" in err and "getcwd" in err, err
    assert not (tmp_path / "s.npz").exists()


class _CarriesCode:
    def __reduce__(self):  # unpickling would call os.getcwd: harmless, but code all the same
        return (os.getcwd, ())


def test_a_model_file_with_a_non_finite_number_is_refused(tmp_path, tiny_run):  # noqa: F811
    payload = torch.load(tiny_run / "model.pt", map_location="cpu", weights_only=True)
    name = next(iter(payload["generator"]))
    payload["generator"][name] = payload["generator"][name].clone().fill_(float("inf"))
    torch.save(payload, tmp_path / "model.pt")
    with pytest.raises(ReachError, match=f"model.pt: generator.{name}: holds a non-finite number"):
        load_model(tmp_path / "model.pt")
    with pytest.raises(ReachError, match="not written: generator.* holds a non-finite number"):
        ckpt.save(tmp_path / "again.pt", payload)
    assert not (tmp_path / "again.pt").exists()


def test_a_failed_write_is_one_line_and_keeps_the_previous_file(tmp_path):
    """A real write failure (the file-size limit) in a child process: torch's own streaming
    writer says "unexpected pos"; reach says which file and why, and the old file stays."""
    target = tmp_path / "checkpoint.pt"
    target.write_bytes(b"previous")
    code = ("import resource, signal, sys, torch\n"
            "from reach.model import checkpoint as ckpt\n"
            "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
            "resource.setrlimit(resource.RLIMIT_FSIZE, (1 << 16, 1 << 16))\n"
            "try:\n"
            "    ckpt.save(sys.argv[1], {'w': torch.zeros(1 << 16)})\n"
            "except Exception as exc:\n"
            "    print(type(exc).__name__, exc)\n")
    out = subprocess.run([sys.executable, "-c", code, str(target)], capture_output=True, text=True, timeout=120)
    assert out.stdout.strip() == f"ReachError {target}: cannot write (File too large)", out.stdout + out.stderr
    assert target.read_bytes() == b"previous"
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint.pt"]  # no temporary file left
    full = ckpt.write_error(target, OSError(28, "No space left on device"))
    assert (
        str(full)
        == f"{target}: no space left on the device holding {tmp_path}; the previous file, if any, is untouched"
    )


def test_export_refuses_non_finite_positions_in_one_line(tmp_path):
    positions = np.zeros((2, 16, 25, 3), np.float32)
    positions[1, 3, 11, 0] = np.nan
    goals = np.zeros((2, 3))
    for ext in ("mp4", "png", "npz"):
        with pytest.raises(ReachError) as info:
            export(tmp_path / f"s.{ext}", positions, goals, goals, 10.0)
        assert "sampled positions must be finite" in str(info.value) and "\n" not in str(info.value)
        assert not (tmp_path / f"s.{ext}").exists()


# --- the sample-goals file ------------------------------------------------------------------
def test_goal_files_name_the_body_frame_and_old_names_still_read(tmp_path):
    rows = "0.2,-0.2,-0.4,-0.2,0.4,-0.45\n0,0.1,-0.3,0.1,0.2,-0.4\n"
    expected = [[0.2, -0.2, -0.4, -0.2, 0.4, -0.45], [0, 0.1, -0.3, 0.1, 0.2, -0.4]]
    new = tmp_path / "new.csv"
    new.write_text("note,body_pick_x,body_pick_y,body_pick_z,body_place_x,body_place_y,body_place_z\n"
                   + "".join(f"n{i},{r}\n" for i, r in enumerate(rows.splitlines())))
    old = tmp_path / "old.csv"
    old.write_text("pick_x,pick_y,pick_z,place_x,place_y,place_z\n" + rows)
    np.testing.assert_array_equal(read_goals_csv(new).as_array(), expected)
    np.testing.assert_array_equal(read_goals_csv(old).as_array(), expected)
    protocol = tmp_path / "protocol.csv"  # capture/protocol.py's header: camera-space goals
    protocol.write_text("take,pick_x,pick_y,pick_z,place_x,place_y,place_z,hands\n1,0.2,-0.2,1.4,-0.2,0.4,1.5,right\n")
    with pytest.raises(ReachError, match="is a capture protocol .goals in camera space."):
        read_goals_csv(protocol)
    both = tmp_path / "both.csv"
    both.write_text("body_pick_x,body_pick_y,body_pick_z,body_place_x,body_place_y,body_place_z,pick_x\n"
                    "0,0,-0.4,0,0.3,-0.4,1\n")
    with pytest.raises(ReachError, match="holds both"):
        read_goals_csv(both)
