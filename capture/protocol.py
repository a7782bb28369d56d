"""Protocols: planned pick and place goal pairs, in camera space (metres).

The workspace is laid out around a nominal standing spot 2.5 m in front of a sensor mounted
0.8 m above the floor: goals from near the floor to about 2 m high, within about 1 m either
side of the actor and in front of them (towards the sensor, smaller Z).
"""

from __future__ import annotations

import csv
import logging
from pathlib import Path

import numpy as np

from reach.core.box import ObjectDescription, held_box_in_frame
from reach.core.camera import CameraModel
from reach.core.errors import GoalError, InputFormatError, ReachError
from reach.core.fileio import atomic_path, open_regular
from reach.core.frames import TakePlan
from reach.core.skeleton import HANDS

log = logging.getLogger(__name__)

SENSOR_HEIGHT_M = 0.8
FLOOR_Y = -SENSOR_HEIGHT_M
STAND_SPOT = (0.0, 2.5)  # x, z of the actor's rest position
WORKSPACE = {
    "x": (-1.0, 1.0),
    "y": (FLOOR_Y + 0.05, FLOOR_Y + 1.95),
    "z": (STAND_SPOT[1] - 0.85, STAND_SPOT[1] - 0.25),
}
# Hard bounds beyond which a planned goal is refused as absurd (a typo, or millimetres).
GOAL_LIMITS = {"x": (-3.0, 3.0), "y": (-2.5, 2.5), "z": (0.3, 6.0)}
COLUMNS = ["take", "pick_x", "pick_y", "pick_z", "place_x", "place_y", "place_z", "hands"]


def _lhs(rng: np.random.Generator, n: int, dims: int) -> np.ndarray:
    """Latin hypercube in [0, 1)^dims: every coordinate covers n strata once."""
    u = (rng.random((n, dims)) + np.arange(n)[:, None]) / n
    for d in range(dims):
        u[:, d] = u[rng.permutation(n), d]
    return u


def _grid_pairs(rng: np.random.Generator, n: int, grid: tuple[int, int, int]) -> np.ndarray:
    """Pick and place cells of a 3-D grid, every ordered pair of distinct cells in turn,
    jittered inside their cells."""
    nx, ny, nz = grid
    cells = np.array([(i, j, k) for i in range(nx) for j in range(ny) for k in range(nz)], float)
    pairs = [(a, b) for a in range(len(cells)) for b in range(len(cells)) if a != b]
    if not pairs:
        pairs = [(0, 0)]
    order = rng.permutation(len(pairs))
    chosen = [pairs[order[i % len(pairs)]] for i in range(n)]
    size = np.array(grid, float)
    out = np.empty((n, 6))
    for i, (a, b) in enumerate(chosen):
        out[i, :3] = (cells[a] + rng.random(3)) / size
        out[i, 3:] = (cells[b] + rng.random(3)) / size
    return out


def make_protocol(n: int, seed: int = 0, grid: tuple[int, int, int] | None = None) -> list[TakePlan]:
    if n < 1:
        raise GoalError("a protocol needs at least one take")
    rng = np.random.default_rng(seed)
    u = _grid_pairs(rng, n, grid) if grid else _lhs(rng, n, 6)
    lo = np.array([WORKSPACE[a][0] for a in "xyz"] * 2)
    hi = np.array([WORKSPACE[a][1] for a in "xyz"] * 2)
    goals = lo + u * (hi - lo)
    return [TakePlan(i + 1, tuple(map(float, np.round(g[:3], 4))), tuple(map(float, np.round(g[3:], 4))))
            for i, g in enumerate(goals)]


