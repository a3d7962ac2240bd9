"""The live dashboard: its data API on a finished and on a growing run, and the page as a
real browser shows it (headless Chromium from Debian's packages)."""

import json
import re
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from sphbench.dashboard.live import LiveRun
from sphbench.dashboard.server import Dashboard

from support.synthetic import passages, write_run

ROOT = Path(__file__).resolve().parent.parent
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def get(url: str, timeout: float = 60.0):
    """The reply to ``url`` once the server answers (the protocol, not a sleep, says when)."""
    t0 = time.monotonic()
    while True:
        try:
            with urllib.request.urlopen(url, timeout=10) as r:
                return r.read()
        except OSError:
            if time.monotonic() - t0 > timeout:
                raise
            time.sleep(0.05)


@pytest.fixture
def served(tmp_path):
    run = tmp_path / "run.h5"
    shutil.copy(ROOT / "data_samples" / "chronometry-1h.h5", run)
    port = free_port()
    d = Dashboard(run, port=port).start()
    get(f"http://127.0.0.1:{port}/api/live")
    yield f"http://127.0.0.1:{port}", run
    d.stop()


def test_the_api_serves_the_series_and_the_summary(served):
    url, run = served
    live = json.loads(get(url + "/api/live"))
    assert live["status"]["passages"] == 15697 and live["status"]["in_progress"] is False
    assert len(live["error"]["t"]) > 200 and len(live["rate"]["t"]) > 200
    assert live["stability"]["adev"][0] > 0 and sum(live["histogram"]["count"]) > 15000
    assert "KEITHLEY" in live["metadata"]["keithley_identity"]
    summary = json.loads(get(url + "/api/summary"))
    assert summary["events"] == 15697 and summary["in_progress"] is False
    # the dashboard's period is the analysis' T* (same passages, same fit)
    assert live["status"]["period_s"] == pytest.approx(summary["period_s"], rel=1e-9)
    assert get(url + "/plotly.min.js")[:200].find(b"plotly") >= 0  # served, not fetched


def test_a_refresh_reads_only_what_was_appended(tmp_path):
    from sphbench.runfile import RunWriter

    tk = passages(20000)
    w = RunWriter(tmp_path / "grow.h5")
    for j, t in enumerate(tk[:10000]):
        w.append("counter", ticks=int(t), seq=j, host_time=0.0, session=0)
    w.flush()
    live = LiveRun(tmp_path / "grow.h5")
    live.refresh()
    assert live.passages == 10000 and live.tail.offsets["counter"] == 10000
    for j, t in enumerate(tk[10000:], 10000):
        w.append("counter", ticks=int(t), seq=j % 65536, host_time=0.0, session=0)
    w.flush()
    assert live.tail.poll().new["counter"]["ticks"].size == 10000  # only the new rows
    live.tail.offsets["counter"] = 10000
    live.refresh()
    w.close("complete", "test")
    assert live.passages == 20000 and live.missed == 0
    whole = write_run(tmp_path / "whole.h5", tk)
    fresh = LiveRun(whole)
    fresh.refresh()
    assert live.period() == pytest.approx(fresh.period(), rel=1e-12)


def test_acquire_watch_serves_a_run_while_it_is_recorded(tmp_path):
    port = free_port()
    out = tmp_path / "watched.h5"
    p = subprocess.Popen([sys.executable, "-m", "sphbench", "acquire", "--sim", "--speed", "20",
                          "--hours", "1", "-o", str(out), "--quiet", "--watch", str(port)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        seen = []
        for _ in range(2):
            t0 = time.monotonic()
            while True:
                live = json.loads(get(f"http://127.0.0.1:{port}/api/live"))
                if live["status"]["passages"] > (seen[-1] if seen else 20):
                    break
                assert time.monotonic() - t0 < 60, "no passages reached the dashboard"
                time.sleep(0.2)
            assert live["status"]["in_progress"] is True
            seen.append(live["status"]["passages"])
        assert seen[1] > seen[0]
    finally:
        p.terminate()
        p.communicate(timeout=60)


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (apt-get install chromium)")
def test_the_page_in_a_real_browser_holds_data(served, tmp_path):
    url, _ = served
    args = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--window-size=1400,1300",
            "--virtual-time-budget=6000"]
    dom = subprocess.run(args + ["--dump-dom", url + "/"], capture_output=True, text=True,
                         timeout=120).stdout
    assert 'data-ready="1"' in dom
    for plot in ("rate", "error", "stability", "histogram", "drive"):
        m = re.search(rf'id="{plot}"[^>]*data-points="(\d+)"', dom)
        assert m and int(m.group(1)) >= 2, plot
    assert dom.count("main-svg") >= 5  # plotly drew them
    shot = tmp_path / "dashboard.png"
    subprocess.run(args + [f"--screenshot={shot}", url + "/"], capture_output=True, timeout=120)
    import matplotlib.image

    img = matplotlib.image.imread(shot)
    assert img.shape[0] > 1000 and np.std(img) > 0.05  # not a blank canvas


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (apt-get install chromium)")
def test_the_report_is_one_self_contained_page_a_browser_renders(tmp_path):
    from support.cli import run_cli

    report = tmp_path / "sweep.html"
    rc, _, err = run_cli("analyze", ROOT / "data_samples" / "sweep.h5", "--report", report)
    assert rc == 0, err
    page = report.read_text()
    assert "http://" not in page and "https://" not in page  # nothing to fetch
    for section in ("Run", "Results", "Isochronism", "Stability", "Plots"):
        assert f"<h2>{section}</h2>" in page
    for fact in ("KEITHLEY INSTRUMENTS", "counter firmware", "simulator seed", "sphbench 0."):
        assert fact in page
    args = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--window-size=1200,1800"]
    dom = subprocess.run(args + ["--dump-dom", report.as_uri()], capture_output=True,
                         text=True, timeout=120).stdout
    assert dom.count('src="data:image/png;base64,') >= 5
    shot = tmp_path / "report.png"
    subprocess.run(args + [f"--screenshot={shot}", report.as_uri()], capture_output=True,
                   timeout=120)
    import matplotlib.image

    assert np.std(matplotlib.image.imread(shot)) > 0.05
