"""The one message channel: the reach logger and the progress protocol rendered on stderr."""

import contextlib
import io
import json
import logging
import shutil

from cli_helpers import FIXTURES, reach

from reach.cli.progress import StderrProgress, collect_warnings, install_logging


def test_log_lines_go_to_the_stderr_of_the_moment():
    install_logging()
    install_logging()  # once per process, however often it is called
    log = logging.getLogger("reach.somewhere")
    first, second = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(first):
        log.info("one")
    with contextlib.redirect_stderr(second):
        log.warning("two")
        log.debug("not shown")
    assert first.getvalue() == "one\n" and second.getvalue() == "warning: two\n"


def test_a_log_line_beneath_a_running_bar_leaves_the_bar_whole():
    install_logging()
    now = [0.0]
    out = io.StringIO()
    with contextlib.redirect_stderr(out):
        bar = StderrProgress(tty=True, clock=lambda: now[0])
        bar.start(4, "capture", "takes")
        now[0] += 1.0
        bar.advance(1)
        logging.getLogger("reach.x").info("hello")
        now[0] += 1.0
        bar.advance(1)
        bar.done()
    text = out.getvalue()
    # The line clears the bar, stands on its own, and the bar is drawn again beneath it.
    assert "\r\x1b[Khello\n\r\x1b[Kcapture [" in text
    assert text.endswith("\n") and "hello" not in text.split("\n")[-2]


def test_progress_without_a_terminal_is_plain_lines_and_nothing_before_start():
    out = io.StringIO()
    with contextlib.redirect_stderr(out):
        bar = StderrProgress(tty=False)
        bar.advance(1)  # before start: nothing to draw on
        assert out.getvalue() == ""
        bar.start(2, "Building", "takes")
        bar.advance(1)
        bar.advance(1)
        bar.done()
    lines = out.getvalue().splitlines()
    assert lines == [line for line in lines if line.startswith("Building: ")]  # no bar codes
    assert lines[0].startswith("Building: 50% 1/2 takes") and lines[-1].startswith("Building: 100% 2/2 takes")


def test_collected_warnings_are_the_texts_logged_while_inside():
    log = logging.getLogger("reach.y")
    with contextlib.redirect_stderr(io.StringIO()):
        log.warning("before")
        with collect_warnings() as warnings:
            log.warning("inside %d", 1)
            log.info("not a warning")
        log.warning("after")
    assert warnings == ["inside 1"]


def test_a_json_summary_stays_alone_on_stdout_with_its_warnings(tmp_path):
    session = tmp_path / "lab1"
    shutil.copytree(FIXTURES / "sim" / "lab1", session)
    reach("label", "auto", session)
    proc = reach("build-dataset", session, "--out", tmp_path / "D", "--frames", 1024, "--json", check=False)
    summary = json.loads(proc.stdout)  # nothing else on stdout
    assert proc.returncode == summary["exit_code"] and proc.returncode in (0, 3)
    (warning,) = [w for w in summary["warnings"] if w.startswith("--frames 1024 is more than the takes hold")]
    assert f"warning: {warning}\n" in proc.stderr


def test_one_bar_per_stage_with_rate_and_time_left_and_messages_between():
    # reach demo's and reach ablate's progress: a stretch of work per stage, each drawn as a bar
    # with rate and time left, and the library's log lines between the bars' lines, never inside.
    install_logging()
    log = logging.getLogger("reach.stages")
    out = io.StringIO()
    now = [0.0]  # a clock the test advances: the first item of a stage at once, then one every 2 s

    def clock():
        return now[0]
    with contextlib.redirect_stderr(out), StderrProgress(tty=False, clock=clock) as bars:
        log.info("[capture] simulating 20 takes")
        bars.start(20, "capture", "takes")
        for _ in range(20):
            bars.advance(1)
            now[0] += 2.0
        log.info("[train] training")
        bars.start(100, "train", "iterations")
        for i in range(1, 101):
            bars.advance(1)
            now[0] += 2.0
            if i == 50:
                log.info("checkpoint saved")
    lines = out.getvalue().splitlines()
    assert lines[0] == "[capture] simulating 20 takes"
    capture = [line for line in lines if line.startswith("capture: ")]
    train = [line for line in lines if line.startswith("train: ")]
    # Every 5 %: each of the 20 takes; the first iteration, then every 5th of the 100.
    assert len(capture) == 20 and len(train) == 21
    assert capture[-1].startswith("capture: 100% 20/20 takes")
    assert train[10].startswith("train: 50% 50/100 iterations")
    assert all("elapsed" in line for line in capture + train)
    # A stage's first line comes at once, too soon for a rate; every later one has time left.
    assert all("left" in line for line in capture[1:] + train[1:])
    assert "left" not in capture[0] and "left" not in train[0]
    assert lines.index("[train] training") == lines.index(capture[-1]) + 1
    assert lines.index("checkpoint saved") == lines.index(train[10]) + 1
