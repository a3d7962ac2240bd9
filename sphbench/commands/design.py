"""``sphbench design`` and ``sphbench orbits``: the design numbers of the flexure oscillator
(paper section 3.2) and the circular orbits of a law, from the analytical model."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from sphbench.ground.errors import ConfigError
from sphbench.ground.paths import output_dir


def run_design(sets: list[str] | None, config: Path | None, as_json: bool, plots: Path | None,
               tune: bool, free: str | None, target: list[str] | None,
               echo: Callable[[str], None]) -> int:
    """The design report, its JSON, its figures, or a tuning of the geometry."""
    from sphbench.studies import design as dz

    params = dz.design_params(sets, config)
    if (free or target) and not tune:
        raise ConfigError("--free and --target belong to --tune")
    if tune:
        if not free:
            raise ConfigError("--tune needs --free, the parameters it may move (e.g. Ly,Lz)")
        result = dz.tune(params, dz.parse_free(free), dz.parse_targets(target or []))
        echo(json.dumps(result, indent=2) if as_json else dz.format_tune(result))
        return 0
    if plots is not None:
        output_dir(plots, "--plots")
    result = dz.compute(params)
    if plots is not None:
        dz.write_plots(params, plots)
    if as_json:
        echo(json.dumps(result, indent=2))
    else:
        echo(dz.format_report(result))
        if plots is not None:
            echo(f"figures written to {plots}/")
    return 0


def run_orbits(law: str, theta: str, sets: list[str] | None, as_json: bool,
               echo: Callable[[str], None]) -> int:
    """Circular-orbit period, isochronism defect and daily rate against theta (degrees)."""
    from sphbench.studies import design as dz

    params = dz.design_params(sets, None)
    t0, rows = dz.orbit_table(law, dz.parse_thetas(theta), params)
    echo(json.dumps(rows, indent=2) if as_json else dz.format_orbits(law, t0, rows))
    return 0
