"""The label store under the second hostile review of issue 23 (docs/benchmarks/hostile-review-2.md):
a session copied as hard links (`cp -al`, `rsync --link-dest`) shares nothing after a change;
a column a person added to labels.csv in a spreadsheet is never dropped by a rewrite; a
labels.csv saved by a spreadsheet with a byte-order mark still reads; a rejection's reason must
hold something visible.

Each test failed on the tree the review started from (4298b8a)."""

import csv
import io
import json
import os
from pathlib import Path

import pytest
from cli_helpers import reach

import reach.label.store as store_module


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


def rewrite_csv(path: Path, edit) -> None:
    rows = list(csv.DictReader(io.StringIO(path.read_text(encoding="utf-8"))))
    fields = edit(rows) or list(rows[0])
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    path.write_text(buf.getvalue(), encoding="utf-8")


def test_a_column_added_in_a_spreadsheet_is_not_dropped_by_the_next_change(lab):
    def add_column(rows):
        for row in rows:
            row["checked_by"] = "Ann, 3 March"
        return [*rows[0]]

    rewrite_csv(lab / "labels.csv", add_column)
    log_before = (lab / "labels.log.jsonl").read_bytes()

    r = reach("label", "set", lab, "0002", "--note", "after the spreadsheet", "--by", "reviewer", check=False)

    # Either the column survives the rewrite or the change is refused naming it, nothing written.
    text = (lab / "labels.csv").read_text(encoding="utf-8")
    rows = list(csv.DictReader(io.StringIO(text)))
    assert all(row.get("checked_by") == "Ann, 3 March" for row in rows), text.splitlines()[0]
    if r.returncode != 0:
        assert "checked_by" in r.stderr and "\n" not in r.stderr.strip()
        assert (lab / "labels.log.jsonl").read_bytes() == log_before
    # Reading is unaffected either way.
    assert len(listed(lab)) == 7


def test_a_column_added_in_a_spreadsheet_survives_a_replay_from_the_log(lab):
    reach("label", "set", lab, "0003", "--note", "logged", "--by", "reviewer")

    def add_column_and_lose_the_change(rows):
        for row in rows:
            row["checked_by"] = "Ann"
            if row["take"] == "0003":
                row["notes"], row["version"] = "", str(int(row["version"]) - 1)
        return [*rows[0]]

    rewrite_csv(lab / "labels.csv", add_column_and_lose_the_change)
    assert listed(lab)["0003"]["notes"] == "logged"  # replayed from the log, at least in memory
    rows = list(csv.DictReader(io.StringIO((lab / "labels.csv").read_text(encoding="utf-8"))))
    assert all(row.get("checked_by") == "Ann" for row in rows)


def test_a_labels_csv_saved_with_a_byte_order_mark_still_reads(lab):
    # Spreadsheets ("CSV UTF-8") start the file with U+FEFF; the columns are the same.
    before = listed(lab)
    path = lab / "labels.csv"
    path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
    assert listed(lab) == before
    reach("label", "set", lab, "0004", "--note", "after the spreadsheet", "--by", "reviewer")
    assert listed(lab)["0004"]["notes"] == "after the spreadsheet"


@pytest.mark.parametrize("reason", ["\u200b", "\ufeff", "\u2060 \u200b", "\u202e"])
def test_a_rejection_whose_reason_shows_nothing_is_refused(lab, reason):
    before = listed(lab)["0003"]
    r = reach("label", "set", lab, "0003", "--reject", reason, "--by", "reviewer", check=False)
    assert r.returncode != 0 and "reason" in r.stderr
    assert listed(lab)["0003"] == before


def test_a_labels_csv_a_spreadsheet_saved_in_a_legacy_encoding_says_how_to_keep_its_edits(lab):
    reach("label", "set", lab, "0002", "--note", "café", "--by", "reviewer")
    path = lab / "labels.csv"
    path.write_bytes(path.read_text(encoding="utf-8").encode("cp1252"))
    r = reach("label", "list", lab, check=False)
    assert r.returncode != 0 and "CSV UTF-8" in r.stderr and "\n" not in r.stderr.strip()
    path.write_bytes(path.read_bytes().decode("cp1252").encode("utf-8"))  # saved again as asked
    assert listed(lab)["0002"]["notes"] == "café"
