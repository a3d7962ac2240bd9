"""The Keithley 2460 driver against its SCPI twin, through real pyvisa-py sockets."""

import socket

import pytest

from sphbench.instruments.errors import InstrumentTimeout, InstrumentUnreachable, WrongInstrument
from sphbench.instruments.keithley2460 import Keithley2460, KeithleyError, SafeState
from sphbench.sim.twins.bench import SimulatedBench
from sphbench.sim.twins.keithley import KeithleyFaults, KeithleyTwin


@pytest.fixture
def twin():
    t = KeithleyTwin(SimulatedBench(seed=1)).start()
    yield t
    t.stop()


class Raw:
    """A plain socket client, as a third-party program would talk to the instrument."""

    def __init__(self, port):
        self.s = socket.create_connection(("127.0.0.1", port), timeout=2)
        self.f = self.s.makefile("rwb")

    def send(self, text):
        self.f.write(text.encode() + b"\n")
        self.f.flush()

    def ask(self, text):
        self.send(text)
        return self.f.readline().decode().strip()

    def errors(self):
        out = []
        while True:
            code, msg = self.ask("SYST:ERR?").split(",", 1)
            if int(code) == 0:
                assert msg == '"No error"'
                return out
            out.append(int(code))


def test_scripted_raw_scpi_session(twin):
    r = Raw(twin.port)
    assert r.ask("*idn?") == "KEITHLEY INSTRUMENTS,MODEL 2460,04686198,1.7.16a"
    assert r.ask("*LANG?") == "SCPI"
    r.send("*RST;:stat:pres;:*CLS;")
    assert r.errors() == []
    r.send(":SOUR:FUNC CURR")
    assert r.ask(":source:function?") == "CURR"
    r.send(":SOUR:CURR:LEV 0.08")
    r.send("SOUR:current:VLIM 2")
    assert r.ask(":sour:curr?") == "8.000000E-02"
    assert r.ask(":SOURce:CURRent:VLIMit:LEVel?") == "2.000000E+00"
    r.send(":SENS:FUNC 'VOLT';:SENS:VOLT:NPLC 1;")
    assert r.ask(':SENS:FUNC?') == '"VOLT:DC"'
    assert r.ask(":sens:volt:nplc?;:OUTP?") == "1.000000E+00;0"
    r.send(":OUTP 1")
    assert r.ask(":OUTPut:STATe?") == "1"
    assert float(r.ask(":READ?")) > 0
    three = r.ask(':READ? "defbuffer1",READ,SOUR,REL').split(",")
    assert len(three) == 3 and float(three[1]) == pytest.approx(0.08)
    assert int(r.ask(":TRAC:ACT?")) == 2
    assert len(r.ask(':TRAC:DATA? 1,2,"defbuffer1",READ,SOUR').split(",")) == 4
    assert r.errors() == []
    r.send(":BOGus:COMMand 1")
    r.send(":SOUR:CURR 9")  # beyond the 7 A range
    r.send(":SENS:VOLT:NPLC 50")
    r.send(":OUTP MAYBE")
    r.send(":SOUR:CURR")
    r.send(":SOUR:CURR abc")
    assert r.errors() == [-113, -222, -222, -224, -109, -104]
    assert r.ask(":sour:curr?") == "8.000000E-02"  # a refused value leaves the level alone
    assert r.ask(":SYST:ERR:COUN?") == "0"
    for _ in range(40):
        r.send(":NOPE")
    codes = r.errors()
    assert codes[-1] == -350 and len(codes) < 40


def test_driver_configures_sources_and_measures(twin):
    with Keithley2460(twin.resource) as k:
        assert k.identity.model == "2460"
        k.configure_current_source(vlim=2.0)
        k.set_current(0.08)
        k.output(True)
        v, i = k.measure()
        assert i == pytest.approx(0.08)
        assert 0.05 < v < 0.5
        assert not k.limit_tripped()
        assert k.poll()[1:] == (pytest.approx(0.08), False, False)
        with pytest.raises(KeithleyError) as err:
            k.checked(":SOUR:CURR:VLIM 500")
        assert err.value.code == -222
        k.write(":NOT:A:COMMAND")
        assert k.poll()[3] is True  # the status byte says the error queue has something
        assert k.errors() == [(-113, "Undefined header")]
    assert not twin.state.output  # safe state: output off
    assert not twin.bench.output_on


def test_exit_state_can_hold_the_drive(twin):
    with Keithley2460(twin.resource, safe_state=SafeState(True, 0.05)) as k:
        k.configure_current_source(2.0)
        k.set_current(0.08)
        k.output(True)
    assert twin.state.output and twin.state.level == pytest.approx(0.05)


def test_compliance_when_the_voltage_limit_is_too_low(twin):
    with Keithley2460(twin.resource) as k:
        k.configure_current_source(vlim=0.05)
        k.set_current(0.1)
        k.output(True)
        assert k.limit_tripped()
        _, i = k.measure()
        assert i < 0.1 * 0.5


@pytest.mark.parametrize("model,ok", [("2450", True), ("2461", True), ("2400", False)])
def test_other_models(model, ok):
    t = KeithleyTwin(SimulatedBench(), model=model).start()
    try:
        k = Keithley2460(t.resource)
        if ok:
            with pytest.warns(UserWarning, match=model):
                k.open()
            k.close()
        else:
            with pytest.raises(WrongInstrument, match="2400"):
                k.open()
    finally:
        t.stop()


def test_tsp_mode_is_an_error_saying_how_to_switch():
    t = KeithleyTwin(SimulatedBench(), language="TSP").start()
    try:
        with pytest.raises(WrongInstrument, match="switch it to SCPI"):
            Keithley2460(t.resource, timeout_s=0.3).open()
    finally:
        t.stop()


def test_timeout_names_the_resource():
    t = KeithleyTwin(SimulatedBench(), faults=KeithleyFaults(timeout_at=[0.0])).start()
    try:
        with pytest.raises(InstrumentTimeout, match=t.resource.replace(".", r"\.")):
            Keithley2460(t.resource, timeout_s=0.3).open()
    finally:
        t.stop()


def test_unreachable_resource():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with pytest.raises(InstrumentUnreachable, match=str(port)):
        Keithley2460(f"TCPIP0::127.0.0.1::{port}::SOCKET", timeout_s=0.5).open()
