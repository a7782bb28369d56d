"""From marker detections to the box: its centre in the skeleton's camera space per frame,
and where it rested before it was lifted (the pick) and after it was released (the place).

Each marker's pose comes from solvePnP with SOLVEPNP_IPPE_SQUARE (the marker's four corners,
its printed size, the camera's intrinsics and distortion); the best of them starts a joint fit
of every corner of every marker seen on the box (their places on the box are known), which
pins depth down far better than one marker can. The centre is then taken into the skeleton's
camera space through the camera's colour_to_camera.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from reach.core.box import ObjectDescription
from reach.core.camera import CameraModel
from reach.core.lazy import lazy_module
from reach.markers.detect import DetectionError, check_detection

cv2 = lazy_module("cv2")

REST_TOLERANCE_M = 0.04  # a measurement further than this from the resting place has moved
REST_MIN_S = 0.3  # the box must be seen still this long to count as resting
MOVED_M = 0.05  # pick and place closer than this: the box never moved
MAX_DETECTION_PX = 16384  # a detection's frame is at most this wide or high (Kinect v2: 1920x1080)


@dataclass(frozen=True)
class BoxPose:
    centre: np.ndarray  # (3,) skeleton camera space, metres
    rotation: np.ndarray  # (3, 3) box frame -> skeleton camera space
    markers: int  # how many of the box's markers the fit used
    reprojection_px: float  # RMS corner reprojection error of the fit


def _marker_points(size: float) -> np.ndarray:
    h = size / 2  # SOLVEPNP_IPPE_SQUARE's required order: TL, TR, BR, BL, y up
    return np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], np.float64)


def box_pose(ids, corners, camera: CameraModel, obj: ObjectDescription) -> BoxPose | None:
    """The box's pose from one frame's markers (ids, corners (N, 4, 2) px at the camera's
    resolution), or None when none of the box's markers is seen. Markers of other ids are
    ignored (another object's, or a misread)."""
    K, dist = camera.matrix, camera.dist
    seen = [(int(i), np.asarray(c, np.float64).reshape(4, 2)) for i, c in zip(ids, corners)
            if obj.face_of(int(i)) is not None]
    if not seen:
        return None
    best = None
    for mid, c in seen:
        n_sol, rvecs, tvecs, errs = cv2.solvePnPGeneric(
            _marker_points(obj.marker_size), c, K, dist, flags=cv2.SOLVEPNP_IPPE_SQUARE)
        for k in range(n_sol):
            err = float(np.ravel(errs)[k])
            if best is None or err < best[0]:
                best = (err, mid, rvecs[k], tvecs[k])
    if best is None:  # no marker gave a pose (degenerate corners: a misread or a corrupt detection)
        return None
    _, mid, rvec, tvec = best
    # Box frame -> marker frame: the marker's x is the face's right, its y the face's up.
    face_centre, normal, right, down = obj.face_frame(obj.face_of(mid))
    A = np.stack([right, -down, normal])
    Rm, _ = cv2.Rodrigues(rvec)
    R_box = Rm @ A
    t_box = tvec.ravel() - R_box @ face_centre
    rvec_box, _ = cv2.Rodrigues(R_box)
    obj_pts = np.concatenate([obj.marker_corners(m) for m, _ in seen])
    img_pts = np.concatenate([c for _, c in seen])
    ok, rvec_box, tvec_box = cv2.solvePnP(obj_pts, img_pts, K, dist, rvec_box.copy(),
                                          t_box.reshape(3, 1).copy(), useExtrinsicGuess=True,
                                          flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok or not np.isfinite(tvec_box).all():
        return None
    proj, _ = cv2.projectPoints(obj_pts, rvec_box, tvec_box, K, dist)
    rms = float(np.sqrt(((proj.reshape(-1, 2) - img_pts) ** 2).sum(1).mean()))
    R_fit, _ = cv2.Rodrigues(rvec_box)
    to_cam = camera.colour_to_camera[:3, :3]
    return BoxPose(camera.to_skeleton(tvec_box.ravel()), to_cam @ R_fit, len(seen), rms)


@dataclass
class MarkerGoals:
    """What the markers say about a take: the box centre per frame (NaN where unseen), the
    pick and place (None where the box was not seen resting), and why not."""

    centres: np.ndarray  # (F, 3)
    pick: np.ndarray | None = None
    place: np.ndarray | None = None
    pick_frames: tuple[int, int] | None = None  # the resting stretch used, inclusive
    place_frames: tuple[int, int] | None = None
    seen_fraction: float = 0.0
    reasons: list[str] = field(default_factory=list)

    @property
    def found(self) -> bool:
        return self.pick is not None and self.place is not None


def detection_camera(det: dict, camera: CameraModel, where: str) -> CameraModel:
    """The camera a stored detection was made with: `camera`, scaled to the frame size the
    detection records (its width and height, when given). A size that is not a whole number
    of pixels from 1 to MAX_DETECTION_PX is a DetectionError naming `where` (take and frame)."""
    size = []
    for name, default in (("width", camera.width), ("height", camera.height)):
        v = det.get(name, default)
        if isinstance(v, float) and v.is_integer():
            v = int(v)
        if isinstance(v, bool) or not isinstance(v, int) or not 0 < v <= MAX_DETECTION_PX:
            raise DetectionError(f"{where}: the detection's {name} must be a whole number of pixels "
                                 f"from 1 to {MAX_DETECTION_PX}, not {v!r:.40}")
        size.append(v)
    w, h = size
    return camera if (w, h) == (camera.width, camera.height) else camera.scaled(w, h)


def track_box(detections, camera: CameraModel, obj: ObjectDescription, where: str = "take",
              max_reprojection_px: float = 3.0) -> np.ndarray:
    """The box centre (F, 3) per frame from per-frame detections (None: no frame or no
    detection there). Detections made at another resolution than the camera's are scaled."""
    out = np.full((len(detections), 3), np.nan)
    for f, det in enumerate(detections):
        if det is None:
            continue
        ids, corners = check_detection(det, f"{where}: frame {f}")
        cam = detection_camera(det, camera, f"{where}: frame {f}")
        if not ids:
            continue
        pose = box_pose(ids, corners, cam, obj)
        if pose is not None and pose.reprojection_px <= max_reprojection_px:
            out[f] = pose.centre
    return out


def _resting_run(centres: np.ndarray, order) -> tuple[list[int], int]:
    """The frames (in `order`, all measured) the box stays at the first resting place it is
    seen at: from the first measurements until three in a row lie over REST_TOLERANCE_M from
    where it rested. Also the position in `order` where the run ended (len(order) if never)."""
    order = [int(f) for f in order]
    if len(order) < 3:
        return [], len(order)
    ref = np.median(centres[order[:5]], axis=0)
    run, out_in_row = [], 0
    for k, f in enumerate(order):
        if np.linalg.norm(centres[f] - ref) > REST_TOLERANCE_M:
            out_in_row += 1
            if out_in_row >= 3:
                return run, k - 2
            continue
        out_in_row = 0
        run.append(f)
        if len(run) <= 15:  # the reference settles on the run's own first frames
            ref = np.median(centres[run], axis=0)
    return run, len(order)


def _resting_places(centres: np.ndarray, times_s: np.ndarray) -> list[list[int]]:
    """Every stretch, in time order, where the measured box stayed put at least REST_MIN_S
    over at least five measurements (frame lists, sorted)."""
    valid = [int(f) for f in np.flatnonzero(np.isfinite(centres[:, 0]))]
    out, i = [], 0
    while i < len(valid):
        run, stop = _resting_run(centres, valid[i:])
        if len(run) >= 5 and times_s[run[-1]] - times_s[run[0]] >= REST_MIN_S:
            out.append(sorted(run))
        i += max(stop, 1)
    return out


def marker_goals(detections, times_s, camera: CameraModel, obj: ObjectDescription,
                 where: str = "take") -> MarkerGoals:
    """The box's resting places before the lift and after the release, each the median of
    the box centre over the stretch it rested there.

    The pick is the first resting place seen, the place the last one seen after it and at
    least MOVED_M from it. A box seen resting at one place only is not taken for a box that
    never moved unless it was seen there from the take's start to its end: a pick or place
    out of the camera's view (a high shelf) or hidden by the actor leaves the other resting
    place the only one seen, and which of the two it is shows only where the box was also
    seen moving (after a pick, before a place)."""
    times_s = np.asarray(times_s, float)
    centres = track_box(detections, camera, obj, where)
    n = len(centres)
    seen = np.isfinite(centres[:, 0])
    g = MarkerGoals(centres, seen_fraction=float(seen.mean()) if n else 0.0)
    if seen.sum() < 6:
        g.reasons.append(f"markers: the box was seen in {int(seen.sum())} of {n} frames")
        return g
    places = _resting_places(centres, times_s)
    if not places:
        g.reasons.append("markers: the object was not seen at rest before it was lifted or "
                         "after it was released")
        return g
    valid = np.flatnonzero(seen)

    def moving(place, frames) -> np.ndarray:
        """Of `frames`, those measured over REST_TOLERANCE_M from the resting `place`."""
        at = np.median(centres[place], axis=0)
        return frames[np.linalg.norm(centres[frames] - at, axis=1) > REST_TOLERANCE_M]

    first = places[0]
    first_at = np.median(centres[first], axis=0)
    later = [p for p in places if p[0] > first[-1]
             and np.linalg.norm(np.median(centres[p], axis=0) - first_at) >= MOVED_M]
    if later:
        last = later[-1]
        # A resting place the box was seen moving towards (before) is not where it was picked
        # up; one it was seen moving away from (after) is not where it was put down.
        if len(moving(first, valid[valid < first[0]])) < 3:
            g.pick, g.pick_frames = first_at, (first[0], first[-1])
        else:
            g.reasons.append("markers: the object was not seen at rest before it was lifted "
                             f"(seen moving before frame {first[0]}; hidden or out of view)")
        if len(moving(last, valid[valid > last[-1]])) < 3:
            # Measured back from its last frames, so the settling does not count.
            run, _ = _resting_run(centres, valid[valid >= last[0]][::-1])
            run = sorted(run) if len(run) >= 5 else last
            g.place, g.place_frames = np.median(centres[run], axis=0), (run[0], run[-1])
        else:
            g.reasons.append("markers: the object was not seen at rest after it was released "
                             f"(seen moving after frame {last[-1]}; hidden or out of view)")
        return g
    # Seen resting at one place only: the pick if the box was seen moving away from it
    # afterwards, the place if seen moving towards it before, else neither (or a box that
    # never moved, if it was seen there all along).
    away = moving(first, valid)
    span = f"frames {first[0]}-{first[-1]}"
    if len(away) >= 3 and away.min() > first[-1]:
        g.pick, g.pick_frames = first_at, (first[0], first[-1])
        g.reasons.append("markers: the object was not seen at rest after it was released "
                         f"(seen moving after frame {first[-1]}, then hidden or out of view)")
    elif len(away) >= 3 and away.max() < first[0]:
        g.place, g.place_frames = first_at, (first[0], first[-1])
        g.reasons.append("markers: the object was not seen at rest before it was lifted "
                         f"(first seen moving at frame {int(away.min())}; hidden or out of view)")
    elif len(away) < 3 and valid[0] <= 0.1 * n and valid[-1] >= 0.9 * (n - 1):
        g.reasons.append(f"markers: the object never moved (seen at one place, {span})")
    else:
        g.reasons.append(f"markers: the object was seen at rest at one place only ({span}); "
                         "the other resting place was hidden or out of the camera's view")
    return g
