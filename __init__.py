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

# name -> (module, attribute): one place says where each public function lives. The model's
# functions need torch (2 s to import): they are loaded when called, not when looked up.
_PUBLIC = {
    "open_session": ("reach.capture.session", "open_session"),
    "propose_labels": ("reach.label.propose", "propose_labels"),
    "build_dataset": ("reach.dataset.build", "build_dataset"),
    "denoise_takes": ("reach.denoise.api", "denoise"),
}
_PUBLIC_WITH_TORCH = {
    "train": ("reach.model.train", "train"),
    "load_model": ("reach.model.generate", "load_model"),
    "evaluate": ("reach.model.evaluation.evaluate", "evaluate_run"),
    "run_demo": ("reach.demo", "run_demo"),
}

__all__ = ["__version__", *_PUBLIC, *_PUBLIC_WITH_TORCH]


class _LoadedWhenCalled:
    """A public function whose module (and torch) is imported at its first call; `__wrapped__`
    is the function itself, so help() and inspect.signature() show the real one."""

    def __init__(self, name: str, module: str, attribute: str):
        self.__name__ = self.__qualname__ = name
        self.__module__ = "reach"
        self._where = (module, attribute)
        self.__doc__ = f"{module}.{attribute}, imported when first called (it needs torch)."

    @property
    def __wrapped__(self):
        module, attribute = self._where
        return getattr(importlib.import_module(module), attribute)

    def __call__(self, *args, **kwargs):
        return self.__wrapped__(*args, **kwargs)

    def __repr__(self) -> str:
        return f"<reach.{self.__name__}: {'.'.join(self._where)}, loaded when called>"


def __getattr__(name: str):
    if name in _PUBLIC:
        module, attribute = _PUBLIC[name]
        value = getattr(importlib.import_module(module), attribute)
    elif name in _PUBLIC_WITH_TORCH:
        value = _LoadedWhenCalled(name, *_PUBLIC_WITH_TORCH[name])
    else:
        raise AttributeError(f"module 'reach' has no attribute {name!r}")
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__():
    return sorted(__all__)
