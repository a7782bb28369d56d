"""Sessions under concurrent writers, bit rot and malformed files: nothing lost, nothing let in."""

import json
import os
import shutil
import threading

import numpy as np
import pyarrow as pa
import pytest
from cli_helpers import popen_reach, reach, reach_json

from reach.capture.session import Session
from reach.capture.takefile import SCHEMA_FIELDS, read_take, sidecar_path, take_schema
from reach.core.errors import SessionError, TakeDamagedError


@pytest.fixture(scope="module")
def base_session(tmp_path_factory):
    s = tmp_path_factory.mktemp("safety") / "S"
    reach("capture", s, "--source", "sim", "--takes", 3, "--seed", 4, "--yes", "--speed", "max")
    return s


def _copy(base, tmp_path, name="S"):
    s = tmp_path / name
    shutil.copytree(base, s)
    return s


def _by_id(session):
    return {t["id"]: t for t in reach_json("info", session, "--json", check=False)["takes"]}


# --- two captures into one session ---------------------------------------------------------

def test_two_captures_started_together_share_nothing(tmp_path):
    s = tmp_path / "S"
    procs = [popen_reach("capture", s, "--source", "sim", "--takes", 4, "--seed", seed,
                         "--yes", "--speed", "max") for seed in (11, 12)]
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (_, err) in zip(procs, outs):
        assert p.returncode == 0, err
    takes = reach_json("info", s, "--json")["takes"]
    ids = [t["id"] for t in takes]
    assert ids == [f"{i:04d}" for i in range(1, 9)]  # eight takes, no id shared or lost
    assert all(t["status"] == "complete" for t in takes)
    seeds = set()
    for t in takes:
        take = read_take(s / "takes" / f"{t['id']}.arrows")
        assert take.metadata["take_id"] == t["id"]
        seeds.add(take.metadata["sim"]["seed"])
        # The truth file beside the take is this take's: its planned goals are the ones the
        # take's own metadata recorded (the two captures plan different goals).
        with np.load(s / "takes" / f"{t['id']}.truth.npz") as z:
            np.testing.assert_allclose(z["planned_pick"], take.metadata["planned"]["pick"])
            np.testing.assert_allclose(z["planned_place"], take.metadata["planned"]["place"])
    assert seeds == {11, 12}


def test_claims_from_threads_of_one_process_never_collide(tmp_path):
    session = Session.create_or_open(tmp_path / "S")
    got, errors = [], []

    def claim():
        try:
            for _ in range(5):
                take_id, writer = Session(session.root).open_new_take({"source": "test"})
                writer.abandon()
                got.append(take_id)
        except Exception as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=claim) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and sorted(got) == [f"{i:04d}" for i in range(1, 21)]


def test_truth_never_replaces_another_file(tmp_path):
    from reach.capture.truth import SimTruth, write_truth

    path = tmp_path / "0001.truth.npz"
    path.write_bytes(b"someone else's")
    truth = SimTruth(positions=np.zeros((2, 25, 3)), timestamps=np.arange(2), pick=np.array([0.0, 0.0, 2.0]),
                     place=np.array([0.0, 0.0, 2.0]), hands="left", pick_frame=0, place_frame=1)
    with pytest.raises(FileExistsError):
        write_truth(path, truth)
    assert path.read_bytes() == b"someone else's"
    assert [p.name for p in tmp_path.iterdir()] == ["0001.truth.npz"]  # no temporary left


# --- bit rot -------------------------------------------------------------------------------

