"""Baseline for the NTU import benchmark: the algorithm of the official NTU RGB+D Python reader.

Re-implemented here (not copied) from the description of shahroudy/NTURGB-D Python/txt2npy.py:
read the whole file with readlines(), then walk it line by line with a cursor, converting the
counts with int(), and for every joint line split on spaces, convert the fields one by one with
float() into a small numpy array and store x, y, z, depth x, y and colour x, y into per-body
arrays preallocated for up to 4 bodies over all frames. Like the original it skips body ids,
hand states and tracking states, and does no validation. It exists to be timed against
reach.capture.importer on the same files (reach.bench.ntu; `reach bench --only import`).
"""

from __future__ import annotations

import numpy as np

MAX_BODIES = 4
N_JOINTS = 25


def read_skeleton(path) -> dict:
    with open(path) as f:
        lines = f.readlines()
    n_frames = int(lines[0][:-1])
    out = {"n_bodies": []}
    for b in range(MAX_BODIES):
        out[f"skel_body{b}"] = np.zeros((n_frames, N_JOINTS, 3))
        out[f"depth_body{b}"] = np.zeros((n_frames, N_JOINTS, 2))
        out[f"rgb_body{b}"] = np.zeros((n_frames, N_JOINTS, 2))
    cursor = 0
    for frame in range(n_frames):
        cursor += 1
        n_bodies = int(lines[cursor][:-1])
        if n_bodies == 0:
            continue
        out["n_bodies"].append(n_bodies)
        for b in range(n_bodies):
            cursor += 1
            body_info = lines[cursor][:-1].split(" ")  # noqa: F841 - parsed and dropped, as there
            cursor += 1
            n_joints = int(lines[cursor][:-1])
            for j in range(n_joints):
                cursor += 1
                fields = np.array(list(map(float, lines[cursor][:-1].split(" "))))
                out[f"skel_body{b}"][frame, j] = fields[:3]
                out[f"depth_body{b}"][frame, j] = fields[3:5]
                out[f"rgb_body{b}"][frame, j] = fields[5:7]
    most = max(out["n_bodies"], default=0)
    for b in range(most, MAX_BODIES):
        for kind in ("skel", "depth", "rgb"):
            del out[f"{kind}_body{b}"]
    return out

