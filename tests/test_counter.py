"""The Arduino counter driver against its pty twin, through real pyserial."""

import os
import select
import time
import tty

import numpy as np
import pytest

from sphbench.instruments.arduino_counter import ArduinoCounter
from sphbench.instruments.counter_protocol import (
    Banner,
    Corrupt,
    Heartbeat,
    LinkEvent,
    Missing,
    Passage,
    PositionSample,
    check_frame,
    crc16,
)
from sphbench.instruments.errors import InstrumentTimeout, ProtocolError
from sphbench.sim.twins.bench import BenchParams, SimClock, SimulatedBench
from sphbench.sim.twins.counter import CounterFaults, CounterTwin, frame


def collect(counter, passages=None, until=None):
    """Events until ``passages`` passages or an event for which ``until`` is true. (The
    120 s only bounds a broken twin; nothing waits on the clock for an order of events.)"""
    out = []
    n = 0
    t0 = time.monotonic()
    while True:
        new = counter.read_events()
        out.extend(new)
        if until is not None and any(until(e) for e in new):
            return out
        n += sum(isinstance(e, Passage) for e in new)
        if passages is not None and n >= passages:
            return out
        if time.monotonic() - t0 > 120:
            raise AssertionError("no progress")


def through_reply(counter):
    """Everything the counter sent before it answers a VERSION sent now: the reply comes
    after every line the firmware had queued, so this is 'all so far', by the protocol."""
    counter.command("VERSION")
    return counter.read_events()


def wait_for_bench(tw, seconds):
    """Until the twin's simulated bench has run ``seconds`` further (its own time, which a
    slow twin only reaches later: the wait is on the twin's state, not on the clock)."""
    t1 = tw.bench.t
    t0 = time.monotonic()
    while tw.bench.t < t1 + seconds:
        if time.monotonic() - t0 > 120:
            raise AssertionError("the twin's bench does not advance")
        time.sleep(0.01)


def twin(**kw):
    bench = SimulatedBench(BenchParams(boot_delay=0.05, **kw.pop("bench", {})), seed=5)
    bench.set_drive(0.08, 2.0, True)
    return CounterTwin(bench, SimClock(kw.pop("speed", None)), **kw).start()


def test_frame_and_crc_are_the_documented_ones():
    assert crc16(b"123456789") == 0x31C3  # CRC-16/XMODEM check value
    line = frame("R 7 123456")
    assert line == b"R 7 123456*%04X\n" % crc16(b"R 7 123456")
    assert check_frame(line[:-1]) == (b"R 7 123456", "")
    assert check_frame(b"R 7 123457*" + line[-5:-1])[0] is None


def test_passage_ticks_equal_ground_truth_quantised():
    tw = twin()
    try:
        with ArduinoCounter(tw.path) as c:
            assert c.banner.protocol == 3 and c.banner.counter_hz == 32768
            evs = collect(c, passages=2000)
        got = np.array([e.tick for e in evs if isinstance(e, Passage)])
        truth = tw.bench.ground_truth()
        # the hardware latches the number of RTC edges before the passage
        expected = np.floor(tw.bench.rtc.phase(truth[:, 0])).astype(np.int64)
        assert np.array_equal(got, expected[: got.size])
        assert not any(isinstance(e, (Corrupt, Missing)) for e in evs)
        hb = [e for e in evs if isinstance(e, Heartbeat)]
        assert hb and all(e.tick % 32768 == 0 for e in hb)
    finally:
        tw.stop()


def test_counter_wraps_at_32_bits_and_driver_unwraps():
    preset = 2**32 - 3 * 32768
    tw = twin(counter_preset=preset)
    try:
        with ArduinoCounter(tw.path) as c:
            evs = collect(c, passages=60)
        p = [e for e in evs if isinstance(e, Passage)]
        ticks = np.array([e.tick for e in p])
        assert ticks[0] < 2**32 < ticks[-1]
        assert np.all(np.diff(ticks) > 0)
        assert any(e.raw < 1_000_000 for e in p)  # the raw value did wrap
        assert list(ticks) == [t for _, t, _ in tw.sent_passages[: len(ticks)]]
    finally:
        tw.stop()


