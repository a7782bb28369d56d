"""The object a session's actor carries: a box with one ArUco marker (DICT_4X4_50) per face.

session.json may describe it under the `object` key; anything left out takes the default
below (a 20 cm cube with 15 cm markers on the five faces that are not under it). 15 cm markers
are what the accuracy figures need: with 10 cm markers depth errors pass only up to 2.5 m, and
with 6 cm markers they reach several centimetres (docs/decisions/0003-marker-edge-fit.md).

Box frame: origin at the box centre, +x right, +y up, +z front, sizes in metres. A marker on a
face is centred on it and faces outward; its image "up" is the box's +y on the side faces and
the box's -z (back) on the top face, so the printed sheet says which way up to stick it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from reach.core.camera import box_in_frame
from reach.core.checks import ValueRangeError, finite_number
from reach.core.errors import InputFormatError

DICTIONARY = "DICT_4X4_50"
DICTIONARY_SIZE = 50
FACES = ("front", "back", "left", "right", "top", "bottom")
DEFAULT_SIZE_M = (0.20, 0.20, 0.20)  # width (x), height (y), depth (z)
DEFAULT_MARKER_M = 0.15
DEFAULT_MARKERS = {"front": 0, "right": 1, "back": 2, "left": 3, "top": 4}
# How the box is held at a goal (the hand's grasp point): one hand grips it by its top, so its
# centre is half a box height and a palm below the hand; two hands hold it by its sides, its
# centre a little below theirs.
PALM_M = 0.035
BOTH_HANDS_BELOW_M = 0.03

# Per face: the outward normal, and the marker's image right and image down axes, in the box frame.
_FACE_AXES = {
    "front": ((0, 0, 1), (1, 0, 0), (0, -1, 0)),
    "back": ((0, 0, -1), (-1, 0, 0), (0, -1, 0)),
    "right": ((1, 0, 0), (0, 0, -1), (0, -1, 0)),
    "left": ((-1, 0, 0), (0, 0, 1), (0, -1, 0)),
    "top": ((0, 1, 0), (1, 0, 0), (0, 0, 1)),
    "bottom": ((0, -1, 0), (1, 0, 0), (0, 0, -1)),
}


@dataclass(frozen=True)
class ObjectDescription:
    size: tuple[float, float, float] = DEFAULT_SIZE_M
    marker_size: float = DEFAULT_MARKER_M  # the printed black square's side, metres
    markers: dict = field(default_factory=lambda: dict(DEFAULT_MARKERS))  # face -> marker id
    dictionary: str = DICTIONARY

    @property
    def half_diagonal(self) -> float:
        return 0.5 * float(np.linalg.norm(self.size))

    def face_of(self, marker_id: int) -> str | None:
        for face, mid in self.markers.items():
            if mid == int(marker_id):
                return face
        return None

    def face_frame(self, face: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(centre, normal, right, down) of a face in the box frame."""
        n, r, d = (np.array(v, float) for v in _FACE_AXES[face])
        half = 0.5 * np.array(self.size)
        return n * float(np.abs(n) @ half), n, r, d

    def marker_corners(self, marker_id: int) -> np.ndarray:
        """The marker's four corners (4, 3) in the box frame, in ArUco's order (top-left,
        top-right, bottom-right, bottom-left as the printed marker is read)."""
        face = self.face_of(marker_id)
        if face is None:
            raise KeyError(marker_id)
        c, _, r, d = self.face_frame(face)
        h = self.marker_size / 2
        return np.array([c - h * r - h * d, c + h * r - h * d, c + h * r + h * d, c - h * r + h * d])

    def held_below(self, hands: str) -> float:
        """How far (m) the box's centre is below the grasp point when held by `hands`."""
        return BOTH_HANDS_BELOW_M if hands == "both" else self.size[1] / 2 + PALM_M

    def as_dict(self) -> dict:
        return {"size_m": list(self.size), "marker_size_m": self.marker_size,
                "markers": dict(self.markers), "dictionary": self.dictionary}


def held_box_in_frame(camera, obj: ObjectDescription, goal, hands: str | None = None,
                      pad_m: float = 0.0, rotation=None) -> bool:
    """Whether the box held at `goal` (a grasp point, skeleton camera space) lies wholly in
    the colour camera's frame: held as `hands` says, or, when the hands are not known, held
    either way (in one hand and in both). `rotation`: the box's turn (None: any turn about
    the up axis; the identity: square to the sensor)."""

    grips = ("right", "both") if hands is None else (hands,)
    goal = np.asarray(goal, float)
    return all(box_in_frame(camera, obj.size, goal - [0.0, obj.held_below(g), 0.0], rotation, pad_m)
               for g in grips)


def object_from_info(info: dict, path="session.json") -> ObjectDescription:
    """The session's object description (session.json's `object`), defaults where left out.
    A wrong value is a one-line InputFormatError naming the file and the key."""
    raw = info.get("object")
    if raw is None:
        return ObjectDescription()
    if not isinstance(raw, dict):
        raise InputFormatError(path, "object", "must be an object like {\"size_m\": [w, h, d], ...}")
    known = {"size_m", "marker_size_m", "markers", "dictionary"}
    extra = sorted(set(raw) - known)
    if extra:
        raise InputFormatError(path, "object", f"unknown key(s) {', '.join(extra)} "
                               f"(known: {', '.join(sorted(known))})")
    dictionary = raw.get("dictionary", DICTIONARY)
    if dictionary != DICTIONARY:
        raise InputFormatError(path, "object.dictionary", f"markers must be {DICTIONARY}, "
                               f"not {dictionary!r} (the detector knows only that dictionary)")
    try:
        size = raw.get("size_m", list(DEFAULT_SIZE_M))
        if not isinstance(size, list) or len(size) != 3:
            raise ValueRangeError("object.size_m must be [width, height, depth] in metres")
        size = tuple(finite_number(v, "object.size_m", low=0.03, high=2.0) for v in size)
        marker = finite_number(raw.get("marker_size_m", DEFAULT_MARKER_M), "object.marker_size_m",
                               low=0.01, high=1.0)
    except ValueRangeError as exc:
        raise InputFormatError(path, "object", str(exc)) from None
    markers = raw.get("markers", DEFAULT_MARKERS)
    if not isinstance(markers, dict) or not markers:
        raise InputFormatError(path, "object.markers", "must map faces to marker ids, e.g. {\"front\": 0}")
    clean = {}
    for face, mid in markers.items():
        if face not in FACES:
            raise InputFormatError(path, "object.markers", f"unknown face {face!r} (faces: {', '.join(FACES)})")
        if isinstance(mid, bool) or not isinstance(mid, int) or not 0 <= mid < DICTIONARY_SIZE:
            raise InputFormatError(path, f"object.markers.{face}",
                                   f"marker id must be a whole number 0..{DICTIONARY_SIZE - 1} "
                                   f"({DICTIONARY}), not {mid!r}")
        if mid in clean.values():
            raise InputFormatError(path, f"object.markers.{face}", f"marker id {mid} is on two faces")
        clean[face] = mid
    for face in clean:
        r = np.abs(np.array(_FACE_AXES[face][1], float))
        d = np.abs(np.array(_FACE_AXES[face][2], float))
        if marker > min(float(r @ size), float(d @ size)) + 1e-9:
            raise InputFormatError(path, f"object.markers.{face}",
                                   f"a {marker * 100:g} cm marker does not fit the box's {face} face")
    return ObjectDescription(size=size, marker_size=float(marker), markers=clean)


def session_object(session) -> ObjectDescription:
    return object_from_info(session.info, session.root / "session.json")
