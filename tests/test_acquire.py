"""`sphbench acquire` end to end on the simulated bench: files, kills, resume, signals."""

import json
import os
import random
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from sphbench.analysis.pipeline import analyze_run
from sphbench.commands.acquire import AcquireOptions, run_acquire
from sphbench.sim.twins.bench import BenchParams, SimulatedBench

from support.cli import run_cli
from support.waiting import wait_for_rows

CLI = [sys.executable, "-m", "sphbench.cli"]


def truth_ticks(n, seed=0, current=0.08, vlim=2.0, path=None):
    """The counter values the bench produces for a constant-drive run, recomputed from the
    seed and the run file's own parameters (``path``; at --speed max the bench steps in
    longer chunks): passages latched by the RTC, counted from the reset at t = 0."""
    params = BenchParams()
    if path is not None:
        with h5py.File(path, "r") as f:
            flat = json.loads(f.attrs["sim_params"])
        params = params.with_overrides({k: str(v) for k, v in flat.items()})
    b = SimulatedBench(params, seed)
    b.set_drive(current, vlim, True)
    while len(b.ground_truth()) < n:
        b.advance()
    gt = b.ground_truth()
    return np.floor(b.rtc.phase(gt[:n, 1])).astype(np.int64)


def test_simulated_run_end_to_end(tmp_path):
    out = tmp_path / "run.h5"
    lines = []
    rc = run_acquire(AcquireOptions(sim=True, speed="max", hours=0.25, output=out, quiet=True,
                                    seed=4), echo=lines.append)
    assert rc == 0
    with h5py.File(out, "r") as f:
        assert f.attrs["schema"] == "sphbench.run" and f.attrs["schema_version"] == 1
        assert f.attrs["status"] == "complete"
        ticks = f["counter/ticks"][...]
        assert f["counter"].attrs["frequency_hz"] == 32768
        assert f["drive"].attrs["torque_constant_nm_per_a"] > 0
        settings = json.loads(f["drive"].attrs["keithley_settings"])  # as the source said
        assert settings["voltage_nplc"] == {"value": 1.0, "unit": "PLC"}
        assert settings["source_current"]["value"] == pytest.approx(0.08)
        assert f["counter/ticks"].attrs["units"] == "counter ticks"
        assert f["drive/voltage_v"].attrs["units"] == "V"
        assert f.attrs["safe_state"] == "output off, confirmed"
        assert f["drive/current_a"].shape[0] > 10
        assert f["segments/start_tick"].shape == (1,)
        assert f["segments/end_tick"][0] >= ticks[-1]  # the last counter value seen
        assert "KEITHLEY" in f.attrs["keithley_identity"]
        assert f.attrs["sim_seed"] == 4
        heart = f["counter/heartbeat/ticks"][...]
    assert np.array_equal(ticks, truth_ticks(ticks.size, seed=4, path=out))
    assert ticks[-1] / 32768 >= 0.25 * 3600 - 1
    assert heart.size >= 0.25 * 3600 - 2
    assert any("passages" in line for line in lines)
    a = analyze_run(out, with_stability=False, predict=False)
    assert a.indexed.missed == 0 and a.indexed.rejected == 0


