"""The model method's assembly steps (denoise/inpaint.py) on tracks with known answers."""

from __future__ import annotations

import numpy as np

from reach.core.skeleton import JOINT, PARENTS, TOPOLOGICAL_ORDER, bone_lengths
from reach.denoise.inpaint import rigid


def skeleton_track(rng, frames=60):
    """A (F, 25, 3) track with exact bone lengths (6-40 cm) and smoothly turning bones, and
    those lengths (25,) (0 at the root)."""
    lengths = np.concatenate([[0.0], rng.uniform(0.06, 0.40, 24)])
    base = rng.standard_normal((25, 3))
    turn = rng.standard_normal((25, 3))
    t = np.linspace(0, 1, frames)[:, None, None]
    directions = base[None] + np.sin(2 * np.pi * t) * turn[None]
    directions /= np.linalg.norm(directions, axis=-1, keepdims=True)
    x = np.zeros((frames, 25, 3))
    x[:, 0] = np.array([0.1, 0.9, 2.5]) + 0.2 * t[:, 0]
    for j in TOPOLOGICAL_ORDER:
        if PARENTS[j] >= 0:
            x[:, j] = x[:, PARENTS[j]] + directions[:, j] * lengths[j]
    return x, lengths


def test_a_rigid_track_is_left_as_it_is():
    x, lengths = skeleton_track(np.random.default_rng(3))
    np.testing.assert_allclose(rigid(x, lengths), x, atol=1e-9)


def test_bones_stretched_along_themselves_get_their_lengths_back_and_move_toward_the_truth():
    rng = np.random.default_rng(4)
    x, lengths = skeleton_track(rng)
    parents = np.array([max(p, 0) for p in PARENTS])
    bones = x - x[:, parents]
    unit = bones / np.maximum(np.linalg.norm(bones, axis=-1, keepdims=True), 1e-12)
    # Each joint slides along its own bone by up to 15 % of the bone (the sensor's breathing).
    wobble = rng.uniform(-0.15, 0.15, x.shape[:2]) * lengths[None]
    noisy = x + wobble[..., None] * unit
    out = rigid(noisy, lengths)
    assert np.abs(bone_lengths(out)[:, 1:] - lengths[1:]).max() < 1e-3  # within a millimetre
    before = np.linalg.norm(noisy - x, axis=-1).mean()
    after = np.linalg.norm(out - x, axis=-1).mean()
    assert after < 0.75 * before


def test_one_stretched_leaf_bone_moves_both_ends_equally_in_the_first_pass():
    x, lengths = skeleton_track(np.random.default_rng(5), frames=4)
    leaf, parent = JOINT["Head"], JOINT["Neck"]  # the neck's only child, a leaf
    assert PARENTS[leaf] == parent and PARENTS.count(parent) == 1 and leaf not in PARENTS
    unit = (x[:, leaf] - x[:, parent]) / lengths[leaf]
    stretched = x.copy()
    stretched[:, leaf] += 0.02 * unit  # 2 cm too long
    out = rigid(stretched, lengths, passes=1)
    # No later bone of the pass touches either end: each takes half of the 2 cm.
    np.testing.assert_allclose(out[:, leaf], x[:, leaf] + 0.01 * unit, atol=1e-9)
    np.testing.assert_allclose(out[:, parent], x[:, parent] + 0.01 * unit, atol=1e-9)

