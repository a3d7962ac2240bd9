"""The simulated bench as the command line starts it (``acquire --sim``, ``sim serve``):
options as the user typed them, checked, into a running SimSession."""

from __future__ import annotations

from sphbench.errors import ConfigError
from sphbench.sim.model.flexure import PARAM_UNITS
from sphbench.units import parse_quantity


def start_sim_session(speed: str = "1", seed: int = 0, sets: list[str] | None = None,
                      sim_faults: str | None = None, firmware: bool = False,
                      keithley_port: int = 0, profile: str = "default"):
    """Start the bench and its twins; every bad option is a one-line ConfigError.

    ``speed`` is a factor of real time or ``max``; ``sets`` are ``NAME=VALUE`` overrides of
    the simulator's parameters (docs/simulator.md); ``sim_faults`` the fault spec
    (docs/reliability.md); ``keithley_port`` the SCPI twin's TCP port (0: any free);
    ``profile`` a named set of parameters (sim.twins.bench.PROFILES) that ``sets`` override.
    """
    from sphbench.sim.twins.bench import PROFILES, BenchParams, parse_speed, profile_overrides
    from sphbench.sim.twins.faults import parse_fault_spec
    from sphbench.sim.twins.firmware import FirmwareMissing
    from sphbench.sim.twins.session import SimSession

    try:
        speed_factor = parse_speed(speed)
    except ValueError:
        raise ConfigError(f"--speed {speed}: give a positive factor or max") from None
    try:
        values = profile_overrides(profile)
    except KeyError:
        raise ConfigError(f"--profile {profile}: unknown bench profile; use one of "
                          f"{', '.join(PROFILES)}") from None
    for item in sets or []:
        if "=" not in item:
            raise ConfigError(f"--set {item}: expected NAME=VALUE")
        k, v = (s.strip() for s in item.split("=", 1))
        group, _, name = k.partition(".")
        if group == "flexure" and name in PARAM_UNITS:
            v = repr(parse_quantity(k, v, PARAM_UNITS[name]))
        values[k] = v
    keithley_model = values.pop("keithley.model", "2460")
    try:
        params = BenchParams().with_overrides(values)
    except KeyError as exc:
        raise ConfigError(f"--set {exc.args[0]}: unknown simulator parameter; see "
                          "docs/simulator.md") from None
    except ValueError as exc:
        raise ConfigError(f"--set: bad value ({exc}); give numbers in SI units (flexure.* "
                          "also take a unit: flexure.L=112mm)") from None
    try:
        faults = parse_fault_spec(sim_faults) if sim_faults else None
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    counter_faults = faults and any(
        v for k, v in vars(faults.counter).items()
        if k not in ("unplug_wall_s", "block_s", "sensor_silent_at", "sensor_silent_s"))
    if firmware and counter_faults:
        raise ConfigError("--firmware runs the real sketch: serial-line faults need the Python "
                          "counter twin (drop --firmware)")
    try:
        return SimSession(params, seed=seed, speed=speed_factor, faults=faults,
                          keithley_model=keithley_model, keithley_port=keithley_port,
                          firmware=firmware).start()
    except FirmwareMissing as exc:
        raise ConfigError(f"--firmware: {exc}") from None
