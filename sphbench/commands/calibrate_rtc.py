"""``sphbench calibrate-rtc``: measure the DS3231 against the GPS 1 PPS, write its aging
register, measure again; on a bench (``--config``) or the simulated one (``--sim``)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from sphbench.ground.errors import ConfigError
from sphbench.ground.units import parse_duration


def run_calibrate_rtc(config: Path | None, sim: bool, measure: str, seed: int,
                      sets: list[str] | None, sim_faults: str | None, as_json: bool,
                      echo: Callable[[str], None]) -> int:
    from sphbench.acquisition.rtc_calibration import run_calibrate_rtc as calibrate
    from sphbench.ground.config import load_config

    seconds = parse_duration(measure, "--measure")
    say = (lambda *_: None) if as_json else echo
    if sim == (config is not None):
        raise ConfigError("calibrate-rtc: give --config bench.toml (a real bench) or --sim")
    if not sim and (sets or sim_faults):
        raise ConfigError("--set and --sim-faults change the simulated bench: add --sim")
    if sim:
        from sphbench.commands.simsession import start_child_sim_session

        session = start_child_sim_session("max", seed, sets or [], sim_faults)
        try:
            cal = calibrate(session.counter_port, seconds, say)
        finally:
            session.stop()
    else:
        cfg = load_config(config)
        if not cfg.counter:
            raise ConfigError(f"--config {config}: no [instruments] counter")
        cal = calibrate(cfg.counter, seconds, say, cfg.baudrate)
    if as_json:
        echo(json.dumps(cal.as_dict(), indent=2))
    else:
        for note in cal.notes:
            echo(f"note: {note}")
    return 0
