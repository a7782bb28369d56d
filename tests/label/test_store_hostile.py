"""The label store under hostile input (issue 23, the label store part): a field it could not
read back is refused from every entry point before anything is written; text that is not UTF-8
never reaches the log, and a log that already holds some still loads; a write that failed is
not applied later; a torn log line is moved aside once; cells that look like formulas are
written as text; a cut-short labels.csv says how to rebuild it.

Each test's docstring says whether it failed on the tree before the redesign (run there with
reach.dataset.labels as the store)."""

import csv
import errno
import json
import logging
import shutil
from dataclasses import replace
from pathlib import Path

import pytest
from cli_helpers import label_files as files
from cli_helpers import reach

import reach.label.store as store_module
from reach.core.errors import ReachError
from reach.label.store import LabelStore

STORE_LOGGER = store_module.__name__


def readable_everywhere(root):
    """`label list`, `build-dataset` and the store all read the labels."""
    assert reach("label", "list", root).returncode == 0
    out = root.parent / "dataset-check"
    shutil.rmtree(out, ignore_errors=True)
    built = reach("build-dataset", root, "--out", out, check=False)
    assert built.returncode in (0, 3) and built.stdout.startswith("wrote "), built.stderr  # 3: takes left out
    LabelStore(root).load()


def store_warnings(caplog):
    return [r.getMessage() for r in caplog.records if r.name == STORE_LOGGER and r.levelno >= logging.WARNING]


# --- 1. a field the store cannot read back -----------------------------------------------------
UNREADABLE = [
    ("hands", "Left"), ("hands", "evil"), ("hands", ["left"]), ("hands", {"left": 1}), ("hands", 3),
    ("hands", "left\nright"), ("status", "maybe"), ("status", ["confirmed"]), ("notes", "one\ntwo"),
    ("reason", "a\rb"), ("labelled_by", "x\x00y"), ("notes", 5), ("pick_frame", "10"), ("pick_frame", 1.5),
    ("pick_frame", -1), ("segment", ("a", "b")), ("segment", (9, 5)), ("review", "yes"), ("version", -1),
    ("pick", ("0", "0", "2")), ("confidence", "high"), ("goal_source", ["manual"]),
]


@pytest.mark.parametrize("field, value", UNREADABLE, ids=[f"{f}-{i}" for i, (f, _) in enumerate(UNREADABLE)])
def test_the_store_itself_refuses_a_label_it_could_not_read_back(lab, field, value):
    """store.apply, the library's own path past the label decision, checks every field before
    the log or labels.csv is written. On the old tree a newline or control character in the
    text, a fractional or negative frame, a bad segment, review or version got through (the
    record logged, or a ValueError part way): those cases failed there."""
    untouched = files(lab)
    current = LabelStore(lab).get("0002")
    with pytest.raises(ReachError) as info:
        LabelStore(lab).apply([replace(current, **{field: value})], "set", "P-01")
    assert "\n" not in str(info.value)
    assert files(lab) == untouched
    readable_everywhere(lab)


@pytest.mark.parametrize("value", ["Left", "evil", ["left"], {"a": 1}, 3, "left\nright"])
def test_the_studio_and_label_set_refuse_unreadable_hands_and_write_nothing(lab, value):
    """The studio's POST /api/takes/{id}/label and `reach label set --hands` (issue 23, item 1).
    Already refused by the label decision on this tree (tests/label/test_decide.py covers the
    rule); on the old tree the studio stored "Left" and every later load failed."""
    pytest.importorskip("starlette")
    pytest.importorskip("httpx2", reason="Starlette's test client needs httpx2 (a test dependency)")
    from starlette.testclient import TestClient

    from reach.studio.server import build

    untouched = files(lab)
    app, _, _ = build([lab], by="tester", token="test-token-0123456789")
    body = json.dumps({"version": LabelStore(lab).get("0002").version, "hands": value})
    r = TestClient(app, base_url="http://127.0.0.1").post("/api/takes/lab1%2F0002/label", content=body.encode(),
                             headers={"Authorization": "Bearer test-token-0123456789",
                                      "Content-Type": "application/json"})
    assert r.status_code == 400 and "hands must be" in r.json()["error"], r.text
    if isinstance(value, str):
        proc = reach("label", "set", lab, "2", "--hands", value, check=False)
        assert proc.returncode == 1 and proc.stderr.strip().count("\n") == 0, proc.stderr
    assert files(lab) == untouched
    readable_everywhere(lab)


