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


def reach(*args, input=None, check=True, timeout=300, env=None):
    cmd = [sys.executable, "-m", "reach.cli.main", *map(str, args)]
    full_env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
    proc = subprocess.run(cmd, input=input, capture_output=True, text=True, timeout=timeout, env=full_env)
    if check and proc.returncode != 0:
        raise AssertionError(f"reach {' '.join(map(str, args))} exited {proc.returncode}\n"
                             f"stdout: {proc.stdout[-2000:]}\nstderr: {proc.stderr[-4000:]}")
    return proc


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