def test_corrupt_and_missing_lines_are_reported_not_dropped():
    faults = CounterFaults(garble_rate=0.01, truncate_rate=0.01, bad_crc_rate=0.01, drop_rate=0.01)
    tw = twin(faults=faults)
    try:
        with ArduinoCounter(tw.path) as c:
            evs = collect(c, passages=3000)
            c.command("STOP")  # replies are never faulted; drain what is in flight
            evs += c.read_events() + through_reply(c)
            corrupt = sum(isinstance(e, Corrupt) for e in evs)
            missing = sum(e.count for e in evs if isinstance(e, Missing))
        inj = tw.injected
        assert corrupt == inj["garble"] + inj["truncate"] + inj["badcrc"]
        # every line not intact leaves a sequence gap (corrupt seq lines and drops)
        assert missing >= inj["drop"]
        got = [e.tick for e in evs if isinstance(e, Passage)]
        intact = [t for _, t, _ in tw.sent_passages]
        assert got == intact[: len(got)]
    finally:
        tw.stop()


def test_host_commands():
    tw = twin()
    try:
        with ArduinoCounter(tw.path) as c:
            r = c.command("VERSION")
            assert r.kind == "V" and r.words[0] == "3"
            # stop the stream, so that every line after START's reply was made with the new
            # CONFIG: the twin runs ahead of the host by whatever the pty holds
            c.command("STOP")
            c.read_events()  # what was in flight before the STOP reply
            c.configure_positions(8, 1)
            with pytest.raises(ProtocolError):
                c.configure_positions(3, 1)
            c.command("START")
            evs = collect(c, passages=20)
            pos = [e for e in evs if isinstance(e, PositionSample)]
            assert len(pos) >= 8 * 19  # eight a turn, every turn
            # eighths of 4096 counts, counted from where the firmware started counting
            assert {(e.position - pos[0].position) % 512 for e in pos} == {0}
            c.command("STOP")
            c.read_events()  # in flight before the reply
            # the bench turns on for 20 simulated seconds (some 87 passages) with the stream
            # stopped; then everything sent before a VERSION reply holds none of them
            wait_for_bench(tw, 20.0)
            assert not any(isinstance(e, Passage) for e in through_reply(c))
            c.command("START")
            assert any(isinstance(e, Passage) for e in collect(c, passages=1))
    finally:
        tw.stop()


def test_port_vanishes_and_returns_by_its_link(tmp_path):
    tw = twin(link_dir=str(tmp_path))
    try:
        c = ArduinoCounter(tw.path, banner_timeout=2)
        c.open()
        first_tty = tw.tty
        collect(c, passages=10)
        tw.vanish()
        evs = collect(c, until=lambda e: isinstance(e, LinkEvent) and e.what == "lost")
        assert any(isinstance(e, LinkEvent) and e.what == "lost" for e in evs)
        tw.reappear()
        assert os.path.realpath(tw.path) == tw.tty  # the by-id link follows the new pty
        evs = collect(c, passages=5)
        kinds = [type(e).__name__ for e in evs]
        assert "LinkEvent" in kinds and "Banner" in kinds
        back = [e for e in evs if isinstance(e, LinkEvent) and e.what == "reconnected"]
        assert back and back[0].detail == tw.path  # found again by its link, not by luck
        assert first_tty  # (the old pty's name may be reused: the link is what matters)
        assert tw.resets == 2
        c.close()
    finally:
        tw.stop()


def test_no_banner_is_a_timeout_naming_the_port():
    master, slave = os.openpty()
    path = os.ttyname(slave)
    try:
        with pytest.raises(InstrumentTimeout, match=path):
            ArduinoCounter(path, banner_timeout=0.3).open()
    finally:
        os.close(slave)
        os.close(master)


def test_a_garbled_banner_is_asked_for_and_nothing_read_before_the_reply_is_lost():
    """No banner (garbled here; lost to pyserial's flush of its input when a loaded host is
    slow to open, in CI): the board is identified by VERSION a second later, and every line
    read meanwhile is kept, counted from the same zero. Until 2026-12 they were dropped: a
    run at --speed max then began some 1200 counter seconds after its counter did."""
    tw = twin(faults=CounterFaults(bad_banners=[1]))
    try:
        with ArduinoCounter(tw.path) as c:
            assert c.banner.protocol == 3 and c.banner.counter_hz == 32768  # from VERSION
            evs = collect(c, passages=3000)
        assert tw.injected["bad-banner"] == 1
        assert isinstance(evs[0], Corrupt)  # the banner, marked, not dropped
        got = [e.tick for e in evs if isinstance(e, Passage)]
        assert got == [t for _, t, _ in tw.sent_passages[: len(got)]]
        assert not any(isinstance(e, Missing) for e in evs)
    finally:
        tw.stop()


