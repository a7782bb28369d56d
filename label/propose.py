"""Proposing labels from the motion itself: grasp and release, carrying hand(s), goals, segment.

A reach-and-place take moves the carrying hand out to the pick goal, where it slows to a stop
and closes (grasp), carries to the place goal, stops and opens (release), and returns. So:
- the carrying hand is the one whose HandState closes for a stretch (where the sensor reports
  hand states), else the arm that extends most relative to its shoulder; both hands when both
  do (two-handed carries);
- the grasp and release are the hand-speed minima at the extremes of the reach (far from where
  the hand rested), taken next to the start and end of the closed stretch when there is one;
- each goal is the hand position there (the midpoint for two hands), the median over the still
  frames around the moment, which beats the sensor's hand jitter (tens of mm);
- the action segment runs from motion onset (any of head, hands, trunk starting to move) to
  settle (all of them still again).
A proposal whose evidence is weak or contradictory gets a low confidence and the review flag.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

import numpy as np

from reach.capture.clean import CleanConfig, CleanTrack, UnusableTake, clean_track
from reach.capture.session import Session, normalise_take_id, now_iso
from reach.capture.takefile import Take, read_take
from reach.core.box import session_object
from reach.core.errors import ReachError, TakeDamagedError
from reach.core.progress import NULL_PROGRESS, Progress
from reach.core.skeleton import HAND_CLOSED, HAND_LEFT, HAND_RIGHT, JOINT, KINECT_FPS, hand_point
from reach.label.marker_goals import session_has_colour, session_marker_source
from reach.label.store import Label, LabelStore

log = logging.getLogger(__name__)

SHOULDER_LEFT, SHOULDER_RIGHT = JOINT["ShoulderLeft"], JOINT["ShoulderRight"]
MOTION_JOINTS = tuple(JOINT[n] for n in ("Head", "SpineShoulder", "SpineBase", "HandLeft", "HandRight"))


@dataclass(frozen=True)
class AutoConfig:
    smooth_s: float = 0.05  # Gaussian smoothing of positions before differentiating
    goal_half_window: int = 4  # frames either side of a moment that may join the goal median
    still_fraction: float = 0.25  # "still": speed under this fraction of the carry's peak
    # Motion onset/settle: head or trunk `onset_body_m` from the rest pose (the median of the
    # take's first or last `rest_s`), or a hand `onset_hand_m` (hands jitter more and hang
    # loose); tuned on simulated takes against their truth (median error about 2 frames).
    rest_s: float = 0.2
    segment_smooth_s: float = 0.1
    onset_body_m: float = 0.02
    onset_hand_m: float = 0.05
    state_match_s: float = 0.35  # how near a speed minimum must be to a hand-state change
    review_below: float = 0.6
    clean: CleanConfig = field(default_factory=CleanConfig)


@dataclass
class Proposal:
    take: str
    pick_frame: int | None = None
    place_frame: int | None = None
    pick: np.ndarray | None = None
    place: np.ndarray | None = None
    segment: tuple[int, int] | None = None
    hands: str | None = None
    confidence: float = 0.0
    reasons: list[str] = field(default_factory=list)
    review_below: float = AutoConfig.review_below

    @property
    def review(self) -> bool:
        return self.confidence < self.review_below

    def to_label(self, by: str = "auto", at: str = "", notes: str = "") -> Label:
        ok = self.pick_frame is not None
        return Label(
            take=self.take, status="auto" if ok else "unlabeled",
            pick_frame=self.pick_frame, place_frame=self.place_frame,
            pick=tuple(float(v) for v in self.pick) if ok else None,
            place=tuple(float(v) for v in self.place) if ok else None,
            segment=self.segment, hands=self.hands, labelled_by=by, labelled_at=at,
            review=self.review or not ok, confidence=round(float(self.confidence), 3),
            reason="; ".join(self.reasons), notes=notes,
        )


# --- signal helpers ------------------------------------------------------------------------
def smooth(times: np.ndarray, x: np.ndarray, sigma_s: float) -> np.ndarray:
    """Gaussian smoothing over time of x (F, ...) on its own (uneven) timestamps."""
    if sigma_s <= 0 or len(times) < 3:
        return x.copy()
    dt = float(np.median(np.diff(times)))
    k = max(1, int(np.ceil(4 * sigma_s / max(dt, 1e-6))))
    n = len(times)
    acc = np.zeros_like(x, dtype=np.float64)
    wsum = np.zeros(n)
    idx = np.arange(n)
    for off in range(-k, k + 1):
        j = np.clip(idx + off, 0, n - 1)
        valid = (idx + off >= 0) & (idx + off < n)
        w = np.exp(-0.5 * ((times[j] - times) / sigma_s) ** 2) * valid
        acc += w.reshape(-1, *([1] * (x.ndim - 1))) * x[j]
        wsum += w
    return acc / wsum.reshape(-1, *([1] * (x.ndim - 1)))


def speed(times: np.ndarray, x: np.ndarray) -> np.ndarray:
    """|dx/dt| (F,) of positions (F, 3) on their timestamps."""
    if len(times) < 2:
        return np.zeros(len(times))
    return np.linalg.norm(np.gradient(x, times, axis=0), axis=-1)


def local_minima(s: np.ndarray) -> np.ndarray:
    """Indices of local minima of s (the middle of a flat bottom)."""
    if len(s) < 3:
        return np.zeros(0, int)
    d = np.sign(np.diff(s))
    # Carry the last non-zero slope across flats so a plateau counts once.
    idx = np.flatnonzero(d)
    if not len(idx):
        return np.zeros(0, int)
    filled = d[idx][np.maximum(np.searchsorted(idx, np.arange(len(d)), side="right") - 1, 0)]
    filled[: idx[0]] = d[idx[0]]
    turns = np.flatnonzero((filled[:-1] < 0) & (filled[1:] > 0)) + 1
    out = []
    for t in turns:
        # The flat bottom ending at t: walk back over equal values.
        a = t
        while a > 0 and s[a - 1] == s[t]:
            a -= 1
        out.append((a + t) // 2)
    return np.array(out, int)


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, end) inclusive of each run of True."""
    m = np.concatenate([[False], mask.astype(bool), [False]])
    d = np.diff(m.astype(int))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1, strict=True))


