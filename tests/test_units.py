"""Values with units on the command line: short and spelled-out forms, and --set with a unit."""

import pytest

from sphbench.ground.errors import ConfigError
from sphbench.ground.units import parse_current, parse_duration, parse_quantity
from sphbench.studies.design import design_params


@pytest.mark.parametrize("text,amps", [("0.08", 0.08), ("0.08A", 0.08), ("80m", 0.08),
                                       ("80mA", 0.08), ("80 mA", 0.08), ("500u", 5e-4),
                                       ("500uA", 5e-4)])
def test_currents(text, amps):
    assert parse_current(text) == pytest.approx(amps)


@pytest.mark.parametrize("text,seconds", [("90s", 90), ("90sec", 90), ("90 seconds", 90),
                                          ("30m", 1800), ("30min", 1800), ("30 minutes", 1800),
                                          ("2h", 7200), ("2hr", 7200), ("2 hours", 7200),
                                          ("1d", 86400), ("1day", 86400), ("2days", 172800)])
def test_durations(text, seconds):
    assert parse_duration(text) == pytest.approx(seconds)


@pytest.mark.parametrize("text", ["30", "30parsecs", "-5m"])
def test_bad_durations(text):
    with pytest.raises(ConfigError):
        parse_duration(text)


def test_set_takes_a_unit_where_the_parameter_has_one():
    p = design_params(["L=112mm", "E=210GPa", "mass=1790g", "r=500um"])
    assert (p.L, p.E, p.mass, p.r) == pytest.approx((0.112, 210e9, 1.79, 5e-4))
    assert parse_quantity("L", "0.112", "m") == 0.112
    with pytest.raises(ConfigError, match="takes a bare number"):
        design_params(["nu=3mm"])
    with pytest.raises(ConfigError, match=r"takes SI \(kg m\^2\)"):
        design_params(["I=3mm"])
    with pytest.raises(ConfigError, match="not a value for L"):
        design_params(["L=112furlongs"])


def test_the_simulator_set_takes_flexure_units_too():
    from sphbench.commands.simsession import start_sim_session

    s = start_sim_session("max", 0, ["flexure.L=112mm", "flexure.E=210GPa"])
    try:
        assert (s.params.flexure.L, s.params.flexure.E) == pytest.approx((0.112, 210e9))
    finally:
        s.stop()
    with pytest.raises(ConfigError, match="SI units"):
        start_sim_session("max", 0, ["motor.resistance=1.2ohm"])
