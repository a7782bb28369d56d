"""BVH export of joint positions, and a small reader (forward kinematics) to check it.

The hierarchy is the Kinect v2 tree rooted at SpineBase, every joint keeping its Kinect name.
Offsets are the rest pose: the dataset's bone lengths along its reference directions, so
every file from one model shares one skeleton. Units are centimetres (as most mocap BVH
files); rotations are Euler angles in degrees, channel order Z X Y.

Joints with several children. A BVH joint has one rotation, shared by all its children's
bones, so rotations alone cannot give each child its own direction at SpineBase (SpineMid,
HipLeft, HipRight), SpineShoulder (Neck, ShoulderLeft, ShoulderRight) and the wrists (Hand,
Thumb). This writer uses position channels, not helper joints: the joint's rotation is the
frame its main child (SpineMid, Neck, Hand) and its next child span, so the main child
follows by rotation, and the other children (HipLeft, HipRight, ShoulderLeft, ShoulderRight,
ThumbLeft, ThumbRight) carry `Xposition Yposition Zposition` channels giving their place in
the parent's frame each frame. BVH has no comment syntax (a leading `#` line makes Blender's
importer refuse the file), so the file states this the only legal way: those six joints
declare 6 channels, the others 3. Blender applies such channels; the skeleton keeps exactly
the 25 Kinect joints, with no extra bones.

Motions whose bone lengths vary over time (the absolute-positions ablation) cannot be
reproduced by rotations of fixed offsets at all: then every joint gets position channels.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from reach.core.errors import InputFormatError
from reach.core.fileio import atomic_path
from reach.core.geometry import rotation_between as _between
from reach.core.geometry import unit as _unit
from reach.core.skeleton import JOINT_NAMES, PARENTS

MAIN_CHILD = {"SpineBase": "SpineMid", "SpineShoulder": "Neck", "WristLeft": "HandLeft", "WristRight": "HandRight"}
UNITS_PER_METRE = 100.0
END_SITE_M = 0.05
LENGTH_TOLERANCE_M = 1e-4
ROTATION_ORDER = "ZXY"


def rest_offsets(bone_lengths, reference_rotations) -> np.ndarray:
    """(25, 3) metres: each joint's rest offset from its parent, lengths along R_j^T z."""
    rot = np.asarray(reference_rotations, np.float64)
    directions = rot[:, 2, :]  # R_j @ d = z  =>  d = R_j^T z, the third row of R_j
    offsets = directions * np.asarray(bone_lengths, np.float64)[:, None]
    offsets[0] = 0
    return offsets


def _children(parents) -> list[list[int]]:
    kids = [[] for _ in parents]
    for j, p in enumerate(parents):
        if p >= 0:
            kids[p].append(j)
    return kids


def _ordered_children(j, kids, names) -> list[int]:
    main = MAIN_CHILD.get(names[j])
    return sorted(kids[j], key=lambda c: (names[c] != main, c))


def _frame(a, b):
    """(..., 3, 3) rotation whose columns are unit(a), the part of b normal to a, and their cross."""
    x = _unit(a)
    y = _unit(b - np.sum(b * x, -1, keepdims=True) * x)
    return np.stack([x, y, np.cross(x, y)], -1)


def _euler_zxy(m):
    """Angles (F, 3) in radians (z, x, y) with m = Rz @ Rx @ Ry."""
    x = np.arcsin(np.clip(m[:, 2, 1], -1, 1))
    z = np.arctan2(-m[:, 0, 1], m[:, 1, 1])
    y = np.arctan2(-m[:, 2, 0], m[:, 2, 2])
    gimbal = np.abs(m[:, 2, 1]) > 1 - 1e-9
    z = np.where(gimbal, np.arctan2(m[:, 1, 0], m[:, 0, 0]), z)
    y = np.where(gimbal, 0.0, y)
    return np.stack([np.unwrap(z), x, np.unwrap(y)], -1)


def _axis_rotation(axis: str, angle):
    c, s = np.cos(angle), np.sin(angle)
    r = np.zeros(np.shape(angle) + (3, 3))
    i = "XYZ".index(axis)
    j, k = [n for n in range(3) if n != i]
    r[..., i, i] = 1
    r[..., j, j], r[..., k, k] = c, c
    sign = -1 if axis == "Y" else 1  # Ry has +sin at [0, 2]
    r[..., j, k], r[..., k, j] = -s * sign, s * sign
    return r


