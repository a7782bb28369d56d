"""The one label decision (label.decide): each rule on the fixture session, every field of a
change refused before the label files are read or written, and the same refusal whether the
change comes from `reach label set` or from the studio's label edit."""

import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import label_files as files
from cli_helpers import reach

from reach.capture.session import Session
from reach.core.errors import ReachError
from reach.label.decide import MAX_TEXT, BadChange, Change, decide
from reach.label.store import Label, LabelStore, StaleLabel
from reach.label.truth import load_truth


def truth(root, tid):
    return load_truth(Session.open(root).truth_path(tid))


def last_record(root):
    return json.loads((root / "labels.log.jsonl").read_text().splitlines()[-1])


# --- the rules -------------------------------------------------------------------------------
def test_confirm_keeps_the_proposal_and_clears_review_and_reason(lab):
    store = LabelStore(lab)
    before = store.get("0001")
    before = replace(before, review=True, reason="weak evidence")
    store.apply([before], "set", "setup")
    before = store.get("0001")
    decided = decide(store, "1", Change(status="confirmed"), "P-01")
    got = LabelStore(lab).get("0001")
    assert decided.changed and decided.label == got
    assert (got.status, got.review, got.reason, got.labelled_by) == ("confirmed", False, "", "P-01")
    assert (got.pick_frame, got.place_frame, got.pick, got.place, got.segment, got.hands) == \
        (before.pick_frame, before.place_frame, before.pick, before.place, before.segment, before.hands)
    assert got.version == before.version + 1
    rec = last_record(lab)
    assert (rec["action"], rec["by"], rec["take"], rec["new"]["status"]) == ("set", "P-01", "0001", "confirmed")


def test_a_rejection_needs_a_one_line_reason_and_keeps_the_frames(lab):
    store = LabelStore(lab)
    before, untouched = store.get("0002"), files(lab)
    for reason in (None, "", "   ", "dropped\nit", "dropped\u2028it"):
        with pytest.raises(BadChange) as info:
            decide(store, "2", Change(status="rejected", reason=reason), "P-01")
        assert info.value.field == "reason"
    assert files(lab) == untouched
    got = decide(store, "2", Change(status="rejected", reason="  dropped it "), "P-01").label
    assert (got.status, got.reason, got.review) == ("rejected", "dropped it", False)
    assert (got.pick_frame, got.place_frame, got.pick) == (before.pick_frame, before.place_frame, before.pick)
    # An empty reason given to a rejected label is refused too; a non-empty one replaces it.
    with pytest.raises(BadChange):
        decide(store, "2", Change(reason=""), "P-01")
    assert decide(store, "2", Change(reason="hand hidden"), "P-01").label.reason == "hand hidden"


def test_frames_are_a_relabel_that_confirms_with_goals_from_the_hands(lab):
    tr = truth(lab, "0002")
    pf, qf = int(tr["pick_frame"]), int(tr["place_frame"])
    got = decide(LabelStore(lab), "2", Change(pick_frame=pf, place_frame=qf), "P-01").label
    assert (got.status, got.review, got.reason, got.goal_source) == ("confirmed", False, "", "manual")
    assert (got.pick_frame, got.place_frame, got.confidence) == (pf, qf, None)
    assert np.linalg.norm(np.subtract(got.pick, tr["pick"])) < 0.03
    assert np.linalg.norm(np.subtract(got.place, tr["place"])) < 0.03
    assert got.segment[0] <= pf < qf <= got.segment[1]


def test_goals_are_a_relabel_that_finds_the_frames(lab):
    tr = truth(lab, "0003")
    pick, place = [round(float(v), 4) for v in tr["pick"]], [round(float(v), 4) for v in tr["place"]]
    seg = (int(tr["pick_frame"]) - 20, int(tr["place_frame"]) + 20)
    got = decide(LabelStore(lab), "3", Change(pick=pick, place=place, segment=seg), "P-01").label
    assert abs(got.pick_frame - int(tr["pick_frame"])) <= 4
    assert abs(got.place_frame - int(tr["place_frame"])) <= 4
    assert got.pick == tuple(pick) and got.place == tuple(place)
    assert got.segment == seg and got.status == "confirmed"


