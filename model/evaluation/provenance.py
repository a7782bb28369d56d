"""Where a dataset's takes came from: its input sessions found by their take files' hashes,
and whether the takes are simulated, recorded from people, or both, said plainly in the report."""

from __future__ import annotations

from pathlib import Path

from reach.capture.takefile import read_metadata
from reach.core.fileio import sha256_file
from reach.dataset.manifest import Manifest

SIMULATED_NOTE = ("simulated: every figure here is measured against a simulator this project "
                  "wrote (reach.capture.sim.actor), not against people; it shows the pipeline works "
                  "on data whose truth is known, not how well real human motion is modelled")
REAL_NOTE = "real: the takes were recorded from people by a sensor"
MIXED_NOTE = "mixed: some takes are simulated by reach's own actor, some were recorded from people"
UNKNOWN_NOTE = ("unknown: the dataset's input sessions were not found, so it cannot say "
                "whether its takes were simulated or recorded")


def find_sessions(manifest: Manifest, dataset_path: Path, search=()) -> dict[str, Path]:
    """The dataset's input sessions that can be found, by name -> folder.

    The manifest names sessions by folder name only, so they are looked for in `search` (a
    session folder or a folder holding sessions), beside the dataset and in the working
    directory; a candidate counts only if its take files hash as the manifest recorded.
    """
    wanted: dict[str, list[dict]] = {}
    for entry in manifest.inputs:
        wanted.setdefault(str(entry.get("session", "")), []).append(entry)
    places = [Path(p) for p in search] + [dataset_path.parent, Path.cwd()]
    found = {}
    for name, entries in wanted.items():
        for place in places:
            for candidate in (place, place / name):
                if candidate.name != name or not (candidate / "session.json").exists():
                    continue
                probes = [entries[0], entries[len(entries) // 2], entries[-1]]
                takes = [candidate / "takes" / f"{p.get('take')}.arrows" for p in probes]
                if all(t.exists() and sha256_file(t) == p.get("sha256") for t, p in zip(takes, probes)):
                    found[name] = candidate
                    break
            if name in found:
                break
    return found


def data_kind(manifest: Manifest, sessions: dict[str, Path]) -> str:
    """simulated | real | mixed | unknown, from the sources of the dataset's input takes.

    A take's own metadata decides (a replayed take counts as what it replays); a session that
    cannot be found falls back on the sensor kind its summary in the manifest records.
    """

    sensor = {s.get("name"): ((s.get("sensor") or {}).get("kind")) for s in manifest.sessions}
    sources = set()
    for entry in manifest.inputs:
        if not entry.get("used", True):
            continue
        name = str(entry.get("session", ""))
        source = None
        if name in sessions:
            try:
                meta = read_metadata(sessions[name] / "takes" / f"{entry.get('take')}.arrows")
                source = meta.get("original_source") if meta.get("source") == "replay" else meta.get("source")
            except Exception:
                source = None
        if source is None:
            source = {"sim": "sim", "replay": None, None: None}.get(sensor.get(name), "sensor")
        sources.add(source)
    if not sources or None in sources:
        return "unknown"
    if sources == {"sim"}:
        return "simulated"
    return "mixed" if "sim" in sources else "real"


def data_note(kind: str) -> str:
    return {"simulated": SIMULATED_NOTE, "real": REAL_NOTE, "mixed": MIXED_NOTE}.get(kind, UNKNOWN_NOTE)


__all__ = ["find_sessions", "data_kind", "data_note", "SIMULATED_NOTE", "REAL_NOTE", "MIXED_NOTE", "UNKNOWN_NOTE"]
