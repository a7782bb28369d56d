"""Training: the command's files, Ctrl-C and resume, every ablation, and torchrun (DDP) on CPU."""

from __future__ import annotations

import json
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
import torch
from cli_helpers import reach

from reach.core.errors import InputFormatError, ReachError
from reach.core.skeleton import bone_lengths
from reach.model.config import resolve
from reach.model.generate import load_model
from reach.model.train import train

# One thread: these batches are tiny, and on a shared machine two spinning OpenMP threads per
# process slow everyone down many times over.
SMALL = ["--batch-size", "8", "--eval-every", "10", "--threads", "1"]


def _generator_weights(path):
    payload = torch.load(path, map_location="cpu", weights_only=True)
    return {k: v for k, v in payload["generator"].items()}


def test_train_50_iterations_leaves_model_metrics_and_checkpoint(model_dataset, tmp_path):  # noqa: F811
    run = tmp_path / "RUN"
    proc = reach("train", model_dataset, "--out", run, "--iterations", "50", *SMALL, "--json")
    summary = json.loads(proc.stdout)
    assert summary["iteration"] == 50 and not summary["interrupted"]
    # Progress in a log (stderr is a pipe here): plain lines with rate and time left, and the metrics lines.
    assert "training: 100% 50/50 it, " in proc.stderr and " left" in proc.stderr, proc.stderr
    assert proc.stderr.count("goal error pick") == 5
    for name in ("model.pt", "checkpoint.pt", "metrics.jsonl", "config.json"):
        assert (run / name).exists(), name
    model = torch.load(run / "model.pt", map_location="cpu", weights_only=True)
    assert model["format"] == "reach-model" and model["frames"] == 32 and len(model["skeleton"]["joint_names"]) == 25
    for key in ("bone_lengths", "reference_rotations", "goal_min", "goal_max", "fps", "normalisation", "config"):
        assert key in model
    ckpt = torch.load(run / "checkpoint.pt", map_location="cpu", weights_only=True)
    assert ckpt["iteration"] == 50 and {"opt_g", "opt_d", "rng", "critic", "generator"} <= set(ckpt)
    lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert [m["iteration"] for m in lines] == [10, 20, 30, 40, 50]
    for key in ("loss_d", "loss_g", "critic_val", "critic_train", "goal_error_pick_cm", "goal_success_both",
                "goal_loss_m", "moment_loss", "jerk_loss", "foot_loss"):  # the fast preset's extra terms are logged
        assert all(np.isfinite(m[key]) for m in lines), key
    config = json.loads((run / "config.json").read_text())
    assert config["iterations"] == 50 and config["batch_size"] == 8 and config["preset"] == "fast"
    # A second run into the same folder is refused rather than overwriting it.
    proc = reach("train", model_dataset, "--out", run, "--iterations", "5", check=False)
    assert proc.returncode == 1 and "already holds a run" in proc.stderr