def test_hands_alone_are_a_relabel_and_a_status_given_wins_over_confirmed(lab):
    store = LabelStore(lab)
    before = store.get("0004")
    other = "left" if before.hands != "left" else "right"
    got = decide(store, "4", Change(hands=other), "P-01").label
    assert (got.hands, got.status, got.pick_frame) == (other, "confirmed", before.pick_frame)
    assert got.pick != before.pick  # measured at the other hand
    got = decide(store, "5", Change(pick_frame=20, place_frame=60, status="rejected", reason="odd"), "P-01").label
    assert (got.status, got.pick_frame, got.place_frame, got.reason) == ("rejected", 20, 60, "odd")


def test_confirming_a_label_without_frames_is_refused(lab):
    store = LabelStore(lab)
    assert store.get("0007").pick_frame is None  # cut short: no proposal
    untouched = files(lab)
    with pytest.raises(ReachError, match="nothing to confirm"):
        decide(store, "7", Change(status="confirmed"), "P-01")
    with pytest.raises(ReachError, match="has no frames yet"):
        decide(store, "7", Change(hands="left"), "P-01")
    assert files(lab) == untouched


def test_frames_that_do_not_fit_the_take_are_refused(lab):
    untouched = files(lab)
    n = Session.open(lab).read_take("0001").n_frames
    for pf, qf in ((50, 10), (10, n), (10, 10)):
        with pytest.raises(ReachError, match="pick frame < place frame"):
            decide(LabelStore(lab), "1", Change(pick_frame=pf, place_frame=qf), "P-01")
    with pytest.raises(ReachError, match="segment"):
        decide(LabelStore(lab), "1", Change(pick_frame=30, place_frame=60, segment=(40, 70)), "P-01")
    assert files(lab) == untouched


def test_other_statuses_clear_the_reason_and_keep_the_review_flag(lab):
    store = LabelStore(lab)
    store.apply([replace(store.get("0006"), review=True, reason="weak")], "set", "setup")
    got = decide(store, "6", Change(status="unlabeled"), "P-01").label
    assert (got.status, got.reason, got.review) == ("unlabeled", "", True)


def test_notes_replace_and_an_added_note_appends(lab):
    store = LabelStore(lab)
    assert decide(store, "1", Change(add_note="first"), "P-01").label.notes == "first"
    assert decide(store, "1", Change(add_note="second"), "P-01").label.notes == "first; second"
    got = decide(store, "1", Change(notes="only this"), "P-01").label
    assert got.notes == "only this" and got.status == "auto"  # a note decides nothing else
    with pytest.raises(BadChange, match="notes would be longer"):
        for i in range(6):
            decide(store, "1", Change(add_note=f"{i}" * MAX_TEXT), "P-01")


def test_a_change_that_changes_nothing_writes_nothing(lab):
    store = LabelStore(lab)
    decide(store, "1", Change(status="confirmed"), "P-01")
    untouched = files(lab)
    for change in (Change(), Change(status="confirmed"), Change(notes="")):
        decided = decide(store, "1", change, "P-02")
        assert not decided.changed and decided.label == store.get("0001")
        assert decided.label.labelled_by == "P-01"
    assert files(lab) == untouched


def test_a_stale_expected_version_is_refused_and_nothing_written(lab):
    store = LabelStore(lab)
    v = store.get("0002").version
    decide(store, "2", Change(add_note="first"), "P-01", expected_version=v)
    untouched = files(lab)
    with pytest.raises(StaleLabel) as info:
        decide(store, "2", Change(status="rejected", reason="late"), "P-02", expected_version=v)
    assert info.value.current == store.get("0002") and info.value.current.version == v + 1
    assert files(lab) == untouched


