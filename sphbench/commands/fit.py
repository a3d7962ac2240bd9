"""``sphbench fit SWEEP.h5``: the model's parameters identified from a sweep."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from sphbench.ground.paths import output_file


def run_fit(run: Path, free: str | None, save: Path | None, as_json: bool,
            echo: Callable[[str], None]) -> int:
    from sphbench.analysis.model_fit import fit_run, format_fit, write_parameters

    names = None if free is None else [x.strip() for x in free.split(",") if x.strip()]
    if save is not None:
        save = output_file(save, "--save")
    result = fit_run(run, names)
    if save is not None:
        from sphbench.sim.model.flexure import FlexureParams

        write_parameters(result, save, FlexureParams().E)
    if as_json:
        from sphbench.outputs.results import clean_json

        echo(json.dumps(clean_json(result.as_dict()), indent=2))
    else:
        echo(format_fit(result))
    return 0
