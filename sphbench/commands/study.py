"""``sphbench study tolerance``: a Monte-Carlo study of the design over machining and
material tolerances, on Dask; its options' rules and its progress bar."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

from sphbench.ground.errors import EXIT_INTERRUPTED, ConfigError
from sphbench.ground.paths import output_dir, output_file


def check_sizes(n: int, batch: int, workers: int | None) -> None:
    if not 1 <= n <= 10_000_000:
        raise ConfigError(f"--n {n}: give 1 to 10,000,000 variants")
    if not 1 <= batch <= 100_000:
        raise ConfigError(f"--batch {batch}: give 1 to 100,000 variants a task")
    if workers is not None and not 1 <= workers <= 256:
        raise ConfigError(f"--workers {workers}: give 1 to 256")


class _Progress:
    """A terminal progress bar of the variants done and their rate."""

    def __init__(self, total: int) -> None:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeRemainingColumn,
        )

        self.bar = Progress(TextColumn("variants"), BarColumn(), MofNCompleteColumn(),
                            TextColumn("{task.fields[rate]}"), TimeRemainingColumn(),
                            transient=True)
        self.task = self.bar.add_task("study", total=total, rate="")
        self.t0: float | None = None

    def __call__(self, done: int, total: int) -> None:
        if self.t0 is None:
            self.t0 = time.monotonic()
        el = max(time.monotonic() - self.t0, 1e-9)
        self.bar.update(self.task, completed=done, rate=f"{done / el:.0f}/s")


def run_tolerance(n: int, tolerances: Path | None, seed: int, output: Path,
                  scheduler: str | None, workers: int | None, batch: int,
                  sets: list[str] | None, plots: Path | None, as_json: bool,
                  echo: Callable[[str], None]) -> int:
    """The study; exit status EXIT_INTERRUPTED when it stopped before every variant."""
    from sphbench.studies import tolerance as study
    from sphbench.studies.design import design_params

    text = study.DEFAULT_TOLERANCES
    if tolerances is not None:
        try:
            text = tolerances.read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(f"--tolerances {tolerances}: cannot read ({exc.strerror})") from None
        except UnicodeDecodeError as exc:
            raise ConfigError(f"--tolerances {tolerances}: not UTF-8 text (byte {exc.start}); "
                              "save it as UTF-8 (TOML is)") from None
    tol = study.parse_tolerances(text, f"--tolerances {tolerances}" if tolerances else "defaults")
    check_sizes(n, batch, workers)
    output = output_file(output, "-o")
    if plots is not None:
        plots = output_dir(plots, "--plots")
    base = design_params(sets)
    show = None if as_json else _Progress(n)
    try:
        if show is not None:
            show.bar.start()
        result = study.run_study(tol, n, seed, base, scheduler, workers, batch, show)
    finally:
        if show is not None:
            show.bar.stop()
    study.write_parquet(result, output, text)
    s = study.summary(result)
    if plots is not None:
        study.write_plots(result, s["sensitivities"], plots)
    if as_json:
        from sphbench.outputs.results import clean_json

        echo(json.dumps(clean_json(s), indent=2))
    else:
        echo(study.format_summary(s))
        echo(f"rows in {output}")
    return 0 if result.complete else EXIT_INTERRUPTED
