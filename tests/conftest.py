"""Shared fixtures. Test modules live in folders that mirror the packages; the helpers here
(cli_helpers, model_fixtures) sit in tests/, which pytest puts on sys.path for this file."""

import shutil
from pathlib import Path

import pytest
from model_fixtures import model_dataset, tiny_run  # noqa: F401  (pytest fixtures, shared by every folder)


@pytest.fixture(scope="session")
def labelled(tmp_path_factory):
    """fixtures/sim/lab1 labelled once by the automatic pass (take 0007, cut by a crash, gets
    no label). Read-only: each test copies it (`lab`, or its folder's own copy)."""
    from cli_helpers import FIXTURES

    from reach.capture.session import Session
    from reach.label.propose import label_session
    from reach.label.store import LabelStore

    root = Path(shutil.copytree(FIXTURES / "sim" / "lab1", tmp_path_factory.mktemp("labelled") / "lab1"))
    label_session(Session.open(root), LabelStore(root))
    return root


@pytest.fixture
def lab(labelled, tmp_path):
    """A copy of `labelled` this test may change."""
    return Path(shutil.copytree(labelled, tmp_path / "lab1"))
