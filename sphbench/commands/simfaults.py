"""The ``--sim-faults`` spec language: comma-separated ``NAME=RATE`` or ``NAME@TIME[;TIME]``
(the workflow's: the twins only hold the faults it builds).

Rates are per protocol line, or per passage for miss and double (0 to 1); times are
simulated seconds with an optional unit (s, m, h), several joined by ``;``. Names: garble,
truncate, badcrc, drop, miss, double, sensor-garbage (rates; sensor-garbage per temperature
reading); noise, reset, unplug, vanish, block, sensor-silent (the DS3231 answers nothing for
10 simulated minutes), keithley-timeout, keithley-drop, keithley-error, keithley-babble (a
300 kB reply), keithley-garble (a reply with a non-ASCII byte), pps-lost (the GPS receiver sends no pulse
for 10 simulated minutes), pps-jump (one pulse 2 ms off: a receiver glitch) (times). See docs/reliability.md.
Example: ``drop=1e-3,garble=1e-3,reset@2h,unplug@30m;5h``.
"""

from __future__ import annotations

from sphbench.ground.errors import ConfigError
from sphbench.ground.units import parse_duration
from sphbench.sim.twins.counter import CounterFaults
from sphbench.sim.twins.keithley import KeithleyFaults
from sphbench.sim.twins.session import SimFaults

RATES = {"garble": "garble_rate", "truncate": "truncate_rate", "badcrc": "bad_crc_rate",
         "drop": "drop_rate", "miss": "miss_rate", "double": "double_rate",
         "sensor-garbage": "sensor_garbage_rate"}
TIMES = {"noise": ("counter", "noise_burst_at"), "reset": ("counter", "reset_at"),
         "unplug": ("counter", "unplug_at"), "vanish": ("counter", "vanish_at"),
         "block": ("counter", "block_at"), "sensor-silent": ("counter", "sensor_silent_at"),
         "hostile": ("counter", "hostile_at"), "pps-lost": ("counter", "pps_lost_at"),
         "pps-jump": ("counter", "pps_jump_at"),
         "keithley-timeout": ("keithley", "timeout_at"), "keithley-drop": ("keithley", "drop_at"),
         "keithley-error": ("keithley", "error_at"), "keithley-babble": ("keithley", "babble_at"),
         "keithley-garble": ("keithley", "garble_at")}
class FaultSpecError(ConfigError):
    """A --sim-faults spec that does not parse; the message names the bad item."""


def _time(text: str, item: str) -> float:
    """Simulated seconds of one fault time: the one duration grammar (sphbench.ground.units), a
    bare number being seconds here (``reset@300``)."""
    return parse_duration(text.strip(), f"--sim-faults {item}: time", bare_unit="s")


def parse_fault_spec(spec: str) -> SimFaults:
    """The twins' faults from a ``--sim-faults`` spec; FaultSpecError naming a bad item."""
    counter, keithley = CounterFaults(), KeithleyFaults()
    for item in (s.strip() for s in spec.split(",")):
        if not item:
            continue
        if "=" in item:
            name, text = item.split("=", 1)
            if name not in RATES:
                raise FaultSpecError(f"--sim-faults {item}: unknown rate fault {name!r}; known: "
                                     + ", ".join(RATES))
            try:
                rate = float(text)
            except ValueError:
                raise FaultSpecError(f"--sim-faults {item}: rate must be a number") from None
            if not 0 <= rate <= 1:
                raise FaultSpecError(f"--sim-faults {item}: rate must lie between 0 and 1")
            setattr(counter, RATES[name], rate)
        elif "@" in item:
            name, text = item.split("@", 1)
            if name not in TIMES:
                raise FaultSpecError(f"--sim-faults {item}: unknown timed fault {name!r}; known: "
                                     + ", ".join(TIMES))
            target, attr = TIMES[name]
            obj = counter if target == "counter" else keithley
            getattr(obj, attr).extend(sorted(_time(t, item) for t in text.split(";")))
        else:
            raise FaultSpecError(f"--sim-faults {item}: expected NAME=RATE or NAME@TIME")
    return SimFaults(counter, keithley)
