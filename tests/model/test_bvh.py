"""BVH export: the written file's forward kinematics reproduces the positions; Blender agrees."""

from __future__ import annotations

import json
import shutil
import subprocess
import textwrap

import numpy as np
import pytest
from model_fixtures import make_takes

from reach.core.geometry import unit
from reach.core.skeleton import JOINT_NAMES, PARENTS
from reach.dataset.representation import reference_rotations, retarget
from reach.model import bvh


@pytest.fixture(scope="module")
def motion():
    raw, *_ = make_takes(2, frames=32, seed=3)
    parents = [max(p, 0) for p in PARENTS]
    lengths = np.linalg.norm(raw[0] - raw[0][:, parents], axis=-1).mean(0)
    ref = unit(raw[:, 0] - raw[:, 0][:, parents]).mean(0)
    ref[0] = (0, 0, 1)
    rots = reference_rotations(unit(ref))
    return retarget(raw, lengths, rots)[1], lengths, rots


def _fk(path) -> np.ndarray:
    b = bvh.read_bvh(path)
    order = [b.names.index(n) for n in JOINT_NAMES]
    return b.positions()[:, order] / bvh.UNITS_PER_METRE


def test_rotations_and_position_channels_reproduce_positions(motion, tmp_path):
    positions, lengths, rots = motion
    info = bvh.write_bvh(tmp_path / "a.bvh", positions, 0.1, bvh.rest_offsets(lengths, rots))
    assert info["position_channels"] == [
        "HipLeft",
        "HipRight",
        "ShoulderLeft",
        "ShoulderRight",
        "ThumbLeft",
        "ThumbRight",
    ]
    assert not info["lengths_vary"]
    b = bvh.read_bvh(tmp_path / "a.bvh")
    assert sorted(b.names) == sorted(JOINT_NAMES) and b.frames == 32 and b.frame_time == pytest.approx(0.1)
    assert np.abs(_fk(tmp_path / "a.bvh") - positions).max() < 1e-4
    # Joints reached by rotation keep their rest offsets: only the six listed carry positions.
    assert sum(len(j.channels) == 6 for j in b.joints) == 7  # the root and those six


def test_varying_bone_lengths_fall_back_to_positions_everywhere(motion, tmp_path):
    positions, lengths, rots = motion
    stretched = positions + np.random.default_rng(0).normal(0, 0.02, positions.shape)
    info = bvh.write_bvh(tmp_path / "b.bvh", stretched, 0.1, bvh.rest_offsets(lengths, rots))
    assert info["lengths_vary"] and len(info["position_channels"]) == 24
    assert np.abs(_fk(tmp_path / "b.bvh") - stretched).max() < 1e-4


def test_reader_reports_the_line_of_bad_input(tmp_path):
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT A\n{\n  OFFSET 0 0 x\n}\n")
    with pytest.raises(bvh.InputFormatError, match="bad.bvh: line 4"):
        bvh.read_bvh(bad)


BLENDER_SCRIPT = textwrap.dedent('''
    import builtins, json, sys
    import bpy
    _open = builtins.open
    def _open_without_u(file, mode="r", *args, **kwargs):
        return _open(file, mode.replace("U", ""), *args, **kwargs)
    builtins.open = _open_without_u  # Blender 3.4's BVH importer opens with 'rU' (gone in Python 3.11)
    path, out = sys.argv[sys.argv.index("--") + 1:]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_anim.bvh(filepath=path, global_scale=0.01, rotate_mode="NATIVE")
    arm = [o for o in bpy.context.scene.objects if o.type == "ARMATURE"][0]
    action = arm.animation_data.action
    start, end = (int(round(f)) for f in action.frame_range)
    frames = []
    for f in range(start, end + 1):
        bpy.context.scene.frame_set(f)
        frames.append({b.name: list(arm.matrix_world @ b.head) for b in arm.pose.bones})
    json.dump({"bones": [b.name for b in arm.data.bones], "frames": frames}, _open(out, "w"))
''')


def blender_positions(bvh_path, tmp_path):
    """(bone names, positions (frames, 25, 3) in the BVH's axes, metres) as Blender imports them."""
    script = tmp_path / "import_check.py"
    script.write_text(BLENDER_SCRIPT)
    out = tmp_path / "blender.json"
    proc = subprocess.run(["blender", "--background", "--factory-startup", "--python-exit-code", "1",
                           "--python", str(script), "--", str(bvh_path), str(out)],
                          capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    data = json.loads(out.read_text())
    world = np.array([[frame[n] for n in JOINT_NAMES] for frame in data["frames"]])
    # The importer turns the BVH's Y-up, -Z-forward axes into Blender's Z-up: (x, y, z) -> (x, -z, y).
    return data["bones"], np.stack([world[..., 0], world[..., 2], -world[..., 1]], -1)


@pytest.mark.skipif(shutil.which("blender") is None, reason="blender is not installed (apt-get install blender)")
@pytest.mark.parametrize("bones", ["rigid", "stretching"])
def test_blender_imports_every_joint_with_positions_within_1cm(motion, tmp_path, bones):
    positions, lengths, rots = motion
    if bones == "stretching":  # position channels on every joint
        positions = positions + np.random.default_rng(1).normal(0, 0.02, positions.shape)
    path = tmp_path / "sample.bvh"
    bvh.write_bvh(path, positions, 0.1, bvh.rest_offsets(lengths, rots))
    bones, world = blender_positions(path, tmp_path)
    assert set(JOINT_NAMES) <= set(bones)
    assert world.shape == positions.shape
    assert np.abs(world - positions).max() < 0.01
