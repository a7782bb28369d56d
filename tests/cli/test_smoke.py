"""One smoke test per command through the real `reach` executable, in a process of its own, as
a user runs it (the rest of the suite calls the same entry point in process). Commands whose
own tests already run the executable: demo (tests/test_demo.py), bench
(tests/bench/test_bench.py), evaluate and ablate (tests/model/evaluation/test_evaluate.py),
studio (tests/studio/), export-video (tests/label/test_markers_colour.py)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import FIXTURES

from reach.cli.main import COMMANDS

BIN = Path(sys.executable).with_name("reach")


def run(*args, ok=(0,)) -> subprocess.CompletedProcess:
    """`reach ARGS` through the console script pip installed (python -m where there is none)."""
    cmd = [str(BIN)] if BIN.exists() else [sys.executable, "-m", "reach.cli.main"]
    proc = subprocess.run([*cmd, *map(str, args)], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "PYTHONUNBUFFERED": "1"}, stdin=subprocess.DEVNULL)
    assert proc.returncode in ok, f"reach {' '.join(map(str, args))}: {proc.returncode}\n{proc.stderr[-3000:]}"
    return proc


@pytest.fixture
def session(tmp_path):
    path = tmp_path / "lab1"
    shutil.copytree(FIXTURES / "sim" / "lab1", path)
    return path


def test_every_command_has_a_smoke_test():
    here = Path(__file__).read_text()
    elsewhere = {"demo", "bench", "evaluate", "ablate", "studio", "export-video"}
    for name in COMMANDS:
        assert name in elsewhere or f'run("{name}"' in here, name


def test_help_lists_every_command():
    out = run("--help").stdout
    assert all(name in out for name in COMMANDS)


def test_protocol(tmp_path):
    run("protocol", "make", tmp_path / "p.csv", "--takes", 4, "--seed", 1)
    rows = (tmp_path / "p.csv").read_text().splitlines()
    assert len(rows) == 5 and rows[0].startswith("take")


def test_capture_and_info(tmp_path):
    run("capture", tmp_path / "S", "--source", "sim", "--takes", 2, "--seed", 3, "--yes", "--speed", "max")
    info = json.loads(run("info", tmp_path / "S", "--json").stdout)
    assert [t["status"] for t in info["takes"]] == ["complete", "complete"]


def test_import(tmp_path):
    run("import", tmp_path / "S", FIXTURES / "kinectreader" / "synthetic_reach.csv", "--format", "kinectreader")
    (take,) = json.loads(run("info", tmp_path / "S", "--json").stdout)["takes"]
    assert take["frames"] > 10 and take["source"] == "import:kinectreader"


def test_strip_colour(session):
    proc = run("strip-colour", session, "--yes", "--json")
    assert json.loads(proc.stdout)["removed"] == []


def test_label(session):
    run("label", "auto", session)
    labels = json.loads(run("label", "list", session, "--json").stdout)
    assert len(labels) >= 6 and all("status" in row for row in labels)


def test_markers(tmp_path):
    run("markers", "sheet", "--out", tmp_path / "sheet.png", "--dpi", 72)
    assert (tmp_path / "sheet.png").read_bytes()[:4] == b"\x89PNG"


def test_build_dataset_train_and_sample(session, tmp_path):
    run("label", "auto", session)
    run("build-dataset", session, "--out", tmp_path / "D", ok=(0, 3))
    assert (tmp_path / "D" / "manifest.json").is_file()
    run("train", tmp_path / "D", "--out", tmp_path / "RUN", "--iterations", 2, "--batch-size", 4,
        "--eval-every", 2, "--threads", 1)
    assert (tmp_path / "RUN" / "model.pt").is_file()
    out = tmp_path / "s.npz"
    run("sample", tmp_path / "RUN", "--pick", "0.3,-0.5,-0.4", "--place", "-0.3,-0.4,-0.5", "--n", 2,
        "--out", out)
    assert np.load(out)["positions"].shape[:1] == (2,)


def test_denoise(session, tmp_path):
    run("label", "auto", session)
    # A filter method: the run folder is read only by --method model.
    proc = run("denoise", tmp_path / "no-run", session, "--method", "savgol", "--out", tmp_path / "S2",
               "--json", ok=(0, 3))
    assert json.loads(proc.stdout)["written"]
