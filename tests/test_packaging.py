"""The package installs whole without -e: a wheel built from the source holds every
subpackage and data file, and installed on its own (outside the source tree) each stage runs.

pyproject.toml lists the subpackages by hand (setuptools cannot discover them through the
`reach = "."` mapping), so a new subpackage, or a data folder, is easily left out of the
wheel while every test run from the source tree still passes. These tests see what a user
who installs the wheel gets.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
FIXTURES = REPO / "fixtures"
# What is the project's and never the package's: build outputs and caches, the folders at the
# top that are not subpackages, and the root's own files other than its modules.
_NOT_SOURCE = ("__pycache__", "*.pyc", "build", "*.egg-info", ".git", ".venv", ".pytest_cache")


def _package_files(repo: Path) -> set[str]:
    """Every file the installed package must hold, as its path in the wheel (reach/...): the
    root's modules, and everything under each folder of the tree that holds an __init__.py
    (so data files beside a subpackage's modules, in folders with or without __init__.py)."""
    expected = {f"reach/{p.name}" for p in repo.glob("*.py")}
    for init in repo.rglob("__init__.py"):
        folder = init.parent
        if folder == repo or any(part.startswith(".") or part in ("build", "tests") for part in
                                 folder.relative_to(repo).parts):
            continue
        for p in folder.rglob("*"):
            if p.is_file() and "__pycache__" not in p.parts and p.suffix != ".pyc":
                expected.add("reach/" + p.relative_to(repo).as_posix())
    return expected


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel, built from a copy of the source so that the build's own folders (build/,
    reach.egg-info) never land in the tree and two runs never share them."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(*_NOT_SOURCE))
    out = tmp / "dist"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "--no-index", "-q", "-w", str(out), str(src)],
                   check=True, capture_output=True, text=True, timeout=180,
                   env={**os.environ, "PIP_DISABLE_PIP_VERSION_CHECK": "1"})
    (built,) = out.glob("reach-*.whl")
    return built


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> Path:
    """The wheel installed alone into a fresh folder (its dependencies come from this venv)."""
    target = tmp_path_factory.mktemp("installed")
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "-q",
                    "--target", str(target), str(wheel)],
                   check=True, capture_output=True, text=True, timeout=180,
                   env={**os.environ, "PIP_DISABLE_PIP_VERSION_CHECK": "1"})
    return target


def _run(installed: Path, cwd: Path, *args, ok=(0,)) -> subprocess.CompletedProcess:
    """`python ARGS` seeing only the installed copy: PYTHONPATH is the install folder alone and
    the working folder is outside the source tree."""
    env = {**os.environ, "PYTHONPATH": str(installed), "PYTHONUNBUFFERED": "1"}
    proc = subprocess.run([sys.executable, *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode in ok, f"{args} exited {proc.returncode}\n{proc.stderr[-3000:]}"
    return proc


def test_wheel_holds_every_package_folder_and_file(wheel):
    names = {n for n in zipfile.ZipFile(wheel).namelist() if ".dist-info/" not in n}
    expected = _package_files(REPO)
    # The walk itself finds the subpackages named in the layout, so it cannot pass empty.
    for sub in ("capture", "dataset", "model", "cli", "bench"):
        assert f"reach/{sub}/__init__.py" in expected
    missing = sorted(expected - names)
    assert not missing, f"left out of the wheel (pyproject's packages / package-data): {missing}"
    assert not any(n.startswith(("reach/tests/", "reach/fixtures/")) for n in names)


def test_installed_package_runs_each_stage_outside_the_source(installed, tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    where = _run(installed, work, "-c", "import reach, reach.cli.main; print(reach.__file__)")
    assert Path(where.stdout.strip()).resolve().is_relative_to(installed.resolve())
    assert not Path(where.stdout.strip()).resolve().is_relative_to(REPO)

    # Every module imports from the installed copy (none reaches back into the source tree).
    code = ("import importlib, pkgutil, reach\n"
            "mods = [importlib.import_module(m.name) for m in pkgutil.walk_packages(reach.__path__, 'reach.')]\n"
            "print('\\n'.join(m.__file__ for m in mods))")
    files = _run(installed, work, "-c", code).stdout.split()
    assert len(files) > 40
    assert all(Path(f).resolve().is_relative_to(installed.resolve()) for f in files)

    # The console script pip wrote, and the help of the commands of each stage.
    help_text = _run(installed, work, installed / "bin" / "reach", "--help").stdout
    for command in ("capture", "label", "build-dataset", "train", "evaluate", "bench", "demo", "studio"):
        assert command in help_text
    for command in ("capture", "train", "bench"):
        assert "Usage:" in _run(installed, work, "-m", "reach.cli.main", command, "--help").stdout

    # Capture: the fixture session read back as recorded.
    info = json.loads(_run(installed, work, "-m", "reach.cli.main", "info",
                           FIXTURES / "sim" / "lab1", "--json").stdout)
    assert info == json.loads((FIXTURES / "sim" / "lab1.info.json").read_text())

    # Labels and the dataset, on a copy of the fixture session.
    session = work / "S"
    shutil.copytree(FIXTURES / "sim" / "lab1", session)
    _run(installed, work, "-m", "reach.cli.main", "label", "auto", session)
    labels = json.loads(_run(installed, work, "-m", "reach.cli.main", "label", "list", session,
                             "--json").stdout)
    assert len(labels) == len(info["takes"])
    built = json.loads(_run(installed, work, "-m", "reach.cli.main", "build-dataset", session,
                            "--out", work / "D", "--json", ok=(0, 3)).stdout)
    assert built and (work / "D" / "manifest.json").is_file()


def test_installed_studio_serves_its_page_and_vendored_files(installed, tmp_path):
    """The studio's static files are package data: the installed copy serves them."""
    session = tmp_path / "S"
    shutil.copytree(FIXTURES / "sim" / "lab1", session)
    code = (
        "import sys\n"
        "from pathlib import Path\n"
        "from starlette.testclient import TestClient\n"
        "from reach.studio.app import static_root\n"
        "from reach.studio.server import build\n"
        "app, token, _ = build([sys.argv[1]], by='t', token='tok')\n"
        "c = TestClient(app, base_url='http://127.0.0.1')\n"
        "page = c.get('/?token=tok')\n"
        "three = c.get('/static/vendor/three/three.module.js')\n"
        "licence = c.get('/static/vendor/three/LICENSE')\n"
        "takes = c.get('/api/takes', headers={'Authorization': 'Bearer tok'}).json()['takes']\n"
        "print(static_root(), page.status_code, three.status_code, licence.status_code, len(takes))\n"
        "assert 'reach studio' in page.text and 'MIT' in licence.text\n"
    )
    root, *codes = _run(installed, tmp_path, "-c", code, session).stdout.split()
    assert Path(root).resolve().is_relative_to(installed.resolve())
    assert codes == ["200", "200", "200", "7"]
