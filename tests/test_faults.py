"""The fault matrix: each fault injected into a short simulated run at --speed max.

For every fault: acquisition keeps going, the fault is in the event log with its tick and
host time, nothing that arrived intact is lost or duplicated (the file is compared with
the twin's record of what it sent), and the analysis accounts for the fault and still
finds T* within its uncertainty of the fault-free run.
"""

import resource
import signal
import subprocess
import sys

import h5py
import numpy as np
import pytest

from sphbench.analysis.pipeline import analyze_run
from sphbench.commands.acquire import AcquireOptions, run_acquire
from sphbench.commands.simfaults import parse_fault_spec
from sphbench.outputs.results import to_json
from sphbench.sim.model.thermal import ThermalParams
from sphbench.sim.twins.bench import BenchParams
from sphbench.sim.twins.rtc import RtcParams
from sphbench.sim.twins.session import SimSession

from support.shared import made_once
from support.waiting import wait_for_rows

HOURS = 0.12  # 432 simulated seconds: every fault below falls inside
# simulated seconds a step of the bench: no drive changes here to place, and the host reads
# a step's lines in one go (0.5 s steps, in lockstep with the host, cost 864 round trips)
CHUNK = 4.0
SEED = 11


def acquire(tmp_path, name, spec="", vlim=None, current=None, config=None, expect=0):
    faults = parse_fault_spec(spec) if spec else None
    # no RTC compensation steps and a lab at constant temperature: the residuals are then
    # white (quantisation), which is what the standard error of T* assumes; the wander is
    # not what these tests are about
    params = BenchParams(boot_delay=0.05, rtc=RtcParams(step_ppm=0.0),
                         thermal=ThermalParams(amplitude_k=0.0), chunk=CHUNK)
    session = SimSession(params, seed=SEED, speed=None, faults=faults)
    session.start()
    out = tmp_path / f"{name}.h5"
    try:
        rc = run_acquire(AcquireOptions(sim=True, speed="max", hours=HOURS, output=out,
                                        quiet=True, vlim=vlim, current=current, config=config),
                         echo=lambda *_: None, session=session)
    finally:
        session.stop()
    assert rc == expect
    return out, session


@pytest.fixture(scope="session")
def clean(tmp_path_factory):
    def make(path):
        out, _ = acquire(tmp_path_factory.mktemp("clean"), "clean")
        out.rename(path)

    return analyze_run(made_once(tmp_path_factory, "faults-clean.h5", make),
                       with_stability=False, predict=False)


def file_passages(path):
    with h5py.File(path, "r") as f:
        return list(zip(f["counter/session"][...].tolist(), f["counter/ticks"][...].tolist()))


def event_kinds(path):
    with h5py.File(path, "r") as f:
        kinds = list(f["events/kind"].asstr()[...])
        host = f["events/host_time"][...]
    assert np.all(host > 1e9)  # every event carries its host time
    return kinds


def is_subsequence(small, big):
    it = iter(big)
    return all(any(x == y for y in it) for x in small)


CASES = [
    # name, spec, expected event kinds, exact (no loss at all), analysis check
    ("garbled", "garble=0.01", {"corrupt", "missing"}, True, None),
    ("truncated", "truncate=0.01", {"corrupt", "missing"}, True, None),
    ("bad-checksum", "badcrc=0.01", {"corrupt", "missing"}, True, None),
    ("dropped", "drop=0.01", {"missing"}, True, None),
    ("noise-burst", "noise@100;300", {"corrupt"}, True, None),
    ("uno-reset", "reset@200", {"reset"}, True, "pieces"),
    ("unplugged", "unplug@150", {"link-lost", "link-reconnected", "reset"}, False, "pieces"),
    ("missed-pulse", "miss=0.01", set(), True, "missed"),
    ("double-trigger", "double=0.01", set(), True, "rejected"),
    ("stalled", "block@200", {"stall", "restart"}, True, "gap"),
    ("keithley-timeout", "keithley-timeout@150", {"source-error"}, True, None),
    ("keithley-drop", "keithley-drop@150", {"source-error", "source-reconnect"}, True, None),
    ("keithley-error", "keithley-error@150", {"source-error"}, True, None),
    ("keithley-babble", "keithley-babble@150", {"source-error"}, True, None),
    ("keithley-garble", "keithley-garble@150", {"source-error"}, True, None),
    ("pps-lost", "pps-lost@100", {"pps-lost"}, True, "pps-end"),
    ("pps-jump", "pps-jump@200", {"pps-glitch"}, True, "pps-glitch"),
]


