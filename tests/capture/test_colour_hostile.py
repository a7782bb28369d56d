"""Colour streams under hostile input (issue 23): strip-colour through a linked takes/ folder,
JPEG frames that declare a picture far larger than their camera's."""

from __future__ import annotations

import os
import shutil

import pytest
from cli_helpers import reach
from test_colour_session import _session_with_colour


@pytest.mark.parametrize("how", ["link", "inside-link"])
def test_strip_colour_refuses_a_linked_takes_folder(tmp_path, how):
    victim, _ = _session_with_colour(tmp_path, "Victim")
    streams = {p.name: p.read_bytes() for p in victim.takes_dir.glob("*.colour.*")}
    assert len(streams) >= 2
    sharer, _ = _session_with_colour(tmp_path, "Sharer")
    shutil.rmtree(sharer.takes_dir)
    if how == "link":  # takes/ is a link into another session
        os.symlink(victim.takes_dir, sharer.takes_dir)
    else:  # a link inside the session whose target is the other session's folder
        os.symlink(victim.takes_dir, sharer.root / "elsewhere")
        os.symlink(sharer.root / "elsewhere", sharer.takes_dir)
    proc = reach("strip-colour", sharer.root, "--yes", check=False)
    assert proc.returncode != 0
    assert "takes" in proc.stderr and "link" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert {p.name: p.read_bytes() for p in victim.takes_dir.glob("*.colour.*")} == streams
    assert "colour_stripped" not in victim.info and "colour_stripped" not in sharer.info