def test_flipped_bytes_are_found_by_info_verify_and_the_reader(base_session, tmp_path):
    s = _copy(base_session, tmp_path)
    path = s / "takes" / "0002.arrows"
    data = bytearray(path.read_bytes())
    before = read_take(path)
    # Flip bits in the middle of the joint values: same length, same frame count.
    middle = len(data) // 2
    for i in range(middle, middle + 16):
        data[i] ^= 0x40
    path.write_bytes(bytes(data))
    side = json.loads(sidecar_path(path).read_text())
    assert side["frames"] == before.n_frames and side["sha256"]  # the frame count still agrees
    proc = reach("info", s, "--verify", check=False)
    assert proc.returncode == 3
    assert "take 0002 failed" in proc.stderr and "sha256" in proc.stderr
    assert "2 of 3 take(s) intact" in proc.stderr
    entries = {e.take_id: e for e in Session.open(s).entries()}
    assert entries["0002"].status == "damaged" and "sha256" in entries["0002"].error
    assert entries["0001"].status == entries["0003"].status == "complete"
    with pytest.raises(TakeDamagedError, match="0002.arrows.*sha256"):
        read_take(path)
    doc = reach_json("info", s, "--json", "--verify", check=False)
    assert doc["verify"] == {"checked": 3, "failed": ["0002"]}


def test_intact_session_verifies_with_exit_0(base_session):
    proc = reach("info", base_session, "--verify")
    assert "3 of 3 take(s) intact" in proc.stderr


# --- malformed takes ------------------------------------------------------------------------

def _write_stream(path, table):
    with pa.OSFile(str(path), "wb") as f:
        with pa.ipc.new_stream(f, table.schema) as w:
            w.write_table(table)


def test_each_malformed_take_is_damaged_with_its_reason(base_session, tmp_path):
    s = _copy(base_session, tmp_path)
    takes = s / "takes"
    # 0004: an Arrow stream of some other program.
    _write_stream(takes / "0004.arrows", pa.table({"x": pa.array([1.0, 2.0])}))
    # 0005: a folder named like a take.
    (takes / "0005.arrows").mkdir()
    # 0006: the take schema, but its frame column jumps back (rows not in frame order).
    good = read_take(takes / "0001.arrows")
    with pa.OSFile(str(takes / "0001.arrows"), "rb") as f:
        table = pa.ipc.open_stream(f).read_all()
    frame = table.column("frame").to_numpy().copy()
    frame[[3, 4]] = frame[[4, 3]] + np.array([5, 5])
    table = table.set_column(0, SCHEMA_FIELDS[0], pa.array(frame, pa.int32()))
    _write_stream(takes / "0006.arrows", table.replace_schema_metadata(
        take_schema({"take_id": "0006", "source": "test"}).metadata))
    # 0007: a whole take whose sidecar is JSON but not an object.
    shutil.copy(takes / "0001.arrows", takes / "0007.arrows")
    (takes / "0007.json").write_text("[1, 2, 3]\n")
    # 0008: a take whose name has five digits (not the take id's file name, 0008.arrows).
    shutil.copy(takes / "0001.arrows", takes / "00008.arrows")

    proc = reach("info", s, "--json", check=False)
    assert proc.returncode == 0, proc.stderr
    by_id = {t["id"]: t for t in json.loads(proc.stdout)["takes"]}
    assert "not a reach take stream" in by_id["0004"]["error"]
    assert by_id["0005"]["status"] == "damaged" and "folder" in by_id["0005"]["error"]
    assert by_id["0006"]["status"] == "damaged" and "frame column out of order" in by_id["0006"]["error"]
    # The stream of 0007 is whole: it is read, as recovered (nothing to check it against).
    assert by_id["0007"]["status"] == "recovered" and by_id["0007"]["frames"] == good.n_frames
    assert any("not a JSON object" in n or "expected a JSON object" in n for n in by_id["0007"]["notes"])
    assert by_id["00008"]["status"] == "damaged" and "0008.arrows" in by_id["00008"]["error"]
    for tid in ("0001", "0002", "0003"):
        assert by_id[tid]["status"] == "complete"
    verify = reach("info", s, "--verify", check=False)
    assert verify.returncode == 3 and "take 0004 failed" in verify.stderr

    label = reach("label", "auto", s, check=False)
    # Damaged takes are left out, not fatal: exit 3 (as build-dataset), one line saying so.
    assert label.returncode == 3 and "Traceback" not in label.stderr, label.stderr
    assert "damaged take(s), unlabelled" in label.stderr
    rows = {r["take"]: r for r in reach_json("label", "list", s, "--json")}
    assert rows["0001"]["status"] == "auto"
    assert "not a reach take stream" in rows["0004"]["reason"]
    assert "frame column out of order" in rows["0006"]["reason"]


