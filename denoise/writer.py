"""Writing denoised takes: a new session beside the input, which is never rewritten.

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

from reach.capture.session import IDS_LOCK, Session
from reach.capture.takefile import TakeWriter, sidecar_path
from reach.core.errors import ReachError
from reach.core.locking import locked
from reach.core.skeleton import INFERRED
from reach.dataset.build import check_out_is_not_input
from reach.denoise.observe import Observation
from reach.label.store import LabelStore

LABELLER = "reach denoise"


def open_output(out, source: Session) -> Session:
    """The output session (created with the source's subject, operator and sensor, or opened
    when it exists), after refusing an --out that is, lies inside or contains the input."""
    out = Path(out)
    check_out_is_not_input(out, [source.root])
    if out.is_symlink():
        raise ReachError(f"{out}: is a symbolic link; choose another --out")
    info = source.info
    session = Session.create_or_open(
        out, subject=info.get("subject"), operator=info.get("operator"),
        sensor_kind=(info.get("sensor") or {}).get("kind"), sensor_serial=(info.get("sensor") or {}).get("serial"),
        consent=(info.get("consent") or {}).get("recorded", False),
        consent_reference=(info.get("consent") or {}).get("form_reference"))
    if "denoised_from" not in session.info:
        session.update_info(denoised_from=str(source.root.resolve()))
    return session


def write_take(out: Session, obs: Observation, track: np.ndarray, filled: np.ndarray, provenance: dict) -> Path:
    """Write one denoised take under its source's id and copy its label (derived)."""
    take = obs.take
    take_id = take.path.stem
    out.takes_dir.mkdir(parents=True, exist_ok=True)
    path = out.takes_dir / f"{take_id}.arrows"
    if not np.isfinite(track).all():
        raise ReachError(f"{take.path}: the denoised track holds non-finite positions; not written")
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


__all__ = ["open_output", "write_take", "LABELLER"]
