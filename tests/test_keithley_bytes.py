"""The Keithley driver's exact bytes, against a fake transport of (sent, reply) pairs.

The twin tests (test_keithley.py) show the driver works with an instrument that answers as
the 2460 does; these pin what it sends, so a change of the wire is a visible change.
"""

import pytest

from sphbench.instruments.keithley2460 import Keithley2460, KeithleyError, SafeState
from sphbench.instruments.settings import OutOfRange

OK = '0,"No error"'
IDN = "KEITHLEY INSTRUMENTS,MODEL 2460,04686198,1.7.16a"


class FakeResource:
    """Plays a script of (sent, reply) pairs; reply None for a write."""

    def __init__(self, script) -> None:
        self.script = list(script)
        self.closed = False

    def _next(self, text, query):
        assert self.script, f"unexpected {text!r}"
        sent, reply = self.script.pop(0)
        assert text == sent
        assert (reply is not None) == query, f"{text!r}: write/query mismatch"
        return reply

    def write(self, text):
        self._next(text, False)

    def query(self, text):
        return self._next(text, True)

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
