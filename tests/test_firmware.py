"""Firmware in the loop: the compiled sketch in simavr, read through the real driver.

Needs firmware/build-uno/firmware.elf (make -C firmware) and the harness
(make -C firmware/harness); .ci/run builds both, so in CI these tests always run.
"""

import time

import numpy as np
import pytest

from sphbench.instruments.arduino_counter import ArduinoCounter
from sphbench.instruments.counter_protocol import (
    Corrupt,
    Heartbeat,
    Missing,
    Passage,
    PositionSample,
    PpsEdge,
)
from sphbench.sim.twins.bench import BenchParams, SimClock, SimulatedBench
from sphbench.sim.twins.counter import CounterTwin
from sphbench.sim.twins.firmware import CPU_HZ, FirmwareTwin, default_paths
from sphbench.sim.twins.gps import PpsParams

pytestmark = pytest.mark.skipif(not all(p.exists() for p in default_paths()),
                                reason="firmware or simavr harness not built")


def bench(seed=21):
    # the receiver's first fix after 2 s rather than 20: the PPS tests need edges, not the
    # wait for them (simavr runs the sketch at about 2.5x real time)
    b = SimulatedBench(BenchParams(boot_delay=0.05, pps=PpsParams(warmup_s=2.0)), seed=seed)
    b.set_drive(0.08, 2.0, True)
    return b


def read_until(counter, twin, sim_seconds, wall_limit=300):
    events = []
    t0 = time.monotonic()
    while True:
        events += counter.read_events()
        last = [e.tick for e in events if isinstance(e, Heartbeat)]
        if last and last[-1] >= sim_seconds * 32768:
            return events
        assert time.monotonic() - t0 < wall_limit, "the firmware made no progress"


def test_every_passage_once_with_the_tick_the_hardware_latches():
    twin = FirmwareTwin(bench(), SimClock(None), probe_wraps=True).start()
    try:
        with ArduinoCounter(twin.path, banner_timeout=10) as c:
            c.configure_positions(0, 1)
            events = read_until(c, twin, 27)  # 27 simulated seconds, 13 counter wraps
        got = [e.tick for e in events if isinstance(e, Passage)]
        assert not [e for e in events if isinstance(e, (Corrupt, Missing))]
        expected = [t for _, t, _ in twin.sent_passages]
        assert len(got) > 110 + 12  # the passages and one probe at each wrap
        assert got == expected[: len(got)]
        low = np.array(got) % 65536
        near_wrap = np.count_nonzero((low < 2) | (low > 65533))  # within 1.3 counts
        # captures racing an overflow, every one exact: each of the six offsets about the
        # wrap twice
        assert near_wrap >= 12
    finally:
        twin.stop()


def test_python_twin_and_firmware_send_the_same_stream():
    # 20x real time rather than max: the CONFIG that turns position samples off must reach
    # both twins before their first sampled turn (turn 64, 15 s in)
    span = 24  # simulated seconds compared
    fw = FirmwareTwin(bench(), SimClock(20.0)).start()
    try:
        with ArduinoCounter(fw.path, banner_timeout=10) as c:
            c.configure_positions(0, 1)
            fw_events = read_until(c, fw, span)
        start_s = fw.counting_cycle / CPU_HZ
    finally:
        fw.stop()
    py = CounterTwin(bench(), SimClock(20.0), counter_start_s=start_s).start()
    try:
        with ArduinoCounter(py.path) as c:
            c.configure_positions(0, 1)
            py_events = read_until(c, py, span)
    finally:
        py.stop()

    def stream(events):
        return [(type(e).__name__, e.seq, e.tick) for e in events
                if isinstance(e, (Passage, Heartbeat, PositionSample, PpsEdge))
                and e.tick <= span * 32768]

    def kinds_and_ticks(events):
        return [(k, t) for k, _, t in stream(events) if k not in ("PositionSample", "PpsEdge")]

    assert kinds_and_ticks(fw_events) == kinds_and_ticks(py_events)
    # the PPS edges: the same ones, latched in the pin-change interrupt at most a tick later
    # than the Python twin's exact instant (docs/firmware.md, "Latency")
    fw_pps = [e.tick for e in fw_events if isinstance(e, PpsEdge) and e.tick <= (span - 1) * 32768]
    py_pps = [e.tick for e in py_events if isinstance(e, PpsEdge) and e.tick <= (span - 1) * 32768]
    assert len(fw_pps) == len(py_pps) >= span - 4  # a fix after 2 s, then one a second
    late = np.array(fw_pps) - np.array(py_pps)
    assert set(late.tolist()) <= {0, 1}
    if not any(k == "PositionSample" for k, _, _ in stream(fw_events) + stream(py_events)):
        def seqs(events):  # sequence numbers too; a PPS tick may be one later (above)
            return [(k, q, None if k == "PpsEdge" else t) for k, q, t in stream(events)]

        assert seqs(fw_events) == seqs(py_events)
    fw_pos = [e.position for e in fw_events if isinstance(e, Heartbeat)]
    py_pos = [e.position for e in py_events if isinstance(e, Heartbeat)]
    n = min(len(fw_pos), len(py_pos))
    # Positions agree to a count or two: the firmware zeroes its position a few cycles before
    # it starts the counter (an edge may fall between), and reads it in the compare
    # interrupt a few cycles after the match; the Python twin uses the exact instants.
    diff = np.array(fw_pos[:n]) - np.array(py_pos[:n])
    assert np.max(np.abs(diff)) <= 2 and np.ptp(diff) <= 1


