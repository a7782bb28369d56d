"""Studio figures, measured in a real browser (Debian's Chromium through playwright) against a
real `reach studio` server process:

- studio_open_ms: from choosing a 300-frame take in the list to its first frame drawn in the
  3D view (the page's own performance.now() stamps), median over alternating openings;
- studio_late_fraction: in 30 fps playback of that take, the share of its frames shown later
  than one frame period after their time, or never shown (requestAnimationFrame timestamps);
- studio_server_mb: the server's resident memory with a 600-take session open, after the
  page's take list (with every take's quality) has been served.

Needs /usr/bin/chromium and the playwright package; `reach bench --only studio` runs it, the
default `reach bench` does not.
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

from reach.bench.build import make_sim_session
from reach.bench.ntu import synthetic_ntu_recording
from reach.capture.importer import import_files
from reach.capture.ntu import format_ntu_skeleton
from reach.capture.session import Session

CHROMIUM = os.environ.get("REACH_CHROMIUM", "/usr/bin/chromium")
BROWSER_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def _rss_mb(pid: int) -> tuple[float, float]:
    """(current, peak) resident memory of a process in MB, from /proc."""
    fields = {}
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            key, _, value = line.partition(":")
            fields[key] = value.strip()
    kb = lambda key: float(fields.get(key, "0 kB").split()[0])  # noqa: E731
    return kb("VmRSS") / 1024, kb("VmHWM") / 1024


def make_session(root: Path, n_takes: int = 600, long_frames: int = 300, seed: int = 0) -> str:
    """A session of n_takes simulated takes plus one imported take of `long_frames` frames;
    returns that take's studio key."""
    import numpy as np


    make_sim_session(root, n_takes - 1, seed=seed)
    rec, extra = synthetic_ntu_recording(np.random.default_rng(seed), long_frames, 1)
    path = root.parent / "S001C001P001R001A001.skeleton"
    path.write_bytes(format_ntu_skeleton(rec, **extra))
    done = import_files(Session.open(root), [path], "ntu")
    return f"{Path(root).resolve().name}/{done[0]['take']}"


def bench_studio(workdir, n_takes: int = 600, openings: int = 10) -> dict:
    from playwright.sync_api import sync_playwright

    if not Path(CHROMIUM).exists():
        raise RuntimeError(f"no Chromium at {CHROMIUM}: apt-get install chromium")
    root = Path(workdir) / "studio-session"
    if root.exists():
        shutil.rmtree(root)
    long_key = make_session(root, n_takes)
    proc = subprocess.Popen([sys.executable, "-m", "reach.cli.main", "studio", str(root), "--no-browser", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        info = json.loads(proc.stdout.readline())
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=BROWSER_ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 850}, bypass_csp=True)
            started = time.perf_counter()
            page.goto(info["url"])
            page.wait_for_function("window.__studio && window.__studio.ready", timeout=600_000)
            list_s = time.perf_counter() - started
            rss_mb, peak_mb = _rss_mb(proc.pid)
            other = page.evaluate("[...document.querySelectorAll('#takes tbody tr')].map(r => r.dataset.key)"
                                  f".find(k => k !== {json.dumps(long_key)})")
            times = []
            for _i in range(openings):
                for key in (other, long_key):
                    page.click(f"#takes tr[data-key='{key}']")
                    page.wait_for_function(f"__studio.key === {json.dumps(key)} && __studio.firstFrameMs !== null")
                    if key == long_key:
                        times.append(page.evaluate("__studio.firstFrameMs"))
            frames = page.evaluate("__studio.drawnFrames")
            page.keyboard.press(" ")
            page.wait_for_function("__studio.playing === false && __studio.playback !== null", timeout=120_000)
            playback = page.evaluate("({shown: __studio.playback.shown, late: __studio.playback.late, "
                                     "skipped: __studio.playback.skipped, ticks: __studio.playback.ticks.length})")
            browser.close()
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
    total = playback["shown"] + playback["skipped"]
    return {
        "studio_open_ms": round(statistics.median(times), 1),
        "studio_late_fraction": round((playback["late"] + playback["skipped"]) / max(total, 1), 4),
        "studio_server_mb": round(rss_mb, 1),
        "studio_server_peak_mb": round(peak_mb, 1),
        "studio_open_ms_max": round(max(times), 1),
        "studio_playback_frames": total,
        "studio_playback_late": playback["late"],
        "studio_playback_skipped": playback["skipped"],
        "studio_first_list_s": round(list_s, 2),
        "studio_takes": n_takes,
        "studio_frames_drawn_while_opening": frames,
    }
