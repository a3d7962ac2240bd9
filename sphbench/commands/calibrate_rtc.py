"""``sphbench calibrate-rtc``: measure the DS3231 against the GPS 1 PPS, write its aging
register, measure again; on a bench (``--config``) or the simulated one (``--sim``)."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path

from sphbench.ground.errors import ConfigError
from sphbench.ground.units import parse_duration


def confirmation(yes: bool, ask: Callable[[str], bool] | None = None,
                 interactive: bool | None = None) -> Callable[[str], bool]:
    """Who says yes to writing the register: --yes, else the person at the terminal
    (``ask``); with neither, a ConfigError before anything is measured."""
    if yes:
        return lambda _question: True
    if interactive is None:
        interactive = sys.stdin.isatty()
    if not interactive or ask is None:
        raise ConfigError("calibrate-rtc writes the DS3231's battery-backed aging register: "
                          "add --yes to write without being asked (there is no terminal to ask)")
    return ask


def run_calibrate_rtc(config: Path | None, sim: bool, measure: str, seed: int,
                      sets: list[str] | None, sim_faults: str | None, as_json: bool,
                      echo: Callable[[str], None], yes: bool = False,
                      ask: Callable[[str], bool] | None = None) -> int:
    from sphbench.acquisition.rtc_calibration import check_measure
    from sphbench.acquisition.rtc_calibration import run_calibrate_rtc as calibrate
    from sphbench.ground.config import load_config

    seconds = parse_duration(measure, "--measure")
    say = (lambda *_: None) if as_json else echo
    if sim == (config is not None):
        raise ConfigError("calibrate-rtc: give --config bench.toml (a real bench) or --sim")
    if not sim and (sets or sim_faults):
        raise ConfigError("--set and --sim-faults change the simulated bench: add --sim")
    check_measure(seconds)
    if sim:
        from sphbench.commands.simsession import start_child_sim_session

        # the drive is never switched on: the bench's time runs from the start
        session = start_child_sim_session("max", seed, sets or [], sim_faults,
                                          hold_until_driven=False)
        try:
            confirm = confirmation(yes, ask)  # (the bench's options checked first)
            cal = calibrate(session.counter_port, seconds, say, confirm=confirm)
        finally:
            session.stop()
    else:
        cfg = load_config(config)
        if not cfg.counter:
            raise ConfigError(f"--config {config}: no [instruments] counter")
        confirm = confirmation(yes, ask)
        cal = calibrate(cfg.counter, seconds, say, cfg.baudrate, confirm=confirm)
    if as_json:
        echo(json.dumps(cal.as_dict(), indent=2))
    else:
        for note in cal.notes:
            echo(f"note: {note}")
    return 0
