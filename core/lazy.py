"""Heavy third-party modules imported on first use, so that a command pays only for what it uses.

OpenCV costs about 0.2 s to import and most commands never draw or detect; a module that needs
it writes ``cv2 = lazy_module("cv2")`` at its top and uses ``cv2.x`` as usual: the real import
happens at the first attribute looked up. (torch is not loaded this way: its classes are
subclassed at import time, so modules built on it import it directly and the modules outside
model/ import them inside the function that opens a model.)
"""

from __future__ import annotations

import importlib
import sys
from types import ModuleType


class _LazyModule(ModuleType):
    def __init__(self, name: str):
        super().__init__(name)
        self.__dict__["_lazy_name"] = name

    def _load(self) -> ModuleType:
        return importlib.import_module(self.__dict__["_lazy_name"])

    def __getattr__(self, attr: str):
        return getattr(self._load(), attr)

    def __repr__(self) -> str:
        return f"<lazy module {self.__dict__['_lazy_name']!r}>"


def lazy_module(name: str) -> ModuleType:
    """`name` if it is already imported, else a stand-in that imports it at first use."""
    return sys.modules.get(name) or _LazyModule(name)