def test_a_take_the_session_lacks_is_refused(lab):
    with pytest.raises(ReachError, match="no take 0042"):
        decide(LabelStore(lab), "42", Change(status="rejected", reason="x"), "P-01")
    assert not LabelStore(lab).get("42").version


# --- every field checked before anything is read or written ---------------------------------
class Untouchable(LabelStore):
    """A store that fails the test if the decision reads or writes it."""

    def load(self):
        raise AssertionError("the store was read")

    def apply(self, *args, **kw):
        raise AssertionError("the store was written")


BAD = [
    (Change(hands="Left"), "hands"), (Change(hands=["left"]), "hands"), (Change(hands=1), "hands"),
    (Change(hands="left\n"), "hands"), (Change(hands=""), "hands"), (Change(hands=True), "hands"),
    (Change(status="maybe"), "status"), (Change(status=3), "status"), (Change(status=["confirmed"]), "status"),
    (Change(pick_frame="10", place_frame=20), "pick_frame"), (Change(pick_frame=1.0, place_frame=20), "pick_frame"),
    (Change(pick_frame=True, place_frame=20), "pick_frame"), (Change(pick_frame=-1, place_frame=20), "pick_frame"),
    (Change(pick_frame=10), "place_frame"), (Change(place_frame=10), "pick_frame"),
    (Change(pick=[0, 0], place=[0, 0, 2]), "pick"), (Change(pick=["0", 0, 2], place=[0, 0, 2]), "pick"),
    (Change(pick=[float("nan"), 0, 2], place=[0, 0, 2]), "pick"), (Change(pick=[0, 0, 50], place=[0, 0, 2]), "pick"),
    (Change(pick=[0, 0, 2], place=[0, 0, float("inf")]), "place"), (Change(pick=[0, 0, 2], place=[9, 0, 2]), "place"),
    (Change(pick="0,0,2", place=[0, 0, 2]), "pick"), (Change(pick=[0, 0, 2]), "place"),
    (Change(segment=(5,)), "segment"), (Change(segment="5:9"), "segment"), (Change(segment=(9, 5)), "segment"),
    (Change(segment=(-1, 5)), "segment"), (Change(segment=(1.0, 5)), "segment"),
    (Change(status="rejected", reason=5), "reason"), (Change(status="rejected", reason="a\nb"), "reason"),
    (Change(status="rejected", reason="a\x00b"), "reason"), (Change(status="rejected", reason="\udcff"), "reason"),
    (Change(status="rejected", reason="x" * (MAX_TEXT + 1)), "reason"),
    (Change(notes="\ud800"), "notes"), (Change(notes="one\r\ntwo"), "notes"), (Change(notes={}), "notes"),
    (Change(add_note=["x"]), "add_note"), (Change(add_note="caf\udce9"), "add_note"),
]


@pytest.mark.parametrize("change, field", BAD, ids=[f"{f}-{i}" for i, (_, f) in enumerate(BAD)])
def test_a_bad_field_is_refused_before_the_store_is_read(lab, change, field):
    untouched = files(lab)
    with pytest.raises(BadChange) as info:
        decide(Untouchable(lab), "2", change, "P-01")
    assert info.value.field == field
    assert str(info.value).startswith("take 0002: ") and "\n" not in str(info.value)
    assert files(lab) == untouched


@pytest.mark.parametrize("by, version", [("", None), ("P\n01", None), ("\udcff", None), (3, None),
                                         ("P-01", -1), ("P-01", "1"), ("P-01", True)])
def test_a_bad_labeller_or_expected_version_is_refused_before_the_store_is_read(lab, by, version):
    with pytest.raises(BadChange) as info:
        decide(Untouchable(lab), "2", Change(status="confirmed"), by, version)
    assert info.value.field is None


