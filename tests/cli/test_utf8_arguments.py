"""A session or dataset path (or any argument) that is not valid UTF-8 is a one-line error
before any work (issue 23 weak spot): reach writes paths and text into UTF-8 files, and such
a name used to fail only after the work (build-dataset: UnicodeEncodeError once every take
was built)."""

import os
import shutil
import subprocess
import sys

import pytest
from cli_helpers import FIXTURES

NOT_UTF8 = os.fsdecode(b"S\xff")  # what Python makes of a Latin-1 folder name


def run(*args, cwd):
    return subprocess.run([sys.executable, "-m", "reach.cli.main", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=120, errors="replace")


@pytest.mark.parametrize("args", [["build-dataset", NOT_UTF8, "--out", "D"],
                                  ["build-dataset", "lab1", "--out", NOT_UTF8],
                                  ["info", NOT_UTF8],
                                  ["label", "auto", NOT_UTF8],
                                  ["studio", NOT_UTF8, "--no-browser"]])
def test_a_path_that_is_not_utf8_is_refused_before_any_work(tmp_path, args):
    shutil.copytree(FIXTURES / "sim" / "lab1", tmp_path / "lab1")
    shutil.copytree(FIXTURES / "sim" / "lab1", tmp_path / NOT_UTF8)
    before = sorted(os.listdir(tmp_path))
    labels = sorted(os.listdir(tmp_path / NOT_UTF8))
    proc = run(*args, cwd=tmp_path)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "not valid UTF-8" in lines[0] and "S\\xff" in lines[0], proc.stderr
    assert proc.stdout == ""
    assert sorted(os.listdir(tmp_path)) == before and sorted(os.listdir(tmp_path / NOT_UTF8)) == labels


def test_the_option_is_named():
    from reach.cli.main import not_utf8_argument
    assert not_utf8_argument(["label", "set", "S", "1", "--note", os.fsdecode(b"x\xffy")]).startswith(
        '--note "x\\xffy" is not valid UTF-8')
    assert not_utf8_argument(["info", "S", "--json"]) is None