def test_reset_mid_run_gives_a_new_banner():
    tw = twin(faults=CounterFaults(reset_at=[5.0]))
    try:
        with ArduinoCounter(tw.path) as c:
            evs = collect(c, passages=60)
        banners = [j for j, e in enumerate(evs) if isinstance(e, Banner)]
        assert banners
        before = [e.tick for e in evs[: banners[0]] if isinstance(e, Passage)]
        after = [e.tick for e in evs[banners[0]:] if isinstance(e, Passage)]
        assert after[0] < before[-1]  # the counter started again from zero
    finally:
        tw.stop()


def test_a_reset_whose_banner_is_garbled_is_still_a_new_count():
    """A reset mid-run whose banner a noisy cable garbles: the count from zero is seen for
    what it is (a Banner marked inferred), not read as 26 repeated lines and then merged
    into the old count as if no time had passed (as until 2026-12: 5 s of passages gone and
    every later tick on another zero, unmarked)."""
    tw = twin(faults=CounterFaults(reset_at=[5.0], bad_banners=[2]))
    try:
        with ArduinoCounter(tw.path) as c:
            evs = collect(c, passages=60)
        assert tw.injected["bad-banner"] == 1
        banners = [j for j, e in enumerate(evs) if isinstance(e, Banner)]
        assert len(banners) == 1 and evs[banners[0]].inferred
        assert [e.reason for e in evs if isinstance(e, Corrupt)] == ["checksum mismatch"]
        assert not any(isinstance(e, Missing) for e in evs)
        session = 1
        got = []
        for e in evs:
            session += isinstance(e, Banner)
            if isinstance(e, Passage):
                got.append((session, e.tick))
        assert got == [(r, t) for r, t, _ in tw.sent_passages[: len(got)]]
    finally:
        tw.stop()


def test_a_repeated_line_from_the_counts_first_seconds_is_a_repeat_not_a_reset():
    """The line a cable repeats may be one of the first of a count (low sequence number,
    low value): it says what that line said, so it is a repeat."""
    c = ArduinoCounter("unused")
    lines = [frame(f"R {k} {7546 * (k + 1)}").rstrip(b"\n") for k in range(30)]
    evs = c._parse(lines + [lines[3]] + [frame("R 30 233926").rstrip(b"\n")])
    assert not any(isinstance(e, Banner) for e in evs)
    assert [e.reason for e in evs if isinstance(e, Corrupt)] == ["repeated line (seq 3 already "
                                                                 "seen)"]
    assert [e.tick for e in evs if isinstance(e, Passage)][-1] == 233926


def test_one_bogus_line_like_a_new_count_is_corrupt_and_the_count_goes_on():
    """A single CRC-valid line that no counter sent, which looks like the first of a new
    count (a low sequence number, a low value) mid-run: the next line continues the old
    count, so it is one corrupt line, not a reset (until 2026-12 the run split into a new
    session there). A real reset's lines continue each other, and it stays a new count."""
    c = ArduinoCounter("unused")
    old = [frame(f"R {k} {10_000_000 + 7546 * k}").rstrip(b"\n") for k in range(100, 110)]
    bogus = frame("R 5 40000").rstrip(b"\n")
    more = [frame(f"R {k} {10_000_000 + 7546 * k}").rstrip(b"\n") for k in range(110, 112)]
    evs = c._parse(old[:5]) + c._parse(old[5:] + [bogus]) + c._parse(more)
    assert not any(isinstance(e, Banner) for e in evs)
    assert [e.line for e in evs if isinstance(e, Corrupt)] == [bogus]
    assert not any(isinstance(e, Missing) for e in evs)
    assert [e.seq for e in evs if isinstance(e, Passage)] == list(range(100, 112))
    assert c.lines == 13 and c.corrupt == 1
    # the same low line followed by its count's next ones (the second lost): a new count
    d = ArduinoCounter("unused")
    d.banner = Banner(1, "1.0.0", 32768.0, 8, 1, 0.0)  # as an opening leaves it
    new = [frame(f"R {k} {40000 + 7546 * (k - 5)}").rstrip(b"\n") for k in (5, 7, 8)]
    evs = d._parse(old) + d._parse(new[:1]) + d._parse(new[1:])
    kinds = [type(e).__name__ for e in evs]
    assert kinds[10:] == ["Banner", "Passage", "Missing", "Passage", "Passage"]
    assert evs[10].inferred
    assert [e.tick for e in evs if isinstance(e, Passage)][10:] == [40000, 40000 + 2 * 7546,
                                                                    40000 + 3 * 7546]
    assert d.lines == 13 and d.corrupt == 0 and d.missing == 1


