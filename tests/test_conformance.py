"""One protocol script against the Python counter twin and the compiled firmware in simavr:
the replies must be the same, apart from ticks and positions (docs/protocol.md).

Also here: what the Python twin owes the host as a Uno does: a reset at every opening that
forgets CONFIG, replies within milliseconds, and a stream never far ahead of what the host
has read, however loaded the machine.
"""

import statistics
import subprocess
import sys
import time

import pytest

from sphbench.instruments.arduino_counter import ArduinoCounter
from sphbench.instruments.counter_protocol import Passage, PositionSample
from sphbench.instruments.errors import ProtocolError
from sphbench.sim.twins.bench import BenchParams, SimClock, SimulatedBench
from sphbench.sim.twins.counter import CounterTwin
from sphbench.sim.twins.firmware import FirmwareTwin, default_paths

FIRMWARE = all(p.exists() for p in default_paths())

SCRIPT = [
    "VERSION",
    "CONFIG POS 8 1",
    "CONFIG POS 3 1",
    "CONFIG POS x 1",
    "STOP",
    "VERSION",
    "START",
    "BOGUS",
    "X" * 40,
    "version",
    "AGING",
    "AGING 15",
    "AGING",
    "AGING -3",
    "AGING 200",
    "AGING x",
    "AGING 0",
]


def bench(**kw):
    b = SimulatedBench(BenchParams(boot_delay=0.05, **kw), seed=8)
    b.set_drive(0.08, 2.0, True)
    return b


def ask(counter: ArduinoCounter, text: str) -> str:
    """The reply's payload, refusals included."""
    try:
        r = counter.command(text, timeout=30)
    except ProtocolError as exc:
        return "N " + str(exc).split(": ", 1)[1]
    return " ".join([r.kind, *r.words])


def run_script(twin) -> list[str]:
    out = []
    for opening in (1, 2):  # the second opening must reset the device: CONFIG forgotten
        with ArduinoCounter(twin.path, banner_timeout=30) as c:
            b = c.banner
            out.append(f"B {b.protocol} {b.firmware} {b.counter_hz:g} {b.div} {b.every}")
            out.extend(ask(c, line) for line in SCRIPT)
        if isinstance(twin, FirmwareTwin):  # reopen once the harness has seen the close
            assert twin.wait_closed(opening)
    return out


EXPECTED = [
    "B 3 1.2.0 32768 1 64",
    "V 3 1.2.0 32768 1 64 1",
    "K CONFIG POS 8 1",
    "N CONFIG bad-division",
    "N CONFIG bad-number",
    "K STOP",
    "V 3 1.2.0 32768 8 1 0",
    "K START",
    "N unknown-command",
    "N line-too-long",
    "V 3 1.2.0 32768 8 1 1",
    # the DS3231's aging register, over I2C; it is the RTC's, so a reset keeps it
    "K AGING 0",
    "K AGING 15",
    "K AGING 15",
    "K AGING -3",
    "N AGING bad-number",
    "N AGING bad-number",
    "K AGING 0",
]


def test_the_python_twin_answers_the_script_as_documented():
    twin = CounterTwin(bench(), SimClock(None)).start()
    try:
        got = run_script(twin)
    finally:
        twin.stop()
    assert got == EXPECTED * 2  # the reopening reset it: div 1, every 64 again


@pytest.mark.skipif(not FIRMWARE, reason="firmware or simavr harness not built")
def test_the_firmware_answers_the_same_script_the_same_way():
    py = CounterTwin(bench(), SimClock(None)).start()
    try:
        python_replies = run_script(py)
    finally:
        py.stop()
    fw = FirmwareTwin(bench(), SimClock(None)).start()
    try:
        firmware_replies = run_script(fw)
    finally:
        fw.stop()
    assert firmware_replies == python_replies


def test_a_close_and_an_immediate_reopen_reset_the_twin():
    twin = CounterTwin(bench(), SimClock(None)).start()
    try:
        c = ArduinoCounter(twin.path)
        c.open()
        c.configure_positions(8, 1)
        c.close()
        c.open()  # at once: a Uno resets on every opening (DTR)
        assert (c.banner.div, c.banner.every) == (1, 64)
        evs = []
        while not any(isinstance(e, Passage) for e in evs):
            evs += c.read_events()
        first = next(e for e in evs if isinstance(e, Passage))
        assert first.tick < 32768  # counting from zero again
        c.close()
        assert twin.resets == 2
    finally:
        twin.stop()


@pytest.mark.parametrize("speed", [1.0, 20.0, None], ids=["1x", "20x", "max"])
def test_replies_come_within_milliseconds_at_every_speed(speed):
    twin = CounterTwin(bench(), SimClock(speed)).start()
    try:
        with ArduinoCounter(twin.path) as c:
            times = []
            for _ in range(15):
                t0 = time.perf_counter()
                assert c.command("VERSION").kind == "V"
                times.append(time.perf_counter() - t0)
                c.read_events()
    finally:
        twin.stop()
    assert statistics.median(times) < 0.020


def hogs(n):
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def test_a_command_acts_within_half_a_second_of_the_last_tick_read_under_load():
    """At --speed max, with two CPU-bound processes beside it: CONFIG turns position samples
    on; the first sample must come at most 0.5 s of counter time (plus the eighth of a turn
    to the next sampling point) after the last tick the host had read when it sent it.

    The twin writes a chunk only when the host has read the last one, so a command acts at
    most one chunk plus the spacing of two lines (a passage, 0.23 s) after the last tick
    read: with the default chunk of 0.5 s that is up to 0.73 s; a chunk of 0.2 s keeps it
    within 0.5 s."""
    load = hogs(2)
    twin = CounterTwin(bench(chunk=0.2), SimClock(None)).start()
    try:
        with ArduinoCounter(twin.path) as c:
            c.command("STOP")
            c.read_events()
            c.configure_positions(0, 1)  # no samples
            c.command("START")
            worst = 0.0
            for _ in range(5):
                seen, last = 0, 0
                while seen < 40:  # read for a while, then act
                    for e in c.read_events():
                        if isinstance(e, Passage):
                            seen += 1
                        if hasattr(e, "tick"):
                            last = e.tick
                c.configure_positions(8, 1)
                evs = []
                while not any(isinstance(e, PositionSample) for e in evs):
                    evs += c.read_events()
                first = next(e.tick for e in evs if isinstance(e, PositionSample))
                worst = max(worst, (first - last) / 32768)
                c.configure_positions(0, 1)
                c.read_events()
    finally:
        twin.stop()
        for p in load:
            p.kill()
    assert worst <= 0.5 + 0.23 / 8 + 0.01, f"command acted {worst:.3f} s after the last tick read"


@pytest.mark.parametrize("speed, drive_changes, batch", [
    ("max", False, True), ("max", True, False), ("50", False, False)])
def test_only_a_run_at_one_current_at_max_speed_lets_the_bench_run_ahead(
        speed, drive_changes, batch):
    """A sweep and every finite speed keep the twin in step with the host (the bound above);
    a run at one current at --speed max has no drive change to place, and its bench steps
    30 s, computing the next step while the host reads the last."""
    from sphbench.commands.simsession import MAX_SPEED_CHUNK_S, start_sim_session

    session = start_sim_session(speed, drive_changes=drive_changes)
    try:
        assert session.counter.read_ahead is batch
        assert session.params.chunk == (MAX_SPEED_CHUNK_S if batch else 0.5)
    finally:
        session.stop()
