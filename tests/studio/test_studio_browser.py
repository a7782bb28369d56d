"""The studio end to end in a real headless Chromium (Debian's package) driven by playwright.

These tests need /usr/bin/chromium (`apt-get install chromium`; .ci/run installs it where it
can) and the playwright Python package; where either is missing they skip and say so.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from cli_helpers import labelled_fixture_copy

CHROMIUM = os.environ.get("REACH_CHROMIUM", "/usr/bin/chromium")
if not Path(CHROMIUM).exists():
    pytest.skip(f"no Chromium at {CHROMIUM} (apt-get install chromium) for the browser tests",
                allow_module_level=True)
sync_api = pytest.importorskip("playwright.sync_api", reason="the playwright package is not installed")

BROWSER_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync"]


class Studio:
    """`reach studio SESSION --no-browser --json` in a subprocess, as a user starts it."""

    def __init__(self, *sessions, by="tester"):
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "reach.cli.main", "studio", *map(str, sessions), "--no-browser", "--json",
             "--by", by],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        line = self.proc.stdout.readline()
        if not line:
            raise AssertionError(f"reach studio did not start: {self.proc.stderr.read()}")
        self.info = json.loads(line)
        self.url = self.info["url"]

    def stop(self):
        self.proc.terminate()
        try:
            self.proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()


@pytest.fixture
def session(tmp_path):
    return labelled_fixture_copy(tmp_path)


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=BROWSER_ARGS)
        yield b
        b.close()


def open_page(browser, url):
    # bypass_csp lets playwright evaluate its wait functions; the page's own CSP is tested
    # through the API test client.
    page = browser.new_page(viewport={"width": 1400, "height": 850}, bypass_csp=True)
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(url)
    page.wait_for_function("window.__studio && window.__studio.ready", timeout=30000)
    page.errors = errors
    return page


def choose(page, key):
    page.click(f"#takes tr[data-key='{key}']")
    page.wait_for_function(f"__studio.key === '{key}' && __studio.firstFrameMs !== null", timeout=15000)


def go_to_frame(page, frame):
    """Scrub to a frame with the timeline's slider, then hand the keys back to the page."""
    page.fill("#scrub", str(frame))
    page.evaluate("document.activeElement.blur()")
    page.wait_for_function(f"__studio.frame === {frame}", timeout=5000)


def labels(session):
    with open(session / "labels.csv", newline="") as f:
        return {row["take"]: row for row in csv.DictReader(f)}


def log_records(session):
    return [json.loads(line) for line in (session / "labels.log.jsonl").read_text().splitlines() if line.strip()]


def test_page_lists_takes_plays_and_edits_by_keys(session, browser):
    before = log_records(session)
    before_rows = labels(session)
    studio = Studio(session, by="ana")
    try:
        page = open_page(browser, studio.url)
        rows = page.eval_on_selector_all("#takes tbody tr", "rows => rows.map(r => r.dataset.key)")
        assert rows == [f"lab1/{i:04d}" for i in range(1, 8)]
        # It opens on the first take that needs review, already drawn.
        assert page.evaluate("__studio.key") == "lab1/0007"
        assert page.evaluate("__studio.drawnFrames") > 0

        choose(page, "lab1/0001")
        page.keyboard.press(" ")  # play
        page.wait_for_function("__studio.frame >= 10", timeout=10000)
        page.keyboard.press(" ")  # pause
        # Set pick and place frames by keys at chosen frames.
        go_to_frame(page, 30)
        page.keyboard.press("1")
        page.wait_for_function("document.getElementById('message').textContent.startsWith('Saved')", timeout=10000)
        go_to_frame(page, 70)
        page.keyboard.press("2")
        want = f"version {int(before_rows['0001']['version']) + 2}"
        page.wait_for_function(f"document.getElementById('message').textContent.includes('{want}')",
                               timeout=10000)

        choose(page, "lab1/0005")
        page.keyboard.press("c")
        page.wait_for_function("document.getElementById('message').textContent.startsWith('Saved')", timeout=10000)

        choose(page, "lab1/0003")
        page.keyboard.press("r")
        page.fill("#ask-text", "object dropped")
        page.press("#ask-text", "Enter")
        page.wait_for_function("document.getElementById('message').textContent.startsWith('Saved')", timeout=10000)
        assert page.errors == []
    finally:
        studio.stop()

    rows = labels(session)
    assert (rows["0001"]["pick_frame"], rows["0001"]["place_frame"], rows["0001"]["status"]) == (
        "30",
        "70",
        "confirmed",
    )
    assert rows["0003"]["status"] == "rejected" and rows["0003"]["reason"] == "object dropped"
    new = log_records(session)[len(before):]
    assert rows["0005"]["status"] == "confirmed"
    # Setting the pick frame at 30 kept the proposed place frame; the place key then set 70.
    assert [(r["take"], r["new"]["status"], r["new"]["pick_frame"], r["new"]["place_frame"], r["by"])
            for r in new] == [
        ("0001", "confirmed", "30", before_rows["0001"]["place_frame"], "ana"),
        ("0001", "confirmed", "30", "70", "ana"),
        ("0005", "confirmed", before_rows["0005"]["pick_frame"], before_rows["0005"]["place_frame"], "ana"),
        ("0003", "rejected", before_rows["0003"]["pick_frame"], before_rows["0003"]["place_frame"], "ana")]
    # Only those changes: every other take's row is as `label auto` left it.
    for tid in ("0002", "0004", "0006", "0007"):
        assert rows[tid] == before_rows[tid]