def test_a_held_line_is_kept_as_corrupt_when_the_link_goes_before_the_next_line():
    """A line like the first of a new count waits for the next line; when the cable goes
    first, it is kept as a corrupt line ahead of the loss, not dropped unseen."""

    class Vanished:
        @property
        def in_waiting(self):
            raise OSError("device disconnected")

        def close(self):
            pass

    c = ArduinoCounter("unused")
    old = [frame(f"R {k} {10_000_000 + 7546 * k}").rstrip(b"\n") for k in range(100, 110)]
    bogus = frame("R 5 40000").rstrip(b"\n")
    evs = c._parse(old + [bogus])
    assert not any(isinstance(e, Corrupt) for e in evs)  # held: the next line decides
    c.serial = Vanished()
    evs = c.read_events()
    assert [type(e).__name__ for e in evs] == ["Corrupt", "LinkEvent"]
    assert evs[0].line == bogus and "unconfirmed" in evs[0].reason
    assert evs[1].what == "lost" and c.corrupt == 1 and c.lines == 11


def test_a_held_line_is_drained_as_corrupt_at_the_runs_end():
    c = ArduinoCounter("unused")
    old = [frame(f"R {k} {10_000_000 + 7546 * k}").rstrip(b"\n") for k in range(100, 110)]
    bogus = frame("R 5 40000").rstrip(b"\n")
    assert not any(isinstance(e, Corrupt) for e in c._parse(old + [bogus]))
    evs = c.drain()
    assert [type(e).__name__ for e in evs] == ["Corrupt"]
    assert evs[0].line == bogus and "the run ended" in evs[0].reason and c.corrupt == 1
    assert c.drain() == []  # once


def test_a_position_past_2_to_the_31_is_a_good_line_read_as_the_firmwares_int32():
    """A run passes 2^31 encoder counts after 33.5 h: its heartbeats stay good lines (until
    2026-12 they were refused as out of range: every heartbeat of a long run was corrupt)."""
    from sphbench.instruments.arduino_counter import ArduinoCounter as Driver

    d = Driver("unused")
    lines = [frame(f"H 0 32768 {2**31 + 5}")[:-1], frame(f"P 1 32800 {2**32 - 1}")[:-1],
             frame("H 2 65536 -7")[:-1], frame(f"H 3 98304 {2**32}")[:-1]]
    ev = d._parse(lines)
    assert [type(e).__name__ for e in ev] == ["Heartbeat", "PositionSample", "Heartbeat",
                                              "Corrupt"]
    assert ev[0].position == -(2**31) + 5 and ev[1].position == -1 and ev[2].position == -7


@pytest.mark.parametrize("hz", ["nan", "inf", "-32768", "0"])
def test_a_version_reply_out_of_range_is_one_protocol_error(hz):
    """A board that sends no banner is identified by VERSION: its reply's fields meet the
    banner's ranges (a count in NaN Hz is no count), never a traceback later in the run."""
    import threading

    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    stop = threading.Event()

    def board():  # answers VERSION only, out of range
        got = b""
        while not stop.is_set():
            r, _, _ = select.select([master], [], [], 0.05)
            if r:
                got += os.read(master, 1024)
                if b"VERSION" in got:
                    got = b""
                    os.write(master, frame(f"V 3 1.2.0 {hz} 1 1"))

    t = threading.Thread(target=board, daemon=True)
    t.start()
    try:
        with pytest.raises(ProtocolError, match=f"VERSION reply.*{path}|{path}.*VERSION reply"):
            ArduinoCounter(path, banner_timeout=5).open()
    finally:
        stop.set()
        t.join()
        os.close(slave)
        os.close(master)


def test_the_config_refuses_a_counter_in_nan_hz():
    from sphbench.commands.acquire import check_counter_hz
    from sphbench.ground.config import BenchConfig
    from sphbench.ground.errors import ConfigError

    with pytest.raises(ConfigError, match="nan Hz"):
        check_counter_hz(BenchConfig(), float("nan"))
