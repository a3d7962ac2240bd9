"""What comes off the counter's wire is checked against the protocol's ranges before it
reaches a column: a CRC-valid line with an impossible number, a bogus counter value, a
repeated line are each one Corrupt event, and the run goes on with every good passage."""

import h5py
import pytest

from sphbench.analysis.pipeline import analyze_run
from sphbench.instruments.arduino_counter import ArduinoCounter
from sphbench.instruments.counter_protocol import Corrupt, Heartbeat, Missing, Passage
from sphbench.sim.twins.counter import frame

from support.cli import run_cli


def parse(*payloads):
    c = ArduinoCounter("loop://")
    return c._parse([frame(p).rstrip(b"\n") for p in payloads])


@pytest.mark.parametrize("hostile", [
    "R 1 99999999999999999999999",  # a counter beyond 32 bits (and int64)
    "R 99999999999999999999 40000",  # a sequence number beyond 16 bits
    "H 1 40000 99999999999999999999",  # a position beyond int32
    "R -1 40000",
])
def test_a_number_outside_its_range_is_one_corrupt_line(hostile):
    events = parse("H 0 32768 0", hostile, "R 2 40000")
    first, bad, after = [e for e in events if not isinstance(e, Missing)]
    assert isinstance(first, Heartbeat) and isinstance(after, Passage)
    assert isinstance(bad, Corrupt) and bad.reason == "field out of range"


def test_a_bogus_counter_value_is_refused_not_unwrapped_into_a_wrap():
    events = parse("H 0 32768 0", "H 1 4294967295 0", "H 2 98304 0", "R 3 100000")
    assert isinstance(events[1], Corrupt) and "out of sequence" in events[1].reason
    assert [e.tick for e in events if not isinstance(e, Corrupt)] == [32768, 98304, 100000]


def test_a_true_wrap_is_still_a_wrap():
    events = parse("H 0 4294950000 0", "R 1 4294960000", "H 2 15000 0")
    assert events[-1].tick == 15000 + (1 << 32)


def test_a_line_lost_in_between_allows_a_longer_step():
    events = parse("H 0 32768 0", "H 2 98304 0")
    assert isinstance(events[0], Heartbeat) and isinstance(events[1], Missing)
    assert isinstance(events[2], Heartbeat)


def test_a_repeated_line_is_one_corrupt_line_not_65535_missing():
    events = parse("H 0 32768 0", "R 1 40000", "R 1 40000", "R 2 47000")
    assert [type(e).__name__ for e in events] == ["Heartbeat", "Passage", "Corrupt", "Passage"]
    assert "repeated" in events[2].reason


def test_a_run_fed_hostile_lines_goes_on_and_keeps_every_good_passage(tmp_path):
    out = tmp_path / "hostile.h5"
    rc, o, err = run_cli("acquire", "--sim", "--speed", "max", "--hours", "0.12", "-o", out,
                         "--quiet", "--sim-faults", "hostile@120", "--seed", "3")
    assert rc == 0, err
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "complete" and "duration" in f.attrs["end_reason"]
        kinds = list(f["events/kind"].asstr()[...])
        details = list(f["events/detail"].asstr()[...])
        ticks = f["counter/ticks"][...]
        lengths = {f[f"counter/{c}"].shape[0] for c in ("ticks", "seq", "host_time", "session")}
    assert len(lengths) == 1  # every column of every row
    assert "missing" not in kinds and "reset" not in kinds
    corrupt = [d for k, d in zip(kinds, details) if k == "corrupt"]
    assert len(corrupt) == 3, corrupt
    assert any("99999999999999999999999" in d for d in corrupt)  # the event names the line
    assert any("out of sequence" in d for d in corrupt) and any("repeated" in d for d in corrupt)
    assert ticks[-1] / 32768 == pytest.approx(0.12 * 3600, abs=2)  # no 36 h jump
    a = analyze_run(out, with_stability=False, predict=False)
    assert a.indexed.missed == 0 and a.indexed.rejected == 0 and len(a.indexed.pieces) == 1


def test_shuffled_ticks_are_flagged_not_fitted_silently(tmp_path):
    import numpy as np

    from support.synthetic import passages, write_run

    ticks = passages(3000)
    rng = np.random.default_rng(1)
    k = rng.choice(ticks.size, 40, replace=False)
    ticks[k] = ticks[rng.permutation(k)]
    path = write_run(tmp_path / "shuffled.h5", ticks, session=np.zeros(ticks.size, dtype=np.int32))
    a = analyze_run(path, with_stability=False, predict=False)
    assert any("go back in time within one counter session" in n for n in a.notes)


def test_a_reconnect_never_takes_another_board_on_the_old_path(monkeypatch):
    """The counter is known by its USB serial number: a board with another one that appears
    on the run's path is not reopened (issue 22, item 10)."""
    import sphbench.instruments.arduino_counter as ac

    c = ac.ArduinoCounter("/dev/ttyACM0")
    c.serial_number = "85735313"
    opened = []
    monkeypatch.setattr(ac, "_serial_number", lambda port: "OTHER0001")
    monkeypatch.setattr(c, "_candidates", lambda: ["/dev/ttyACM0"])
    monkeypatch.setattr(c, "_open_port", lambda port: opened.append(port))
    monkeypatch.setattr(ac.time, "sleep", lambda s: None)
    assert c._try_reconnect() == [] and opened == []
    monkeypatch.setattr(ac, "_serial_number", lambda port: "85735313")
    monkeypatch.setattr(c, "_await_banner", lambda: "banner")
    events = c._try_reconnect()
    assert opened == ["/dev/ttyACM0"] and events[-1] == "banner"


def test_a_jump_of_the_ticks_is_flagged(tmp_path):
    import numpy as np

    from support.synthetic import passages, write_run

    ticks = passages(3000)
    ticks[2000:] += 10**8  # an hour gone in the middle
    path = write_run(tmp_path / "jump.h5", ticks, session=np.zeros(ticks.size, dtype=np.int32))
    a = analyze_run(path, with_stability=False, predict=False)
    assert a.indexed.long_gaps == 1 and any("jump(s) of more than" in n for n in a.notes)