def test_a_fifo_named_like_a_take_does_not_hang(base_session, tmp_path):
    s = _copy(base_session, tmp_path)
    os.mkfifo(s / "takes" / "0004.arrows")
    proc = reach("info", s, "--json", timeout=60)
    by_id = {t["id"]: t for t in json.loads(proc.stdout)["takes"]}
    assert by_id["0004"]["status"] == "damaged" and "pipe" in by_id["0004"]["error"]


def test_a_fifo_given_to_import_is_refused_at_once(tmp_path):
    fifo = tmp_path / "in.skeleton"
    os.mkfifo(fifo)
    proc = reach("import", tmp_path / "S", fifo, "--format", "ntu", check=False, timeout=60)
    assert proc.returncode == 1 and "in.skeleton" in proc.stderr and "pipe" in proc.stderr


def test_backwards_timestamps_are_flagged(base_session, tmp_path):
    s = _copy(base_session, tmp_path)
    src = s / "takes" / "0001.arrows"
    with pa.OSFile(str(src), "rb") as f:
        table = pa.ipc.open_stream(f).read_all()
    ts = table.column("timestamp").to_numpy().copy()
    last = ts == ts.max()
    ts[last] = ts[0] - 1  # the last frame stamped before the first
    table = table.set_column(1, SCHEMA_FIELDS[1], pa.array(ts, pa.int64()))
    _write_stream(s / "takes" / "0004.arrows", table)
    by_id = _by_id(s)
    assert any("timestamps run backwards" in n for n in by_id["0004"]["notes"])
    assert "notes" not in by_id["0001"]
    assert "timestamps run backwards" in reach("info", s).stdout


# --- session.json and take ids -------------------------------------------------------------

@pytest.mark.parametrize("content, message", [
    (b"[1, 2]\n", "expected a JSON object"),
    (b'{"subject": "\xff\xfe"}', "not a UTF-8 text file"),
    (b'{"subject": "P", "height": NaN}', "NaN"),
    (b'{"subject": "P", "height": 1e999}', "height: inf is not a finite number"),
    (b'{"subject": "P", "takes_rejected": {"\xc2\xb2": "x"}}', "takes_rejected: take id"),
    (b'{"subject": "P", "takes_rejected": ["0001"]}', "takes_rejected: expected an object"),
])
def test_bad_session_file_names_the_file_and_field(tmp_path, content, message):
    s = tmp_path / "S"
    (s / "takes").mkdir(parents=True)
    (s / "session.json").write_bytes(content)
    proc = reach("info", s, check=False)
    assert proc.returncode == 1
    line = proc.stderr.strip()
    assert "\n" not in line and "session.json" in line and message in line, line
    assert "Traceback" not in line and "Error: ValueError" not in line


def test_take_ids_accept_ascii_digits_only(tmp_path):
    s = Session.create_or_open(tmp_path / "S")
    with pytest.raises(SessionError, match="digits 0-9"):
        s.take_path("\u00b2")  # superscript two: isdigit() says yes, int() says no
    with pytest.raises(SessionError, match="digits 0-9"):
        s.take_path("\u0661")  # Arabic-Indic one


# --- options checked before the disk is touched; outputs never inputs ------------------------

def test_refused_option_mix_creates_no_session(base_session, tmp_path):
    protocol = tmp_path / "p.csv"
    reach("protocol", "make", protocol, "--takes", 2)
    proc = reach("capture", tmp_path / "NEW", "--source", "replay", "--from", base_session,
                 "--protocol", protocol, "--yes", check=False)
    assert proc.returncode == 2 and "--protocol does not apply" in proc.stderr
    assert not (tmp_path / "NEW").exists()
    proc = reach("capture", tmp_path / "NEW", "--source", "replay", "--yes", check=False)
    assert proc.returncode == 2 and not (tmp_path / "NEW").exists()