def test_ctrl_c_or_kill_then_resume_equals_an_uninterrupted_run(model_dataset, tmp_path):  # noqa: F811
    args = [
        "--iterations",
        "40",
        "--batch-size",
        "8",
        "--eval-every",
        "2",
        "--checkpoint-every",
        "1000",
        "--threads",
        "1",
    ]
    whole = tmp_path / "whole"
    reach("train", model_dataset, "--out", whole, *args)

    cut = tmp_path / "cut"
    cmd = [sys.executable, "-m", "reach.cli.main", "train", str(model_dataset), "--out", str(cut), *args]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    deadline = time.monotonic() + 120
    metrics = cut / "metrics.jsonl"
    while time.monotonic() < deadline and proc.poll() is None:
        if metrics.exists() and metrics.read_text().count("\n") >= 2:  # part-way: iteration 4 done
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert not (cut / "model.pt").exists()
    stopped = torch.load(cut / "checkpoint.pt", map_location="cpu", weights_only=True)["iteration"]
    assert 4 <= stopped < 40
    assert "interrupted" in err and "--resume" in err

    reach("train", model_dataset, "--out", cut, "--resume")
    a, b = _generator_weights(whole / "model.pt"), _generator_weights(cut / "model.pt")
    assert a.keys() == b.keys()
    worst = max(float((a[k].double() - b[k].double()).abs().max()) for k in a)
    assert worst <= 1e-5, worst
    iterations = [json.loads(x)["iteration"] for x in (cut / "metrics.jsonl").read_text().splitlines()]
    assert iterations == list(range(2, 41, 2))  # no line lost or repeated across the cut

    # kill -9 between checkpoints: the resumed run redoes the lost steps and still ends equal.
    killed = tmp_path / "killed"
    cmd = [sys.executable, "-m", "reach.cli.main", "train", str(model_dataset), "--out", str(killed), *args,
           "--checkpoint-every", "5"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        lines = (killed / "metrics.jsonl").read_text().count("\n") if (killed / "metrics.jsonl").exists() else 0
        if (killed / "checkpoint.pt").exists() and lines >= 6:  # iteration 12 done, checkpoint at 10
            break
        time.sleep(0.02)
    proc.kill()
    proc.wait(timeout=60)
    assert not (killed / "model.pt").exists()
    reach("train", model_dataset, "--out", killed, "--resume")
    c = _generator_weights(killed / "model.pt")
    assert max(float((a[k].double() - c[k].double()).abs().max()) for k in a) <= 1e-5
    iterations = [json.loads(x)["iteration"] for x in (killed / "metrics.jsonl").read_text().splitlines()]
    assert iterations == list(range(2, 41, 2))


def test_config_file_is_applied_and_command_line_options_win(model_dataset, tmp_path):  # noqa: F811
    (tmp_path / "t.toml").write_text("batch_size = 4\nlr = 0.002\nn_critic = 3\n")
    run = tmp_path / "RUN"
    reach("train", model_dataset, "--out", run, "--config", tmp_path / "t.toml", "--iterations", "2",
          "--lr", "0.0007", "--eval-every", "2", "--threads", "1")
    saved = json.loads((run / "config.json").read_text())
    assert (saved["batch_size"], saved["n_critic"], saved["lr"], saved["iterations"]) == (4, 3, 0.0007, 2)
    (tmp_path / "bad.toml").write_text("batch_sise = 4\n")
    proc = reach("train", model_dataset, "--out", tmp_path / "bad", "--config", tmp_path / "bad.toml", check=False)
    assert proc.returncode == 1 and "bad.toml: batch_sise: unknown setting" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / "bad").exists()


class _Recorded:
    """A reach.core.progress.Progress that keeps every call."""

    def __init__(self):
        self.calls = []

    def start(self, total, label, unit=""):
        self.calls.append(("start", total, label, unit))

    def advance(self, n=1, note=None):
        self.calls.append(("advance", n, note))

    def done(self):
        self.calls.append(("done",))


def test_training_reports_steps_to_the_progress_and_lines_to_the_logger(model_dataset, tmp_path, caplog):  # noqa: F811
    caplog.set_level(logging.INFO, logger="reach")
    progress = _Recorded()
    run = tmp_path / "RUN"
    train(model_dataset, run, resolve(overrides=dict(iterations=4, batch_size=8, eval_every=2, threads=1)),
          progress=progress)
    calls = progress.calls
    assert calls[0] == ("start", 4, "training", "it") and calls[-1] == ("done",)
    steps = calls[1:-1]
    assert [c[:2] for c in steps] == [("advance", 1)] * 4
    assert all(c[2].startswith("D ") and " G " in c[2] for c in steps)  # each step's losses as its note
    # One line per evaluation, with the figures metrics.jsonl holds.
    records = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    lines = [r.getMessage() for r in caplog.records if r.name == "reach.model.train"]
    assert len(lines) == len(records) == 2
    for line, m in zip(lines, records, strict=True):
        assert line.startswith(f"it {m['iteration']}  D {m['loss_d']:+.3f}  G {m['loss_g']:+.3f}")
        assert f"goal error pick {m['goal_error_pick_cm']:.1f} cm, place {m['goal_error_place_cm']:.1f} cm" in line
    # Resumed after the end: no steps to count, and the logger says the model was rewritten.
    caplog.clear()
    progress = _Recorded()
    train(model_dataset, run, resume=True, progress=progress)
    assert progress.calls == [("done",)]
    assert [r.getMessage() for r in caplog.records] == [
        "the run had already finished 4 iterations; model.pt rewritten"]


