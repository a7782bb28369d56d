"""Body-frame sources by kind: the one place that knows which class records which `--source`."""

from __future__ import annotations

from reach.capture.azure import AzureSource
from reach.capture.kinect2 import Kinect2Source
from reach.capture.replay import ReplaySource
from reach.capture.sim.actor import SimSource
from reach.core.errors import ReachError

KINDS = ("sim", "replay", "kinect2", "azure")
LIVE_KINDS = ("kinect2", "azure")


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