def median_filter_bool(mask: np.ndarray, half: int = 2) -> np.ndarray:
    if len(mask) == 0:
        return mask.astype(bool)
    padded = np.pad(mask.astype(float), half, mode="edge")
    win = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1)
    return win.mean(axis=1) > 0.5


# --- the steps -----------------------------------------------------------------------------
def closed_runs(track: CleanTrack, max_gap: int = 8) -> list[tuple[int, int] | None]:
    """Per hand (left, right) the longest stretch the sensor reported it closed, or None."""
    out = []
    for h in range(2):
        closed = median_filter_bool(track.hand_states[:, h] == HAND_CLOSED)
        merged: list[list[int]] = []
        for a, b in runs(closed):
            # A hand state that drops out for a few frames mid-carry is the sensor, not a release.
            if merged and a - merged[-1][1] <= max_gap:
                merged[-1][1] = b
            else:
                merged.append([a, b])
        out.append(tuple(max(merged, key=lambda ab: ab[1] - ab[0])) if merged else None)
    return out


def arm_extension(track: CleanTrack, times: np.ndarray, sigma_s: float) -> np.ndarray:
    """Per hand, how far it moved away from its rest place relative to its shoulder (m)."""
    out = []
    for hand, shoulder in ((HAND_LEFT, SHOULDER_LEFT), (HAND_RIGHT, SHOULDER_RIGHT)):
        rel = smooth(times, track.positions[:, hand] - track.positions[:, shoulder], sigma_s)
        rest = np.median(rel[: max(3, len(rel) // 10)], axis=0)
        out.append(float(np.linalg.norm(rel - rest, axis=1).max()))
    return np.array(out)


def choose_hands(track: CleanTrack, times: np.ndarray, config: AutoConfig) -> tuple[str, list[str]]:
    ext = arm_extension(track, times, config.smooth_s)
    closed = closed_runs(track)
    long_enough = [r is not None and r[1] - r[0] >= 5 for r in closed]
    moved = ext >= 0.4 * ext.max()
    carrying = [long_enough[h] and moved[h] for h in range(2)]
    notes = []
    if any(carrying):
        if all(carrying):
            (a0, a1), (b0, b1) = closed
            overlap = min(a1, b1) - max(a0, b0)
            if overlap >= 0.5 * min(a1 - a0, b1 - b0):
                return "both", notes
            notes.append("both hands closed at different times")
            h = int(np.argmax(ext))
            return ("left", "right")[h], notes
        return ("left", "right")[int(carrying[1])], notes
    notes.append("no closed hand state seen; hands chosen from arm extension")
    if ext.min() >= 0.6 * ext.max():
        return "both", notes
    return ("left", "right")[int(np.argmax(ext))], notes


def goal_at(positions: np.ndarray, frame: int, hands: str, still: np.ndarray | None = None,
            half_window: int = 2, trusted: np.ndarray | None = None) -> np.ndarray:
    """The hand position (midpoint for two hands) at `frame`, as the median over the still,
    trusted frames within `half_window` of it (the frame itself always counts)."""
    n = len(positions)
    lo, hi = max(0, frame - half_window), min(n, frame + half_window + 1)
    keep = np.ones(hi - lo, bool)
    if still is not None:
        keep &= still[lo:hi]
    if trusted is not None and (keep & trusted[lo:hi]).sum() >= 3:
        keep &= trusted[lo:hi]
    keep[frame - lo] = True
    return np.median(hand_point(positions[lo:hi][keep], hands), axis=0)


def _moments_from_states(minima, s, times, state_run, peak, config) -> tuple[int, int] | None:
    """Grasp and release: the speed minima by the start and end of the closed stretch."""
    still_speed = config.still_fraction * peak
    pick = _nearest_minimum(minima, s, times, state_run[0], config.state_match_s, still_speed)
    # The hand opens on the frame after the release: the closed stretch ends just before.
    place = _nearest_minimum(minima, s, times, min(state_run[1] + 1, len(s) - 1),
                             config.state_match_s, still_speed)
    if pick is None or place is None or place <= pick:
        return None
    return pick, place


def _moments_from_pauses(minima, s, times, h, far, peak, config) -> tuple[int, int] | None:
    """Grasp and release without hand states: the hand pauses at each goal, away from where
    it rested; a slowdown mid-carry (a step, a turn) is shallower. Still pauses are preferred,
    and of those the pair with the longest carry between them."""
    away = minima[far[minima] > 0.08]
    still = away[s[away] <= config.still_fraction * peak]
    pool = still if len(still) >= 2 else away
    far_n = far / max(float(far.max()), 1e-6)
    span = max(float(np.ptp(h, axis=0).max()), 1e-6)
    best = None
    for a in range(len(pool)):
        for b in range(a + 1, len(pool)):
            i, j = int(pool[a]), int(pool[b])
            carry = float(np.linalg.norm(h[j] - h[i]))
            if times[j] - times[i] < 0.2 or (carry < 0.05 and s[i:j].max() < 0.3 * peak):
                continue
            score = (1 - s[i] / peak) * far_n[i] + (1 - s[j] / peak) * far_n[j] + carry / span
            if best is None or score > best[0]:
                best = (score, i, j)
    return None if best is None else (best[1], best[2])


def take_id_of(take: Take) -> str:
    """A take's id is its file name (takes/NNNN.arrows), never the id written inside the
    stream: a copied or renamed take keeps its label on itself."""
    return take.path.stem


def kinematic_times(take: Take) -> tuple[np.ndarray, int]:
    """The take's times (s) for differentiating, and how many frames' timestamps do not
    increase. A clock that runs backwards or stalls would make speeds infinite, so such a take
    is measured on evenly spaced frames over its median frame interval instead."""
    times = take.times_s
    stuck = int((np.diff(times) <= 0).sum()) if len(times) > 1 else 0
    if not stuck:
        return times, 0
    steps = np.diff(times)
    dt = 1 / take.fps if (steps > 0).any() else 1 / KINECT_FPS
    return np.arange(len(times)) * dt, stuck


def propose(take: Take, config: AutoConfig = AutoConfig()) -> Proposal:
    """A label proposal for one take (no frames, review flag set, when it cannot find one)."""
    p = Proposal(take_id_of(take), review_below=config.review_below)
    try:
        track = clean_track(take, config=config.clean)
    except UnusableTake as exc:
        p.reasons.append(f"cannot clean the take: {exc}")
        return p
    times, stuck = kinematic_times(take)
    n = len(times)
    if n < 10:
        p.reasons.append(f"only {n} frames")
        return p
    hands, notes = choose_hands(track, times, config)
    p.hands = hands
    p.reasons += notes
    smoothed = smooth(times, track.positions, config.smooth_s)
    h = hand_point(smoothed, hands)
    s = speed(times, h)
    peak = float(s.max())
    if peak < 0.1:
        p.reasons.append(f"the hand hardly moves (peak speed {peak:.2f} m/s)")
        return p
    rest = np.median(h[: max(3, n // 10)], axis=0)
    far = np.linalg.norm(h - rest, axis=1)

    minima = local_minima(s)
    minima = minima[s[minima] < 0.6 * peak]
    closed = [r for r, side in zip(closed_runs(track), ("left", "right"), strict=True)
             if hands in (side, "both") and r]
    state_run = (min(r[0] for r in closed), max(r[1] for r in closed)) if closed else None

    moments = None
    if state_run is not None:
        moments = _moments_from_states(minima, s, times, state_run, peak, config)
        if moments is None:
            p.reasons.append("hand-state changes have no matching speed minima")
    if moments is None:
        moments = _moments_from_pauses(minima, s, times, h, far, peak, config)
    if moments is None:
        p.reasons.append("no pair of speed minima at the extremes of the reach")
        return p
    pick, place = moments

    still = s <= config.still_fraction * peak
    trusted = ~(track.inferred | track.repaired)
    if hands == "both":
        trusted_hand = trusted[:, HAND_LEFT] & trusted[:, HAND_RIGHT]
    else:
        trusted_hand = trusted[:, HAND_LEFT if hands == "left" else HAND_RIGHT]
    p.pick_frame, p.place_frame = int(pick), int(place)
    p.pick = goal_at(track.positions, pick, hands, still, config.goal_half_window, trusted_hand)
    p.place = goal_at(track.positions, place, hands, still, config.goal_half_window, trusted_hand)
    p.segment = segment(times, track.positions, pick, place, config)

    # Confidence: each weak piece of evidence lowers it and says why.
    conf = 1.0
    if state_run is None:
        conf *= 0.75
    else:
        gap = max(abs(times[pick] - times[state_run[0]]), abs(times[place] - times[state_run[1]]))
        if gap > config.state_match_s:
            conf *= 0.5
            p.reasons.append(f"grasp/release {gap:.2f} s from the hand-state change")
    slow = max(s[pick], s[place]) / peak
    if slow > 0.2:
        conf *= max(0.3, 1 - 1.5 * (slow - 0.2))
        p.reasons.append(f"hand not still at a goal ({slow:.0%} of peak speed)")
    def around(frame):
        return slice(max(0, frame - config.goal_half_window), frame + config.goal_half_window + 1)

    tracked = min(trusted_hand[around(pick)].mean(), trusted_hand[around(place)].mean())
    if tracked < 0.6:
        conf *= 0.5 + 0.5 * tracked
        p.reasons.append(f"hand inferred or repaired in {1 - tracked:.0%} of frames at a goal")
    if min(far[pick], far[place]) < 0.1:
        conf *= 0.6
        p.reasons.append("a goal lies within 10 cm of where the hand rested")
    if np.linalg.norm(p.pick - p.place) < 0.05:
        conf *= 0.6
        p.reasons.append("pick and place less than 5 cm apart")
    if stuck:
        # The recorded timing cannot be trusted, so neither can the speeds the moments rest on.
        conf = min(conf * 0.5, 0.5 * config.review_below)
        p.reasons.append(f"timestamps do not increase at {stuck} frame(s); measured on evenly "
                         "spaced frames")
    p.confidence = float(conf)
    return p


def _nearest_minimum(minima, s, times, frame: int, within_s: float, still: float) -> int | None:
    """The speed minimum nearest `frame` (within `within_s`) among those slower than `still`,
    else the slowest one within reach, else None. The hand dwells at a goal, so several
    minima can lie in the dwell; the grasp is the one by the hand-state change."""
    near = [m for m in minima if abs(times[m] - times[frame]) <= within_s]
    if not near:
        return None
    slow = [m for m in near if s[m] <= still]
    if slow:
        return int(min(slow, key=lambda m: (abs(times[m] - times[frame]), m)))
    return int(min(near, key=lambda m: s[m]))


def segment(times, positions, pick: int, place: int, config: AutoConfig) -> tuple[int, int]:
    """Motion onset to settle: the first frame where head, trunk or a hand leaves its rest
    place at the start, and the last where one is still away from its rest place at the end.

    Displacement is measured from the median pose of the take's first (last) `rest_s`
    seconds; a crossing of the threshold is walked back to where the joint was still within
    a third of it, since a minimum-jerk start creeps before it speeds up.
    """
    n = len(times)
    joints = list(MOTION_JOINTS)
    smoothed = smooth(times, positions[:, joints], config.segment_smooth_s)
    thr = np.array([config.onset_hand_m if j in (HAND_LEFT, HAND_RIGHT) else config.onset_body_m
                    for j in joints])

    def first_departure(pos: np.ndarray, limit: int) -> int:
        k = max(2, int(np.searchsorted(pos_times, pos_times[0] + config.rest_s)))
        rest = np.median(pos[:k], axis=0)
        d = np.linalg.norm(pos - rest, axis=-1)  # (F, J)
        out = limit
        for c in range(d.shape[1]):
            over = np.flatnonzero(d[: limit + 1, c] > thr[c])
            if not len(over):
                continue
            below = np.flatnonzero(d[: over[0], c] < thr[c] / 3)
            out = min(out, int(below[-1]) if len(below) else 0)
        return out

    pos_times = times
    start = first_departure(smoothed, pick)
    pos_times = times[-1] - times[::-1]
    end = n - 1 - first_departure(smoothed[::-1], n - 1 - place)
    return min(start, pick), max(end, place)


# --- labels from a person's frames or goals -----------------------------------------------
def label_from_frames(take: Take, pick_frame: int, place_frame: int, hands: str | None = None,
                      segment_: tuple[int, int] | None = None,
                      config: AutoConfig = AutoConfig()) -> Proposal:
    """Goals (and, unless given, hands and segment) for frames a person chose."""
    track = clean_track(take, config=config.clean)
    times, _ = kinematic_times(take)
    if hands is None:
        hands, _ = choose_hands(track, times, config)
    smoothed = smooth(times, track.positions, config.smooth_s)
    s = speed(times, hand_point(smoothed, hands))
    still = s <= config.still_fraction * max(float(s.max()), 1e-6)
    p = Proposal(take_id_of(take), int(pick_frame), int(place_frame), hands=hands, confidence=1.0)
    p.pick = goal_at(track.positions, p.pick_frame, hands, still, config.goal_half_window)
    p.place = goal_at(track.positions, p.place_frame, hands, still, config.goal_half_window)
    p.segment = segment_ or segment(times, track.positions, p.pick_frame, p.place_frame, config)
    return p


def frames_from_goals(take: Take, pick, place, hands: str | None = None,
                      config: AutoConfig = AutoConfig()) -> tuple[int, int, str]:
    """The frames where the hand(s) came nearest the given goals, the place after the pick."""
    track = clean_track(take, config=config.clean)
    times, _ = kinematic_times(take)
    if hands is None:
        hands, _ = choose_hands(track, times, config)
    h = hand_point(smooth(times, track.positions, config.smooth_s), hands)
    d_pick = np.linalg.norm(h - np.asarray(pick, float), axis=1)
    d_place = np.linalg.norm(h - np.asarray(place, float), axis=1)
    n = len(h)
    # Best pair i < j minimising the summed distances (a running minimum of d_pick).
    best_before = np.minimum.accumulate(d_pick)
    arg_before = np.maximum.accumulate(np.where(d_pick == best_before, np.arange(n), 0))
    total = best_before[:-1] + d_place[1:]
    j = int(np.argmin(total)) + 1
    i = int(arg_before[j - 1])
    # The hand dwells at a goal, so the closest approach can lie anywhere in the dwell; where
    # the sensor saw the hand close and open nearby, those moments are the grasp and release.
    closed = [r for r, side in zip(closed_runs(track), ("left", "right"), strict=True)
             if r is not None and hands in (side, "both")]
    if closed:
        a, b = min(r[0] for r in closed), min(max(r[1] for r in closed) + 1, n - 1)
        near = config.state_match_s
        if abs(times[a] - times[i]) <= near and abs(times[b] - times[j]) <= near and a < b:
            i, j = int(a), int(b)
    return i, j, hands


def normalise_take_id_or_none(text: str) -> str | None:
    """The normal form of a take id (0001), or None where `text` is not a take id."""

    try:
        return normalise_take_id(text)
    except ReachError:
        return None


def label_session(session, store, config: AutoConfig = AutoConfig(), redo: bool = False,
                  progress: Progress = NULL_PROGRESS, by: str = "auto", goals: str = "hands",
                  marker_source=None) -> dict:
    """Propose labels for a session's unlabeled takes (and, with redo, re-propose automatic
    ones). Confirmed and rejected labels are never touched. Returns counts; `progress` counts
    the takes looked at, and each warning goes to this module's logger as it arises.

    With `goals` markers or both, `marker_source(take_id, take)` gives the take's
    markers.pose.MarkerGoals (None without colour); a ReachError from it (a missing
    calibration, an unknown dictionary) is a warning and the take keeps its hand goals."""

    current = store.load()
    rejected_at_capture = session.info.get("takes_rejected", {})
    summary = {"takes": 0, "proposed": 0, "review": 0, "no_proposal": 0, "kept": 0,
               "damaged": 0, "rejected_at_capture": 0}
    proposals = []
    at = now_iso()
    paths = session.take_paths()
    progress.start(len(paths), "Labelling", "takes")
    for path in paths:
        summary["takes"] += 1
        tid = path.stem
        progress.advance(1)
        if tid != normalise_take_id_or_none(tid):
            # A file named like a take but not by a take id's normal form (00008.arrows): it is
            # listed as damaged by `reach info`, and a label cannot name it.
            summary["damaged"] += 1
            log.warning(f"{path}: not a take id's file name; left unlabelled")
            continue
        old = current.get(tid, Label(tid))
        if old.status in ("confirmed", "rejected") or (
                old.status == "auto" and not redo and tid not in rejected_at_capture):
            summary["kept"] += 1
            continue
        # Every take gets a row, so labels.csv accounts for the whole session.
        if tid in rejected_at_capture:
            summary["rejected_at_capture"] += 1
            proposals.append(Label(tid, "rejected", labelled_by="capture", labelled_at=at,
                                   reason=f"rejected at capture: {rejected_at_capture[tid]}",
                                   notes=old.notes))
            continue
        try:
            take = read_take(path)
        except TakeDamagedError as exc:
            summary["damaged"] += 1
            proposals.append(Label(tid, "unlabeled", labelled_by=by, labelled_at=at,
                                   reason=f"damaged: {str(exc).split(': ', 1)[-1]}", notes=old.notes))
            continue
        embedded = take.metadata.get("take_id")
        if embedded is not None and str(embedded) != tid:
            # A copied or renamed take: the file name decides where the label goes.
            log.warning(f"{path}: the stream calls itself take {str(embedded)[:40]!r}; labelled as "
                        f"take {tid}, its file name")
        p = propose(take, config)
        label = p.to_label(by=by, at=at, notes=old.notes)
        if goals != "hands" and marker_source is not None:
            try:
                measured = marker_source(tid, take)
            except ReachError as exc:
                log.warning(f"{path}: {exc}; hand goals only")
                measured = None
            label = apply_marker_goals(label, measured, session_object_of(session), goals)
            summary["marker_goals"] = summary.get("marker_goals", 0) + int(label.goal_source == "markers")
        proposals.append(label)
        if label.status == "auto":
            summary["proposed"] += 1
            summary["review"] += int(label.review)
        else:
            summary["no_proposal"] += 1
    progress.done()
    # A proposal that only differs in when it was made is no change (and no log line); the
    # version is the store's to set.
    def same(a: Label, b: Label) -> bool:
        def key(label):
            return {**label.to_row(), "labelled_at": "", "version": ""}
        return key(a) == key(b)

    fresh = [p for p in proposals if p.take not in current or not same(p, current[p.take])]
    # Proposals took a while: a label a person changed meanwhile keeps their change.
    store.propose(fresh, by=by, based_on={tid: label.version for tid, label in current.items()})
    return summary


def session_object_of(session):
    return session_object(session)


# --- goals from the object's markers -------------------------------------------------------
GOAL_MODES = ("markers", "hands", "both")


def apply_marker_goals(label: Label, goals, obj, mode: str = "both") -> Label:
    """`label` (hand-derived goals) with what the markers measured (`goals`, a
    markers.pose.MarkerGoals, or None when the take has no colour or calibration).

    The label keeps the hand goals, which the dataset uses: the model generates hand motion,
    so its goal condition is where the hand goes, and the box's centre lies a grip away from it
    (about 13 cm for a one-handed top grip). The markers are the independent check: where the
    object's resting places and the hand goals disagree by more than the box's half-diagonal
    plus 3 cm, or the object never came to rest, the take is flagged for review."""
    if mode == "hands" or goals is None:
        return replace(label, goal_source="hands")
    reasons = [label.reason] if label.reason else []
    reasons += goals.reasons
    review = label.review or bool(goals.reasons)
    changes = {}
    if goals.pick is not None:
        changes["marker_pick"] = tuple(round(float(v), 5) for v in goals.pick)
    if goals.place is not None:
        changes["marker_place"] = tuple(round(float(v), 5) for v in goals.place)
    limit = obj.half_diagonal + 0.03
    for name in ("pick", "place"):
        hand, mark = getattr(label, name), getattr(goals, name)
        if hand is not None and mark is not None:
            d = float(np.linalg.norm(np.subtract(hand, mark)))
            if d > limit:
                review = True
                reasons.append(f"markers: {name} {d * 100:.0f} cm from the hand goal "
                               f"(over the box's half-diagonal + 3 cm, {limit * 100:.0f} cm)")
    return replace(label, review=review, reason="; ".join(reasons),
                   goal_source="markers" if goals.found else "hands", **changes)


def propose_labels(session, *, goals: str | None = None, redo: bool = False,
                   config: AutoConfig = AutoConfig(), progress: Progress = NULL_PROGRESS,
                   by: str = "auto") -> dict:
    """Propose labels for a session (a folder or an open Session): what `reach label auto` does.

    `goals` None chooses by what was recorded: "both" (hand and marker goals) where the session
    has colour streams, else "hands". Returns label_session's counts with the session's name
    and the goal mode; every warning (the store's, a torn log line or a replayed change, and
    the markers' notes among them) goes to the "reach" logger."""
    s = session if isinstance(session, Session) else Session.open(session)
    store = LabelStore(s.root)
    if goals is None:
        goals = "both" if session_has_colour(s) else "hands"
    if goals not in GOAL_MODES:
        raise ReachError(f"goals must be one of {', '.join(GOAL_MODES)}, not {goals!r}")
    notes: list[str] = []
    source = session_marker_source(s, session_object(s), notes) if goals != "hands" else None
    summary = label_session(s, store, config, redo=redo, progress=progress, by=by, goals=goals,
                            marker_source=source)
    for note in notes:
        log.warning(note)
    return {"session": s.name, "goals": goals, **summary}
