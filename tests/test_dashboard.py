"""The live dashboard: its data API on a finished and on a growing run, and the page as a
real browser shows it (headless Chromium from Debian's packages)."""

import json
import os
import re
import shutil
import socket
import subprocess
import sys
import time
import urllib.error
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
    assert live["stability"] is None  # the page draws the analysis' own, from /api/summary
    assert sum(live["histogram"]["count"]) > 15000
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
    shot = tmp_path / "dashboard.png"  # the page and its picture from one browser
    dom = subprocess.run(args + ["--dump-dom", f"--screenshot={shot}", url + "/"],
                         capture_output=True, text=True, timeout=300).stdout
    assert 'data-ready="1"' in dom
    for plot in ("rate", "error", "stability", "histogram", "drive"):
        m = re.search(rf'id="{plot}"[^>]*data-points="(\d+)"', dom)
        assert m and int(m.group(1)) >= 2, plot
    assert dom.count("main-svg") >= 5  # plotly drew them
    import matplotlib.image

    img = matplotlib.image.imread(shot)
    assert img.shape[0] > 1000 and np.std(img) > 0.05  # not a blank canvas


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (apt-get install chromium)")
def test_the_page_draws_the_time_base_of_a_run_with_a_pps(tmp_path):
    run = tmp_path / "gps.h5"
    shutil.copy(ROOT / "data_samples" / "gps-1h.h5", run)
    port = free_port()
    d = Dashboard(run, port=port).start()
    try:
        summary = json.loads(get(f"http://127.0.0.1:{port}/api/summary"))
        assert summary["timebase"]["source"] == "gps-pps"
        args = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--window-size=1400,1600",
                "--virtual-time-budget=6000"]
        dom = subprocess.run(args + ["--dump-dom", f"http://127.0.0.1:{port}/"],
                             capture_output=True, text=True, timeout=300).stdout
    finally:
        d.stop()
    m = re.search(r'id="timebase"[^>]*data-points="(\d+)"', dom)
    assert m and int(m.group(1)) >= 5  # the offset of every knot interval
    assert "against the GPS PPS" in dom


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
    shot = tmp_path / "report.png"  # the page and its picture from one browser
    dom = subprocess.run(args + ["--dump-dom", f"--screenshot={shot}", report.as_uri()],
                         capture_output=True, text=True, timeout=300).stdout
    assert dom.count('src="data:image/png;base64,') >= 5
    import matplotlib.image

    assert np.std(matplotlib.image.imread(shot)) > 0.05


def _status(url, headers=None):
    req = urllib.request.Request(url, headers=headers or {})
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read()


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (apt-get install chromium)")
def test_a_hostile_file_name_runs_no_script_in_a_real_browser(tmp_path):
    import h5py

    run = tmp_path / "<img src=x onerror=document.title='pwned'>.h5"
    shutil.copy(ROOT / "data_samples" / "chronometry-1h.h5", run)
    with h5py.File(run, "a") as f:  # and a status that is markup (a crafted file)
        f.attrs["status"] = "<img src=y onerror=document.title='owned'>"
    port = free_port()
    d = Dashboard(run, port=port).start()
    try:
        get(f"http://127.0.0.1:{port}/api/live")
        args = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--virtual-time-budget=4000",
                "--dump-dom", f"http://127.0.0.1:{port}/"]
        dom = subprocess.run(args, capture_output=True, text=True, timeout=300).stdout
    finally:
        d.stop()
    title = dom.split("<title>")[1].split("</title>")[0]
    assert title.startswith("sphbench watch:") and title not in ("pwned", "owned")  # no onerror ran
    assert "<img src=x" not in dom and "&lt;img src=x" in dom
    assert "<img src=y" not in dom and "&lt;img src=y" in dom  # the status is text
    assert 'data-ready="1"' in dom  # the page itself works


def test_a_foreign_host_header_is_refused_on_loopback(served):
    url, _ = served
    assert _status(url + "/api/live")[0] == 200
    code, body = _status(url + "/api/live", {"Host": "attacker.example:8050"})
    assert code == 421 and b"attacker.example" in body  # DNS rebinding reads nothing
    # an address is matched as an address, never as a prefix of a name
    for host in ("127.0.0.1.attacker.example", "127.evil.example:8050", "localhost.evil"):
        assert _status(url + "/api/live", {"Host": host})[0] == 421, host
    for host in ("127.0.0.2:8050", "localhost", "[::1]:8050"):
        assert _status(url + "/api/live", {"Host": host})[0] == 200, host


