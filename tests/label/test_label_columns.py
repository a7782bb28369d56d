"""labels.csv's columns are versioned: labels.json beside it records the version, every log
record carries it, a session from before labels.json reads as version 1, and a file of a newer
version is refused rather than misread."""

import csv
import json

import pytest
from cli_helpers import reach

from reach.capture.session import Session
from reach.core.errors import InputFormatError, ReachError
from reach.label.store import COLUMNS, COLUMNS_VERSION, Label, LabelStore, upgrade_row

# The header labels.csv had before labels.json, written out by hand (the columns of version 1).
V1_HEADER = ("take,status,pick_frame,place_frame,pick_x,pick_y,pick_z,place_x,place_y,place_z,"
             "segment_start,segment_end,hands,labelled_by,labelled_at,review,confidence,reason,notes,"
             "version,marker_pick_x,marker_pick_y,marker_pick_z,marker_place_x,marker_place_y,"
             "marker_place_z,goal_source")


@pytest.fixture
def root(tmp_path):
    return Session.create_or_open(tmp_path / "S").root


def test_a_write_records_the_columns_version_beside_the_csv_and_in_the_log(root):
    LabelStore(root).apply([Label("0001", "rejected", reason="dropped it")], "set", "P-01")
    info = json.loads((root / "labels.json").read_text())
    assert info == {"format": "reach labels", "columns_version": 1, "columns": V1_HEADER.split(",")}
    assert COLUMNS_VERSION == 1
    # The CSV stays a plain spreadsheet: the header, then one row a take.
    lines = (root / "labels.csv").read_text().splitlines()
    assert lines[0] == V1_HEADER and lines[1].startswith("0001,rejected,")
    record = json.loads((root / "labels.log.jsonl").read_text().splitlines()[0])
    assert record["columns_version"] == 1


def test_a_session_from_before_labels_json_reads_as_version_1_and_gains_it_on_the_next_write(root):
    row = "0002,auto,10,40,0.1,0.2,2.0,0.3,0.1,2.0,5,60,left,auto,t0,true,0.500,weak,,3,,,,,,,hands"
    (root / "labels.csv").write_text(V1_HEADER + "\n" + row + "\n")
    (root / "labels.log.jsonl").write_text(json.dumps(
        {"at": "t", "action": "auto", "by": "auto", "take": "0002", "old": None,
         "new": dict(zip(V1_HEADER.split(","), row.split(","), strict=True))}) + "\n")
    store = LabelStore(root)
    assert store.columns_version() == 1
    got = store.get("2")
    assert (got.pick_frame, got.pick, got.segment, got.hands, got.version, got.goal_source) == \
        (10, (0.1, 0.2, 2.0), (5, 60), "left", 3, "hands")
    assert not (root / "labels.json").exists()  # reading writes nothing
    store.apply([Label("0002", "rejected", reason="redone")], "set")
    assert json.loads((root / "labels.json").read_text())["columns_version"] == 1
    assert LabelStore(root).get("2").version == 4


def test_an_old_csv_lacking_later_columns_reads_them_as_empty(root):
    (root / "labels.csv").write_text("take,status,pick_frame,place_frame,hands\n0003,auto,4,9,right\n")
    got = LabelStore(root).get("3")
    assert got == Label("0003", "auto", 4, 9, hands="right")


def test_upgrade_row_maps_any_row_to_the_current_columns():
    row = upgrade_row({"take": "0001", "status": "auto", "comment": "mine", "confidence": None}, 1, "f", "line 2")
    assert list(row) == COLUMNS
    assert row["take"] == "0001" and row["confidence"] == "" and "comment" not in row
    for bad in (0, "1", True, None):
        with pytest.raises(InputFormatError, match="columns version"):
            upgrade_row({}, bad, "f", "line 2")
    with pytest.raises(InputFormatError, match="newer"):
        upgrade_row({}, COLUMNS_VERSION + 1, "f", "line 2")


def test_labels_of_a_newer_version_are_refused_and_left_alone(root):
    LabelStore(root).apply([Label("0001", "rejected", reason="dropped it")], "set")
    newer = {"format": "reach labels", "columns_version": COLUMNS_VERSION + 1, "columns": COLUMNS + ["grip"]}
    (root / "labels.json").write_text(json.dumps(newer))
    before = {p.name: p.read_bytes() for p in root.iterdir() if p.name.startswith("labels")}
    with pytest.raises(InputFormatError) as info:
        LabelStore(root).load()
    assert "labels.json" in str(info.value) and "newer reach" in str(info.value)
    with pytest.raises(ReachError, match="newer reach"):
        LabelStore(root).apply([Label("0001", "confirmed", 1, 5)], "set")
    proc = reach("label", "list", root, check=False)
    assert proc.returncode == 1 and "labels.json: columns_version" in proc.stderr
    assert proc.stderr.strip().count("\n") == 0
    assert {p.name: p.read_bytes() for p in root.iterdir() if p.name.startswith("labels")} == before


@pytest.mark.parametrize("text, said", [("not json", "not valid JSON"), ('{"columns_version": "1"}', "whole number"),
                                        ('{"columns_version": 0}', "whole number"), ("[1]", "JSON object")])
def test_a_damaged_labels_json_is_a_one_line_error_naming_it(root, text, said):
    (root / "labels.csv").write_text("take,status\n0001,rejected\n")
    (root / "labels.json").write_text(text)
    proc = reach("label", "list", root, check=False)
    assert proc.returncode == 1 and proc.stderr.strip().count("\n") == 0
    assert "labels.json" in proc.stderr and said in proc.stderr


def test_the_store_refuses_a_label_it_could_not_read_back(root):
    store = LabelStore(root)
    for bad in (Label("0001", "maybe"), Label("0001", "auto", hands="Left"),
                Label("0001", "rejected", reason="caf\udce9")):
        with pytest.raises(ReachError):
            store.apply([bad], "set")
    assert not (root / "labels.csv").exists() and not (root / "labels.log.jsonl").exists()


def test_rows_read_back_as_written(root):
    a = Label("0001", "auto", 10, 50, (0.1, 0.2, 2.0), (-0.3, 0.4, 2.1), (5, 80), "both", "auto", "t0", True,
              0.42, "weak", "a, \"quoted\" note", marker_pick=(0.1, 0.1, 2.0), goal_source="markers")
    LabelStore(root).apply([a], "auto")
    with open(root / "labels.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert rows[0]["notes"] == 'a, "quoted" note' and rows[0]["marker_place_x"] == ""
    assert LabelStore(root).get("1").notes == 'a, "quoted" note'
