"""The Keithley driver's exact bytes, against a fake transport of (sent, reply) pairs.

The twin tests (test_keithley.py) show the driver works with an instrument that answers as
the 2460 does; these pin what it sends, so a change of the wire is a visible change.
"""

import pytest
import pyvisa

from sphbench.instruments.errors import InstrumentUnreachable, ProtocolError
from sphbench.instruments.keithley2460 import (
    MAX_DISCARD,
    MAX_REPLY,
    Keithley2460,
    KeithleyError,
    SafeState,
)
from sphbench.instruments.settings import OutOfRange

OK = '0,"No error"'
IDN = "KEITHLEY INSTRUMENTS,MODEL 2460,04686198,1.7.16a"


class FakeResource:
    """Plays a script of (sent, reply) pairs; reply None for a write. A reply is given as
    the instrument sends it, terminated, and read back through ``read_bytes`` as pyvisa
    does: up to ``count`` bytes, stopping after the terminator."""

    def __init__(self, script) -> None:
        self.script = list(script)
        self.closed = False
        self.pending = b""  # reply bytes sent by the instrument, not yet read
        self.reads = []  # the count of every read_bytes

    def write(self, text):
        assert not self.pending, f"{text!r} sent before the last reply was read"
        assert self.script, f"unexpected {text!r}"
        sent, reply = self.script.pop(0)
        assert text == sent
        if reply is not None:
            self.pending = reply if isinstance(reply, bytes) else reply.encode() + b"\n"

    def read_bytes(self, count, break_on_termchar=False):
        assert break_on_termchar
        self.reads.append(count)
        if not self.pending:
            raise pyvisa.errors.VisaIOError(pyvisa.constants.StatusCode.error_timeout)
        end = self.pending.find(b"\n", 0, count)
        cut = count if end < 0 else end + 1
        out, self.pending = self.pending[:cut], self.pending[cut:]
        return out

    def close(self):
        self.closed = True


class FakeRM:
    def __init__(self, script) -> None:
        self.res = FakeResource(script)
        self.opened_with = None

    def open_resource(self, resource, **kw):
        self.opened_with = (resource, kw)
        return self.res

    def close(self):
        pass


OPEN = [("*IDN?", IDN), ("*LANG?", "SCPI"), ("*CLS", None)]


def checked(command):
    return [(command, None), (":SYST:ERR?", OK)]


def driver(script, **kw):
    rm = FakeRM(OPEN + script)
    k = Keithley2460("TCPIP0::10.0.0.5::5025::SOCKET", rm=rm, **kw)
    k.open()
    return k, rm


def test_open_identifies_and_sets_the_terminations():
    k, rm = driver([])
    resource, kw = rm.opened_with
    assert kw == {"read_termination": "\n", "write_termination": "\n", "timeout": 2000}
    assert str(k.identity) == "KEITHLEY INSTRUMENTS 2460 s/n 04686198 fw 1.7.16a"
    assert not rm.res.script


def test_configure_current_source_bytes():
    k, rm = driver(checked(":SOUR:FUNC CURR") + checked(":SOUR:CURR:RANG:AUTO 1")
                   + checked(":SOUR:CURR:VLIM 2") + checked(':SENS:FUNC "VOLT"')
                   + checked(":SENS:VOLT:RANG:AUTO 1") + checked(":SENS:VOLT:NPLC 1"))
    k.configure_current_source(vlim=2.0)
    assert not rm.res.script


def test_drive_bytes_and_poll():
    k, rm = driver(checked(":SOUR:CURR 0.0801") + checked(":OUTP ON")
                   + [(":MEAS:VOLT?;:MEAS:CURR?;:SOUR:CURR:VLIM:TRIP?;*STB?",
                       "1.234500E-01;8.010000E-02;0;4")])
    k.set_current(0.0801)
    k.output(True)
    assert k.poll() == (0.12345, 0.0801, False, True)
    assert not rm.res.script


def test_settings_read_back_through_their_queries():
    k, rm = driver([(":SOUR:CURR:VLIM?", "2.000000E+00"), (":SENS:FUNC?", '"VOLT:DC"'),
                    (":OUTP?", "0"), (":SOUR:CURR:VLIM:TRIP?", "1")])
    assert k.voltage_limit == 2.0
    assert k.sense_function == "VOLT"
    assert k.output_is_on() is False
    assert k.limit_tripped() is True


def test_a_queued_error_names_the_command():
    k, rm = driver([(":SOUR:CURR:VLIM 50", None), (":SYST:ERR?", '-222,"Data out of range"'),
                    (":SYST:ERR?", OK)])
    with pytest.raises(KeithleyError, match="-222.*VLIM 50") as err:
        k.voltage_limit = 50
    assert err.value.code == -222