# --- 2. text that is not UTF-8 -------------------------------------------------------------------
@pytest.mark.parametrize("args", [["--note", "\udcff"], ["--by", "x\udcffy", "--confirm"]])
def test_label_set_refuses_an_undecodable_byte_before_the_log_is_written(lab, args):
    """`--note $'\\xff'` and `--by $'x\\xffy'` from a Latin-1 terminal, through the real
    executable (the byte arrives as the lone surrogate \\udcff). On the old tree --by was
    logged and labels.csv never written again: failed there."""
    untouched = files(lab)
    proc = reach("label", "set", lab, "2", *args, check=False, subprocess_run=True)
    assert proc.returncode == 1 and "not valid UTF-8" in proc.stderr, proc.stderr
    assert files(lab) == untouched


@pytest.mark.parametrize("field", ["notes", "reason"])
def test_the_studio_refuses_a_note_with_a_lone_surrogate_before_the_log_is_written(lab, field):
    """A page sending "\\ud800" (JSON's escape of a lone surrogate) in a note. On the old tree
    the record was logged and labels.csv never written again: failed there."""
    pytest.importorskip("starlette")
    pytest.importorskip("httpx2", reason="Starlette's test client needs httpx2 (a test dependency)")
    from starlette.testclient import TestClient

    from reach.studio.server import build

    untouched = files(lab)
    app, _, _ = build([lab], by="tester", token="test-token-0123456789")
    fields = {"version": LabelStore(lab).get("0002").version, field: "bad \ud800 text"}
    if field == "reason":
        fields["status"] = "rejected"
    body = json.dumps(fields)
    assert "\\ud800" in body
    r = TestClient(app, base_url="http://127.0.0.1").post("/api/takes/lab1%2F0002/label", content=body.encode(),
                             headers={"Authorization": "Bearer test-token-0123456789",
                                      "Content-Type": "application/json"})
    assert r.status_code == 400 and "not valid UTF-8" in r.json()["error"], r.text
    assert files(lab) == untouched
    readable_everywhere(lab)


def test_the_store_refuses_a_lone_surrogate_handed_to_it_directly(lab):
    untouched = files(lab)
    current = LabelStore(lab).get("0002")
    with pytest.raises(ReachError, match="not valid UTF-8"):
        LabelStore(lab).apply([replace(current, notes="\ud800")], "studio", "P-01")
    assert files(lab) == untouched


def test_a_log_that_already_holds_text_that_is_not_utf8_still_loads(lab, caplog):
    """A record with an escaped lone surrogate (what the studio wrote before) and one with a raw
    0xff byte, written by hand, labels.csv deleted: the load keeps both records with U+FFFD
    for the bad text, says so once per line, moves the original lines to the quarantine file
    and rebuilds labels.csv; the next load is quiet. On the old tree the load failed with
    UnicodeEncodeError: failed there."""
    log = lab / "labels.log.jsonl"
    base = json.loads(log.read_text().splitlines()[-1])
    records = []
    for take, notes in (("0002", "bad \ud800 note"), ("0003", "caf\u00e9")):
        old = LabelStore(lab).get(take)
        new = {**old.to_row(), "notes": notes, "version": str(old.version + 1)}
        records.append(json.dumps({**base, "take": take, "old": old.to_row(), "new": new}, sort_keys=True))
    surrogate = records[0].encode()
    assert b"\\ud800" in surrogate
    raw_byte = records[1].encode("ascii").replace(b"caf\\u00e9", b"caf\xff")
    log.write_bytes(log.read_bytes() + surrogate + b"\n" + raw_byte + b"\n")
    (lab / "labels.csv").unlink()
    caplog.set_level(logging.WARNING)
    labels = LabelStore(lab).load()
    assert labels["0002"].notes == "bad \ufffd note" and labels["0003"].notes == "caf\ufffd"
    said = store_warnings(caplog)
    assert len([w for w in said if "lone surrogate" in w]) == 1, said
    assert len([w for w in said if "not UTF-8" in w and "bytes" in w]) == 1, said
    on_disk = {r["take"]: r for r in csv.DictReader(open(lab / "labels.csv", encoding="utf-8"))}
    assert on_disk["0002"]["notes"] == "bad \ufffd note"
    kept = [json.loads(line) for line in (lab / "labels.log.quarantine.jsonl").read_text().splitlines()]
    assert [bytes.fromhex(k["bytes_hex"]) for k in kept] == [surrogate, raw_byte]
    log.read_bytes().decode("utf-8")  # the log itself is UTF-8 again
    caplog.clear()
    assert LabelStore(lab).load() == labels
    assert store_warnings(caplog) == []
    readable_everywhere(lab)


