"""The dataset manifest's one reader and writer: a round trip, each refusal one line naming the
file and the key, and an old-schema manifest migrated with the documented defaults."""

from __future__ import annotations

import json
from dataclasses import fields, replace

import numpy as np
import pytest

from reach.core.errors import ReachError
from reach.core.skeleton import JOINT_NAMES, N_JOINTS, PARENTS
from reach.dataset.manifest import SCHEMA_VERSION, Manifest, Normalisation


def full_manifest() -> Manifest:
    rng = np.random.default_rng(0)
    lo = rng.uniform(-0.5, 0.0, 6)
    return Manifest(
        frames=32, reach_version="9.9", bone_lengths=rng.uniform(0.05, 0.4, N_JOINTS),
        reference_directions=rng.normal(size=(N_JOINTS, 3)), reference_rotations=rng.normal(size=(N_JOINTS, 3, 3)),
        frame="body frame", units="metres",
        normalisation=Normalisation(rng.normal(size=75), rng.uniform(0.1, 1, 75), rng.normal(size=75),
                                    rng.uniform(0.1, 1, 75)),
        goal_min=lo, goal_max=lo + rng.uniform(0.1, 0.5, 6), mean_duration_s=3.25,
        splits={"train": 5, "val": 1, "test": 1}, mirrored_takes=0,
        sessions=[{"name": "S1", "sensor": {"kind": "sim"}}], inputs=[{"session": "S1", "take": "0001"}],
        left_out=[], cleaning={"S1/0001": {"gaps": 0}}, seed=3, options={"frames": 32, "clean": {}},
        outputs={"takes.parquet": "a" * 64, "README.md": "b" * 64})


def same(a: Manifest, b: Manifest) -> bool:
    for f in fields(Manifest):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, Normalisation):
            if not all(np.array_equal(getattr(x, g.name), getattr(y, g.name)) for g in fields(Normalisation)):
                return False
        elif isinstance(x, np.ndarray):
            if not np.array_equal(x, y):
                return False
        elif x != y:
            return False
    return True


def test_write_then_read_gives_the_same_manifest(tmp_path):
    m = full_manifest()
    path = m.write(tmp_path)
    assert path == tmp_path / "manifest.json"
    back = Manifest.read(tmp_path)
    assert same(m, back) and back.schema_version == SCHEMA_VERSION
    raw = json.loads(path.read_text())
    assert raw["kind"] == "reach-dataset" and raw["joint_names"] == list(JOINT_NAMES)
    assert back.fps == pytest.approx(32 / 3.25)
    # Writing what was read gives the same bytes.
    back.write(tmp_path / "again")
    assert (tmp_path / "again" / "manifest.json").read_bytes() == path.read_bytes()


def _write_raw(tmp_path, raw: dict):
    (tmp_path / "manifest.json").write_text(json.dumps(raw))


@pytest.mark.parametrize("key, value, message", [
    ("frames", 20, "frames: must be a positive multiple of 8"),
    ("frames", None, "frames: missing"),
    ("schema_version", 99, "schema_version: 99 is newer than this reach reads"),
    ("schema_version", "two", "schema_version: expected a positive integer"),
    ("source_fps", 0, "source_fps must be > 0"),
    ("source_fps", 1e999, "source_fps must be a finite number"),
    ("mean_duration_s", 1e999, "mean_duration_s (seconds) must be a finite number"),
    ("mean_duration_s", 600, "mean_duration_s (seconds) must be <= 60"),
    ("joint_names", ["Root"], "joint_names: not the Kinect v2 skeleton"),
    ("parents", list(range(25)), "parents: not the Kinect v2 skeleton"),
    ("bone_lengths", [0.1] * 24, "bone_lengths: expected shape (25,), got (24,)"),
    ("bone_lengths", ["x"] * 25, "bone_lengths: not an array of numbers"),
    ("reference_rotations", None, "reference_rotations: missing"),
    ("goal_min", [0.0] * 5 + [1e999], "goal_min: holds a non-finite number"),
    ("goal_max", [-1.0] * 6, "goal_max: must exceed goal_min in every coordinate"),
    ("goal_max", [50.0] * 6, "goal_max: a goal further than 10 m"),
    ("normalisation", {"relative": {"mean": [0.0] * 75}}, "normalisation.relative.std: missing"),
    ("splits", {"train": -1}, "splits: expected an object of split name to a count"),
    ("seed", "x", "seed: expected an integer"),
    ("inputs", {}, "inputs: expected a list"),
    ("outputs", {"../x": "a" * 64}, "outputs: '../x' is not a file name"),
    ("outputs", {"takes.parquet": "abc"}, "outputs.takes.parquet: expected a sha256 as 64 hex digits"),
])
def test_each_refusal_is_one_line_naming_the_file_and_the_key(tmp_path, key, value, message):
    raw = full_manifest().to_json()
    if value is None:
        del raw[key]
    else:
        raw[key] = value
    # JSON has no infinity literal, but reads 1e999 as one.
    (tmp_path / "manifest.json").write_text(json.dumps(raw).replace("Infinity", "1e999"))
    with pytest.raises(ReachError) as caught:
        Manifest.read(tmp_path)
    text = str(caught.value)
    assert "\n" not in text and text.startswith(f"{tmp_path / 'manifest.json'}: ")
    assert message in text, text


def test_a_missing_file_says_what_it_expected(tmp_path):
    with pytest.raises(ReachError, match=r"manifest.json: no such file \(is this a dataset folder"):
        Manifest.read(tmp_path)


def test_a_schema_1_manifest_loads_with_the_documented_defaults(tmp_path):
    """An older builder's (or a hand-made) manifest: no source_fps, skeleton, outputs or kind."""
    old = {"schema_version": 1, "frames": 16, "bone_lengths": [0.2] * 25, "mean_duration_s": 2.0,
           "splits": {"train": 4, "val": 1}, "inputs": [], "seed": 0}
    _write_raw(tmp_path, old)
    m = Manifest.read(tmp_path, ("bone_lengths", "mean_duration_s"))
    assert m.schema_version == SCHEMA_VERSION  # migrated
    assert m.source_fps == 30.0 and m.joint_names == JOINT_NAMES and m.parents == PARENTS
    assert m.outputs is None and m.kind is None and m.normalisation is None and m.goal_min is None
    assert m.fps == 8.0 and m.splits == {"train": 4, "val": 1}
    # A manifest without a schema version is read as schema 1, and one without a duration
    # plays at the source rate.
    _write_raw(tmp_path, {"frames": 16})
    bare = Manifest.read(tmp_path)
    assert bare.source_fps == 30.0 and bare.mean_duration_s is None and bare.fps == 30.0
    # A field the caller needs and an old manifest lacks is "missing", named.
    with pytest.raises(ReachError, match=r"manifest.json: goal_min: missing"):
        Manifest.read(tmp_path, ("goal_min",))
    # The defaults are only for the old schema: a current manifest must hold every field.
    current = full_manifest().to_json()
    del current["source_fps"]
    _write_raw(tmp_path, current)
    with pytest.raises(ReachError, match=r"manifest.json: source_fps: missing"):
        Manifest.read(tmp_path)


def test_outputs_are_kept_as_written_in_lower_case(tmp_path):
    m = replace(full_manifest(), outputs={"takes.parquet": "A" * 64})
    m.write(tmp_path)
    assert Manifest.read(tmp_path).outputs == {"takes.parquet": "a" * 64}
