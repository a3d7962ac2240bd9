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


def test_pymeasure_keithley2450_reads_every_property_with_an_empty_error_queue(twin):
    """Every readable property of PyMeasure's Keithley2450, one by one; after each the error
    queue must be empty. The mean/max/min/std helpers index the statistics reply as a list;
    the 2450 answers one number, so PyMeasure itself cannot read those from a real one."""
    pymeasure = pytest.importorskip("pymeasure.instruments.keithley")
    import warnings

    k = pymeasure.Keithley2450(twin.resource, read_termination="\n", write_termination="\n",
                               timeout=2000)
    k.ask(":READ?")  # something in the buffer for the buffer properties
    cls = type(k)
    names = sorted(n for n in dir(cls) if isinstance(getattr(cls, n, None), property))
    helpers = {f"{s}_{q}" for s in ("mean", "max", "min", "std")
               for q in ("voltage", "current", "resistance")}
    bad = []
    for name in names:
        if name in helpers or name in ("error",):
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            getattr(k, name)
        reply = k.ask(":SYST:ERR?")
        if not reply.startswith("0,"):
            bad.append((name, reply))
    assert len(names) - len(helpers) > 35
    assert bad == []
    k.wires = 4
    assert k.wires == 4
    k.beep(1000, 0.1)
    k.use_rear_terminals()
    assert k.ask(":ROUT:TERM?") == "REAR"
    k.use_front_terminals()
    k.compliance_current = 0.01
    assert k.compliance_current == pytest.approx(0.01)
    k.current_filter_type = "MOV"
    assert k.current_filter_type == "MOV"
    assert k.ask(":SYST:ERR?").startswith("0,")
    k.adapter.close()


def test_standard_event_status_per_ieee_488_2(twin):
    r = Raw(twin.port)
    assert r.ask("*ESR?") == "0"
    r.send(":BOGus")  # command error -113: CME, bit 5
    assert r.ask("*ESR?") == "32"
    assert r.ask("*ESR?") == "0"  # reading clears it
    r.send(":SOUR:CURR 99")  # execution error -222: EXE, bit 4
    r.send("*ESE 16")
    assert r.ask("*ESE?") == "16"
    assert int(r.ask("*STB?")) & 32  # ESB: an enabled event is set
    r.send("*SRE 32")
    assert int(r.ask("*STB?")) & 64  # MSS follows the enabled summary bits
    r.send("*CLS")
    assert r.ask("*ESR?") == "0" and r.ask("*STB?") == "0"
    assert r.errors() == []


def test_what_qcodes_keithley2450_exercises(twin):
    """The behaviours QCoDeS's driver tests use, as raw SCPI: function switching, sense count,
    NPLC, source delay, line frequency, buffer elements, 4-wire sense, a sweep into the
    buffer read back with :TRACe:DATA?."""
    r = Raw(twin.port)
    r.send("*RST")
    assert r.ask(":SOUR:FUNC?") == "VOLT" and r.ask(":SENS:FUNC?") == '"CURR:DC"'
    r.send(":SOUR:FUNC CURR")
    r.send(':SENS:FUNC "RES"')
    assert r.ask(":SENS:FUNC?") == '"RES"'
    r.send(':SENS:FUNC "VOLT"')
    r.send(":SENS:COUNT 5")
    assert r.ask(":SENS:COUN?") == "5"
    r.send(":SENS:VOLT:NPLC 0.5")
    assert float(r.ask(":SENS:VOLT:NPLC?")) == 0.5
    r.send(":SOUR:CURR:DEL 0.02")
    assert float(r.ask(":SOUR:CURR:DEL?")) == pytest.approx(0.02)
    assert r.ask(":SYST:LFR?") in ("50", "60")
    r.send(":SENS:RES:RSEN ON")
    assert r.ask(":SENS:RES:RSEN?") == "1"
    r.send(":SOUR:CURR:VLIM 2;:OUTP ON")
    r.send(":TRAC:CLE")
    r.send(':SOUR:SWE:CURR:LIN 0.01, 0.1, 10, 0, 1, BEST, OFF, OFF, "defbuffer1"')
    r.send(":INIT;*WAI")
    assert r.ask(":TRAC:ACT:END?") == "10"
    rows = r.ask(":TRACe:DATA? 1, 10, 'defbuffer1', READ, SOUR").split(",")
    sources = [float(x) for x in rows[1::2]]
    assert sources == pytest.approx([0.01 * k for k in range(1, 11)])
    assert all(float(v) > 0 for v in rows[0::2])  # the motor's voltage rises with the current
    assert r.errors() == []


def test_docs_scpi_lists_every_command_the_twin_answers():
    from pathlib import Path

    from sphbench.sim.twins.keithley import scpi_rows

    page = (Path(__file__).parent.parent / "docs" / "scpi.md").read_text()
    missing = [header for header, _, _ in scpi_rows() if header not in page]
    assert not missing, f"docs/scpi.md lacks {missing}; regenerate the table"
    # every row says what the twin does: the handlers carry their own docstrings
    assert all(doc for _, _, doc in scpi_rows())


def test_an_endless_line_is_refused_in_bounded_memory(twin):
    """A client that sends megabytes without LF: the twin reads it in bounded pieces, queues
    -223 and answers the next command (issue 22, item 13)."""
    r = Raw(twin.port)
    r.f.write(b"X" * 5_000_000 + b"\n")
    r.f.flush()
    assert r.ask("*IDN?").startswith("KEITHLEY")
    assert r.errors() == [-223]


def test_a_source_list_is_bounded_and_never_copied_whole(twin):
    """:SOUR:LIST:CURR:APP holds the 2460's 2500 points and no more (-225), in place."""
    r = Raw(twin.port)
    r.send(":SOUR:LIST:CURR 0.01")
    assert r.errors() == []  # (a reply: the twin has taken the list)
    held = twin.state.source_list
    for _ in range(2499 // 100):
        r.send(":SOUR:LIST:CURR:APP " + ",".join(["0.02"] * 100))
    r.send(":SOUR:LIST:CURR:APP " + ",".join(["0.02"] * 99))
    assert r.errors() == [] and len(twin.state.source_list) == 2500
    assert twin.state.source_list is held  # appended in place
    r.send(":SOUR:LIST:CURR:APP 0.03")
    assert r.errors() == [-225] and len(twin.state.source_list) == 2500


def test_a_client_that_resets_its_connection_leaves_no_traceback(twin, capfd):
    import struct

    for _ in range(3):
        s = socket.create_connection(("127.0.0.1", twin.port), timeout=2)
        s.sendall(b"*IDN?\n" * 200)  # replies pending when the client resets
        s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        s.close()  # an RST, not a FIN
    r = Raw(twin.port)
    assert r.ask("*IDN?").startswith("KEITHLEY")  # the twin still serves
    assert "Traceback" not in capfd.readouterr().err