def test_view_shows_the_goal_colours(session, browser):
    studio = Studio(session)
    try:
        page = open_page(browser, studio.url)
        choose(page, "lab1/0002")
        shot = page.locator("#view3d").screenshot()
    finally:
        studio.stop()
    import cv2
    import numpy as np

    img = cv2.imdecode(np.frombuffer(shot, np.uint8), cv2.IMREAD_COLOR)[:, :, ::-1].astype(int)
    assert img.std() > 5  # not blank

    def near(rgb):
        return int((np.abs(img - np.array(rgb)).sum(axis=2) < 30).sum())
    assert near((255, 0, 200)) > 30, "no pink pick goal in the 3D view"
    assert near((0, 220, 255)) > 30, "no cyan place goal in the 3D view"


def test_second_page_editing_a_stale_label_is_refused(session, browser):
    studio = Studio(session)
    try:
        first, second = open_page(browser, studio.url), open_page(browser, studio.url)
        for page in (first, second):
            choose(page, "lab1/0002")
        first.keyboard.press("c")
        first.wait_for_function("document.getElementById('message').textContent.startsWith('Saved')", timeout=10000)
        second.keyboard.press("r")
        second.fill("#ask-text", "too late")
        second.press("#ask-text", "Enter")
        second.wait_for_function("document.getElementById('message').textContent.startsWith('Not saved')",
                                 timeout=10000)
        assert "changed since" in second.text_content("#message")
    finally:
        studio.stop()
    assert labels(session)["0002"]["status"] == "confirmed"


def test_notes_are_shown_as_text_and_undo_restores(session, browser):
    hostile = '<img src=x onerror="window.__pwned = 1">'
    studio = Studio(session)
    try:
        page = open_page(browser, studio.url)
        choose(page, "lab1/0006")
        page.keyboard.press("n")
        page.fill("#ask-text", hostile)
        page.press("#ask-text", "Enter")
        page.wait_for_function("document.getElementById('message').textContent.startsWith('Saved')", timeout=10000)
        assert hostile in page.text_content("#label-fields")
        assert page.evaluate("document.querySelectorAll('#label-fields img, #takes img').length") == 0
        assert page.evaluate("window.__pwned === undefined")
        assert labels(session)["0006"]["notes"] == hostile
        page.keyboard.press("u")
        page.wait_for_function("document.getElementById('message').textContent === 'Undone.'", timeout=10000)
    finally:
        studio.stop()
    assert labels(session)["0006"]["notes"] == ""
    notes = [r["new"]["notes"] for r in log_records(session) if r["take"] == "0006" and r["action"] == "studio"]
    assert notes == [hostile, ""]


def test_a_take_being_recorded_appears_and_its_view_follows_the_stream(session, browser):
    studio = Studio(session)
    capture = None
    try:
        page = open_page(browser, studio.url)
        capture = subprocess.Popen([sys.executable, "-m", "reach.cli.main", "capture", str(session), "--source",
                                    "sim", "--takes", "1", "--seed", "3", "--yes", "--speed", "1"],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        page.wait_for_selector("#takes tr[data-key='lab1/0008'] td.status-recording", timeout=30000)
        page.click("#takes tr[data-key='lab1/0008']")
        page.wait_for_function("__studio.key === 'lab1/0008' && __studio.firstFrameMs !== null", timeout=15000)
        first = page.evaluate("__studio.frame")
        page.wait_for_function(f"__studio.frame > {first} + 10", timeout=20000)  # it follows the newest frame
        assert capture.wait(timeout=60) == 0, capture.stderr.read()
        page.wait_for_selector("#takes tr[data-key='lab1/0008'] td.status-auto, "
                               "#takes tr[data-key='lab1/0008'] td.status-unlabeled", timeout=15000)
    finally:
        if capture is not None and capture.poll() is None:
            capture.kill()
        studio.stop()


def test_the_token_lives_in_the_tab_not_in_a_cookie_or_the_address_bar(session, browser):
    """Issue 23 item 8: no cookie (every server on localhost would get it), the address bar
    loses the token once it is read, and a reload of the same tab keeps working."""
    studio = Studio(session)
    try:
        page = open_page(browser, studio.url)
        token = studio.info["token"]
        assert "token" not in page.url and page.url.endswith("/")
        assert page.context.cookies() == []
        assert page.evaluate("sessionStorage.getItem('reach-studio-token')") == token
        page.reload()
        page.wait_for_function("window.__studio && window.__studio.ready", timeout=30000)
        assert page.evaluate("__studio.lastError") is None and page.errors == []
        assert len(page.eval_on_selector_all("#takes tbody tr", "rows => rows")) == 7
        # Another tab opened on the bare address has no token: it says how to get in, reads nothing.
        other = browser.new_page(bypass_csp=True)
        other.goto(page.url)
        other.wait_for_function("window.__studio && window.__studio.lastError", timeout=30000)
        assert "token" in other.evaluate("__studio.lastError")
        assert other.eval_on_selector_all("#takes tbody tr", "rows => rows.length") == 0
        other.close()
    finally:
        studio.stop()
