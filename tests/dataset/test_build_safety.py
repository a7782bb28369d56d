"""`reach build-dataset` never deletes what it did not write, never lets an input be its
output, mends a rebuild killed between its two renames, and keeps non-finite numbers out of
the dataset (issue 10, items 2 and 10 and the weaker spots on rebuilds and --frames)."""

import csv
import hashlib
import io
import json

import pyarrow.parquet as pq
import pytest
from cli_helpers import reach


def labelled_session(path, takes=3, seed=1):
    reach("capture", path, "--source", "sim", "--takes", takes, "--seed", seed, "--yes",
          "--speed", "max", "--subject", "P01", "--operator", "lab")
    reach("label", "auto", path)
    return path


@pytest.fixture
def session(tmp_path):
    return labelled_session(tmp_path / "S")


def snapshot(folder):
    """Every file under `folder` (names relative to it) with its sha256."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def hidden(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.startswith(".") and
                  not p.name.endswith(".lock"))


def refused(proc, *words):
    """Exit 1 with a one-line error (after any progress lines) that holds `words`."""
    assert proc.returncode == 1, proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1 and "Traceback" not in proc.stderr, proc.stderr
    for word in words:
        assert word in errors[0], errors[0]
    return errors[0]


def test_a_notes_file_in_an_earlier_build_is_refused_and_kept(session, tmp_path):
    out = tmp_path / "D"
    reach("build-dataset", session, "--out", out)
    (out / "notes.txt").write_text("which takes looked odd")
    before = snapshot(out)
    proc = reach("build-dataset", session, "--out", out, check=False)
    refused(proc, "notes.txt", "not replacing")
    assert snapshot(out) == before and hidden(tmp_path) == []


def test_a_changed_or_missing_output_file_is_not_proof_of_a_build(session, tmp_path):
    out = tmp_path / "D"
    reach("build-dataset", session, "--out", out)
    (out / "README.md").write_text("my own notes on the data\n")
    before = snapshot(out)
    refused(reach("build-dataset", session, "--out", out, check=False), "README.md", "sha256")
    assert snapshot(out) == before
    (out / "README.md").unlink()
    refused(reach("build-dataset", session, "--out", out, check=False), "README.md", "missing")
    assert snapshot(out) == {k: v for k, v in before.items() if k != "README.md"}


def test_a_stray_manifest_does_not_make_a_folder_an_earlier_build(session, tmp_path):
    # A session given as its own output, with a manifest a user copied into it.
    stray = {"kind": "reach-dataset", "outputs": {}}
    (session / "manifest.json").write_text(json.dumps(stray))
    before = snapshot(session)
    refused(reach("build-dataset", session, "--out", session, check=False), "input session")
    assert snapshot(session) == before
    # Any other folder with that manifest and files of its own.
    other = tmp_path / "mine"
    other.mkdir()
    (other / "manifest.json").write_text(json.dumps(stray))
    (other / "data.csv").write_text("1,2,3\n")
    before = snapshot(other)
    refused(reach("build-dataset", session, "--out", other, check=False), "not a dataset")
    assert snapshot(other) == before


def test_out_inside_or_containing_an_input_session_is_refused(session, tmp_path):
    before = snapshot(session)
    refused(reach("build-dataset", session, "--out", session / "D", check=False),
            "inside the input session")
    refused(reach("build-dataset", session, "--out", session / "takes", check=False),
            "inside the input session")
    refused(reach("build-dataset", session, "--out", tmp_path, check=False),
            "contains the input session")
    # A link to the session is the session.
    link = tmp_path / "link"
    link.symlink_to(session, target_is_directory=True)
    refused(reach("build-dataset", session, "--out", link, check=False), "input session")
    assert snapshot(session) == before and not (session / "D").exists()


def test_a_clean_earlier_build_is_replaced_whole(session, tmp_path):
    out = tmp_path / "D"
    reach("build-dataset", session, "--out", out, "--frames", 16)
    first = json.loads((out / "manifest.json").read_text())
    # The manifest lists every other file in the folder with its sha256.
    assert set(first["outputs"]) | {"manifest.json"} == {p.name for p in out.iterdir()}
    assert snapshot(out)["takes.parquet"] == first["outputs"]["takes.parquet"]
    reach("build-dataset", session, "--out", out, "--frames", 24)
    second = json.loads((out / "manifest.json").read_text())
    assert first["frames"] == 16 and second["frames"] == 24
    assert sorted(p.name for p in out.iterdir()) == ["README.md", "manifest.json", "takes.parquet"]
    assert hidden(tmp_path) == []
    # The output is never among the inputs the manifest lists.
    assert [s["name"] for s in second["sessions"]] == ["S"]
    assert {i["session"] for i in second["inputs"]} == {"S"}


def test_a_rebuild_killed_between_its_renames_is_mended_by_the_next(session, tmp_path):
    out = tmp_path / "D"
    reach("build-dataset", session, "--out", out, "--frames", 16)
    earlier = snapshot(out)
    proc = reach("build-dataset", session, "--out", out, "--frames", 24, check=False,
                 env={"REACH_TEST_CRASH_AT": "between-renames"})
    assert proc.returncode == 70, proc.stderr
    assert not out.exists()
    strays = hidden(tmp_path)
    assert [s.split("-")[0] for s in strays] == [".D.building", ".D.old"], strays
    old = tmp_path / strays[1]
    assert snapshot(old) == earlier
    # The next build puts the earlier build back, removes the new one, then rebuilds.
    proc = reach("build-dataset", session, "--out", out, "--frames", 32)
    assert f"restored {out} from {strays[1]}" in proc.stderr
    assert f"removed {tmp_path / strays[0]}" in proc.stderr
    assert hidden(tmp_path) == []
    assert json.loads((out / "manifest.json").read_text())["frames"] == 32


def test_after_the_crash_a_refused_build_still_leaves_the_earlier_build_in_place(session, tmp_path):
    out = tmp_path / "D"
    reach("build-dataset", session, "--out", out, "--frames", 16)
    earlier = snapshot(out)
    reach("build-dataset", session, "--out", out, check=False,
          env={"REACH_TEST_CRASH_AT": "between-renames"})
    proc = reach("build-dataset", session, "--out", out, "--frames", 12, check=False)
    refused(proc, "multiple of 8")
    # Options are checked before anything is touched; a valid build that writes nothing
    # (--strict with a take left out) still mends the crash first.
    reach("label", "set", session, "1", "--reject", "dropped the cup")
    proc = reach("build-dataset", session, "--out", out, "--strict", check=False)
    assert proc.returncode == 1 and "restored" in proc.stderr
    assert snapshot(out) == earlier and hidden(tmp_path) == []


def test_an_unfinished_build_folder_is_removed_and_a_foreign_one_kept(session, tmp_path):
    out = tmp_path / "D"
    proc = reach("build-dataset", session, "--out", out, check=False,
                 env={"REACH_TEST_CRASH_AT": "before-rename"})
    assert proc.returncode == 70 and not out.exists()
    [unfinished] = hidden(tmp_path)
    foreign = tmp_path / ".D.building-mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    proc = reach("build-dataset", session, "--out", out)
    assert f"removed {tmp_path / unfinished}, left unfinished" in proc.stderr
    assert f"left {foreign} alone" in proc.stderr
    assert hidden(tmp_path) == [".D.building-mine"]
    assert (foreign / "notes.txt").read_text() == "keep me" and (out / "takes.parquet").exists()


def rewrite_labels(session, take, **cells):
    path = session / "labels.csv"
    rows = list(csv.DictReader(io.StringIO(path.read_text())))
    for row in rows:
        if row["take"] == take:
            row.update(cells)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    path.write_text(buf.getvalue())


@pytest.mark.parametrize("cell", ["nan", "inf", "-1e308", "40"])
def test_a_non_finite_or_far_goal_in_labels_is_refused_naming_the_cell(session, tmp_path, cell):
    """labels.csv is where a label's goals enter: a cell that is not a finite goal within
    reach is refused there (file and line named), and nothing is built from it."""
    rewrite_labels(session, "0002", pick_x=cell)
    out = tmp_path / "D"
    proc = reach("build-dataset", session, "--out", out, check=False)
    assert proc.returncode == 1, proc.stderr
    [line] = [text for text in proc.stderr.splitlines() if text.startswith("Error")]
    assert "labels.csv: line 3" in line and "pick" in line, line
    assert not out.exists()


def test_a_non_finite_number_in_session_json_is_refused_naming_file_and_field(session, tmp_path):
    info = json.loads((session / "session.json").read_text())
    info["sensor"]["serial"] = float("nan")
    (session / "session.json").write_text(json.dumps(info))  # Python writes NaN
    out = tmp_path / "D"
    line = refused(reach("build-dataset", session, "--out", out, check=False))
    assert str(session / "session.json") in line and "sensor.serial" in line
    assert not out.exists() and hidden(tmp_path) == []


def test_frames_beyond_what_the_takes_hold_are_lowered_with_a_warning(session, tmp_path):
    out = tmp_path / "D"
    proc = reach("build-dataset", session, "--out", out, "--frames", 100000)
    manifest = json.loads((out / "manifest.json").read_text())
    table = pq.read_table(out / "takes.parquet")
    longest = max(table.column("source_frames").to_pylist())
    expected = (longest + 7) // 8 * 8  # the longest segment, up to a multiple of 8
    assert longest < 200 and manifest["frames"] == expected
    assert manifest["options"]["frames_requested"] == 100000
    assert "warning: --frames 100000" in proc.stderr and f"using {expected}" in proc.stderr
    assert len(table.column("positions")[0]) == expected * 75
    # Within what the takes hold, --frames is used as given, with no warning.
    reach("build-dataset", session, "--out", out, "--frames", 64)
    assert json.loads((out / "manifest.json").read_text())["frames"] == 64


def test_levelling_turns_a_tilted_floor_normal_to_up_without_turning_about_it():
    """Independent expectation: a sensor pitched down by 10 degrees sees the floor's normal
    tilted by 10 degrees about X; levelling is the 10-degree turn about X back, nothing more."""
    import numpy as np

    from reach.core.bodyframe import levelling_rotation

    a = np.radians(10.0)
    normal = 3.0 * np.array([0.0, np.cos(a), np.sin(a)])  # not unit length: the plane's (nx, ny, nz)
    expected = np.array([[1, 0, 0], [0, np.cos(a), np.sin(a)], [0, -np.sin(a), np.cos(a)]])
    np.testing.assert_allclose(levelling_rotation(normal), expected, atol=1e-12)
    np.testing.assert_allclose(levelling_rotation([0.0, 2.0, 0.0]), np.eye(3), atol=1e-12)


@pytest.mark.parametrize("frames", [0, -8, 12, True])
def test_frames_must_be_a_positive_multiple_of_8(frames):
    from reach.core.errors import ReachError
    from reach.dataset.build import BuildOptions

    with pytest.raises(ReachError, match=f"--frames must be a positive multiple of 8 .*got {frames}$"):
        BuildOptions(frames=frames).check()
    BuildOptions(frames=8).check()


@pytest.mark.parametrize("value", ["nan", "inf", "-0.1", "1"])
def test_val_fraction_must_be_finite_and_below_one(session, tmp_path, value):
    refused(reach("build-dataset", session, "--out", tmp_path / "D", "--val-fraction", value,
                  check=False), "--val-fraction")
    assert not (tmp_path / "D").exists()