def test_a_dataset_without_output_hashes_is_trained_on_with_a_logged_warning(model_dataset, tmp_path,  # noqa: F811
                                                                          caplog):
    old = tmp_path / "OLD"
    shutil.copytree(model_dataset, old)
    manifest = json.loads((old / "manifest.json").read_text())
    del manifest["outputs"]
    manifest["schema_version"] = 1  # written before the outputs were listed
    (old / "manifest.json").write_text(json.dumps(manifest))
    caplog.set_level(logging.INFO, logger="reach")
    train(old, tmp_path / "RUN", resolve(overrides=dict(iterations=1, batch_size=8, eval_every=1, threads=1)))
    (warning,) = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert warning.name == "reach.model.dataset_check"
    assert warning.getMessage() == (f"{old / 'manifest.json'} lists no output hashes (an older or hand-made "
                                    "dataset); takes.parquet is read unverified")


def test_resume_needs_a_checkpoint(model_dataset, tmp_path):  # noqa: F811
    with pytest.raises(InputFormatError, match="checkpoint.pt: no such file"):
        train(model_dataset, tmp_path / "none", resume=True)


@pytest.mark.parametrize("ablation", ["none", "no-coord", "absolute-root", "absolute-positions"])
def test_every_ablation_trains_and_samples(model_dataset, tmp_path, ablation):  # noqa: F811
    run = tmp_path / ablation
    result = train(model_dataset, run, resolve(overrides=dict(ablation=ablation, iterations=3, batch_size=8,
                                                              eval_every=3, threads=1)))
    assert result.iteration == 3 and result.last_metrics["iteration"] == 3
    m = load_model(run / "model.pt")
    motions = m.sample([0.2, -0.2, -0.4], [-0.2, 0.4, -0.4], n=4, seed=1)
    assert motions.shape == (4, 32, 25, 3) and np.isfinite(motions).all()
    lengths_error = np.abs(bone_lengths(motions) - m.bone_lengths).max()
    if ablation == "absolute-positions":
        assert lengths_error > 1e-3  # bone lengths are free in this ablation
    else:
        assert lengths_error < 1e-4


def test_paper_preset_trains(model_dataset, tmp_path):  # noqa: F811
    result = train(model_dataset, tmp_path / "paper", resolve(overrides=dict(preset="paper", iterations=2,
                                                                             batch_size=8, eval_every=2, threads=1)))
    for key in ("goal_loss_m", "moment_loss", "jerk_loss", "foot_loss"):  # the paper's loss alone
        assert key not in result.last_metrics, key
    assert json.loads((tmp_path / "paper" / "config.json").read_text())["n_critic"] == 5


def test_torchrun_two_processes_agree_on_weights(model_dataset, tmp_path):  # noqa: F811
    run = tmp_path / "ddp"
    with socket.socket() as sock:  # a free port for the rendezvous
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_addr", "127.0.0.1",
           "--master_port", str(port),
           "-m", "reach.cli.main", "train", str(model_dataset), "--out", str(run), "--iterations", "4",
           "--batch-size", "8", "--eval-every", "4", "--device", "cpu", "--json"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=240,
                          env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout)
    digests = summary["metrics"]["weights_sha256_by_rank"]
    assert len(digests) == 2 and digests[0] == digests[1]
    assert json.loads((run / "config.json").read_text())["world_size"] == 2
    assert load_model(run).sample([0, 0, -0.4], [0, 0.3, -0.4], n=2).shape == (2, 32, 25, 3)


def test_cuda_request_without_cuda_is_a_one_line_error(model_dataset, tmp_path):  # noqa: F811
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    with pytest.raises(ReachError, match="no CUDA device"):
        train(model_dataset, tmp_path / "gpu", resolve(overrides=dict(device="cuda", iterations=1, threads=1)))
