"""reach: capture, label, model and evaluate human reach-and-place action.

The public face, loaded lazily: ``import reach`` imports nothing heavy, and each name below is
imported from its stage the first time it is used (torch only with the model functions)::

    import reach
    session = reach.open_session("S1")
    reach.propose_labels("S1")
    reach.build_dataset(["S1"], "D1")
    model = reach.load_model("RUN1/model.pt")
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

# name -> (module, attribute): one place says where each public function lives.
_PUBLIC = {
    "open_session": ("reach.capture.session", "open_session"),
    "propose_labels": ("reach.label.propose", "propose_labels"),
    "build_dataset": ("reach.dataset.build", "build_dataset"),
    "train": ("reach.model.train", "train"),
    "load_model": ("reach.model.generate", "load_model"),
    "evaluate": ("reach.model.evaluation.evaluate", "evaluate_run"),
    "denoise_takes": ("reach.denoise.api", "denoise"),
    "run_demo": ("reach.demo", "run_demo"),
}

__all__ = ["__version__", *_PUBLIC]


def __getattr__(name: str):
    if name not in _PUBLIC:
        raise AttributeError(f"module 'reach' has no attribute {name!r}")
    module, attribute = _PUBLIC[name]
    value = getattr(importlib.import_module(module), attribute)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__():
    return sorted(__all__)