def test_a_value_out_of_range_sends_nothing():
    k, rm = driver([])
    with pytest.raises(OutOfRange, match="voltage_limit 500 outside 0.02 to 100"):
        k.voltage_limit = 500
    with pytest.raises(OutOfRange, match="source_current"):
        k.set_current(9.0)
    with pytest.raises(AttributeError, match="read-only"):
        k.voltage_limit_tripped = True


@pytest.mark.parametrize("safe,tail", [
    (SafeState(), [(":OUTP OFF", None), ("*OPC?", "1")]),
    (SafeState(output_on=True, current_a=0.08),
     [(":SOUR:CURR 0.08", None), (":OUTP ON", None), ("*OPC?", "1")]),
])
def test_close_puts_the_output_in_its_safe_state_and_waits_for_it(safe, tail):
    k, rm = driver(tail, safe_state=safe)
    k.driving = True  # as after bring_up
    assert k.close() is None
    assert not rm.res.script and rm.res.closed


def test_a_driver_that_never_drove_lets_go_without_a_byte():
    """A second process (a dry run, a refused acquire) never switches another's output off."""
    k, rm = driver([], safe_state=SafeState())
    assert k.close() is None
    assert rm.res.closed


def test_a_failed_safe_state_is_returned_and_logged(caplog):
    class Dead(FakeResource):
        def write(self, text):
            import pyvisa

            raise pyvisa.errors.VisaIOError(pyvisa.constants.StatusCode.error_connection_lost)

    k, rm = driver([])
    rm.res = Dead([])
    k.inst = rm.res
    k.set_current = None  # nothing else is sent
    k.driving = True
    with caplog.at_level("ERROR"):
        failure = k.close()
    assert failure and "safe state (output off) not confirmed" in failure
    assert k.safe_state_error == failure and rm.res.closed
    assert [r.levelname for r in caplog.records] == ["ERROR"]


def test_every_setting_is_documented_with_its_unit():
    rows = [getattr(Keithley2460, name).row() for name in Keithley2460.SETTINGS]
    assert {r["name"] for r in rows} == set(Keithley2460.SETTINGS)
    for r in rows:
        assert r["query"].endswith("?") and r["doc"]
    units = {r["name"]: r["unit"] for r in rows}
    assert units["source_current"] == "A" and units["voltage_limit"] == "V"


POLL = ":MEAS:VOLT?;:MEAS:CURR?;:SOUR:CURR:VLIM:TRIP?;*STB?"


def test_every_reply_is_read_with_a_bound():
    k, rm = driver([(":OUTP?", "1")])
    assert k.output_is_on() is True
    assert rm.res.reads and set(rm.res.reads) == {MAX_REPLY}


def test_an_over_long_reply_is_refused_and_the_next_query_reads_its_own_reply():
    long = b"9" * (3 * MAX_REPLY + 17) + b"\n"
    k, rm = driver([(POLL, long), (":OUTP?", "0")])
    with pytest.raises(ProtocolError, match=f"is {len(long)} bytes, beyond the {MAX_REPLY}"):
        k.poll()
    assert k.output_is_on() is False  # the tail was discarded up to its LF: back in step
    assert not rm.res.script and not rm.res.pending
    assert max(rm.res.reads) == MAX_REPLY  # never more asked of the transport at once


def test_a_reply_that_never_ends_is_a_lost_connection_with_bounded_reads():
    k, rm = driver([(POLL, None)])
    rm.res.reads.clear()
    rm.res.read_bytes = lambda count, break_on_termchar: rm.res.reads.append(count) or b"7" * count
    with pytest.raises(InstrumentUnreachable, match="without a terminator"):
        k.poll()
    assert sum(rm.res.reads) <= MAX_DISCARD + MAX_REPLY


def test_a_reply_cut_off_before_its_end_is_refused_and_the_next_reply_is_clean():
    # the tail of an over-long reply stops without its LF (the read times out): refused
    k, rm = driver([(POLL, b"5" * MAX_REPLY), (":OUTP?", "1")])
    with pytest.raises(ProtocolError, match="beyond the"):
        k.poll()
    assert k.output_is_on() is True


def test_a_byte_that_is_not_ascii_is_a_protocol_error_and_the_next_query_works():
    k, rm = driver([(":OUTP?", b"1\xff\n"), (":OUTP?", "0")])
    with pytest.raises(ProtocolError, match="not ASCII"):
        k.output_is_on()
    assert k.output_is_on() is False


@pytest.mark.parametrize("reply", ["nan;8.0E-02;0;0", "1.2E-01;inf;0;0", "9.9E37;8.0E-02;0;0",
                                   "1.2E-01;-9.9E37;0;0", "1.2E-01;8.0E-02;0;999"])
def test_a_reading_that_is_no_number_is_a_source_error_never_stored(reply):
    from sphbench.instruments.errors import InstrumentError

    k, rm = driver([(":MEAS:VOLT?;:MEAS:CURR?;:SOUR:CURR:VLIM:TRIP?;*STB?", reply)])
    with pytest.raises(InstrumentError, match="beyond the 2460's ranges"):
        k.poll()
