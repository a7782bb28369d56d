"""Which body in a take is the actor: one rule, used by quality figures and by cleaning.

A take can hold more than one body: a bystander walking past, or a second person standing in
view for the whole take. The rule:

1. Bodies tracked in at least `NEARLY_AS_LONG` (80 %) of the frames of the longest-tracked
   body are candidates. A person crossing the room behind the actor is tracked for a fraction
   of the take and never competes.
2. Among candidates the actor is the body nearest the centre of the view: the smallest
   angle off the sensor's axis (from the median SpineBase position), plus 0.1 per metre of
   depth away from the nominal standing spot (protocol.STAND_SPOT). The actor stands where
   the protocol places them; a second person tracked as long stands off to one side.
3. Remaining ties go to the body tracked in more frames, then to the smaller tracking id,
   so the choice never depends on the order of rows in the file.

This was capture/clean.py's rule; quality.py used to take the most-tracked body alone, so
`reach info --quality` could describe a different person from the one the dataset was built
from. The dataset's rule is kept because it is what training and evaluation see.
"""

from __future__ import annotations

import numpy as np

from reach.capture.protocol import STAND_SPOT
from reach.capture.takefile import Take
from reach.core.skeleton import JOINT

NEARLY_AS_LONG = 0.8
DEPTH_WEIGHT_PER_M = 0.1


def off_centre(take: Take, tracking_id: int) -> float:
    """How far body `tracking_id` stands from where the actor should: radians off the sensor's
    axis plus DEPTH_WEIGHT_PER_M per metre of depth from the standing spot."""
    root = take.joints[take.tracking_id == tracking_id, JOINT["SpineBase"]]
    x, z = float(np.median(root[:, 0])), float(np.median(root[:, 2]))
    return abs(np.arctan2(x - STAND_SPOT[0], max(z, 0.1))) + DEPTH_WEIGHT_PER_M * abs(z - STAND_SPOT[1])


def select_actor(take: Take) -> int | None:
    """The actor's tracking id by the rule in the module docstring, or None when no body is
    tracked in any frame."""
    counts = take.body_frames_count()
    if not counts:
        return None
    longest = max(counts.values())
    candidates = sorted(tid for tid, c in counts.items() if c >= NEARLY_AS_LONG * longest)
    if len(candidates) == 1:
        return candidates[0]
    return min(candidates, key=lambda tid: (off_centre(take, tid), -counts[tid], tid))
