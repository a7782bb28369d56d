"""The label store under the second hostile review of issue 23 (docs/benchmarks/hostile-review-2.md):
a session copied as hard links (`cp -al`, `rsync --link-dest`) shares nothing after a change;
a column a person added to labels.csv in a spreadsheet is never dropped by a rewrite; a
labels.csv saved by a spreadsheet with a byte-order mark still reads; a rejection's reason must
hold something visible.

Each test failed on the tree the review started from (4298b8a)."""

import json
import os
import shutil
from pathlib import Path

import pytest
from cli_helpers import FIXTURES, reach

import reach.label.store as store_module
from reach.capture.session import Session
from reach.label.propose import label_session
from reach.label.store import LabelStore


@pytest.fixture(scope="module")
def labelled(tmp_path_factory):
    """fixtures/sim/lab1 labelled once by the automatic pass (each test copies it)."""
    root = Path(shutil.copytree(FIXTURES / "sim" / "lab1", tmp_path_factory.mktemp("review2") / "lab1"))
    label_session(Session.open(root), LabelStore(root))
    return root


@pytest.fixture
def lab(labelled, tmp_path):
    return Path(shutil.copytree(labelled, tmp_path / "lab1"))


def listed(session) -> dict[str, dict]:
    store_module._LOAD_CACHE.clear()  # as a new process would read it
    return {row["take"]: row for row in json.loads(reach("label", "list", session, "--json").stdout)}


def hard_link_copy(src: Path, dst: Path) -> None:
    """`cp -al src dst`: the folders new, every file a hard link to the original's."""
    for path in sorted(src.rglob("*")):
        target = dst / path.relative_to(src)
        if path.is_dir():
            target.mkdir(parents=True)
        else:
            target.parent.mkdir(parents=True, exist_ok=True)
            os.link(path, target)


def test_a_change_in_a_hard_linked_copy_of_a_session_stays_in_the_copy(lab, tmp_path):
    copy = tmp_path / "copy" / "lab1"
    hard_link_copy(lab, copy)
    log_before = (lab / "labels.log.jsonl").read_bytes()
    before = listed(lab)["0001"]

    reach("label", "set", copy, "0001", "--reject", "only in the copy", "--by", "reviewer")

    assert listed(copy)["0001"]["reason"] == "only in the copy"
    # The original session's log is its own: the copy's change is neither appended to it nor
    # replayed into the original's labels.
    assert (lab / "labels.log.jsonl").read_bytes() == log_before
    after = listed(lab)["0001"]
    assert after["status"] == before["status"] and after["reason"] == before["reason"]
    assert after["version"] == before["version"]