def _check_replaceable(path: Path) -> None:
    """Refuse to replace an existing file that is not a protocol (or empty): `protocol make`
    may remake a protocol under its old name, but a mistyped OUT (a session's session.json, a
    goals file) must not be overwritten with goal pairs."""
    if not path.exists() and not path.is_symlink():
        return
    try:
        with open_regular(path, "protocol") as f:
            first = f.readline(4096).decode("utf-8", "replace")
    except InputFormatError as exc:
        raise ReachError(f"{exc}; not replacing it") from None
    if first and [c.strip() for c in first.strip().split(",")[:7]] != COLUMNS[:7]:
        raise ReachError(f"{path}: exists and is not a protocol (its first line is not the header "
                         f"{','.join(COLUMNS)}); not replacing it, choose another file")


def write_protocol(path, plans: list[TakePlan]) -> None:
    path = Path(path)
    _check_replaceable(path)
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(COLUMNS)
            for p in plans:
                w.writerow([p.index, *p.pick, *p.place, p.hands or ""])


def check_goal(goal, path, where: str) -> None:
    for axis, v in zip("xyz", goal):
        lo, hi = GOAL_LIMITS[axis]
        if not np.isfinite(v) or not lo <= v <= hi:
            raise InputFormatError(path, where, f"goal {axis}={v} is outside {lo}..{hi} m (camera space)")


def read_protocol(path) -> list[TakePlan]:
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFormatError(path, None, f"cannot read protocol ({exc})") from None
    rows = list(csv.reader(text.splitlines()))
    if not rows or [c.strip() for c in rows[0][:7]] != COLUMNS[:7]:
        raise InputFormatError(path, "line 1", f"expected header {','.join(COLUMNS)}")
    plans = []
    for lineno, row in enumerate(rows[1:], start=2):
        if not row or not any(c.strip() for c in row):
            continue
        if len(row) not in (7, 8):
            raise InputFormatError(path, f"line {lineno}", f"expected 7 or 8 fields, found {len(row)}")
        try:
            vals = [float(c) for c in row[1:7]]
            index = int(row[0])
        except ValueError:
            raise InputFormatError(path, f"line {lineno}", "non-numeric field") from None
        pick, place = tuple(vals[:3]), tuple(vals[3:])
        check_goal(pick, path, f"line {lineno}")
        check_goal(place, path, f"line {lineno}")
        hands = row[7].strip() if len(row) == 8 and row[7].strip() else None
        if hands is not None and hands not in HANDS:
            raise InputFormatError(path, f"line {lineno}", f"hands must be left, right or both, not {hands!r}")
        plans.append(TakePlan(index, pick, place, hands))
    if not plans:
        raise InputFormatError(path, None, "protocol has no takes")
    return plans


def check_colour_view(plans: list[TakePlan], camera, obj=None, path=None) -> int:
    """How many planned goals the colour camera cannot see whole, each told to this module's
    logger as a one-line warning: goals where the box, held there square to the sensor, would
    not lie wholly in the colour camera's frame (`camera`: a CameraModel or its metadata)
    with the take's hands (with either grip, one hand or both, when the plan leaves the hands
    open): markers cannot measure such a goal, and the take keeps its hand goals. Not an
    error: the take is recorded as planned."""

    if isinstance(camera, dict):
        camera = CameraModel.from_metadata(camera, "colour camera")
    obj = obj or ObjectDescription()
    where = f"{path}: " if path is not None else ""
    grip_names = {"left": "in the left hand", "right": "in the right hand", "one": "in one hand",
                  "both": "in both hands"}
    unseen_goals = 0
    for plan in plans:
        for name in ("pick", "place"):
            goal = getattr(plan, name)
            if goal is None:
                continue
            grips = [plan.hands] if plan.hands else ["one", "both"]
            unseen = [g for g in grips if not held_box_in_frame(
                camera, obj, goal, "right" if g == "one" else g, rotation=np.eye(3))]
            if not unseen:
                continue
            held = " or ".join(grip_names[g] for g in unseen)
            log.warning(f"{where}take {plan.index}: the {name} goal ({', '.join(f'{v:g}' for v in goal)}) "
                        f"puts the box held {held} partly outside the colour camera's frame: markers "
                        "cannot measure it there and the take will use its hand goals (aim the camera "
                        "to see the whole goal area)")
            unseen_goals += 1
    return unseen_goals
