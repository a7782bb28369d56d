"""reach denoise under hostile input (issue 23): an --out that is another session, refused runs
that must leave no --out folder, filter settings that make a singular filter."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from cli_helpers import FIXTURES, reach
from test_denoise import digest

from reach.denoise import filters
from reach.denoise.api import denoise


@pytest.fixture
def session(tmp_path, labelled):
    s = tmp_path / "lab1"
    shutil.copytree(labelled, s)
    return s


def test_out_holding_another_recorded_session_is_refused_and_left_alone(session, tmp_path, tiny_run):
    other = tmp_path / "other"
    shutil.copytree(FIXTURES / "sim" / "lab1", other)
    info = json.loads((other / "session.json").read_text())
    info["subject"] = "someone else"
    (other / "session.json").write_text(json.dumps(info))
    for p in (other / "takes").glob("000[2-7].*"):
        p.unlink()
    before = digest(other)
    proc = reach("denoise", tiny_run, session, "--out", other, "--method", "holt", check=False)
    assert proc.returncode == 1
    assert len(proc.stderr.strip().splitlines()) == 1 and "--out" in proc.stderr, proc.stderr
    assert digest(other) == before
    assert "denoised_from" not in json.loads((other / "session.json").read_text())


def test_out_from_a_denoise_of_another_source_is_refused(session, tmp_path, tiny_run):
    out = tmp_path / "clean"
    assert denoise(tiny_run, session, out=out, takes=["0001"], method="holt").written == ["0001"]
    second = tmp_path / "second"
    shutil.copytree(session, second)
    before = digest(out)
    proc = reach("denoise", tiny_run, second, "0002", "--out", out, "--method", "holt", check=False)
    assert proc.returncode == 1 and "--out" in proc.stderr, proc.stderr
    assert digest(out) == before
    # The same source again is fine: the earlier denoise's session takes the other takes.
    assert denoise(tiny_run, session, out=out, takes=["0002"], method="holt").written == ["0002"]


def test_out_folder_holding_other_files_is_refused(session, tmp_path, tiny_run):
    out = tmp_path / "notes"
    out.mkdir()
    (out / "mine.txt").write_text("keep")
    proc = reach("denoise", tiny_run, session, "--out", out, "--method", "holt", check=False)
    assert proc.returncode == 1 and sorted(p.name for p in out.iterdir()) == ["mine.txt"]


@pytest.mark.parametrize("args", [["--method", "savgol", "--param", "window=4"],
                                  ["--method", "butterworth", "--param", "cutoff_hz=99"],
                                  ["0042", "--method", "holt"],
                                  ["--param", "alpha=1"]])
def test_refused_runs_leave_no_out_folder(session, tmp_path, tiny_run, args):
    out = tmp_path / "never"
    proc = reach("denoise", tiny_run, session, "--out", out, *args, check=False)
    assert proc.returncode != 0
    assert not out.exists()


@pytest.mark.parametrize("args, parameter", [
    (["--method", "butterworth", "--param", "cutoff_hz=1e-300"], "cutoff_hz"),
    (["--method", "butterworth", "--param", "cutoff_hz=1e-12"], "cutoff_hz"),
    (["--method", "butterworth", "--param", "order=1000"], "order"),
    (["--method", "butterworth", "--param", "order=60"], "order"),
    (["--method", "savgol", "--param", "window=199", "--param", "polyorder=198"], "polyorder"),
    (["--method", "savgol", "--param", "window=999999999"], "window"),
])
def test_a_singular_filter_setting_is_a_one_line_error_naming_the_parameter(session, tmp_path, tiny_run, args,
                                                                             parameter):
    out = tmp_path / "o"
    proc = reach("denoise", tiny_run, session, "--out", out, *args, check=False)
    assert proc.returncode == 1, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and parameter in lines[0] and "Traceback" not in proc.stderr, proc.stderr
    assert not out.exists()


def test_filter_settings_near_the_limits_still_filter(session, tmp_path, tiny_run):
    t = np.arange(120) / 30.0
    x = np.random.default_rng(0).normal(size=(120, 25, 3))
    valid = np.ones((120, 25), bool)
    for method, params in (("butterworth", {"order": 8, "cutoff_hz": 0.5}), ("butterworth", {"cutoff_hz": 0.05}),
                           ("butterworth", {"cutoff_hz": 14.9}), ("savgol", {"window": 9, "polyorder": 8}),
                           ("savgol", {"window": 301, "polyorder": 3})):
        out = filters.apply(method, x, valid, t, filters.make_params(method, params))
        assert np.isfinite(out).all(), (method, params)