@pytest.mark.parametrize("options, said", [
    (("--source", "sim", "--speed", "nan"), "--speed: must be a finite number"),
    (("--source", "sim", "--speed", "inf"), "--speed: must be a finite number"),
    (("--source", "sim", "--from", "elsewhere"), "--from applies to --source replay only"),
])
def test_a_refused_speed_or_from_creates_no_session(tmp_path, options, said):
    proc = reach("capture", tmp_path / "NEW", *options, "--takes", 1, "--yes", check=False)
    assert proc.returncode == 2 and said in proc.stderr, proc.stderr
    assert "ValueError" not in proc.stderr and not (tmp_path / "NEW").exists()


def test_capture_never_replays_into_its_own_session(base_session, tmp_path):
    s = _copy(base_session, tmp_path)
    for spec in (s, s / "takes" / "0001.arrows", s / "0002"):
        proc = reach("capture", s, "--source", "replay", "--from", spec, "--yes", "--speed", "max",
                     check=False)
        assert proc.returncode == 2 and "inside" in proc.stderr, proc.stderr
    assert len(_by_id(s)) == 3


def test_protocol_refuses_non_finite_and_huge_goals(tmp_path):
    p = tmp_path / "p.csv"
    for bad in ("inf", "1e308", "-nan"):
        p.write_text("take,pick_x,pick_y,pick_z,place_x,place_y,place_z\n"
                     f"1,0,0,2,0,{bad},2\n")
        proc = reach("capture", tmp_path / "S", "--source", "sim", "--protocol", p, "--yes",
                     check=False)
        assert proc.returncode == 1 and "p.csv: line 2" in proc.stderr, proc.stderr
        assert not (tmp_path / "S").exists()


# --- import: all or nothing, never from the session itself ----------------------------------

NTU = __import__("pathlib").Path(__file__).resolve().parents[2] / "fixtures" / "ntu" / \
    "S099C001P001R001A006.skeleton"

_KILLED_IMPORT = """
import os, sys
from reach.capture import takefile
from reach.capture.importer import import_files
from reach.capture.session import Session
real_close = takefile.TakeWriter.close
calls = []
def close_then_die(self, *a, **k):
    out = real_close(self, *a, **k)
    calls.append(1)
    if len(calls) == 2:
        os._exit(9)  # killed after the second of three takes is whole
    return out
takefile.TakeWriter.close = close_then_die
import_files(Session.create_or_open(sys.argv[1]), [sys.argv[2]] * 3, "ntu")
"""


