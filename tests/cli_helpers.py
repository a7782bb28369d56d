"""Run the real `reach` command line in a subprocess, as a user would."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
FIXTURES = REPO / "fixtures"


def reach(*args, input=None, check=True, timeout=300, env=None, subprocess_run=False):
    """Run `reach ARGS` as a user would and return a CompletedProcess (returncode, stdout, stderr).

    The command runs in this process through the same entry point the executable calls
    (`reach.cli.main.main`), with its own stdin, stdout, stderr and environment, which saves the
    second or two of imports a new interpreter pays per call. `subprocess_run=True` (or
    REACH_TEST_SUBPROCESS=1 for the whole suite) runs the real executable instead: the smoke
    tests of each command do, and so does anything that needs a process of its own."""
    if subprocess_run or env is not None or os.environ.get("REACH_TEST_SUBPROCESS") == "1":
        return _reach_subprocess(*args, input=input, check=check, timeout=timeout, env=env)
    proc = _reach_in_process(*map(str, args), input=input)
    if check and proc.returncode != 0:
        raise AssertionError(f"reach {' '.join(map(str, args))} exited {proc.returncode}\n"
                             f"stdout: {proc.stdout[-2000:]}\nstderr: {proc.stderr[-4000:]}")
    return proc


def _reach_subprocess(*args, input=None, check=True, timeout=300, env=None):
    cmd = [sys.executable, "-m", "reach.cli.main", *map(str, args)]
    full_env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
    proc = subprocess.run(cmd, input=input, capture_output=True, text=True, timeout=timeout, env=full_env)
    if check and proc.returncode != 0:
        raise AssertionError(f"reach {' '.join(map(str, args))} exited {proc.returncode}\n"
                             f"stdout: {proc.stdout[-2000:]}\nstderr: {proc.stderr[-4000:]}")
    return proc


def _reach_in_process(*args: str, input=None) -> subprocess.CompletedProcess:
    from click.testing import CliRunner

    from reach.cli.main import main

    environ = dict(os.environ)
    torch = sys.modules.get("torch")
    threads = torch.get_num_threads() if torch is not None else None
    code = 0
    runner = CliRunner()
    try:
        with runner.isolation(input=input) as (out, err, _):
            try:
                main(list(args))
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
            finally:
                sys.stdout.flush()
                sys.stderr.flush()
            stdout = out.getvalue().decode("utf-8", "replace")
            stderr = err.getvalue().decode("utf-8", "replace")
    finally:
        os.environ.clear()
        os.environ.update(environ)
        torch = sys.modules.get("torch")
        if torch is not None:
            torch.set_num_threads(threads or torch.get_num_threads())
    return subprocess.CompletedProcess(["reach", *args], code, stdout, stderr)


def reach_json(*args, **kw):
    proc = reach(*args, **kw)
    return json.loads(proc.stdout)


def popen_reach(*args, **kw):
    cmd = [sys.executable, "-m", "reach.cli.main", *map(str, args)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"}, **kw)


def labelled_fixture_copy(folder):
    """A copy of fixtures/sim/lab1 at folder/lab1, labelled by `reach label auto`."""
    import shutil

    session = Path(folder) / "lab1"
    shutil.copytree(FIXTURES / "sim" / "lab1", session)
    reach("label", "auto", session)
    return session


def label_files(root):
    """A session's label files' bytes (None where absent): what a refused change must leave alone."""
    return {name: (root / name).read_bytes() if (root / name).exists() else None
            for name in ("labels.csv", "labels.log.jsonl", "labels.json")}