# --- the same refusal from the studio and from `reach label set` -------------------------------
def _studio_post(root, body: bytes):
    pytest.importorskip("starlette")
    pytest.importorskip("httpx2", reason="Starlette's test client needs httpx2 (a test dependency)")
    from starlette.testclient import TestClient

    from reach.studio.server import build

    app, _, _ = build([root], by="tester", token="test-token-0123456789")
    return TestClient(app, base_url="http://127.0.0.1").post("/api/takes/lab1%2F0002/label", content=body,
                                headers={"Authorization": "Bearer test-token-0123456789",
                                         "Content-Type": "application/json"})


@pytest.mark.parametrize("field, value, option, args", [
    ("hands", "Left", "--hands", ["--hands", "Left"]),
    ("hands", "left\nright", "--hands", ["--hands", "left\nright"]),
    ("reason", "\udcff", "--reject", ["--reject", "\udcff"]),
    ("reason", "two\nlines", "--reject", ["--reject", "two\nlines"]),
])
def test_the_studio_and_label_set_refuse_alike_and_write_nothing(lab, field, value, option, args):
    untouched = files(lab)
    version = LabelStore(lab).get("0002").version
    fields = {"version": version, field: value}
    if field == "reason":
        fields["status"] = "rejected"
    # json.dumps writes a lone surrogate as the \udcff escape, as a page could send it.
    r = _studio_post(lab, json.dumps(fields).encode())
    assert r.status_code == 400, r.text
    said = r.json()["error"]
    assert said.startswith("take 0002: ")
    proc = reach("label", "set", lab, "2", *args, check=False)
    assert proc.returncode == 1 and proc.stderr.strip().count("\n") == 0, proc.stderr
    if "\udcff" in value:  # refused by the command line itself, before any work, for every option
        assert proc.stderr.strip().startswith(f'Error: {option} "\\xff" is not valid UTF-8'), proc.stderr
    else:
        assert proc.stderr.strip() == f"Error: {option}: {said}"
    assert files(lab) == untouched


@pytest.mark.parametrize("value", [["left"], 1, None])
def test_the_studio_refuses_hands_that_are_not_text(lab, value):
    untouched = files(lab)
    body = json.dumps({"version": LabelStore(lab).get("0002").version, "hands": value}).encode()
    r = _studio_post(lab, body)
    if value is None:  # null: hands not given, nothing to change
        assert r.status_code == 200, r.text
    else:
        assert r.status_code == 400 and "hands must be left, right or both" in r.json()["error"]
    assert files(lab) == untouched


def test_label_set_refuses_an_undecodable_byte_from_the_real_command_line(lab):
    """Through the real executable: the byte 0xff on the command line arrives as the lone
    surrogate \\udcff (Python's surrogateescape) and is refused, not written to labels.csv."""
    untouched = files(lab)
    proc = reach("label", "set", lab, "2", "--note", "caf\udcff", check=False, subprocess_run=True)
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr.strip() == ('Error: --note "caf\\xff" is not valid UTF-8; reach stores paths and text as '
                                   "UTF-8 (rename the folder or retype the text in UTF-8)")
    assert files(lab) == untouched


def test_label_set_and_the_studio_decide_alike(lab, tmp_path):
    """The same change through both shells gives the same label (the log says which)."""
    twin = Path(shutil.copytree(lab, tmp_path / "twin" / "lab1"))
    v = LabelStore(lab).get("0002").version
    r = _studio_post(lab, json.dumps({"version": v, "status": "rejected", "reason": "blurred",
                                      "notes": "seen twice"}).encode())
    assert r.status_code == 200, r.text
    reach("label", "set", twin, "2", "--reject", "blurred", "--note", "seen twice", "--by", "tester")
    mine, theirs = LabelStore(lab).get("0002"), LabelStore(twin).get("0002")
    assert replace(mine, labelled_at="") == replace(theirs, labelled_at="")
    assert last_record(lab)["action"] == "studio" and last_record(twin)["action"] == "set"
    assert isinstance(mine, Label)
