"""``sphbench instruments``: what VISA resources and serial ports answer on this machine.

VISA is always reported (its backend, what it lists, or why it lists nothing). Serial
ports are listed with their stable /dev/serial/by-id path (the one to put in bench.toml),
and only those whose USB IDs are an Arduino's are opened to ask for the counter's banner:
opening a port resets a Uno, and another device's port is none of our business (``--all``
probes every one). TCPIP sockets (a 2460 on the LAN) are never listed by VISA: they are
given in bench.toml.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

from sphbench.instruments.arduino_counter import ArduinoCounter, SerialPort, serial_ports
from sphbench.instruments.errors import InstrumentError
from sphbench.instruments.keithley2460 import Keithley2460, open_resource_manager


def visa_lines(backend: str) -> list[str]:
    """What the VISA backend sees, each resource identified, as lines for a person."""
    name = {"@py": "pyvisa-py", "@ivi": "NI-VISA (IVI)"}.get(backend, backend)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # pyvisa-py's hints about optional packages
            rm = open_resource_manager(backend)
    except InstrumentError as exc:  # a missing library is a line, not a traceback
        return [str(exc)]
    try:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # pyvisa-py's hints about optional packages
                listed = rm.list_resources()
            resources = [r for r in listed if not r.upper().startswith("ASRL")]
        except Exception as exc:  # noqa: BLE001 - a backend that cannot list is a line
            return [f"VISA backend {backend} ({name}): cannot list resources ({exc})"]
        lines = [f"VISA backend {backend} ({name}): {len(resources)} resource(s) on USB or GPIB"
                 + ("" if resources else "; a 2460 on the LAN is not listed: give "
                    "TCPIP0::ADDRESS::5025::SOCKET in bench.toml")]
        for res in resources:
            try:
                with Keithley2460(res, rm=rm, timeout_s=1.0) as k:
                    lines.append(f"  {res}: {k.identity}")
            except Exception as exc:  # noqa: BLE001 - report, keep looking
                lines.append(f"  {res}: no SourceMeter ({exc})")
        return lines
    finally:
        rm.close()


def serial_lines(probe_all: bool = False, ports: list[SerialPort] | None = None,
                 probe: Callable[[str], str] | None = None) -> list[str]:
    """Every serial port with its by-id path; the banner of those probed."""
    ports = serial_ports() if ports is None else ports
    probe = probe or _banner
    if not ports:
        return ["serial: no ports (is the Uno plugged in? see docs/bench.md)"]
    lines = [f"serial: {len(ports)} port(s)"]
    for p in ports:
        where = p.by_id or p.device
        ids = f"{p.vid:04x}:{p.pid:04x}" if p.vid is not None else "not USB"
        head = f"  {where}" + (f" ({p.device})" if p.by_id else "") + f" [{ids}]"
        if p.arduino or probe_all:
            lines.append(f"{head}: {probe(where)}")
        else:
            lines.append(f"{head}: {p.description or 'unknown device'}; not an Arduino's USB "
                         "IDs, not opened (--all probes it)")
    return lines


def _banner(port: str) -> str:
    try:
        with ArduinoCounter(port, banner_timeout=3.0) as c:
            b = c.banner
            return (f"sphbench counter, protocol v{b.protocol}, firmware {b.firmware}, "
                    f"{b.counter_hz:g} Hz")
    except InstrumentError as exc:
        return f"no sphbench counter ({exc})"