def test_killed_import_leaves_nothing_and_the_next_one_cleans_up(tmp_path):
    import subprocess
    import sys

    s = tmp_path / "S"
    reach("import", s, NTU, "--format", "ntu")
    proc = subprocess.run([sys.executable, "-c", _KILLED_IMPORT, str(s), str(NTU)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 9, proc.stderr
    assert sorted(p.name for p in (s / "takes").iterdir()) == ["0001.arrows", "0001.json"]
    assert [p.name for p in s.glob(".import-*") if p.is_dir()]  # its staging folder remains
    assert [t["id"] for t in reach_json("info", s, "--json")["takes"]] == ["0001"]
    proc = reach("import", s, NTU, "--format", "ntu")
    assert "removed" in proc.stderr and ".import-" in proc.stderr
    assert not [p for p in s.glob(".import-*") if p.is_dir()]
    assert [t["id"] for t in reach_json("info", s, "--json")["takes"]] == ["0001", "0002"]


def test_a_refused_import_creates_no_session(tmp_path):
    """The files are checked before the session is made: a malformed file or a device
    given to a new session leaves no empty session folder behind."""
    bad = tmp_path / "cut.skeleton"
    bad.write_bytes(NTU.read_bytes()[:200])
    for given in (bad, "/dev/zero"):
        proc = reach("import", tmp_path / "NEW", NTU, given, "--format", "ntu", check=False, timeout=60)
        assert proc.returncode == 1 and str(given) in proc.stderr, proc.stderr
        assert not (tmp_path / "NEW").exists()
    reach("import", tmp_path / "NEW", NTU, "--format", "ntu")
    assert [t["id"] for t in reach_json("info", tmp_path / "NEW", "--json")["takes"]] == ["0001"]


def test_import_refuses_the_sessions_own_files(tmp_path):
    s = tmp_path / "S"
    reach("import", s, NTU, "--format", "ntu")
    copy = s / "notes.skeleton"
    shutil.copy(NTU, copy)
    for inside in (s / "takes" / "0001.arrows", copy):
        proc = reach("import", s, inside, "--format", "ntu", check=False)
        assert proc.returncode == 1 and "inside the session" in proc.stderr
    assert [t["id"] for t in reach_json("info", s, "--json")["takes"]] == ["0001"]


def test_verify_fails_a_take_whose_sidecar_cannot_vouch_for_it(base_session, tmp_path):
    """Bit rot behind a broken sidecar: the flipped take must not count as intact."""
    s = _copy(base_session, tmp_path)
    take = s / "takes" / "0002.arrows"
    data = bytearray(take.read_bytes())
    for i in range(len(data) // 2, len(data) // 2 + 16):
        data[i] ^= 0xFF
    take.write_bytes(bytes(data))
    (s / "takes" / "0002.json").write_text("[]\n")
    proc = reach("info", s, "--verify", check=False)
    assert proc.returncode == 3, proc.stderr
    assert "take 0002 failed" in proc.stderr and "holds no hash" in proc.stderr


def test_capture_never_writes_takes_through_a_linked_takes_folder(tmp_path):
    """takes/ as a link to a folder elsewhere: recording refuses instead of writing there."""
    session = tmp_path / "S"
    reach("capture", session, "--source", "sim", "--takes", "1", "--seed", "2", "--yes", "--speed", "max")
    elsewhere = tmp_path / "elsewhere"
    (session / "takes").rename(elsewhere)
    (session / "takes").symlink_to(elsewhere, target_is_directory=True)
    before = sorted(p.name for p in elsewhere.iterdir())
    proc = reach("capture", session, "--source", "sim", "--takes", "1", "--seed", "3", "--yes", "--speed", "max",
                 check=False)
    assert proc.returncode == 1 and "outside" in proc.stderr, proc.stderr
    assert sorted(p.name for p in elsewhere.iterdir()) == before


# --- the capture stage's own decisions, called by `reach capture` and `reach info` ------------

def test_colour_is_recorded_only_with_video_consent(tmp_path, caplog):
    from reach.capture.sources import ColourConsentError, colour_wanted

    s = tmp_path / "S"
    assert colour_wanted(s, "sim", None, None) is False          # the simulator draws only when asked
    assert colour_wanted(s, "kinect2", False, "form 7") is False  # --no-colour
    assert colour_wanted(s, "kinect2", True, "form 7") is True
    with caplog.at_level("WARNING", logger="reach"):
        assert colour_wanted(s, "azure", None, None) is False     # on by default, no consent
    assert "recording the skeleton without colour" in caplog.text
    with pytest.raises(ColourConsentError, match="video consent"):
        colour_wanted(s, "sim", True, None)
    Session.create_or_open(s, consent_video="form 8")               # consent kept in the session
    assert colour_wanted(s, "replay", None, None) is True


def test_a_replay_never_writes_into_the_session_it_plays(tmp_path):
    from reach.capture.replay import replay_inside

    inside = tmp_path / "S" / "takes" / "0001.arrows"
    assert replay_inside([tmp_path / "T" / "takes" / "0001.arrows", inside], tmp_path / "S") == inside
    assert replay_inside([tmp_path / "T" / "takes" / "0001.arrows"], tmp_path / "S") is None
