"""Measuring marker goals against simulated truth, with no colour stream in between: takes
are simulated, their colour frames rendered by the simulated camera (capture/sim/camera.py),
detected and turned into goals exactly as `reach label auto` does, and compared with the
object's true resting places (object_pick, object_place), beside the hand goals against
the hand's. Also a static box at set distances (docs/benchmarks/markers.md has the figures)."""

from __future__ import annotations

import numpy as np

from reach.capture.sim.actor import SimSource
from reach.capture.sim.camera import (
    KINECT_V2_COLOUR,
    Lighting,
    lighting_over,
    object_track,
    render_colour,
    yaw_rotation,
)
from reach.capture.truth import SimTruth
from reach.core.box import ObjectDescription
from reach.core.camera import box_in_frame
from reach.core.frames import TakePlan
from reach.markers.detect import Detector
from reach.markers.pose import marker_goals, track_box


def simulated_detections(truth: SimTruth, obj: ObjectDescription, seed: int, stride: int = 1,
                         detector=None) -> tuple[list, np.ndarray]:
    """Per frame the detections in the rendered colour frame of a simulated take (None for
    frames skipped by `stride`), and the frame times (s)."""
    detector = detector or Detector()
    rng = np.random.default_rng(seed)
    pos = truth.positions
    times = (truth.timestamps - truth.timestamps[0]) / 1e7
    track = object_track(pos, times, truth.hands, truth.pick_frame, truth.place_frame, truth.object_offset,
                         (float(truth.object_yaw[0]), float(truth.object_yaw[1])))
    light = lighting_over(rng, len(pos))
    dets = []
    for f in range(len(pos)):
        if f % stride:
            dets.append(None)
            continue
        img = render_colour(KINECT_V2_COLOUR, pos[f], (track.centres[f], track.rotations[f],
                            track.velocities[f]), obj, rng, f, light[f])
        dets.append(detector(img))
    return dets, times


def in_view(camera, obj: ObjectDescription, centre, yaw: float | None = None) -> bool:
    """Whether the whole box, centred at `centre` and turned by `yaw` about the up axis (any
    turn when None), lies inside the colour frame: a box partly above or beside the frame
    shows no whole marker."""
    return box_in_frame(camera, obj.size, centre, None if yaw is None else yaw_rotation(float(yaw)))


def _stats(errors) -> dict:
    e = np.asarray(errors, float) * 100
    if not len(e):
        return {"n": 0}
    return {"n": int(len(e)), "median_cm": round(float(np.median(e)), 2),
            "p95_cm": round(float(np.percentile(e, 95)), 2), "max_cm": round(float(e.max()), 2)}


def measure_takes(n_takes: int, seed: int = 0, stride: int = 1, obj: ObjectDescription | None = None,
                  progress=None, colour: bool = True) -> dict:
    """Marker goals of `n_takes` simulated takes against the object's true resting places.
    `colour`: the takes of a simulated colour session (`capture --source sim --colour`),
    whose goals the colour camera sees, as the documented set-up asks; False: the goals of
    a session without colour, some of them outside the colour frame."""
    obj = obj or ObjectDescription()
    sim = SimSource(seed=seed, obj=obj, colour=colour)
    detector = Detector()
    marker_err, found, depths, rows = [], 0, [], []
    found_in_view, in_view_takes = 0, 0
    for k in range(1, n_takes + 1):
        truth = SimTruth.from_arrays(sim.simulate(TakePlan(k)).truth, f"simulated take {k}")
        dets, times = simulated_detections(truth, obj, seed * 1000 + k, stride, detector)
        g = marker_goals(dets, times, KINECT_V2_COLOUR, obj, where=f"simulated take {k}")
        row = {"take": k, "found": g.found, "reasons": g.reasons}
        view = [in_view(KINECT_V2_COLOUR, obj, getattr(truth, f"object_{name}"), truth.object_yaw[i])
                for i, name in enumerate(("pick", "place"))]
        row["in_view"] = view
        if all(view):
            in_view_takes += 1
            found_in_view += int(g.found)
        for name in ("pick", "place"):
            true = getattr(truth, f"object_{name}")
            depths.append(float(KINECT_V2_COLOUR.to_colour(true)[2]))
            if getattr(g, name) is not None:
                e = float(np.linalg.norm(getattr(g, name) - true))
                marker_err.append(e)
                row[f"{name}_error_cm"] = round(e * 100, 2)
        found += int(g.found)
        rows.append(row)
        if progress:
            progress(1)
    return {"takes": n_takes, "seed": seed, "stride": stride, "colour_session": colour,
            "goals_found_fraction": round(found / n_takes, 4),
            "takes_with_both_resting_places_in_view": in_view_takes,
            "goals_found_fraction_in_view": round(found_in_view / max(in_view_takes, 1), 4),
            "object_distance_m": [round(min(depths), 2), round(max(depths), 2)],
            "marker_goal_error": _stats(marker_err), "worst": sorted(
                rows, key=lambda r: -max(r.get("pick_error_cm", 1e9), r.get("place_error_cm", 1e9)))[:5],
            "marker_size_m": obj.marker_size}


def measure_static(distances=(1.5, 2.0, 2.5, 3.0, 3.5), placements: int = 3, frames: int = 20,
                   seed: int = 0, obj: ObjectDescription | None = None) -> dict:
    """A still box (no actor in view) at each distance from the colour camera, turned and set
    off-centre at random: the error of its centre averaged over `frames` frames."""
    obj = obj or ObjectDescription()
    cam = KINECT_V2_COLOUR
    rng = np.random.default_rng(seed)
    detector = Detector()
    away = np.tile([[0.0, -3.0, -1.0]], (25, 1))  # the actor behind the camera, out of view
    out = {}
    for d in distances:
        errs = []
        for _ in range(placements):
            lens = cam.colour_to_camera[:3, 3]
            centre = lens + np.array([rng.uniform(-0.3, 0.3) * d / 2, rng.uniform(-0.3, 0.1), d])
            R = yaw_rotation(rng.uniform(-0.7, 0.7))
            light = Lighting(gain=float(rng.uniform(0.7, 1.1)))
            dets = [detector(render_colour(cam, away, (centre, R, None), obj, rng, f, light))
                    for f in range(frames)]
            c = track_box(dets, cam, obj)
            if np.isfinite(c[:, 0]).any():
                errs.append(float(np.linalg.norm(np.nanmean(c, axis=0) - centre)))
        out[f"{d:g}"] = {**_stats(errs), "found": len(errs), "placements": placements}
    return out
