"""A take drawn with its label, for a person checking it: the actor's front and side views
over time (a strip picture) or as an animation, with the goals and the labelled frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ReachError
from .build import floor_plane
from .clean import UnusableTake, clean_track, select_actor
from .labels import Label
from .render import ANIMATED, STILL, VIDEO_CODECS, render_animation, render_strip

FORMATS = STILL + ANIMATED + tuple(VIDEO_CODECS)


def check_format(out) -> str:
    """The picture format of `out` by its extension, or ReachError naming those there are."""
    ext = Path(out).suffix.lower()
    if ext not in FORMATS:
        raise ReachError(f"{out}: unknown picture format {ext!r} (use {', '.join(FORMATS)})")
    return ext


def floor_height(floor: np.ndarray, positions: np.ndarray) -> float | None:
    """The floor's height (camera y, metres) under the actor's median root position, from the
    floor plane the dataset builder trusts (dataset.build.floor_plane), or None without one."""
    plane = floor_plane(floor)
    if plane is None:
        return None
    nx, ny, nz, w = plane
    root = np.nanmedian(positions[:, 0], axis=0)
    # On the plane nx*x + ny*y + nz*z + w = 0, straight below the root.
    return float(-(w + nx * root[0] + nz * root[2]) / ny)


def draw_take(take, label: Label, out, title: str) -> Path:
    """Draw a take's actor with its label: a strip picture, or an animation by extension."""
    out = Path(out)
    ext = check_format(out)
    try:
        track = clean_track(take)
        positions, inferred = track.positions, track.inferred
    except UnusableTake:
        joints, states, _, _ = take.track(select_actor(take))
        positions, inferred = joints, states == 1
    goals = (label.pick, label.place)
    highlight = (label.pick_frame, label.place_frame)
    floor_y = floor_height(take.floor, positions)
    if ext in ANIMATED or ext in VIDEO_CODECS:
        fps = 1.0 / float(np.median(np.diff(take.times_s))) if take.n_frames > 1 else 30.0
        render_animation([positions], [goals], out, fps=fps, highlight=[highlight],
                         inferred=[inferred], titles=[title], floor_y=[floor_y])
    else:
        render_strip([positions], [goals], highlight=[highlight], out_png=out,
                     inferred=[inferred], titles=[title], floor_y=[floor_y], columns=10)
    return out