def write_bvh(path, positions, frame_time: float, offsets=None, joint_names=JOINT_NAMES, parents=PARENTS) -> dict:
    """Write positions (F, 25, 3) metres as BVH; offsets (25, 3) metres default to frame 0's bones.

    Returns a summary: which joints carry position channels and why.
    """
    p = np.asarray(positions, np.float64)
    names, parents = list(joint_names), list(parents)
    frames, n_joints = p.shape[:2]
    if p.shape[1:] != (len(names), 3):
        raise ValueError(f"positions must be (frames, {len(names)}, 3), got {p.shape}")
    parent_index = np.array([max(q, 0) for q in parents])
    off = np.asarray(offsets, np.float64) if offsets is not None else p[0] - p[0, parent_index]
    off = off.copy()
    off[0] = 0
    kids = _children(parents)
    order = _topological(parents)
    current = p - p[:, parent_index]
    rest_len = np.linalg.norm(off, axis=-1)
    lengths_vary = bool(np.any(np.abs(np.linalg.norm(current[:, 1:], axis=-1) - rest_len[1:]) > LENGTH_TOLERANCE_M))

    positional = set()
    for j in range(n_joints):
        ordered = _ordered_children(j, kids, names)
        positional.update(ordered[1:])
    if lengths_vary:
        positional = set(range(1, n_joints))

    glob = np.zeros((n_joints, frames, 3, 3))
    eye = np.broadcast_to(np.eye(3), (frames, 3, 3))
    for j in order:
        g_parent = glob[parents[j]] if parents[j] >= 0 else eye
        ordered = _ordered_children(j, kids, names)
        if not ordered:
            glob[j] = g_parent
        elif len(ordered) == 1:
            c = ordered[0]
            glob[j] = _between(np.einsum("fab,b->fa", g_parent, _unit(off[c])), _unit(current[:, c])) @ g_parent
        else:
            c0, c1 = ordered[:2]
            glob[j] = _frame(current[:, c0], current[:, c1]) @ _frame(off[c0], off[c1]).T

    channels, values = {}, {}
    for j in order:
        g_parent = glob[parents[j]] if parents[j] >= 0 else eye
        local = np.swapaxes(g_parent, -1, -2) @ glob[j]
        angles = np.degrees(_euler_zxy(local))
        cols = []
        if j == 0:
            cols.append(p[:, 0] * UNITS_PER_METRE)
        elif j in positional:
            cols.append(np.einsum("fba,fb->fa", g_parent, current[:, j]) * UNITS_PER_METRE)
        cols.append(angles)
        values[j] = np.concatenate(cols, 1)
        channels[j] = (["Xposition", "Yposition", "Zposition"] if (j == 0 or j in positional) else []) + \
            [f"{a}rotation" for a in ROTATION_ORDER]

    lines = ["HIERARCHY"]
    file_order = []  # motion columns follow the joints as the hierarchy lists them

    def emit(j, depth):
        file_order.append(j)
        pad = "  " * depth
        kind = "ROOT" if parents[j] < 0 else "JOINT"
        lines.append(f"{pad}{kind} {names[j]}")
        lines.append(f"{pad}{{")
        o = off[j] * UNITS_PER_METRE
        lines.append(f"{pad}  OFFSET {o[0]:.6f} {o[1]:.6f} {o[2]:.6f}")
        lines.append(f"{pad}  CHANNELS {len(channels[j])} {' '.join(channels[j])}")
        ordered = _ordered_children(j, kids, names)
        for c in ordered:
            emit(c, depth + 1)
        if not ordered:
            tip = (
                _unit(off[j]) * END_SITE_M * UNITS_PER_METRE
                if rest_len[j] > 0
                else np.array([0, END_SITE_M * UNITS_PER_METRE, 0])
            )
            lines.extend(
                [
                    f"{pad}  End Site",
                    f"{pad}  {{",
                    f"{pad}    OFFSET {tip[0]:.6f} {tip[1]:.6f} {tip[2]:.6f}",
                    f"{pad}  }}",
                ]
            )
        lines.append(f"{pad}}}")

    emit(0, 0)
    lines += ["MOTION", f"Frames: {frames}", f"Frame Time: {frame_time:.8f}"]
    table = np.concatenate([values[j] for j in file_order], 1)
    body = "\n".join(" ".join(f"{v:.6f}" for v in row) for row in table)
    with atomic_path(path) as tmp:
        Path(tmp).write_text("\n".join(lines) + "\n" + body + "\n")
    return {"position_channels": sorted(names[j] for j in positional), "lengths_vary": lengths_vary,
            "frames": frames, "frame_time": frame_time}


