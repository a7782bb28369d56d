"""Labels changed by several people at once: real `reach label set` processes on different
takes of one session, threads of one process through the store, and compare-and-set."""

import csv
import shutil
import threading
from pathlib import Path

import pytest
from cli_helpers import FIXTURES, popen_reach, reach

from reach.capture.takefile import sidecar_path
from reach.label.store import Label, LabelStore, StaleLabel, with_changes


@pytest.fixture
def lab(tmp_path):
    """A copy of lab1 with an eighth take (a copy of 0001), so eight people can each take one."""
    root = Path(shutil.copytree(FIXTURES / "sim" / "lab1", tmp_path / "lab1"))
    takes = root / "takes"
    shutil.copy(takes / "0001.arrows", takes / "0008.arrows")
    shutil.copy(sidecar_path(takes / "0001.arrows"), sidecar_path(takes / "0008.arrows"))
    return root


def csv_rows(root):
    with open(root / "labels.csv", newline="") as f:
        return {r["take"]: r for r in csv.DictReader(f)}


def test_eight_processes_rejecting_different_takes_all_keep_their_change(lab):
    procs = [popen_reach("label", "set", lab, str(t), "--reject", f"reason {t}", "--by", f"P{t}")
             for t in range(1, 9)]
    results = [(p.wait(timeout=120), p.stderr.read()) for p in procs]
    for p in procs:
        p.stdout.close()
        p.stderr.close()
    assert [rc for rc, _ in results] == [0] * 8, results
    rows = csv_rows(lab)
    assert sorted(rows) == [f"{t:04d}" for t in range(1, 9)]
    for t in range(1, 9):
        row = rows[f"{t:04d}"]
        assert (row["status"], row["reason"], row["labelled_by"], row["version"]) == \
            ("rejected", f"reason {t}", f"P{t}", "1")
    history = LabelStore(lab).history()
    assert sorted(r["take"] for r in history) == [f"{t:04d}" for t in range(1, 9)]


def test_threads_counting_through_compare_and_set_lose_nothing(lab):
    """Eight threads each add five notes to one take (re-reading and retrying when refused as
    stale) and five to a take of their own: every note and every version is there."""
    store = LabelStore(lab)
    errors, refused = [], []

    def work(n):
        try:
            own = f"{n + 2:04d}"
            for i in range(5):
                while True:
                    current = store.get("0001")
                    note = "; ".join(x for x in (current.notes, f"t{n}.{i}") if x)
                    try:
                        store.apply([with_changes(current, notes=note)], "set", f"t{n}",
                                    expected_version=current.version)
                        break
                    except StaleLabel as exc:
                        assert exc.current.version > current.version
                        refused.append(n)
                store.apply([Label(own, "rejected", reason=f"thread {n} step {i}")], "set")
        except Exception as exc:  # reported below: an assertion in a thread would be lost
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(n,)) for n in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert not errors
    labels = LabelStore(lab).load()
    notes = labels["0001"].notes.split("; ")
    assert sorted(notes) == sorted(f"t{n}.{i}" for n in range(8) for i in range(5))
    assert labels["0001"].version == 40
    for n in range(8):
        own = labels[f"{n + 2:04d}"]
        assert own.reason == f"thread {n} step 4" and own.version == 5
    assert len(LabelStore(lab).history()) == 80


def test_stale_compare_and_set_is_refused_with_the_current_label(lab):
    store = LabelStore(lab)
    first = store.apply([Label("0003", "auto", 10, 40, hands="left")], "auto", "auto")[0]
    assert first.version == 1
    second = store.apply([with_changes(first, status="rejected", reason="hand hidden")], "set",
                         "P-01", expected_version=1)[0]
    before = ((lab / "labels.csv").read_bytes(), (lab / "labels.log.jsonl").read_bytes())
    with pytest.raises(StaleLabel) as info:
        store.apply([with_changes(first, status="confirmed")], "set", "P-02", expected_version=1)
    assert info.value.current == second and info.value.current.version == 2
    assert "version 2, not 1" in str(info.value)
    # Refused, not merged: nothing written.
    assert ((lab / "labels.csv").read_bytes(), (lab / "labels.log.jsonl").read_bytes()) == before

    proc = reach("label", "set", lab, "3", "--note", "late", "--expect-version", "1", check=False)
    assert proc.returncode == 1
    assert proc.stderr.strip().count("\n") == 0 and "version 2, not 1" in proc.stderr
    assert ((lab / "labels.csv").read_bytes(), (lab / "labels.log.jsonl").read_bytes()) == before
    reach("label", "set", lab, "3", "--note", "in time", "--expect-version", "2")
    assert LabelStore(lab).get("3").notes == "in time" and LabelStore(lab).get("3").version == 3


def test_old_labels_file_without_versions_reads_as_version_zero(lab):
    (lab / "labels.csv").write_text("take,status,pick_frame,place_frame,reason\n"
                                    "0002,rejected,,,too fast\n")
    store = LabelStore(lab)
    assert store.get("2") == Label("0002", "rejected", reason="too fast", version=0)
    stored = store.apply([Label("0002", "rejected", reason="too fast; redone")], "set",
                         expected_version=0)
    assert stored[0].version == 1 and csv_rows(lab)["0002"]["version"] == "1"
