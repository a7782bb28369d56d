"""Body-frame sources by kind: the one place that knows which class records which `--source`."""

from __future__ import annotations

import logging
from pathlib import Path

from reach.capture.azure import AzureSource
from reach.capture.kinect2 import Kinect2Source
from reach.capture.replay import ReplaySource
from reach.capture.session import SESSION_FILE, Session
from reach.capture.sim.actor import SimSource
from reach.core.errors import ReachError

KINDS = ("sim", "replay", "kinect2", "azure")
LIVE_KINDS = ("kinect2", "azure")
# The kinds that record colour unless told not to (the simulator draws it only when asked).
COLOUR_BY_DEFAULT = (*LIVE_KINDS, "replay")

log = logging.getLogger(__name__)


def make_source(kind: str, seed: int = 0, from_spec=None, colour: bool = False):
    """A source of the given kind. Each class is imported only when asked for, so a sim
    capture never loads a sensor SDK. `seed` is the simulated actor's; `from_spec` the takes
    a replay plays (a take file, a session, or SESSION/TAKE); `colour` whether colour frames
    are wanted (the simulator draws them only then; live sensors open their colour reader)."""
    if kind == "sim":
        return SimSource(seed=seed, colour=colour)
    if kind == "replay":
        if not from_spec:
            raise ReachError("a replay source needs the takes to replay (--from TAKE_OR_SESSION)")
        return ReplaySource(from_spec, colour=colour)
    if kind == "kinect2":
        return Kinect2Source(colour=colour)
    if kind == "azure":
        return AzureSource(colour=colour)
    raise ReachError(f"unknown source {kind!r}: use one of {', '.join(KINDS)}")

class ColourConsentError(ReachError):
    """Colour was asked for where the subject gave no consent to video."""


def colour_wanted(session_dir, kind: str, asked: bool | None, video_consent: str | None) -> bool:
    """Whether a capture into `session_dir` from a `kind` source records colour. `asked` is
    True (--colour), False (--no-colour) or None (the source's default: on for live sensors and
    replays). Colour shows the person: asked for without video consent (given now, or in the
    session) it is refused (ColourConsentError); on by default without it, the capture records
    the skeleton alone and a warning says so."""
    if asked is False:
        return False
    root = Path(session_dir)
    consented = video_consent is not None or (
        (root / SESSION_FILE).exists() and Session.open(root).video_consent() is not None)
    if asked is None:
        if kind not in COLOUR_BY_DEFAULT:
            return False
        if not consented:
            log.warning(f"No video consent for {root}: recording the skeleton without colour "
                        "(give --video-consent REF to record colour, --no-colour to silence this)")
            return False
        return True
    if not consented:
        raise ColourConsentError("--colour needs the subject's video consent: give --video-consent REF "
                                 "(colour video shows the person)")
    return True
