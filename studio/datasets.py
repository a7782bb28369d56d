"""A built dataset seen from the studio: its takes by split, mirrored copies marked, its card,
and each take's motion (body frame, the dataset's fixed frame count) for the page."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reach.core.errors import ReachError
from reach.dataset.manifest import Manifest
from reach.dataset.reader import read_takes
from reach.studio.catalogue import encode_arrays


class DatasetView:
    def __init__(self, root):

        self.root = Path(root)
        self.manifest = Manifest.read(self.root)
        self.arrays = read_takes(self.root, ["take_id", "session", "split", "mirrored", "pick", "place",
                                             "pick_frame", "place_frame", "positions"],
                                 self.manifest.frames)
        self.arrays["positions"] = self.arrays["positions"].astype(np.float32)
        self.split = [str(s) for s in self.arrays["split"]]
        self.session = [str(s) for s in self.arrays["session"]]
        card = self.root / "README.md"
        self.card = card.read_text(encoding="utf-8") if card.is_file() else ""
        self.fps = self.manifest.fps

    def __len__(self) -> int:
        return len(self.split)

    def index(self) -> dict:
        a = self.arrays
        rows = [{"index": i, "take_id": str(a["take_id"][i]), "session": self.session[i],
                 "split": self.split[i], "mirrored": bool(a["mirrored"][i]),
                 "pick": [round(float(v), 4) for v in a["pick"][i]],
                 "place": [round(float(v), 4) for v in a["place"][i]],
                 "pick_frame": int(a["pick_frame"][i]), "place_frame": int(a["place_frame"][i])}
                for i in range(len(self))]
        counts = {s: self.split.count(s) for s in sorted(set(self.split))}
        return {"path": str(self.root), "frames": self.manifest.frames, "splits": counts,
                "takes": rows, "card": self.card}

    def frames(self, i: int) -> bytes:
        if not 0 <= i < len(self):
            raise ReachError(f"the dataset has no take {i}")
        a = self.arrays
        positions = a["positions"][i][:, None]  # (F, 1, 25, 3)
        times = np.arange(positions.shape[0]) / self.fps
        return encode_arrays(times, positions, None, {
            "id": f"dataset/{i}", "status": "dataset", "frame_space": "body",
            "label": {"pick": a["pick"][i].tolist(), "place": a["place"][i].tolist(),
                      "pick_frame": int(a["pick_frame"][i]), "place_frame": int(a["place_frame"][i]),
                      "status": self.split[i], "segment": [0, positions.shape[0] - 1]},
            "floor": None})

    def nearest(self, pick, place, k: int = 2) -> list[int]:
        """Rows of the k takes whose goal pair is nearest (pick and place distance summed)."""
        a = self.arrays
        d = np.linalg.norm(a["pick"] - np.asarray(pick), axis=1) + np.linalg.norm(
            a["place"] - np.asarray(place), axis=1
        )
        return [int(i) for i in np.argsort(d, kind="stable")[:k]]
