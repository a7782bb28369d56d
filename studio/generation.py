"""Generate motions for goals typed or dragged in the studio, beside the real takes nearest
those goals (from the dataset opened with --dataset, or the one the run was trained on)."""

from __future__ import annotations

import numpy as np

from reach.core.checks import finite_number, position
from reach.core.errors import ReachError
from reach.core.goals import GoalPair
from reach.model.export import sample_pairs
from reach.studio.catalogue import encode_arrays

MAX_SAMPLES = 16
NEAREST_REAL = 2


def parse_request(req) -> tuple[GoalPair, int, int]:
    """The generate request's goal pair (body frame, the frame the page's goals are in), n and seed."""
    if not isinstance(req, dict):
        raise ReachError("the body must be a JSON object")
    try:
        pick = position(req.get("pick"), "pick")
        place = position(req.get("place"), "place")
    except (TypeError, ValueError):
        raise ReachError("pick and place must be lists of three numbers") from None
    if pick.shape != (3,) or place.shape != (3,):
        raise ReachError("pick and place must be lists of three numbers")
    n = int(finite_number(req.get("n", 4), "n", low=1, high=MAX_SAMPLES))
    seed = int(finite_number(req.get("seed", 0), "seed", low=0, high=2**31 - 1))
    return GoalPair(pick, place, "body"), n, seed


def generate_message(model, dataset, goal: GoalPair, n: int, seed: int) -> bytes:
    """n samples at the goal pair (body frame), then up to NEAREST_REAL real takes, as one frames
    message whose bodies are the motions side by side (body frame, metres)."""
    samples = sample_pairs(model, goal.require("body", "the studio's goals") if hasattr(goal, "require") else goal,
                           n, seed=seed).positions  # (n, F, 25, 3)
    pick, place = goal.pick, goal.place
    motions = [m for m in samples]
    kinds = ["sample"] * n
    nearest = []
    if dataset is not None and dataset.arrays["positions"].shape[1] == samples.shape[1]:
        for i in dataset.nearest(pick, place, NEAREST_REAL):
            motions.append(dataset.arrays["positions"][i])
            kinds.append("real")
            nearest.append({"index": i, "take_id": str(dataset.arrays["take_id"][i]),
                            "pick": dataset.arrays["pick"][i].tolist(),
                            "place": dataset.arrays["place"][i].tolist()})
    joints = np.stack(motions, axis=1).astype(np.float32)  # (F, B, 25, 3)
    times = np.arange(joints.shape[0]) / model.fps
    return encode_arrays(times, joints, None, {
        "id": "generated", "status": "generated", "frame_space": "body", "kinds": kinds,
        "nearest": nearest, "floor": None,
        "label": {"pick": [float(v) for v in pick], "place": [float(v) for v in place]}})