def test_beyond_loopback_a_token_is_needed(tmp_path):
    run = tmp_path / "run.h5"
    shutil.copy(ROOT / "data_samples" / "chronometry-1h.h5", run)
    port = free_port()
    d = Dashboard(run, host="0.0.0.0", port=port).start()
    try:
        assert "?token=" in d.url
        base = f"http://127.0.0.1:{port}"
        get(f"{base}/api/live?token={d.token}")
        assert _status(f"{base}/api/live")[0] == 403
        assert _status(f"{base}/api/live?token=wrong")[0] == 403
        assert _status(f"{base}/api/live?token={d.token}")[0] == 200
        assert _status(f"{base}/api/summary", {"Cookie": f"sphbench_token={d.token}"})[0] == 200
        # a token or cookie of any characters is a wrong token, never a 500
        for bad in ("?token=%C3%A9", "?token=%FF%FE", "?token=%00"):
            code, body = _status(f"{base}/api/live{bad}")
            assert code == 403 and b"Traceback" not in body, bad
        code, _ = _status(f"{base}/api/live", {"Cookie": "sphbench_token=\u00e9t\u00e9"})
        assert code == 403
    finally:
        d.stop()


def test_one_summary_per_state_of_the_file_shared_by_every_client(served, monkeypatch):
    import sphbench.analysis.pipeline

    url, run = served
    calls = []
    real = sphbench.analysis.pipeline.analyze_run
    monkeypatch.setattr(sphbench.analysis.pipeline, "analyze_run", lambda *a, **k: calls.append(1) or real(*a, **k))
    bodies = {_status(url + "/api/summary")[1] for _ in range(5)}
    assert len(calls) == 1 and len(bodies) == 1
    os.utime(run)  # the file changed (as a flush does) within SUMMARY_EVERY_S: not yet
    _status(url + "/api/summary")
    assert len(calls) == 1
    import sphbench.dashboard.server

    monkeypatch.setattr(sphbench.dashboard.server, "SUMMARY_EVERY_S", 0.0)
    os.utime(run)  # changed again, the interval past: analysed again, once
    _status(url + "/api/summary")
    _status(url + "/api/summary")
    assert len(calls) == 2


def test_a_vanished_or_replaced_file_is_said_so(served, tmp_path):
    url, run = served
    first = json.loads(get(url + "/api/live"))
    other = tmp_path / "other.h5"
    shutil.copy(ROOT / "data_samples" / "sweep.h5", other)
    os.replace(other, run)  # another run under the same name
    second = json.loads(get(url + "/api/live"))
    assert second["status"]["passages"] != first["status"]["passages"]
    assert json.loads(_status(url + "/api/summary")[1])["events"] == second["status"]["passages"]
    os.unlink(run)
    code, body = _status(url + "/api/live")
    assert code == 404 and b"gone" in body and b"Traceback" not in body
    assert _status(url + "/")[0] == 404


