"""A second `reach build-dataset` into the same DATASET while a first one is still writing
(issue 23 item 9): the live build's `.DATASET.building-*` folder is not "left by an
interrupted build" and must be left alone."""

import json
import subprocess
import sys

from cli_helpers import reach
from test_build_safety import hidden, labelled_session

from reach.dataset.build import BUILDING_MARKER, MANIFEST_KIND


def _building_folder(tmp_path, pid):
    """A build's work folder as _write leaves it mid-way: its marker naming the builder's pid."""
    folder = tmp_path / ".D.building-live1234"
    folder.mkdir()
    (folder / BUILDING_MARKER).write_text(json.dumps({"kind": MANIFEST_KIND + "-building", "out": "D",
                                                      "pid": pid}))
    (folder / "takes.parquet").write_bytes(b"half written")
    return folder


def test_a_live_builders_folder_is_left_alone_and_a_dead_ones_removed(tmp_path):
    session = labelled_session(tmp_path / "S")
    out = tmp_path / "D"
    builder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    try:
        live = _building_folder(tmp_path, builder.pid)
        proc = reach("build-dataset", session, "--out", out)
        assert live.is_dir() and (live / "takes.parquet").read_bytes() == b"half written"
        assert f"left {live} alone" in proc.stderr and str(builder.pid) in proc.stderr
        assert (out / "takes.parquet").exists()
    finally:
        builder.kill()
        builder.wait()
    # The builder is gone now: its folder was left by an interrupted build after all.
    proc = reach("build-dataset", session, "--out", out)
    assert f"removed {live}, left unfinished by an interrupted build" in proc.stderr
    assert hidden(tmp_path) == []
