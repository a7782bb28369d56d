"""The package's floors, read from the source: every import between reach modules points down
(or stays in its own package), no package imports another of its own floor, core imports no
stage, and imports between reach modules sit at the top of files, except the few that would
pull torch into a command that never opens a model."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# Lowest first; packages on one floor may not import each other.
FLOORS = [["core"], ["capture"], ["markers"], ["label"], ["dataset"], ["viz"], ["model"],
          ["denoise", "studio", "demo"], ["bench"], ["cli"]]
FLOOR = {pkg: i for i, names in enumerate(FLOORS) for pkg in names}
SKIP = {".git", ".venv", "tests", "fixtures", "docs", "build", "__pycache__"}
# A reach import inside a function is allowed only with one of these reasons written beside it.
LAZY_REASONS = ("# torch:",)


def _modules():
    for path in sorted(REPO.rglob("*.py")):
        rel = path.relative_to(REPO)
        if set(rel.parts) & SKIP or any(p.endswith(".egg-info") for p in rel.parts):
            continue
        parts = list(rel.with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        yield ".".join(["reach", *parts]), path


def _package(module: str) -> str | None:
    """The floor package of a module: reach.model.evaluation.x -> model; reach.demo -> demo."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def _imports(path: Path):
    """(line, target module, at top level, the source line) of every reach import."""
    source = path.read_text(encoding="utf-8")
    lines = source.splitlines()
    tree = ast.parse(source)
    top = {id(node) for node in tree.body}
    type_checking = set()
    for node in tree.body:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            type_checking |= {id(n) for n in ast.walk(node)}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{path}:{node.lineno}: relative import"
            names = [node.module or ""]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        for name in names:
            if name == "reach" or name.startswith("reach."):
                yield (node.lineno, name, id(node) in top or id(node) in type_checking,
                       lines[node.lineno - 1])


MODULES = dict(_modules())


def test_the_tree_has_every_floor():
    packages = {_package(m) for m in MODULES} - {None}
    assert packages == set(FLOOR), packages ^ set(FLOOR)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_point_down(module):
    here = _package(module)
    if here is None:  # reach/__init__.py: the public face, which loads lazily from every floor
        return
    for line, target, at_top, text in _imports(MODULES[module]):
        there = _package(target)
        where = f"{MODULES[module].relative_to(REPO)}:{line}: {module} imports {target}"
        if there is None:
            assert target == "reach" and text.strip().startswith("from reach import __version__"), where
            continue
        assert FLOOR[there] <= FLOOR[here], f"{where}: an arrow back up"
        assert FLOOR[there] < FLOOR[here] or there == here, f"{where}: two packages of one floor"
        if here == "model" and not module.startswith("reach.model.evaluation"):
            assert not target.startswith("reach.model.evaluation"), f"{where}: model below its evaluation"
        assert at_top or any(reason in text for reason in LAZY_REASONS), \
            f"{where}: imports between reach modules sit at the top of the file"


def test_core_imports_no_stage():
    for module, path in MODULES.items():
        if _package(module) == "core":
            for line, target, _, _ in _imports(path):
                assert _package(target) == "core", f"{path}:{line}: core imports {target}"


def test_the_checker_sees_an_upward_import(tmp_path):
    # The check above must be able to fail: an import of a stage from core is caught.
    bad = tmp_path / "bad.py"
    bad.write_text("from reach.model.train import train\n")
    (line, target, at_top, _), = list(_imports(bad))
    assert (line, target, at_top) == (1, "reach.model.train", True)
    assert FLOOR[_package(target)] > FLOOR["core"]