def _topological(parents) -> list[int]:
    order, placed = [], set()
    while len(order) < len(parents):
        for j, q in enumerate(parents):
            if j not in placed and (q < 0 or q in placed):
                order.append(j)
                placed.add(j)
    return order


# --- reading -------------------------------------------------------------------------------
@dataclass
class BVHJoint:
    name: str
    parent: int
    offset: np.ndarray
    channels: list[str]
    children: list[int] = field(default_factory=list)


@dataclass
class BVH:
    joints: list[BVHJoint]
    frame_time: float
    motion: np.ndarray  # (frames, total channels)

    @property
    def names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def frames(self) -> int:
        return self.motion.shape[0]

    def positions(self) -> np.ndarray:
        """World positions (frames, joints, 3) in file units, by forward kinematics.

        A joint with position channels is placed by them (they replace its OFFSET, as
        Blender reads them); rotation channels compose in the order they are listed.
        """
        f = self.frames
        out = np.zeros((f, len(self.joints), 3))
        rot = np.zeros((len(self.joints), f, 3, 3))
        col = 0
        for j, joint in enumerate(self.joints):
            values = self.motion[:, col:col + len(joint.channels)]
            col += len(joint.channels)
            local_t = np.broadcast_to(joint.offset, (f, 3)).copy()
            local_r = np.broadcast_to(np.eye(3), (f, 3, 3)).copy()
            for k, ch in enumerate(joint.channels):
                axis, kind = ch[0].upper(), ch[1:].lower()
                if kind == "position":
                    local_t[:, "XYZ".index(axis)] = values[:, k]
                else:
                    local_r = local_r @ _axis_rotation(axis, np.radians(values[:, k]))
            if joint.parent < 0:
                out[:, j] = local_t
                rot[j] = local_r
            else:
                out[:, j] = out[:, joint.parent] + np.einsum("fab,fb->fa", rot[joint.parent], local_t)
                rot[j] = rot[joint.parent] @ local_r
        return out


def read_bvh(path) -> BVH:
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputFormatError(path, None, "no such file") from None
    lines = [ln.split() for ln in text.splitlines()]
    joints: list[BVHJoint] = []
    stack: list[int] = []
    i = 0

    def fail(message):
        raise InputFormatError(path, f"line {i + 1}", message)

    if not lines or lines[0] != ["HIERARCHY"]:
        fail("expected HIERARCHY")
    i = 1
    in_end = False
    while i < len(lines):
        words = lines[i]
        if not words:
            i += 1
            continue
        key = words[0].upper()
        if key in ("ROOT", "JOINT"):
            parent = stack[-1] if stack else -1
            joints.append(BVHJoint(" ".join(words[1:]), parent, np.zeros(3), []))
            if parent >= 0:
                joints[parent].children.append(len(joints) - 1)
        elif key == "END":
            in_end = True
        elif key == "{":
            if not in_end:
                stack.append(len(joints) - 1)
        elif key == "}":
            if in_end:
                in_end = False
            elif stack:
                stack.pop()
            else:
                fail("unbalanced }")
        elif key == "OFFSET":
            if not in_end:
                try:
                    joints[-1].offset = np.array([float(v) for v in words[1:4]])
                except (ValueError, IndexError):
                    fail("bad OFFSET")
        elif key == "CHANNELS":
            joints[-1].channels = words[2:2 + int(words[1])]
        elif key == "MOTION":
            break
        else:
            fail(f"unexpected {words[0]!r}")
        i += 1
    try:
        n_frames = int(lines[i + 1][1])
        frame_time = float(lines[i + 2][2])
        rows = [list(map(float, ln)) for ln in lines[i + 3:i + 3 + n_frames]]
    except (IndexError, ValueError):
        fail("bad MOTION header or data")
    width = sum(len(j.channels) for j in joints)
    if len(rows) != n_frames or any(len(r) != width for r in rows):
        fail(f"expected {n_frames} frames of {width} values")
    return BVH(joints, frame_time, np.array(rows).reshape(n_frames, width))


__all__ = ["write_bvh", "read_bvh", "rest_offsets", "BVH", "BVHJoint", "MAIN_CHILD", "UNITS_PER_METRE"]
