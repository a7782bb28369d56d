"""Where `reach label auto` gets a take's marker goals: its colour stream
(takes/NNNN.colour.arrows, capture/colour.py), from the detections stored beside each frame
while recording (made on the full-resolution frame), or, where none were stored, by detecting
again in the stored frames, which are smaller (--colour-size), so less accurate.

Every reason a take has no marker goals (no colour stream, this build reading none, a
missing or malformed calibration, an unknown dictionary, a corrupt frame) is a one-line
ReachError; label_session turns it into a warning and keeps the take's hand goals.
"""

from __future__ import annotations

from reach.capture import colour
from reach.core.box import ObjectDescription
from reach.core.camera import CameraModel
from reach.core.errors import ReachError
from reach.markers.detect import Detector
from reach.markers.pose import MarkerGoals, marker_goals


class NoColour(ReachError):
    """A take without a usable colour stream."""


def colour_stream_path(take_path):
    """The colour stream beside a take file (it may not exist)."""
    return colour.colour_path(take_path)


def session_has_colour(session) -> bool:
    """Whether any of the session's takes has a colour stream beside it."""
    return any(colour_stream_path(p).exists() for p in session.take_paths())


def stream_marker_goals(stream, obj: ObjectDescription, where: str,
                        notes: list[str] | None = None) -> MarkerGoals:
    """Marker goals from a read colour stream (capture.colour.ColourStream): its stored
    detections, or detection again in its stored frames where it holds none."""
    camera = CameraModel.from_metadata(stream.metadata.get("colour_camera"), where)
    detections = [stream.detections(i) for i in range(stream.n_frames)]
    if stream.n_frames and all(d is None for d in detections):
        detector = Detector()
        detections, refused = [], []
        for i in range(stream.n_frames):
            try:
                detections.append(detector(stream.frame(i)))
            except colour.ColourError as exc:  # a frame that does not decode, or would not fit memory
                detections.append(None)
                refused.append(str(exc))
        if len(refused) == stream.n_frames:
            raise colour.ColourError(f"{where}: no colour frame could be searched for markers "
                                     f"({len(refused)} refused; the first: {refused[0]})")
        if refused and notes is not None:
            notes.append(f"{where}: {len(refused)} colour frame(s) refused and not searched for markers "
                         f"(the first: {refused[0]})")
        if notes is not None:
            first = next(d for d in detections if d is not None)
            h, w = first["height"], first["width"]
            notes.append(f"{where}: no detections stored; markers detected again in the stored "
                         f"{w}x{h} frames, less accurate than at the camera's "
                         f"{camera.width}x{camera.height}")
    return marker_goals(detections, stream.times_s, camera, obj, where)


def open_colour(take_id: str, take_path):
    """The colour stream beside a take, read (capture.colour.ColourStream); NoColour (one
    line) where the take was recorded without colour."""
    path = colour.colour_path(take_path)
    if not path.exists():
        raise NoColour(f"take {take_id}: no colour stream ({path.name}); recorded without colour")
    return colour.read_colour(path)


def session_marker_source(session, obj: ObjectDescription, notes: list[str] | None = None):
    """label_session's marker_source for a session: take id, Take -> MarkerGoals, raising
    NoColour (or another one-line ReachError) where the take has no usable colour."""
    def source(take_id, take) -> MarkerGoals:
        return stream_marker_goals(open_colour(take_id, take.path), obj,
                                   f"take {take_id} colour", notes)
    return source