def _start(path, hours=2.0, extra=()):
    return subprocess.Popen(CLI + ["acquire", "--sim", "--speed", "max", "--hours", str(hours),
                                   "-o", str(path), "--quiet", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _lock_died_with(path) -> None:
    """A run killed by -9 leaves its bench's lock file (nothing runs to remove it) but not
    its lock: the kernel dropped the flock, so the bench can be taken at once, and the
    taker removes the file."""
    from sphbench.ground.lock import BenchLock, lock_path

    with h5py.File(path, "r") as f:
        port = str(f.attrs["counter_port"])
    with BenchLock(port):
        pass
    assert not lock_path(port).exists()


@pytest.mark.parametrize("trial", range(3))
def test_kill_9_leaves_a_readable_file_with_every_flushed_event(tmp_path, trial):
    path = tmp_path / "killed.h5"
    p = _start(path, hours=4.0)
    wait_for_rows(path)
    time.sleep(random.Random(trial).uniform(0.0, 0.6))  # a kill at any moment of a flush
    p.send_signal(signal.SIGKILL)
    p.wait()
    _lock_died_with(path)
    with h5py.File(path, "r") as f:
        ticks = f["counter/ticks"][...]
        assert f.attrs["status"] == "running"
    assert ticks.size > 100
    assert np.array_equal(ticks, truth_ticks(ticks.size, path=path))
    if os.path.exists("/usr/bin/h5ls"):
        assert subprocess.run(["h5ls", "-r", str(path)], capture_output=True).returncode == 0
    if os.path.exists("/usr/bin/h5dump"):  # deflated, and read without any plugin
        r = subprocess.run(["h5dump", "-d", "/counter/ticks", "-c", "3", str(path)],
                           capture_output=True, text=True)
        assert r.returncode == 0 and f"(0): {ticks[0]}, {ticks[1]}, {ticks[2]}" in r.stdout


def test_the_numeric_columns_are_deflated_with_their_checksums(tmp_path):
    from sphbench.runfile import RunWriter

    w = RunWriter(tmp_path / "r.h5")
    for k in range(10000):
        w.append("counter", ticks=7547 * k, seq=k % 65536, host_time=1.7e9 + 0.23 * k, session=0)
    w.close("complete", "test")
    with h5py.File(tmp_path / "r.h5", "r") as f:
        ds = f["counter/ticks"]
        assert ds.compression == "gzip" and ds.shuffle and ds.fletcher32
        assert ds.id.get_storage_size() < 0.2 * ds.size * ds.dtype.itemsize


def test_resume_after_kill_marks_the_gap(tmp_path):
    path = tmp_path / "resumed.h5"
    # paced, so the 0.4 h cannot all be recorded before the kill on a loaded machine
    p = _start(path, hours=0.4, extra=("--speed", "100"))
    wait_for_rows(path)
    p.send_signal(signal.SIGKILL)
    p.wait()
    _lock_died_with(path)
    with h5py.File(path, "r") as f:
        before = f["counter/ticks"].shape[0]
    r = subprocess.run(CLI + ["acquire", "--resume", str(path), "--quiet", "--speed", "max"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    with h5py.File(path, "r") as f:
        assert f.attrs["status"] == "complete"
        sessions = f["counter/session"][...]
        kinds = list(f["events/kind"].asstr()[...])
        assert f["counter/ticks"].shape[0] > before
    assert set(sessions) == {0, 1}
    assert "resume" in kinds
    assert "in the whole run" in r.stdout and "(whole run)" in r.stdout
    a = analyze_run(path, with_stability=False, predict=False)
    assert len(a.indexed.pieces) == 2
    # one drive for the whole run: a chronometry run with a gap, not an isochronism sweep
    rc, out, err = run_cli("analyze", path, "--json")
    assert rc == 0, err
    j = json.loads(out)
    assert j["isochronism"] is None and any("one drive current" in n for n in j["notes"])
    rc, out, err = run_cli("analyze", path)
    assert rc == 0 and "period T*" in out, err


def test_a_run_analysed_while_it_is_recorded_then_after(tmp_path):
    """Two processes, no environment variable: the analysis reads the live file as of its
    last flush (in_progress true, passages growing), then the closed one (false)."""
    env = {k: v for k, v in os.environ.items() if k != "HDF5_USE_FILE_LOCKING"}
    path = tmp_path / "live.h5"
    p = subprocess.Popen(CLI + ["acquire", "--sim", "--speed", "20", "--hours", "2", "-o",
                                str(path), "--quiet"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=env)
    try:
        counts = []
        for rows in (50, 120):
            wait_for_rows(path, rows)
            r = subprocess.run(CLI + ["analyze", str(path), "--json"], capture_output=True,
                               text=True, env=env, timeout=120)
            assert r.returncode == 0, r.stderr
            j = json.loads(r.stdout)
            assert j["in_progress"] is True and j["status"] == "running"
            counts.append(j["events"])
        rc, text, err = run_cli("analyze", path)  # this process reads it too
        assert rc == 0 and "still being recorded" in text, err
    finally:
        p.send_signal(signal.SIGINT)
        p.communicate(timeout=60)
    rc, out, err = run_cli("analyze", path, "--json")
    assert rc == 0, err
    j = json.loads(out)
    assert j["in_progress"] is False and j["status"] == "interrupted"
    counts.append(j["events"])
    assert counts == sorted(counts) and counts[0] > 50


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_cleanly(tmp_path, sig):
    path = tmp_path / "stopped.h5"
    p = _start(path, hours=5.0)
    wait_for_rows(path)
    p.send_signal(sig)
    out, err = p.communicate(timeout=30)
    assert p.returncode == 0, err
    assert "Traceback" not in err
    assert "passages" in out
    with h5py.File(path, "r") as f:
        assert f.attrs["status"] == "interrupted"
        assert sig.name in f.attrs["end_reason"]
        assert f["events/kind"].asstr()[-1] == "end"


@pytest.mark.parametrize("args,message", [
    (["acquire", "--hours", "1"], "no instruments"),
    (["acquire", "--sim", "--hours", "-1"], "--hours"),
    (["acquire", "--sim", "--current", "9"], "current"),
    (["acquire", "--sim", "--current", "80mm"], "--current"),
    (["acquire", "--sim", "--vlim", "0"], "voltage limit"),
    (["acquire", "--sim", "--sweep", "60m,80m"], "--dwell"),
    (["acquire", "--sim", "--sweep", "60m", "--dwell", "30"], "ambiguous"),
    (["acquire", "--sim", "--sweep", "60m", "--dwell", "1m", "--settle", "2m"], "shorter"),
    (["acquire", "--sim", "--speed", "fast"], "--speed"),
    (["acquire", "--sim", "--set", "nonsense=1"], "nonsense"),
    (["acquire", "--sim", "--sim-faults", "lightning=1"], "lightning"),
    (["acquire", "--config", "/nonexistent/bench.toml"], "no such config"),
])
def test_bad_acquire_input_is_one_line(args, message):
    rc, out, err = run_cli(*args)
    assert rc == 2
    assert "Traceback" not in err
    lines = [x for x in err.strip().splitlines() if x]
    assert len(lines) == 1 and message in lines[0]


def test_bad_config_and_unreachable_instruments(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[drive]\ncurrent_a = 'lots'\n")
    rc, _, err = run_cli("acquire", "--config", str(bad))
    assert rc == 2 and "current_a" in err and "Traceback" not in err
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("[drive]\nvoltage = 3\n")
    rc, _, err = run_cli("acquire", "--config", str(unknown))
    assert rc == 2 and "voltage" in err
    cfg = tmp_path / "bench.toml"
    cfg.write_text('[instruments]\nkeithley = "TCPIP0::127.0.0.1::9::SOCKET"\n'
                   'counter = "/dev/nonexistent-tty"\n')
    rc, _, err = run_cli("acquire", "--config", str(cfg), "--hours", "1")
    assert rc == 4 and "127.0.0.1" in err and "Traceback" not in err  # an instrument failure
    assert len(err.strip().splitlines()) == 1


def test_a_counter_frequency_other_than_the_configs_stops_the_run_at_once(tmp_path):
    cfg = tmp_path / "bench.toml"
    cfg.write_text("[counter]\ncounter_hz = 32000.0\n")
    for extra in ((), ("--dry-run",)):
        out = tmp_path / f"run{len(extra)}.h5"
        rc, _, err = run_cli("acquire", "--sim", "--config", cfg, "--hours", "0.01", "-o", out,
                             *extra)
        lines = err.strip().splitlines()
        assert rc == 2 and len(lines) == 1 and "32768 Hz" in lines[0] and "32000 Hz" in lines[0]
        assert not out.exists()


def test_a_counter_refused_at_the_start_never_switches_the_motor_on(tmp_path, monkeypatch):
    """The counter is opened and checked before the drive: a board counting in the wrong Hz
    (or of the wrong protocol, or refusing CONFIG) stops the run with the output never on."""
    from sphbench.instruments.keithley2460 import Keithley2460

    switched = []
    original = Keithley2460.output

    def output(self, on):
        switched.append(on)
        return original(self, on)

    monkeypatch.setattr(Keithley2460, "output", output)
    cfg = tmp_path / "bench.toml"
    cfg.write_text("[counter]\ncounter_hz = 32000.0\n")
    rc, _, err = run_cli("acquire", "--sim", "--config", cfg, "--hours", "0.01", "-o",
                         tmp_path / "run.h5")
    assert rc == 2 and "32000 Hz" in err
    assert True not in switched


def test_dry_run_changes_nothing():
    rc, out, err = run_cli("acquire", "--sim", "--dry-run", "--hours", "1")
    assert rc == 0, err
    assert "MODEL 2460" in out or "2460" in out
    assert "protocol v3" in out and "would run" in out


def test_the_live_panel_shows_the_run_on_a_terminal(tmp_path, monkeypatch):
    """On a terminal the panel is drawn (not the plain lines), from the engine's own counts."""
    from sphbench.acquisition.display import LiveDisplay

    shown = []
    original = LiveDisplay.update

    def update(self, engine):
        drawn = []
        live_update = self.live.update
        self.live.update = lambda table, **kw: (drawn.append(table), live_update(table, **kw))
        original(self, engine)
        self.live.update = live_update
        cells = [str(c) for col in drawn[-1].columns for c in col._cells]
        shown.append((engine.stats.passages, cells))

    monkeypatch.setattr(LiveDisplay, "update", update)
    monkeypatch.setattr("sphbench.commands.acquire.on_a_terminal", lambda: True)
    out = tmp_path / "live.h5"
    lines = []
    # 1.8 s of the run on the wall clock: the panel (redrawn once a second) twice at least
    assert run_acquire(AcquireOptions(sim=True, speed="6", hours=0.003, output=out),
                       echo=lines.append) == 0
    assert shown, "the panel was never drawn"
    passages, cells = shown[-1]
    assert passages > 0 and "passages" in cells and any(c.startswith(str(passages)) for c in cells)
    assert any(line.startswith("ended          complete") for line in lines)


def test_the_example_config_is_valid():
    from pathlib import Path

    from sphbench.ground.config import load_config

    cfg = load_config(Path(__file__).parent.parent / "bench.example.toml")
    assert cfg.current_a == 0.08 and cfg.exit_state == "off" and cfg.description["operator"]


def test_a_sweep_runs_as_asked_its_brackets_printed_and_switchable():
    """--sweep 60m,100m runs 80, 60, 100, 80 mA (the nominal brackets, said), or with
    --no-brackets 60 and 100 mA alone; the plan is a table, in the dry run and the log."""
    from sphbench.ground.plan import plan_table, sweep_plan

    assert [s.current_a for s in sweep_plan(0.08, [0.06, 0.1], 60.0, 0.0)] == [0.08, 0.06, 0.1, 0.08]
    assert [s.current_a for s in sweep_plan(0.08, [0.06, 0.1], 60.0, 0.0, brackets=False)] == [0.06, 0.1]
    rc, out, err = run_cli("acquire", "--sim", "--dry-run", "--sweep", "60m,100m", "--dwell", "30m")
    assert rc == 0, err
    assert [ln.split()[1] for ln in out.splitlines() if ln.strip()[:1].isdigit()] == ["80", "60", "100", "80"]
    rc, out, err = run_cli("acquire", "--sim", "--dry-run", "--sweep", "60m,100m", "--dwell", "30m",
                           "--no-brackets")
    assert rc == 0, err
    assert [ln.split()[1] for ln in out.splitlines() if ln.strip()[:1].isdigit()] == ["60", "100"]
    table = plan_table(sweep_plan(0.08, [0.06], 1800.0, 300.0))
    assert table[0].split() == ["step", "current", "dwell", "settle"]
    assert table[1].split() == ["1", "80", "mA", "1800", "s", "300", "s"]
