"""Tracking-quality figures of takes, measured the way docs/reference/kinect.md measures real recordings.

- jitter: per joint, the RMS distance (mm) of its position from a centred 5-frame moving
  average, the first and last 5 frames left out; a group's figure is the median over its joints.
- inferred / not-tracked fractions of joint samples; timestamp gaps over 50 ms; per-bone
  coefficient of variation of length over the take; frames with more than one body.
- implausible samples: joints reported where no body can be (plausibility.py). They are
  counted, and left out of jitter and bone lengths as cleaning leaves them out of the track.
Figures are of the take's actor, chosen by actor.select_actor (the rule the dataset uses);
multi-body frames count every frame with more than one body, whoever they are.
"""

from __future__ import annotations

import numpy as np

from reach.capture.actor import select_actor
from reach.capture.plausibility import implausible_joints
from reach.capture.takefile import Take
from reach.core.frames import TICKS_PER_SECOND
from reach.core.skeleton import BONES, INFERRED, JOINT_GROUPS, JOINT_NAMES, N_JOINTS, NOT_TRACKED

EDGE_FRAMES = 5
WINDOW = 5
GAP_S = 0.050


def _jitter_sums(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per joint: sum of squared distances from the centred moving average, and sample count."""
    t = len(joints)
    sq = np.zeros(N_JOINTS)
    n = np.zeros(N_JOINTS)
    if t < 2 * EDGE_FRAMES + 1:
        return sq, n
    kernel_half = WINDOW // 2
    csum = np.cumsum(np.nan_to_num(joints, nan=0.0).astype(np.float64), axis=0)
    csum = np.concatenate([np.zeros((1, N_JOINTS, 3)), csum])
    valid = ~np.isnan(joints[..., 0])
    vsum = np.concatenate([np.zeros((1, N_JOINTS)), np.cumsum(valid, axis=0)])
    idx = np.arange(EDGE_FRAMES, t - EDGE_FRAMES)
    lo, hi = idx - kernel_half, idx + kernel_half + 1
    mean = (csum[hi] - csum[lo]) / WINDOW
    full = (vsum[hi] - vsum[lo]) == WINDOW  # the whole window is present
    d2 = ((joints[idx].astype(np.float64) - mean) ** 2).sum(-1)
    d2 = np.where(full, d2, 0.0)
    return d2.sum(0), full.sum(0).astype(float)


def _group_jitter(sq: np.ndarray, n: np.ndarray) -> dict:
    per_joint = np.sqrt(sq / np.maximum(n, 1)) * 1000.0
    per_joint[n == 0] = np.nan
    out = {}
    for group, joints in JOINT_GROUPS.items():
        vals = per_joint[list(joints)]
        vals = vals[~np.isnan(vals)]
        out[group] = round(float(np.median(vals)), 3) if len(vals) else None
    return out


def _bone_cv(joints: np.ndarray) -> dict:
    out = {}
    for child, parent in BONES:
        length = np.linalg.norm(joints[:, child] - joints[:, parent], axis=-1)
        length = length[~np.isnan(length)]
        if len(length) < 2 or length.mean() <= 0:
            out[JOINT_NAMES[child]] = None
        else:
            out[JOINT_NAMES[child]] = round(float(length.std() / length.mean()), 5)
    return out


def take_quality(take: Take) -> dict:
    """The quality figures of one take (see the module docstring)."""
    gaps = np.diff(take.timestamps) / TICKS_PER_SECOND
    actor_id = select_actor(take)
    if actor_id is None:
        return {"id": take.take_id, "frames": take.n_frames, "jitter_mm": {g: None for g in JOINT_GROUPS},
                "inferred_fraction": 0.0, "not_tracked_fraction": 0.0, "implausible_samples": 0,
                "gaps_over_50ms": int((gaps > GAP_S).sum()), "bone_length_cv": {},
                "multi_body_frames": take.multi_body_frames(), "_sums": None}
    joints, states, _, present = take.track(actor_id)
    implausible = implausible_joints(joints, states)
    joints = np.where(implausible[..., None], np.nan, joints)
    actor_states = states[present]
    samples = actor_states.size
    sq, n = _jitter_sums(joints)
    return {
        "id": take.take_id,
        "frames": take.n_frames,
        "actor_tracking_id": actor_id,
        "jitter_mm": _group_jitter(sq, n),
        "inferred_fraction": round(float((actor_states == INFERRED).sum() / max(samples, 1)), 6),
        "not_tracked_fraction": round(float((actor_states == NOT_TRACKED).sum() / max(samples, 1)), 6),
        "inferred_samples": int((actor_states == INFERRED).sum()),
        "not_tracked_samples": int((actor_states == NOT_TRACKED).sum()),
        "implausible_samples": int(implausible.sum()),
        "joint_samples": int(samples),
        "gaps_over_50ms": int((gaps > GAP_S).sum()),
        "median_gap_ms": round(float(np.median(gaps) * 1000), 3) if len(gaps) else None,
        "bone_length_cv": _bone_cv(joints[present]),
        "multi_body_frames": take.multi_body_frames(),
        "_sums": (sq, n),
    }


def session_quality(per_take: list[dict]) -> dict:
    """Pool take figures: jitter over all samples, fractions over all joint samples, gaps,
    implausible samples and multi-body frames summed, bone-length CV the mean of the takes'
    (it is a within-take variation)."""
    sq = np.zeros(N_JOINTS)
    n = np.zeros(N_JOINTS)
    inferred = not_tracked = implausible = samples = gaps = multi = frames = 0
    cvs: dict[str, list[float]] = {}
    for q in per_take:
        if q.get("_sums") is not None:
            sq += q["_sums"][0]
            n += q["_sums"][1]
        inferred += q.get("inferred_samples", 0)
        not_tracked += q.get("not_tracked_samples", 0)
        implausible += q["implausible_samples"]
        samples += q.get("joint_samples", 0)
        gaps += q["gaps_over_50ms"]
        multi += q["multi_body_frames"]
        frames += q["frames"]
        for bone, cv in q["bone_length_cv"].items():
            if cv is not None:
                cvs.setdefault(bone, []).append(cv)
    return {
        "takes": len(per_take),
        "frames": frames,
        "jitter_mm": _group_jitter(sq, n),
        "inferred_fraction": round(inferred / max(samples, 1), 6),
        "not_tracked_fraction": round(not_tracked / max(samples, 1), 6),
        "implausible_samples": int(implausible),
        "gaps_over_50ms": int(gaps),
        "bone_length_cv": {b: round(float(np.mean(v)), 5) for b, v in cvs.items()},
        "multi_body_frames": int(multi),
    }


def public(q: dict) -> dict:
    """A figure dict without its internal pooling sums (for JSON)."""
    return {k: v for k, v in q.items() if not k.startswith("_")}