@pytest.mark.parametrize("name,spec,kinds,exact,check", CASES, ids=[c[0] for c in CASES])
def test_fault(tmp_path, clean, name, spec, kinds, exact, check):
    out, session = acquire(tmp_path, name, spec)
    got = file_passages(out)
    sent = [(r - 1, tick) for r, tick, _ in session.counter.sent_passages]
    assert len(set(got)) == len(got), "duplicated passages"
    if exact:
        # everything sent up to the last passage the run kept (the twin runs ahead of the
        # host at --speed max; what it sent after the run's end was never read)
        assert got == sent[: len(got)]
    else:
        assert is_subsequence(got, sent)
    log = set(event_kinds(out))
    assert kinds <= log, f"missing events {kinds - log}"
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "complete"
    a = analyze_run(out, with_stability=False, predict=False)
    j = to_json(a)
    last = got[-1][1]

    def injected(kind):  # injections inside the span the run kept
        return sum(1 for t in session.counter.injected_ticks.get(kind, []) if t <= last)

    if check == "pieces":
        assert j["pieces"] == 2 and j["resets"] == 1
    elif check == "missed":
        assert j["missed"] == injected("miss") > 0
    elif check == "rejected":
        assert j["rejected"] == injected("double") > 0
    elif check == "gap":
        assert j["long_gaps"] == 1 and j["pieces"] == 2
    elif check == "pps-end":  # the outage lasts past the run's end: the RTC carries on
        assert any("extrapolated" in n for n in j["notes"])
    elif check == "pps-glitch":
        assert j["timebase"]["glitches"] == 1
    if check == "pps-end":
        # the last 330 s in the RTC's seconds extrapolated from 80 s of edges: the time
        # base's own uncertainty, not the white residuals', holds the difference
        ref = clean.chrono
        diff = abs(a.chrono.period - ref.period)
        assert diff <= 4 * np.hypot(a.period_u.stderr, clean.period_u.stderr)
        assert a.period_u.parts["reference"] > 10 * clean.period_u.parts["reference"]
    elif check != "gap":  # a stall slips the phase and restarts from rest: another orbit
        ref = clean.chrono
        diff = abs(a.chrono.period - ref.period)
        assert diff <= 4 * np.hypot(a.chrono.period_stderr, ref.period_stderr)


def test_compliance_is_logged_and_flagged(tmp_path):
    out, _ = acquire(tmp_path, "compliance", vlim=0.1)
    assert "compliance" in event_kinds(out)
    a = analyze_run(out, with_stability=False, predict=False)
    assert any("compliance" in n for n in a.notes)


def test_drive_too_low_stalls_and_is_logged(tmp_path):
    out, _ = acquire(tmp_path, "low", current="1m")
    assert "stall" in event_kinds(out)


def test_counter_gone_for_good_stops_the_run_cleanly(tmp_path):
    from sphbench.instruments.errors import InstrumentError

    cfg = tmp_path / "bench.toml"
    cfg.write_text("[counter]\ngive_up_s = 2.0\n")
    with pytest.raises(InstrumentError, match="nothing received"):  # an instrument failure, not a config one
        acquire(tmp_path, "gone", spec="vanish@100", config=cfg)
    with h5py.File(tmp_path / "gone.h5", "r") as f:
        assert f.attrs["status"] == "failed"
        assert f["counter/ticks"].shape[0] > 0  # what was read before the cable went
        assert "link-lost" in list(f["events/kind"].asstr()[...])


def _acquire_until_full(out, preexec=None):
    r = subprocess.run([sys.executable, "-m", "sphbench.cli", "acquire", "--sim", "--speed", "max",
                        "--hours", "24", "-o", str(out), "--quiet"], capture_output=True,
                       text=True, timeout=180, preexec_fn=preexec)
    assert r.returncode == 3, r.stderr  # a data error
    assert "Traceback" not in r.stderr
    assert "write failed" in r.stderr.strip().splitlines()[-1]
    with h5py.File(out, "r") as f:
        assert f["counter/ticks"].shape[0] > 0  # what was read before the cable went0
        assert f.attrs["status"] == "failed"


def test_disk_full_is_a_clear_error_and_keeps_what_was_flushed(tmp_path):
    mnt = tmp_path / "small"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)],
                      capture_output=True).returncode:
        pytest.skip("cannot mount a small tmpfs here (needs root)")
    try:
        _acquire_until_full(mnt / "full.h5")
    finally:
        subprocess.run(["umount", str(mnt)])


def test_file_size_limit_is_a_clear_error(tmp_path):
    def small_limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (2_000_000, 2_000_000))

    _acquire_until_full(tmp_path / "limited.h5", small_limit)


def test_run_file_removed_is_a_clear_error(tmp_path):
    import os

    out = tmp_path / "removed.h5"
    p = subprocess.Popen([sys.executable, "-m", "sphbench.cli", "acquire", "--sim", "--speed",
                          "max", "--hours", "24", "-o", str(out), "--quiet"],
                         stderr=subprocess.PIPE, text=True)
    wait_for_rows(out)
    os.unlink(out)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 3
    assert "Traceback" not in err and "removed" in err.strip().splitlines()[-1]