def test_pps_edges_are_latched_within_a_tick_while_the_encoder_and_passages_run():
    """Every PPS edge through D9's pin-change interrupt, with the encoder's edges (17,600 a
    second) and passages beside it: the latched count is the counter at the edge or one
    later, never more (the worst-case latency is below one tick), and the aging register
    written through the firmware moves the simulated RTC."""
    b = bench()
    twin = FirmwareTwin(b, SimClock(None)).start()
    try:
        with ArduinoCounter(twin.path, banner_timeout=10) as c:
            assert c.set_aging(20) == 20
            events = read_until(c, twin, 30)
            assert c.aging() == 20
        assert twin.aging_writes and twin.aging_writes[-1][1] == 20
        assert b.rtc.aging == 20
        edges = [e.tick for e in events if isinstance(e, PpsEdge)]
        assert not [e for e in events if isinstance(e, (Corrupt, Missing))]
        _, start, epoch = twin._starts[-1]
        te = b.gps.edges(start, 30.0)
        want = np.floor(b.rtc.phase(te)).astype(np.int64) - epoch
        n = len(edges)
        assert n >= 25  # a fix after 2 s, then one a second
        late = np.array(edges) - want[:n]
        assert set(late.tolist()) <= {0, 1}, late
    finally:
        twin.stop()


def test_reopening_the_port_resets_the_uno():
    twin = FirmwareTwin(bench(), SimClock(None)).start()
    try:
        for k in range(2):
            with ArduinoCounter(twin.path, banner_timeout=10) as c:
                first = read_until(c, twin, 2)
            # the harness looks at the port every few thousand instructions: reopen once it
            # has seen the close, whatever the machine's load
            assert twin.wait_closed(k + 1)
        assert twin.resets == 2
        ticks = [e.tick for e in first if isinstance(e, Passage)]
        assert ticks and ticks[0] < 32768  # the counter started again from zero
        expected = [t for r, t, _ in twin.sent_passages if r == 2]
        assert ticks == expected[: len(ticks)]
    finally:
        twin.stop()


def test_the_worst_case_pps_latency_is_below_one_tick():
    """firmware/latency.py bounds it from the compiled instructions: the longest handler or
    critical section, the AVR's response and the PPS handler's own cycles up to its read of
    TCNT1 (docs/firmware.md, "Latency")."""
    import importlib.util
    import shutil
    from pathlib import Path

    if shutil.which("avr-objdump") is None:
        pytest.skip("avr-objdump not installed (binutils-avr)")
    root = Path(__file__).parents[1]
    spec = importlib.util.spec_from_file_location("latency", root / "firmware/latency.py")
    latency = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(latency)
    worst, handlers = latency.report(default_paths()[1])
    assert len(handlers) >= 8  # every handler of the sketch was read
    assert 100 < worst < latency.TICK_CYCLES