def test_the_button_confirms_a_turn_from_loopback_only(tmp_path):
    from sphbench.acquisition.operators import TerminalOperator

    run = tmp_path / "run.h5"
    shutil.copy(ROOT / "data_samples" / "chronometry-1h.h5", run)
    r, w = os.pipe()  # a terminal nobody types at
    op = TerminalOperator(stream=os.fdopen(r), echo=lambda *_: None, button=True)
    port = free_port()
    d = Dashboard(run, port=port, operator=op).start()
    try:
        base = f"http://127.0.0.1:{port}"
        url = base + "/api/operator"
        token = re.search(r'name="sphbench-confirm" content="([^"]+)"', get(base + "/").decode())[1]
        mine = {"X-Sphbench-Confirm": token, "Origin": base}

        def post(headers):
            return _status_post(url + "/confirm", headers)

        assert json.loads(get(url)) == {"awaiting": None}
        assert post(mine)[0] == 409  # no turn awaited
        op.request("i-down", "turn it")
        assert json.loads(get(url)) == {"awaiting": "i-down"}
        # another site's page: a simple cross-origin POST, a forged Origin, a name that
        # starts like loopback, no token, a wrong one: none confirms
        refused = [{}, {"Origin": "http://evil.example"},
                   {"X-Sphbench-Confirm": token, "Origin": "http://evil.example"},
                   {"X-Sphbench-Confirm": token, "Sec-Fetch-Site": "cross-site"},
                   {"X-Sphbench-Confirm": "wrong", "Origin": base},
                   {"X-Sphbench-Confirm": "\u00e9", "Origin": base}]
        for headers in refused:
            code, body = post(headers)
            assert code == 403 and b"Traceback" not in body, headers
        assert post({**mine, "Host": "127.0.0.1.attacker.example"})[0] == 421
        assert json.loads(get(url)) == {"awaiting": "i-down"} and not op.confirmed()
        code, body = post(mine)
        assert code == 200 and json.loads(body) == {"confirmed": "i-down"}
        assert op.confirmed() and json.loads(get(url)) == {"awaiting": None}
    finally:
        d.stop()
        os.close(w)


def _status_post(url, headers):
    req = urllib.request.Request(url, method="POST", data=b"")
    for k, v in headers.items():
        req.add_header(k, v)
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read()


def test_a_damaged_file_is_one_line_never_a_500(tmp_path):
    import h5py

    run = tmp_path / "run.h5"
    shutil.copy(ROOT / "data_samples" / "chronometry-1h.h5", run)
    with h5py.File(run, "a") as f:
        f.attrs["elapsed_s"] = "soon"
        kind = f["events/kind"][...]
        ticks = f["events/ticks"][...].astype(float)
        ticks[0] = np.nan
        del f["events/ticks"]
        f["events/ticks"] = ticks
        assert kind.size
    port = free_port()
    d = Dashboard(run, port=port).start()
    try:
        code, body = _status(f"http://127.0.0.1:{port}/api/live")
        assert code in (200, 409) and b"Traceback" not in body
        if code == 200:
            live = json.loads(body)
            assert live["status"]["counter_time_s"] == 0.0
            assert live["events"][0][0] is None or all(e[0] is not None for e in live["events"])
        else:
            assert "run.h5" in json.loads(body)["error"]
    finally:
        d.stop()


@pytest.fixture(scope="module")
def pps_sweep(tmp_path_factory):
    """A short simulated sweep with a GPS PPS (the RTC 1.5 ppm off), made once."""
    from support.cli import run_cli
    from support.shared import made_once

    def make(path):
        rc, _, err = run_cli("acquire", "--sim", "--speed", "max", "--sweep", "70m,90m",
                             "--dwell", "6m", "--settle", "1m", "--set", "pps.enabled=1",
                             "--set", "rtc.offset_ppm=1.5", "-o", path.with_suffix(".h5"),
                             "--quiet")
        assert rc == 0, err
        path.with_suffix(".h5").rename(path)

    return made_once(tmp_path_factory, "pps-sweep.h5", make)


def test_one_period_on_every_view_of_a_sweep_with_a_pps(pps_sweep, tmp_path):
    """The dashboard's T*, /api/summary's and analyze --json's are one number, in the PPS's
    seconds, the time base named; the counter-second figure is kept beside, 1.5 ppm off."""
    from support.cli import run_cli

    run = tmp_path / "sweep.h5"
    shutil.copy(pps_sweep, run)
    rc, out, err = run_cli("analyze", run, "--json")
    assert rc == 0, err
    analysed = json.loads(out)
    port = free_port()
    d = Dashboard(run, port=port).start()
    try:
        base = f"http://127.0.0.1:{port}"
        first = json.loads(get(base + "/api/live"))["status"]
        assert first["period_timebase"] == "counter"  # before any analysis, and said so
        summary = json.loads(get(base + "/api/summary"))
        status = json.loads(get(base + "/api/live"))["status"]
    finally:
        d.stop()
    assert status["period_s"] == summary["period_s"] == analysed["period_s"]
    assert status["period_timebase"] == summary["timebase"]["source"] == "gps-pps"
    assert 1e6 * (status["period_counter_s"] / status["period_s"] - 1) == pytest.approx(1.5, abs=0.2)
