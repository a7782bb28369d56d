"""Take previews (viz/preview.py): an animated preview plays at the take's measured rate."""

import numpy as np
from cli_helpers import reach

from reach.capture.session import Session
from reach.capture.takefile import TakeWriter
from reach.core.frames import Body, SensorFrame


def _session_with_one_frame_take(root):
    s = Session.create_or_open(root)
    take_id, path = s.new_take_path()
    w = TakeWriter(path, {"take_id": take_id, "source": "test"}, flush_interval_s=0.0)
    joints = np.zeros((25, 3), np.float32)
    joints[:, 2] = 2.5
    w.write(SensorFrame(10_000_000, [Body(7, joints, np.full(25, 2))], (0.0, 1.0, 0.0, 1.0)))
    w.close()
    return s, take_id


def test_animated_preview_of_a_one_frame_take_is_a_one_line_error(tmp_path):
    s, take_id = _session_with_one_frame_take(tmp_path / "S")
    out = tmp_path / "one.gif"
    proc = reach("label", "show", s.root, take_id, "--out", out, check=False)
    assert proc.returncode != 0
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("Error") and f"take {take_id}" in lines[0], lines[0]
    assert "only one frame recorded" in lines[0] and "Traceback" not in proc.stderr
    assert not out.exists()
