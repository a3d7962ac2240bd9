"""``bench.toml``: where the instruments are, the drive, and a description of the bench.

See ``bench.example.toml`` at the top of the repository for every key with its unit.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from sphbench.ground.errors import ConfigError
from sphbench.ground.quantities import COUNTER_HZ, TORQUE_CONSTANT_NM_PER_A

MAX_CURRENT_A = 1.05  # the 1 A range; the 2460 goes to 7 A but the motor never needs it
MAX_VLIM_V = 100.0


@dataclass
class BenchConfig:
    """Attributes (SI units):
    keithley: VISA resource of the SourceMeter.
    counter: serial port or pyserial URL of the counter (a /dev/serial/by-id path is best).
    baudrate: counter baud rate (bit/s).
    visa_backend: pyvisa backend ("@py" for pyvisa-py, "@ivi" for NI-VISA).
    current_a: nominal drive current (A).
    vlim_v: voltage limit (V).
    max_current_a: highest current sphbench will ever set (A).
    exit_state: "off", or "hold" to leave the output on at the nominal current.
    torque_constant_nm_per_a: motor torque constant k_t (N m/A), for the energy estimate.
    counter_hz: counter frequency (Hz); acquisition refuses a counter whose banner differs.
    reference: how the reference is made ("index" or "homing").
    drive_poll_s: counter seconds between drive readings (s).
    position_div, position_every: position samples per turn, one turn in this many.
    give_up_s: host seconds without any line from the counter before the run stops (s).
    description: operator, oscillator, notes.
    """

    keithley: str = ""
    counter: str = ""
    baudrate: int = 500000
    visa_backend: str = "@py"
    current_a: float = 0.08
    vlim_v: float = 2.0
    max_current_a: float = 0.5
    exit_state: str = "off"
    torque_constant_nm_per_a: float = TORQUE_CONSTANT_NM_PER_A
    counter_hz: float = COUNTER_HZ
    reference: str = "index"
    drive_poll_s: float = 10.0
    position_div: int = 1
    position_every: int = 64
    give_up_s: float = 600.0
    description: dict[str, str] = field(default_factory=dict)
    source_text: str = ""

    def check_current(self, current_a: float, what: str = "current") -> None:
        """The one home of the drive's limit: every current sphbench sets (the nominal, each
        sweep step, every step of a resumed plan) must be finite, above 0 and at most
        ``max_current_a``. ConfigError naming ``what`` otherwise. (The driver checks the
        2460's own range, ±7 A, as a wire rule; this is the bench's.)"""
        if not (isinstance(current_a, int | float) and not isinstance(current_a, bool)
                and math.isfinite(current_a) and 0 < current_a <= self.max_current_a):
            shown = f"{current_a * 1e3:g} mA" if isinstance(current_a, int | float) else repr(current_a)
            raise ConfigError(f"{what} {shown}: must be above 0 and at most max_current_a "
                              f"{self.max_current_a * 1e3:g} mA")

    def validate(self) -> None:
        if not (math.isfinite(self.max_current_a) and 0 < self.max_current_a <= MAX_CURRENT_A):
            raise ConfigError(f"max_current_a {self.max_current_a:g} A: must be above 0 and at "
                              f"most the {MAX_CURRENT_A} A this motor setup allows")
        self.check_current(self.current_a, "current")
        if not 0.02 <= self.vlim_v <= MAX_VLIM_V:  # (False for NaN too)
            raise ConfigError(f"voltage limit {self.vlim_v:g} V: must be 0.02 to {MAX_VLIM_V:g} V")
        if self.exit_state not in ("off", "hold"):
            raise ConfigError(f"exit_state {self.exit_state!r}: use off or hold")
        # every number finite and positive: a NaN passes a "<= 0" test and then silently
        # stops what it paces (NaN drive_poll_s: no drive reading ever again)
        for name, unit, hi in (("torque_constant_nm_per_a", "N m/A", 1.0),
                               ("counter_hz", "Hz", 1e9), ("drive_poll_s", "s", 86400.0),
                               ("give_up_s", "s", 30 * 86400.0)):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0 < value <= hi):
                raise ConfigError(f"{name} {value!r}: must be a positive finite number of {unit}, "
                                  f"at most {hi:g}")
        if not 300 <= self.baudrate <= 4_000_000:
            raise ConfigError(f"baudrate {self.baudrate}: must be 300 to 4000000 bit/s (the "
                              "firmware speaks 500000)")
        if not self.visa_backend.startswith("@") or not self.visa_backend[1:].isidentifier():
            raise ConfigError(f"visa_backend {self.visa_backend!r}: use @py (pyvisa-py) or @ivi "
                              "(NI-VISA)")
        for name in ("position_div", "position_every"):
            if not 0 <= getattr(self, name) <= 4096:
                raise ConfigError(f"{name} {getattr(self, name)}: must be 0 to 4096")
        if self.reference not in ("index", "homing"):
            raise ConfigError(f"reference {self.reference!r}: use index or homing")


_SECTIONS = {
    "instruments": {"keithley": str, "counter": str, "baudrate": int, "visa_backend": str},
    "drive": {"current_a": float, "vlim_v": float, "max_current_a": float, "exit_state": str,
              "drive_poll_s": float},
    "motor": {"torque_constant_nm_per_a": float},
    "counter": {"counter_hz": float, "reference": str, "position_div": int,
                "position_every": int, "give_up_s": float},
}


def load_config(path: Path) -> BenchConfig:
    """Read and validate a bench.toml; every problem is one ConfigError line."""
    if Path(path).exists() and not Path(path).is_file() and not Path(path).is_dir():
        # a FIFO or a device would block the read for ever
        raise ConfigError(f"{path}: not a regular file; give a bench.toml")
    try:
        text = Path(path).read_text()
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file (see bench.example.toml)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read ({exc})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    cfg = BenchConfig(source_text=text)
    for section, body in data.items():
        if section == "bench":
            if not isinstance(body, dict):
                raise ConfigError(f"{path}: [bench] must be a table")
            cfg.description = {str(k): str(v) for k, v in body.items()}
            continue
        if section not in _SECTIONS or not isinstance(body, dict):
            raise ConfigError(f"{path}: unknown section [{section}]; known: bench, "
                              + ", ".join(_SECTIONS))
        for key, value in body.items():
            kind = _SECTIONS[section].get(key)
            if kind is None:
                raise ConfigError(f"{path}: unknown key {key!r} in [{section}]")
            if kind is float and isinstance(value, int | float) and not isinstance(value, bool):
                value = float(value)
            if not isinstance(value, kind) or isinstance(value, bool):
                raise ConfigError(f"{path}: [{section}] {key} must be a {kind.__name__}")
            setattr(cfg, key, value)
    try:
        cfg.validate()
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    return cfg
