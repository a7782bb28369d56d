"""Writing denoised takes: a new session beside the input, which is never rewritten.

--out must be new (or an empty folder), or a session an earlier denoise of the same source
wrote (its session.json's `denoised_from`): denoised takes never join another recorded
session. It is created only when the first take is written, so a refused run leaves none.

Each denoised take keeps its source's take id, timestamps, floor and hand states; every frame
holds the actor, every joint a position. Joints the denoiser filled (missing, not tracked,
gross errors) are marked Inferred, the others keep their source state, so `reach info
--quality` still tells observed samples from made ones. The take's metadata carries its
provenance under "denoise"; its label is the source's, copied and marked as derived (notes,
labelled_by), so `reach build-dataset` and the studio read the new session as any other.
A take is written completely or not at all: the file is created exclusively (an existing take
of that id is refused, never replaced) and removed again, with its sidecar, if writing fails.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from reach.capture.session import IDS_LOCK, SESSION_FILE, Session
from reach.capture.takefile import TakeWriter, sidecar_path
from reach.core.errors import ReachError
from reach.core.locking import locked
from reach.core.skeleton import INFERRED
from reach.dataset.build import check_out_is_not_input
from reach.denoise.observe import Observation
from reach.label.store import LabelStore

LABELLER = "reach denoise"


class DenoiseOutput:
    """The --out session of a run: checked when the run starts, created only when its first
    take is written, so that a run refused on its settings, its model or its takes leaves no
    --out folder behind."""

    def __init__(self, path: Path, source: Session):
        self.path, self.source = path, source
        self.source_root = str(source.root.resolve())
        self._session: Session | None = None

    def check(self) -> None:
        """Refuse an --out that holds anything but a session an earlier denoise of this same
        source wrote: denoised takes are never merged into another recorded session."""
        out = self.path
        if out.is_symlink():
            raise ReachError(f"{out}: is a symbolic link; choose another --out")
        if not out.exists():
            return
        if not out.is_dir():
            raise ReachError(f"{out}: exists and is not a folder; choose a new --out")
        if not (out / SESSION_FILE).exists():
            if any(out.iterdir()):
                raise ReachError(f"{out}: folder exists and is not a reach session; choose a new --out")
            return
        self._check_derived(Session.open(out))

    def _check_derived(self, session: Session) -> None:
        origin = session.info.get("denoised_from")
        if origin != self.source_root:
            what = "a session recorded or imported" if origin is None else f"the denoised session of {origin}"
            raise ReachError(f"{session.root}: --out is {what}, not one an earlier denoise of "
                             f"{self.source_root} wrote; choose a new --out")

    @property
    def session(self) -> Session:
        """The output session, created (with the source's subject, operator and sensor) on first use."""
        if self._session is not None:
            return self._session
        self.check()  # again: another command may have made the folder since the run started
        info = self.source.info
        session = Session.create_or_open(
            self.path, subject=info.get("subject"), operator=info.get("operator"),
            sensor_kind=(info.get("sensor") or {}).get("kind"),
            sensor_serial=(info.get("sensor") or {}).get("serial"),
            consent=(info.get("consent") or {}).get("recorded", False),
            consent_reference=(info.get("consent") or {}).get("form_reference"))
        with locked(session.root / SESSION_FILE):  # re-entrant: update_info takes it again
            if "denoised_from" not in session.info:
                if session.take_paths():
                    self._check_derived(session)  # refuses: takes, and no denoise wrote them
                session.update_info(denoised_from=self.source_root)
            self._check_derived(session)
        self._session = session
        return session


def open_output(out, source: Session) -> DenoiseOutput:
    """The output of a run, after refusing an --out that is, lies inside or contains the input,
    or that is anything but new or a session an earlier denoise of the same source wrote.
    Nothing is created until the first take is written (DenoiseOutput.session)."""
    out = Path(out)
    check_out_is_not_input(out, [source.root])
    output = DenoiseOutput(out, source)
    output.check()
    return output


def write_take(output: DenoiseOutput, obs: Observation, track: np.ndarray, filled: np.ndarray,
               provenance: dict) -> Path:
    """Write one denoised take under its source's id and copy its label (derived)."""
    take = obs.take
    take_id = take.path.stem
    if not np.isfinite(track).all():
        raise ReachError(f"{take.path}: the denoised track holds non-finite positions; not written")
    out = output.session
    out.takes_dir.mkdir(parents=True, exist_ok=True)
    path = out.takes_dir / f"{take_id}.arrows"
    meta = {k: v for k, v in take.metadata.items() if k not in ("take_id", "format_version", "reach_version")}
    meta.update({"take_id": take_id, "source": "denoise", "derived_from_source": take.metadata.get("source"),
                 "denoise": provenance})
    with locked(out.root / IDS_LOCK, what="take ids are being claimed"):
        if any(out.takes_dir.glob(f"{take_id}.*")):
            raise ReachError(f"{path}: the output session already holds take {take_id}; "
                             "not replacing it (choose another --out)")
        writer = TakeWriter(path, meta)
    try:
        f = take.n_frames
        states = np.where(filled, INFERRED, obs.states).astype(np.int8)
        hands = np.zeros((f, 4), np.int8)
        _, _, src_hands, present = take.track(obs.tracking_id)
        hands[present] = src_hands[present]
        writer.write_block(take.timestamps, np.arange(f), np.full(f, obs.tracking_id, np.int64),
                           track.astype(np.float32), states, hands, floor=take.floor,
                           wall_time_ns=take.wall_time_ns)
        writer.close(extra={"derived_from": provenance["source"]})
    except BaseException:
        writer.abandon()
        for p in (path, sidecar_path(path)):
            p.unlink(missing_ok=True)
        raise
    label = replace(obs.label, labelled_by=LABELLER,
                    notes=f"derived: copied from {provenance['source']['session']}/{take_id} "
                          f"by reach denoise ({provenance['method']})")
    LabelStore(out.root).apply([label], action="derived", by=LABELLER)
    return path


__all__ = ["DenoiseOutput", "open_output", "write_take", "LABELLER"]