# --- 3. weak spots -------------------------------------------------------------------------------
def test_a_change_whose_csv_write_failed_is_not_applied_later(lab, monkeypatch):
    """The log append and the CSV are one transaction: when labels.csv cannot be written after
    the log took the record, the user is told the change was not stored and the log is set back
    (cut to its length before the append, under the lock), so no later load replays it. On the
    old tree the next load replayed the change the user had been told failed: failed there."""
    untouched = files(lab)
    real = store_module.atomic_write_text

    def full_disk(path, text, **kw):
        if Path(path).name == "labels.csv":
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(path, text, **kw)

    monkeypatch.setattr(store_module, "atomic_write_text", full_disk)
    proc = reach("label", "set", lab, "2", "--reject", "hand hidden", check=False)
    assert proc.returncode == 1 and "not stored" in proc.stderr, proc.stderr
    assert proc.stderr.strip().count("\n") == 0
    monkeypatch.setattr(store_module, "atomic_write_text", real)
    assert files(lab) == untouched
    proc = reach("label", "list", lab, "--json")
    assert proc.stderr == ""
    assert {r["take"]: r for r in json.loads(proc.stdout)}["0002"]["status"] != "rejected"


def test_a_failed_multi_take_append_is_all_or_nothing(lab, monkeypatch):
    """A full disk cuts the append of a two-take change part way: neither take's change is
    stored, now or by a later load. On the old tree the first record stayed in the log and the
    next load replayed it: failed there."""
    untouched = files(lab)
    store = LabelStore(lab)
    a, b = store.get("0002"), store.get("0003")

    def half_then_full(path, line, root=None, sync=True):
        data = (line + "\n").encode()
        with open(path, "ab") as f:
            f.write(data[: len(data) // 2 + 10])
        raise ReachError(f"{path}: cannot append (No space left on device)")

    monkeypatch.setattr(store_module, "append_line", half_then_full)
    with pytest.raises(ReachError, match="not stored"):
        store.apply([replace(a, notes="first"), replace(b, notes="second")], "set", "P-01")
    monkeypatch.undo()
    assert files(lab) == untouched
    after = LabelStore(lab).load()
    assert after["0002"].notes == a.notes and after["0003"].notes == b.notes


def test_a_torn_log_line_is_repaired_once_not_warned_about_on_every_command(lab):
    """The torn line is moved, whole, to labels.log.quarantine.jsonl and the log compacted under
    the lock: one warning, then quiet. On the old tree every command warned again: failed there."""
    log = lab / "labels.log.jsonl"
    data = log.read_bytes()
    log.write_bytes(data[:-40])
    first = reach("label", "list", lab)
    assert first.stderr.count("skipped, not a whole label record") == 1, first.stderr
    assert "labels.log.quarantine.jsonl" in first.stderr
    assert reach("label", "list", lab).stderr == ""
    assert log.read_bytes() == b"\n".join(data.split(b"\n")[:-2]) + b"\n"
    kept = json.loads((lab / "labels.log.quarantine.jsonl").read_text())
    assert bytes.fromhex(kept["bytes_hex"]) == data[:-40].split(b"\n")[-1]
    reach("label", "set", lab, "2", "--reject", "hand hidden")
    assert LabelStore(lab).get("2").status == "rejected"
    assert len(LabelStore(lab).history()) == len(data.split(b"\n")) - 2 + 1


def test_the_replay_message_counts_the_changes_it_replays(lab, caplog):
    """Three changes to one take that labels.csv lacks are three changes (to one take). On the
    old tree the message said "1 change(s)": failed there."""
    csv_before = (lab / "labels.csv").read_bytes()
    store = LabelStore(lab)
    for note in ("one", "two", "three"):
        store.apply([replace(store.get("0002"), notes=note)], "set", "P-01")
    (lab / "labels.csv").unlink()
    (lab / "labels.csv").write_bytes(csv_before)
    caplog.set_level(logging.WARNING)
    assert LabelStore(lab).get("0002").notes == "three"
    said = [w for w in store_warnings(caplog) if "replayed" in w]
    assert len(said) == 1 and "lacked 3 change(s) to 1 take(s)" in said[0], said


def test_cells_that_look_like_formulas_are_written_as_text_and_read_back_unchanged(lab):
    """A spreadsheet opening labels.csv runs a cell starting with =, +, - or @ as a formula:
    those text cells are written behind an apostrophe and read back without it; number cells
    (a negative goal) are left as numbers. On the old tree the cells were written bare: failed
    there."""
    store = LabelStore(lab)
    texts = {"notes": '=HYPERLINK("http://x","y")', "reason": "+1 frame off", "labelled_by": "@P-01"}
    cur = store.get("0002")
    store.apply([replace(cur, status="rejected", **texts)], "set", "P-01")
    cur3 = store.get("0003")
    store.apply([replace(cur3, notes="-2 cm", reason="'=already quoted")], "set", "P-01")
    rows = {r["take"]: r for r in csv.DictReader(open(lab / "labels.csv", encoding="utf-8"))}
    for name, value in texts.items():
        assert rows["0002"][name] == "'" + value
    assert rows["0003"]["notes"] == "'-2 cm" and rows["0003"]["reason"] == "''=already quoted"
    negative = [r[c] for r in rows.values() for c in ("pick_x", "pick_y", "place_x", "place_y")
                if r[c].startswith("-")]
    assert negative and all(float(v) < 0 for v in negative)  # numbers stay numbers
    again = LabelStore(lab).load()
    assert {n: getattr(again["0002"], n) for n in texts} == texts
    assert again["0003"].notes == "-2 cm" and again["0003"].reason == "'=already quoted"
    assert again["0002"].pick == cur.pick
    plain = LabelStore(lab).get("0004")
    assert rows["0004"]["notes"] == plain.notes  # ordinary text untouched


def test_a_cut_short_labels_csv_says_how_to_rebuild_it_from_the_log(lab):
    """labels.csv truncated by something else: the one-line error says how to rebuild it from
    the log, and following it gives back every label. On the old tree the error said only what
    was wrong with the line: failed there."""
    before = LabelStore(lab).load()
    path = lab / "labels.csv"
    data = path.read_bytes()
    path.write_bytes(data[: data.index(b"\n0003") + 8])
    proc = reach("label", "list", lab, check=False)
    assert proc.returncode == 1 and proc.stderr.strip().count("\n") == 0, proc.stderr
    assert "cut short" in proc.stderr and "mv labels.csv labels.csv.damaged" in proc.stderr
    path.rename(lab / "labels.csv.damaged")
    assert reach("label", "list", lab).returncode == 0
    assert LabelStore(lab).load() == before


def test_a_session_an_older_reach_filled_with_unreadable_hands_recovers_without_losing_edits(lab):
    """What the old studio left: "Left" in labels.csv and in the log. The error says how to
    rebuild; following it brings back every other label, and the bad record is kept, whole, in
    the quarantine file rather than lost. On the old tree the error named the line but not the
    way back, and the bad log line was warned about on every command: failed there (on the
    message)."""
    log = lab / "labels.log.jsonl"
    good = LabelStore(lab).load()
    base = json.loads(log.read_text().splitlines()[-1])
    old = good["0002"]
    bad = json.dumps({**base, "take": "0002", "old": old.to_row(),
                      "new": {**old.to_row(), "hands": "Left", "version": str(old.version + 1)}}, sort_keys=True)
    log.write_text(log.read_text() + bad + "\n")
    path = lab / "labels.csv"
    path.write_text(path.read_text().replace(",left,", ",Left,", 1))
    proc = reach("label", "list", lab, check=False)
    assert proc.returncode == 1 and "mv labels.csv labels.csv.damaged" in proc.stderr, proc.stderr
    path.rename(lab / "labels.csv.damaged")
    proc = reach("label", "list", lab)
    assert "labels.log.quarantine.jsonl" in proc.stderr
    assert LabelStore(lab).load() == good
    kept = json.loads((lab / "labels.log.quarantine.jsonl").read_text())
    assert bytes.fromhex(kept["bytes_hex"]).decode() == bad
    assert reach("label", "list", lab).stderr == ""


def test_a_log_record_of_a_newer_reach_is_refused_not_moved_out_of_the_log(lab):
    """The repair moves only lines no reach could read: a record a newer reach wrote (a newer
    columns version) makes the load refuse, naming it, and the log stays as it is. (New with
    the repair; the old tree skipped such a record with a warning.)"""
    log = lab / "labels.log.jsonl"
    rec = json.loads(log.read_text().splitlines()[-1])
    log.write_text(log.read_text() + json.dumps({**rec, "columns_version": 2}) + "\n")
    before = log.read_bytes()
    proc = reach("label", "list", lab, check=False)
    assert proc.returncode == 1 and "newer than this reach reads" in proc.stderr, proc.stderr
    assert proc.stderr.strip().count("\n") == 0
    assert log.read_bytes() == before and not (lab / "labels.log.quarantine.jsonl").exists()
