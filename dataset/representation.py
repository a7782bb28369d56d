"""The paper's motion representations and the transforms between them, each with its inverse.

- absolute: positions (..., T, 25, 3), metres.
- relative: (..., T, 25, 3); for joint j > 0 the unit direction of its bone (joint minus parent)
  expressed in a per-joint frame whose z axis is that bone's reference direction, i.e.
  `relative[t, j] = R_j @ unit(p_j - p_parent(j))`; for the root its displacement since the
  previous frame (zero at frame 0, so the root starts at the origin).

One implementation serves NumPy arrays and torch tensors (the dataset builder and the model),
so the two can never disagree. Every function here is differentiable under torch and has no
learned parameters.
"""

from __future__ import annotations

import numpy as np

from reach.core.geometry import is_torch as _is_torch
from reach.core.geometry import rotation_between, unit
from reach.core.skeleton import N_JOINTS, PARENTS, TOPOLOGICAL_ORDER

_PARENT_INDEX = np.array([max(p, 0) for p in PARENTS])


def _like(x, array: np.ndarray):
    """`array` as the same kind (and dtype, device) as `x`."""
    if _is_torch(x):
        import torch
        return torch.as_tensor(array, dtype=x.dtype, device=x.device)
    return np.asarray(array, dtype=x.dtype if np.issubdtype(np.asarray(x).dtype, np.floating) else np.float64)


def _ancestor_matrix() -> np.ndarray:
    """A[j, k] = 1 where bone k (named by its child) lies on the path from the root to j."""
    a = np.zeros((N_JOINTS, N_JOINTS))
    for j in range(N_JOINTS):
        k = j
        while k > 0:
            a[j, k] = 1.0
            k = PARENTS[k]
    return a


ANCESTORS = _ancestor_matrix()


def bone_vectors(positions):
    """p_j - p_parent(j) for every joint; zero for the root."""
    return positions - positions[..., _PARENT_INDEX, :]


def rotation_to_z(direction: np.ndarray) -> np.ndarray:
    """The smallest rotation R with R @ direction = +z (Rodrigues)."""
    return rotation_between(direction, np.array([0.0, 0.0, 1.0]))


def reference_rotations(reference_directions: np.ndarray) -> np.ndarray:
    """(25, 3, 3) rotations taking each joint's reference bone direction to +z; identity at the root."""
    rot = np.zeros((N_JOINTS, 3, 3))
    rot[0] = np.eye(3)
    for j in range(1, N_JOINTS):
        rot[j] = rotation_to_z(reference_directions[j])
    return rot


def a_to_r(positions, rotations):
    """Absolute positions (..., T, 25, 3) -> relative motion (..., T, 25, 3)."""
    r = _like(positions, rotations)
    dirs = unit(bone_vectors(positions))
    local = _apply(r, dirs)
    root = positions[..., :, 0, :]
    disp = root[..., 1:, :] - root[..., :-1, :]
    zero = root[..., :1, :] * 0
    disp = _cat(positions, [zero, disp], -2)
    return _cat(positions, [disp[..., None, :], local[..., 1:, :]], -2)


def r_to_a(relative, lengths, rotations):
    """Relative motion (..., T, 25, 3) and bone lengths (25,) -> positions (..., T, 25, 3).

    Directions are used as given (the model normalises them first). The root is placed by
    summing its displacements, so frame 0's root is at the origin.
    """
    r = _like(relative, rotations)
    length = _like(relative, np.asarray(lengths, np.float64).reshape(N_JOINTS))
    world = _apply_transpose(r, relative)  # R_j^T @ relative_j
    bones = world * length[:, None]
    bones = bones * _like(relative, (np.arange(N_JOINTS) > 0).astype(np.float64))[:, None]
    anc = _like(relative, ANCESTORS)
    offsets = _einsum(relative, "jk,...kc->...jc", anc, bones)
    root = _cumsum(relative, relative[..., :, 0, :], -2)
    return root[..., None, :] + offsets


def _apply(r, v):
    """R_j @ v_j for every joint: r (25, 3, 3), v (..., 25, 3)."""
    return _einsum(v, "jab,...jb->...ja", r, v)


def _apply_transpose(r, v):
    return _einsum(v, "jba,...jb->...ja", r, v)


def _einsum(x, spec, *ops):
    if _is_torch(x):
        import torch
        return torch.einsum(spec, *ops)
    return np.einsum(spec, *ops)


def _cat(x, parts, axis):
    if _is_torch(x):
        import torch
        return torch.cat(parts, dim=axis)
    return np.concatenate(parts, axis=axis)


def _cumsum(x, values, axis):
    if _is_torch(x):
        import torch
        return torch.cumsum(values, dim=axis)
    return np.cumsum(values, axis=axis)


def retarget(positions, lengths, rotations):
    """Positions with their bones set to `lengths` and directions kept: rToA(aToR(p), s).

    The root keeps its own path relative to frame 0 (the result starts at the origin).
    """
    return r_to_a(a_to_r(positions, rotations), lengths, rotations)


# --- normalisation, each with its inverse -------------------------------------------------
def normalise(x, mean, std):
    """Per-channel whitening: (x - mean) / std, channels last."""
    return (x - _like(x, mean)) / _like(x, std)


def denormalise(z, mean, std):
    return z * _like(z, std) + _like(z, mean)


def scale_goals(goals, goal_min, goal_max):
    """Goals (..., 6) in metres -> [-1, 1] per coordinate over the training range."""
    lo, hi = _like(goals, goal_min), _like(goals, goal_max)
    return 2 * (goals - lo) / (hi - lo) - 1


def unscale_goals(scaled, goal_min, goal_max):
    lo, hi = _like(scaled, goal_min), _like(scaled, goal_max)
    return (scaled + 1) / 2 * (hi - lo) + lo


__all__ = [
    "a_to_r", "r_to_a", "retarget", "reference_rotations", "rotation_to_z", "bone_vectors",
    "normalise", "denormalise", "scale_goals", "unscale_goals", "TOPOLOGICAL_ORDER",
]
