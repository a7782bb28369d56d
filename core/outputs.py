"""An output is never one of the command's inputs.

`reach sample --goals G.csv --out G.csv` once replaced the goals with samples. Every command
that writes lists what it reads and what it will write, and this refuses the pair before
anything is read or written: the same file after links are resolved (a symbolic or a hard link
to an input counts as the input), an output inside an input folder (a run or a report written
into a dataset spoils it), and, for an output folder that will be replaced whole
(build-dataset --out), one that contains an input.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from reach.core.errors import ReachError


def same_file(a, b) -> bool:
    """Whether paths `a` and `b` name one file: the same inode when both exist, else the
    same place once every link is resolved."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)


def inside(path, folder) -> bool:
    """Whether `path` is `folder` or lies beneath it, after links are resolved."""
    real, root = os.path.realpath(path), os.path.realpath(folder)
    try:
        return os.path.commonpath([real, root]) == root
    except ValueError:  # Windows: different drives
        return False


def refuse_overlap(outputs: Iterable[tuple[str, Path]], inputs: Iterable[tuple[str, Path]],
                   replaced: bool = False) -> None:
    """ReachError naming both paths when an output (description, path) is one of the inputs
    (description, path), or lies inside an input that is a folder; with `replaced` (the
    output is a folder that will be replaced whole), also when it contains an input."""
    inputs = [(what, Path(p)) for what, p in inputs if p is not None]
    for out_what, out in outputs:
        out = Path(out)
        for in_what, inp in inputs:
            if replaced and inside(inp, out) and not same_file(out, inp):
                raise ReachError(f"{out}: {out_what} contains {in_what} ({inp}); replacing it would "
                                 "delete the input: choose a folder that does not")
            if inp.is_dir() and inside(out, inp):
                if same_file(out, inp):
                    raise ReachError(f"{out}: {out_what} is {in_what} ({inp}); choose another output")
                raise ReachError(f"{out}: {out_what} lies inside {in_what} ({inp}); choose another output")
            if same_file(out, inp):
                raise ReachError(f"{out}: {out_what} would overwrite {in_what} ({inp}); choose another output")


__all__ = ["same_file", "inside", "refuse_overlap"]
