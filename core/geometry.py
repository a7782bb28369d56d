"""Small geometry every stage uses: unit vectors, the rotation between two directions, and a
rotation about an axis. One definition each, for NumPy arrays and (where noted) torch tensors.

Vectors run along the last axis; leading axes are batch axes.
"""

from __future__ import annotations

import numpy as np

EPS = 1e-9  # a vector shorter than this has no direction; dividing by it is avoided


def is_torch(x) -> bool:
    """Whether x is a torch tensor (checked without importing torch)."""
    return type(x).__module__.startswith("torch")


def norm(v):
    """Euclidean length along the last axis (keeps that axis, length 1)."""
    if is_torch(v):
        return (v * v).sum(-1, keepdim=True).sqrt()
    return np.sqrt((np.asarray(v) ** 2).sum(-1, keepdims=True))


def unit(v, eps: float = EPS):
    """v scaled to length 1 along the last axis: v / max(|v|, eps), so a zero vector stays zero.
    Works on NumPy arrays and torch tensors (differentiable)."""
    if is_torch(v):
        return v / norm(v).clamp_min(eps)
    v = np.asarray(v)
    if not np.issubdtype(v.dtype, np.floating):
        v = v.astype(np.float64)
    return v / np.maximum(norm(v), eps)


def unit_and_length(v, eps: float = EPS) -> tuple[np.ndarray, np.ndarray]:
    """(unit(v), |v|) with the length's last axis dropped."""
    n = norm(v)
    return unit(v, eps), n[..., 0]


def skew(v: np.ndarray) -> np.ndarray:
    """(..., 3, 3) cross-product matrices: skew(a) @ b == cross(a, b)."""
    v = np.asarray(v, np.float64)
    k = np.zeros(v.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return k


def rotation_between(a, b) -> np.ndarray:
    """(..., 3, 3): the smallest rotation R with R @ unit(a) = unit(b) (Rodrigues). Opposite
    directions get a half turn about an axis perpendicular to a."""
    a = unit(np.asarray(a, np.float64))
    b = unit(np.asarray(b, np.float64))
    a, b = np.broadcast_arrays(a, b)
    v = np.cross(a, b)
    c = (a * b).sum(-1)
    k = skew(v)
    r = np.eye(3) + k + k @ k / np.maximum(1 + c, 1e-12)[..., None, None]
    opposite = c < -1 + 1e-9
    if np.any(opposite):
        ao = a[opposite]
        helper = np.where(np.abs(ao[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        axis = unit(np.cross(ao, helper))
        r[opposite] = 2 * axis[:, :, None] * axis[:, None, :] - np.eye(3)
    return r


def rotate_about(v, axis, angle) -> np.ndarray:
    """v rotated by `angle` radians about `axis` (right hand; Rodrigues' rotation formula)."""
    axis = unit(np.asarray(axis, np.float64))
    v = np.asarray(v, np.float64)
    c, s = np.cos(angle), np.sin(angle)
    return v * c + np.cross(axis, v) * s + axis * (v @ axis)[..., None] * (1 - c)


__all__ = ["EPS", "is_torch", "norm", "unit", "unit_and_length", "skew", "rotation_between", "rotate_about"]
