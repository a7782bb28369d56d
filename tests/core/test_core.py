"""The helpers every stage shares: locks, strict JSON, safe appends and opens, number checks,
geometry, progress."""

from __future__ import annotations

import io
import math
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from reach.cli.progress import Progress, format_duration
from reach.core.checks import ValueRangeError, finite_array, finite_number, position
from reach.core.errors import InputFormatError, ReachError
from reach.core.fileio import (
    append_line,
    atomic_write_json,
    check_inside,
    open_regular,
    parse_json_strict,
    read_json_object,
    to_json,
)
from reach.core.geometry import rotate_about, rotation_between, unit
from reach.core.locking import LockTimeout, exclusive, locked

# --- locks -------------------------------------------------------------------------------

def test_lock_excludes_threads_of_one_process(tmp_path):
    target = tmp_path / "counter.txt"
    target.write_text("0")

    def bump():
        for _ in range(50):
            with locked(target):
                n = int(target.read_text())
                time.sleep(0.0005)
                target.write_text(str(n + 1))

    threads = [threading.Thread(target=bump) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert int(target.read_text()) == 200


def test_lock_excludes_processes(tmp_path):
    target = tmp_path / "counter.txt"
    target.write_text("0")
    code = (
        "import sys, time\n"
        "from pathlib import Path\n"
        "from reach.core.locking import locked\n"
        "p = Path(sys.argv[1])\n"
        "for _ in range(40):\n"
        "    with locked(p):\n"
        "        n = int(p.read_text()); time.sleep(0.001); p.write_text(str(n + 1))\n"
    )
    procs = [subprocess.Popen([sys.executable, "-c", code, str(target)]) for _ in range(3)]
    assert [p.wait(timeout=120) for p in procs] == [0, 0, 0]
    assert int(target.read_text()) == 120


def test_lock_is_reentrant_in_one_thread(tmp_path):
    with locked(tmp_path / "x"):
        with locked(tmp_path / "x"):
            pass


def test_a_linked_lock_file_is_refused_in_one_line_and_its_target_kept(tmp_path):
    target = tmp_path / "elsewhere.txt"
    target.write_text("keep")
    (tmp_path / ".x.lock").symlink_to(target)
    (tmp_path / ".run.lock").symlink_to(target)
    with pytest.raises(ReachError, match=r"\.x\.lock: the lock file is a symbolic link"):
        with locked(tmp_path / "x"):
            pass
    with pytest.raises(ReachError, match=r"\.run\.lock: the lock file is a symbolic link"):
        with exclusive(tmp_path / "run", "in use"):
            pass
    assert target.read_text() == "keep"
    # The refused attempt left nothing held: with the link gone, another thread takes the lock.
    (tmp_path / ".x.lock").unlink()
    taken = []
    other = threading.Thread(target=lambda: taken.append(_take(locked(tmp_path / "x", timeout=5))))
    other.start()
    other.join(timeout=30)
    assert taken == [True]


def _take(lock) -> bool:
    with lock:
        return True


def test_exclusive_refuses_a_second_holder_at_once(tmp_path):
    with exclusive(tmp_path / "run", "in use by another reach train"):
        started = time.monotonic()
        with pytest.raises(LockTimeout, match="in use by another reach train"):
            with exclusive(tmp_path / "run", "in use by another reach train"):
                pass
        assert time.monotonic() - started < 5
    with exclusive(tmp_path / "run", "in use"):  # free again
        pass


# --- JSON, appends, opens ---------------------------------------------------------------

@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_json_written_is_strict(tmp_path, bad):
    with pytest.raises(ReachError, match="non-finite"):
        to_json({"x": [1.0, bad]})
    out = tmp_path / "o.json"
    with pytest.raises(ReachError):
        atomic_write_json(out, {"x": bad})
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("text", ['{"a": NaN}', '{"a": Infinity}', '{"a": -Infinity}'])
def test_json_read_refuses_non_finite_constants(tmp_path, text):
    with pytest.raises(ValueError):
        parse_json_strict(text)
    p = tmp_path / "s.json"
    p.write_text(text)
    with pytest.raises(InputFormatError, match=r"s\.json: holds .*not a JSON number"):
        read_json_object(p)


def test_read_json_object_names_file_for_wrong_type_and_encoding(tmp_path):
    p = tmp_path / "s.json"
    p.write_text("[1, 2]")
    with pytest.raises(InputFormatError, match=r"s\.json: expected a JSON object"):
        read_json_object(p)
    p.write_bytes(b'{"a": "\xff\xfe"}')
    with pytest.raises(InputFormatError, match=r"s\.json: not a UTF-8 text file"):
        read_json_object(p)


def test_append_line_refuses_a_symlink(tmp_path):
    outside = tmp_path / "outside.txt"
    outside.write_text("keep\n")
    session = tmp_path / "session"
    session.mkdir()
    (session / "log.jsonl").symlink_to(outside)
    with pytest.raises(ReachError, match="symbolic link"):
        append_line(session / "log.jsonl", "{}", root=session)
    assert outside.read_text() == "keep\n"


def test_append_line_refuses_a_folder_linked_out_of_the_root(tmp_path):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    session = tmp_path / "session"
    session.mkdir()
    (session / "sub").symlink_to(elsewhere, target_is_directory=True)
    with pytest.raises(ReachError, match="outside"):
        append_line(session / "sub" / "log.jsonl", "{}", root=session)
    assert list(elsewhere.iterdir()) == []
    with pytest.raises(ReachError, match="outside"):
        check_inside(session / "sub" / "x", session)


def test_append_line_appends_whole_lines(tmp_path):
    p = tmp_path / "log.jsonl"
    append_line(p, '{"a": 1}', root=tmp_path)
    append_line(p, '{"a": 2}\n', root=tmp_path)
    assert p.read_text() == '{"a": 1}\n{"a": 2}\n'


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs on this platform")
def test_open_regular_refuses_a_fifo_without_hanging(tmp_path):
    fifo = tmp_path / "pipe.arrows"
    os.mkfifo(fifo)
    started = time.monotonic()
    with pytest.raises(InputFormatError, match=r"pipe\.arrows: is a pipe"):
        open_regular(fifo, "take file")
    assert time.monotonic() - started < 5


def test_open_regular_refuses_a_device_and_a_folder(tmp_path):
    if os.path.exists("/dev/zero"):
        with pytest.raises(InputFormatError, match="is a device"):
            open_regular("/dev/zero")
    with pytest.raises(InputFormatError, match="folder"):
        open_regular(tmp_path)


# --- numbers -----------------------------------------------------------------------------

@pytest.mark.parametrize("bad", ["nan", "inf", "-inf", float("nan"), 1e308])
def test_finite_number_refuses_non_finite_and_out_of_bound(bad):
    with pytest.raises(ValueRangeError, match="--lr"):
        finite_number(bad, "--lr", low=0, high=1.0, low_open=True)


def test_finite_number_accepts_and_names_bounds():
    assert finite_number("0.5", "x", low=0, high=1) == 0.5
    with pytest.raises(ValueRangeError, match="must be > 0"):
        finite_number(0, "x", low=0, low_open=True)


def test_position_bound_names_the_entry():
    assert position([0.3, -0.6, -0.4], "pick").shape == (3,)
    with pytest.raises(ValueRangeError, match=r"pick \(metres\) must be finite within \+-10; found 40 at \[1\]$"):
        position([0.3, 40.0, -0.4], "pick")
    with pytest.raises(ValueRangeError, match=r"goals must be finite; found nan at \[1, 1\]$"):
        finite_array([[0, 0, 0], [0, float("nan"), 0]], "goals")
    with pytest.raises(ValueRangeError, match=r"x must be finite; found inf$"):
        finite_array(float("inf"), "x")


# --- geometry ----------------------------------------------------------------------------

def test_unit_numpy_and_torch_agree_and_keep_zero():
    v = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(unit(v), [[0.6, 0.8, 0.0], [0, 0, 0]])
    torch = pytest.importorskip("torch")
    np.testing.assert_allclose(unit(torch.tensor(v)).numpy(), unit(v))


def test_rotation_between_known_answers():
    r = rotation_between([1.0, 0, 0], [0, 1.0, 0])  # a quarter turn about +z
    np.testing.assert_allclose(r, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    r = rotation_between(a, b)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", r, unit(a)), unit(b), atol=1e-12)
    np.testing.assert_allclose(r @ np.swapaxes(r, -1, -2), np.broadcast_to(np.eye(3), r.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)
    opposite = rotation_between([0, 0, 1.0], [0, 0, -1.0])
    np.testing.assert_allclose(opposite @ [0, 0, 1.0], [0, 0, -1.0], atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(opposite), 1.0, atol=1e-12)


def test_rotate_about_known_answer():
    np.testing.assert_allclose(rotate_about(np.array([1.0, 0, 0]), [0, 0, 2.0], math.pi / 2), [0, 1, 0],
                               atol=1e-12)


# --- progress ----------------------------------------------------------------------------

class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_progress_lines_carry_rate_and_time_left():
    clock, out = _Clock(), io.StringIO()
    with Progress(total=10, label="capture", unit="takes", stream=out, tty=False, clock=clock) as bar:
        for _ in range(10):
            clock.t += 2.0
            bar.update(1)
    lines = out.getvalue().splitlines()
    assert len(lines) == 10  # one per 10 % here (every 5 % step that is reached)
    assert lines[4] == "capture: 50% 5/10 takes, 2 s each, 0:10 elapsed, 0:10 left"
    assert lines[-1].startswith("capture: 100% 10/10 takes")
    assert format_duration(3725) == "1:02:05"


def test_progress_on_a_terminal_redraws_one_line():
    clock, out = _Clock(), io.StringIO()
    bar = Progress(total=4, label="train", unit="it", stream=out, tty=True, clock=clock)
    for _ in range(4):
        clock.t += 1.0
        bar.update(1)
    bar.close()
    text = out.getvalue()
    assert text.count("\n") == 1 and "\r" in text
    assert "[########################] 100% 4/4 it, 1 it/s" in text


def test_progress_rates_read_as_plain_numbers():
    clock, out = _Clock(), io.StringIO()
    bar = Progress(total=2000, label="labelling", unit="takes", stream=out, tty=False, clock=clock)
    clock.t = 1.0
    bar.set(1160)
    assert "1,160 takes/s" in out.getvalue()


def test_progress_shows_no_rate_before_a_second_has_passed():
    clock, out = _Clock(), io.StringIO()
    bar = Progress(total=3000, label="train", unit="iterations", stream=out, tty=False, clock=clock)
    clock.t = 0.01
    bar.set(1)
    assert out.getvalue().strip() == "train: 0% 1/3000 iterations, 0:00 elapsed"
