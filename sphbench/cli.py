"""The ``sphbench`` command line. Each command is a thin layer over a module that does the work.

User mistakes end as one line on stderr (``sphbench: error: ...``) and a distinct exit
status: 2 usage, 3 data, 4 instrument (``sphbench.errors``; README, "Exit status").
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path
from typing import Annotated

import typer

from sphbench.errors import (
    EXIT_INSTRUMENT,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_USAGE,
    ConfigError,
    SphbenchError,
)
from sphbench.instruments.errors import InstrumentError

SENSOR_LAG_MAX_S = 6 * 3600.0  # --sensor-lag beyond this is a mistyped unit, not a lag

app = typer.Typer(
    help="Acquisition and analysis for a spherical oscillator time base.",
    no_args_is_help=True,
    add_completion=True,  # --install-completion, --show-completion
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # plain help: flags shown as flags, not as taking a <bool>
)
sim_app = typer.Typer(help="The simulated bench.", no_args_is_help=True, rich_markup_mode=None)
app.add_typer(sim_app, name="sim")
study_app = typer.Typer(help="Studies of the design.", no_args_is_help=True, rich_markup_mode=None)
app.add_typer(study_app, name="study")

SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", help="Override a parameter, NAME=VALUE in SI units; lengths, moduli "
                 "and masses may carry a unit (L=112mm, E=210GPa). Repeatable."),
]
ProfileOption = Annotated[
    str,
    typer.Option("--profile", help="Simulated bench profile (docs/simulator.md): default, "
                 "quiet (no noise, constant temperature) or lab (a 2 K daily swing, noisier); "
                 "--set overrides it."),
]


def _version(value: bool) -> None:
    if value:
        from sphbench import __version__

        typer.echo(f"sphbench {__version__}")
        raise typer.Exit(0)


@app.callback()
def _root(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                          help="Print the version and exit.")] = False,
) -> None:
    """Acquisition and analysis for a spherical oscillator time base."""


@app.command()
def design(
    set_: SetOption = None,
    config: Annotated[
        Path | None, typer.Option("--config", help="TOML file of design parameters (SI units).")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the results as JSON.")] = False,
    plots: Annotated[
        Path | None, typer.Option("--plots", help="Directory for PNG figures 12 to 23.")
    ] = None,
    tune_: Annotated[bool, typer.Option("--tune", help="Find the geometry change that meets "
                                        "the --target values with the --free parameters.")] = False,
    free: Annotated[str | None, typer.Option("--free", help="Parameters --tune may move: "
                                             "some of L, Lp, r, Ly, Lz.")] = None,
    target: Annotated[list[str] | None, typer.Option(
        "--target", help="NAME=VALUE: isochronism=0 (s/day at 5 deg), period=230ms, rate=0, "
        "position:i-down=0. Repeatable.")] = None,
) -> None:
    """Design numbers of the flexure oscillator (paper section 3.2) from the analytical model."""
    from sphbench import design as dz
    from sphbench.paths import output_dir

    params = dz.design_params(set_, config)
    if (free or target) and not tune_:
        raise ConfigError("--free and --target belong to --tune")
    if tune_:
        if not free:
            raise ConfigError("--tune needs --free, the parameters it may move (e.g. Ly,Lz)")
        result = dz.tune(params, dz.parse_free(free), dz.parse_targets(target or []))
        typer.echo(json.dumps(result, indent=2) if as_json else dz.format_tune(result))
        return
    if plots is not None:
        output_dir(plots, "--plots")
    result = dz.compute(params)
    if plots is not None:
        dz.write_plots(params, plots)
    if as_json:
        typer.echo(json.dumps(result, indent=2))
    else:
        typer.echo(dz.format_report(result))
        if plots is not None:
            typer.echo(f"figures written to {plots}/")


@app.command()
def orbits(
    law: Annotated[
        str, typer.Option("--law", help="Restoring law: linear, scissors, springs or design.")
    ] = "design",
    theta: Annotated[
        str, typer.Option("--theta", help="Comma-separated tilt angles theta, in degrees.")
    ] = "1,2,5,10",
    set_: SetOption = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the results as JSON.")] = False,
) -> None:
    """Circular-orbit period, isochronism defect and daily rate against theta."""
    from sphbench import design as dz

    params = dz.design_params(set_, None)
    t0, rows = dz.orbit_table(law, dz.parse_thetas(theta), params)
    typer.echo(json.dumps(rows, indent=2) if as_json else dz.format_orbits(law, t0, rows))


@app.command()
def acquire(
    hours: Annotated[float | None, typer.Option(help="Run length in hours of counter time "
                                                "(fractional allowed); default: until Ctrl-C.")] = None,
    sim: Annotated[bool, typer.Option("--sim", help="Run against the simulated bench.")] = False,
    config: Annotated[Path | None, typer.Option(help="Bench configuration (bench.toml).")] = None,
    output: Annotated[Path | None, typer.Option("-o", "--output", help="Run file (HDF5); "
                                                "default run-<UTC start>.h5.")] = None,
    current: Annotated[str | None, typer.Option(help="Drive current: amperes (0.08, 0.08A) "
                                                "or mA (80m, 80mA).")] = None,
    vlim: Annotated[float | None, typer.Option(help="Source voltage limit, volts.")] = None,
    sweep: Annotated[str | None, typer.Option(help="Isochronism sweep currents, e.g. "
                                              "60m,70m,80m or 60mA,70mA (A, or mA).")] = None,
    dwell: Annotated[str | None, typer.Option(help="Time per sweep step with a unit: 30m or "
                                              "30min (minutes), 90s, 2h, 1d.")] = None,
    settle: Annotated[str | None, typer.Option(help="Settling time at the start of each step, "
                                               "with a unit (5m, 5min, 300s).")] = None,
    speed: Annotated[str | None, typer.Option(help="Simulated time per wall second (times "
                                              "real time), or max; default 1 (a resumed "
                                              "simulated run: its own).")] = None,
    seed: Annotated[int | None, typer.Option(help="Simulator seed (integer, default 0).")] = None,
    set_: SetOption = None,
    profile: ProfileOption = "default",
    sim_faults: Annotated[str | None, typer.Option("--sim-faults", help="Faults to inject, "
                                                   "see docs/reliability.md.")] = None,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="Check config and instruments; "
                                          "change nothing.")] = False,
    resume: Annotated[Path | None, typer.Option(help="Continue an interrupted run file.")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", help="Only warnings and the summary instead of the live "
                                        "display.")] = False,
    firmware: Annotated[bool, typer.Option("--firmware", help="With --sim: run the compiled "
                                           "counter firmware in simavr.")] = False,
    watch: Annotated[int | None, typer.Option("--watch", help="Also serve the live dashboard "
                                              "on this port (e.g. 8050) of 127.0.0.1.")] = None,
    position: Annotated[str | None, typer.Option("--position", help="The bench's position, "
                                                 "recorded with the run: i-up (the paper's), "
                                                 "i-down, k-down, j-down, k-up, j-up, or the "
                                                 "direction of gravity gi,gj,gk.")] = None,
    positions: Annotated[str | None, typer.Option("--positions", help="A position program, "
                                                  "e.g. i-up,i-down,k-up with --dwell 24h "
                                                  "(and --settle): the operator turns the "
                                                  "bench at each change and confirms.")] = None,
) -> None:
    """Record a chronometry run (constant drive), an isochronism sweep or a position program
    into an HDF5 file."""
    from sphbench.acquire_cmd import AcquireOptions, run_acquire

    opts = AcquireOptions(hours=hours, sim=sim, config=config, output=output, current=current,
                          vlim=vlim, sweep=sweep, dwell=dwell, settle=settle, speed=speed,
                          seed=seed, sets=set_ or [], profile=profile, sim_faults=sim_faults,
                          dry_run=dry_run,
                          resume=resume, quiet=quiet, firmware=firmware, watch=watch,
                          position=position, positions=positions)
    raise typer.Exit(run_acquire(opts, echo=typer.echo))


@app.command()
def analyze(
    ctx: typer.Context,
    run: Annotated[Path, typer.Argument(help="Run file (HDF5).")],
    as_json: Annotated[bool, typer.Option("--json", help="Print the results as JSON.")] = False,
    plots: Annotated[Path | None, typer.Option(help="Directory for PNG plots.")] = None,
    report: Annotated[Path | None, typer.Option(help="Write a self-contained HTML report.")] = None,
    settle: Annotated[str | None, typer.Option(help="Override each segment's settle time, "
                                               "with a unit (5m).")] = None,
    no_model: Annotated[bool, typer.Option("--no-model", help="Skip the model prediction of "
                                           "a simulated sweep.")] = False,
    outlier_sigma: Annotated[float, typer.Option(
        help="A passage displaced from its neighbours by more than this many robust "
             "standard deviations is an outlier, left out of the fits (docs/analysis.md).")
    ] = 8.0,
    sensor_lag: Annotated[str | None, typer.Option(
        help="How long the temperature sensor lags the springs, measured apart, with a "
             "unit (2m; negative where the springs lag the sensor): the thermal fit "
             "then takes the springs' temperature (docs/analysis.md).")] = None,
) -> None:
    """Chronometry, isochronism and stability of a run (paper section 4)."""
    from sphbench.analyze import analyze_run
    from sphbench.paths import output_dir, output_file
    from sphbench.results import clean_json, to_json
    from sphbench.summary import format_summary
    from sphbench.units import parse_duration

    settle_s = parse_duration(settle, "--settle") if settle else None
    if not (math.isfinite(outlier_sigma) and outlier_sigma > 0):
        raise ConfigError(f"--outlier-sigma {outlier_sigma:g}: give a positive number of "
                         "standard deviations (8 is the default; 1e9 keeps every passage)")
    lag_s = None
    if sensor_lag is not None:
        lag_s = parse_duration(sensor_lag, "--sensor-lag", signed=True)
        if abs(lag_s) > SENSOR_LAG_MAX_S:
            raise ConfigError(f"--sensor-lag {sensor_lag}: a lag of more than "
                              f"{SENSOR_LAG_MAX_S / 3600:g} h is no sensor's lag; give it in "
                              "s or min (2m)")
    if plots is not None:
        output_dir(plots, "--plots")
    if report is not None:
        output_file(report, "--report")
    result = analyze_run(run, settle_s=settle_s, predict=not no_model,
                         outlier_sigma=outlier_sigma, sensor_lag_s=lag_s)
    data = clean_json(to_json(result))
    if plots is not None or report is not None:
        from sphbench.plots import write_plots

        files = write_plots(result, plots) if plots is not None else None
        if report is not None:
            from sphbench.report import write_report

            write_report(result, data, report, files)
        # where things went; on stderr under --json, so that stdout stays JSON
        if files is not None:
            typer.echo(f"plots written to {plots}/ ({len(files)} files)", err=as_json)
        if report is not None:
            typer.echo(f"report written to {report}", err=as_json)
    if as_json:
        typer.echo(json.dumps(data, indent=2))
    else:
        typer.echo(format_summary(data))
    if isinstance(ctx.obj, dict):
        ctx.obj[QUICK_EXIT] = True  # nothing left to close: main() may skip the teardown


@app.command()
def watch(
    run: Annotated[Path, typer.Argument(help="Run file (HDF5), being recorded or finished.")],
    port: Annotated[int, typer.Option(help="TCP port of the dashboard.")] = 8050,
    host: Annotated[str, typer.Option(help="Address to listen on (loopback by default; "
                                      "0.0.0.0 to let other machines see it).")] = "127.0.0.1",
) -> None:
    """A live web dashboard of a run: rate, e_i, stability, periods, drive, events."""
    from sphbench.dashboard.server import Dashboard
    from sphbench.runfile import read_run

    read_run(run)  # a file that is not a run is a one-line error here, not in the browser
    d = Dashboard(run, host=host, port=port)
    typer.echo(f"sphbench watch: {d.url} (Ctrl-C stops it)")
    d.run()


@app.command("import")
def import_(
    log: Annotated[Path, typer.Argument(help="Text log: one counter value per line, "
                                        "optionally 'seq value', or 'seq value celsius' with "
                                        "the temperature at that passage.")],
    output: Annotated[Path, typer.Option("-o", "--output", help="Run file to write (HDF5).")],
    frequency: Annotated[float, typer.Option(help="Counter frequency, Hz.")] = 32768.0,
    temperature: Annotated[Path | None, typer.Option(
        "--temperature", help="A temperature log of its own: 'time_s celsius' per line, the "
        "time in counter seconds from the log's first passage.")] = None,
    pps: Annotated[Path | None, typer.Option(
        "--pps", help="A 1 PPS log: the counter value at each PPS edge, one a line, from the "
        "same counter: the run's rates then come in the reference's seconds.")] = None,
) -> None:
    """Turn a plain text log of counter values into a run file."""
    from sphbench.convert import import_log

    if not 0 < frequency <= 1e9:  # (False for NaN and infinity too)
        raise ConfigError(f"--frequency {frequency:g}: must be a positive number of Hz, at most "
                          "1e9 (a counter's clock)")
    n = import_log(log, output, frequency, temperature, pps)
    typer.echo(f"{output}: {n} passages")


@app.command()
def export(
    run: Annotated[Path, typer.Argument(help="Run file (HDF5).")],
    csv: Annotated[Path | None, typer.Option("--csv", help="Directory for one CSV file a table, "
                                             "with the columns of RunData.frames().")] = None,
    phase: Annotated[Path | None, typer.Option("--phase", help="File for phase data (one time "
                                               "error in s a line, tau0 = T*), as Stable32 "
                                               "and TimeLab read it.")] = None,
) -> None:
    """Write a run's tables as CSV, or its phase data for Stable32 or TimeLab."""
    from sphbench.convert import export_csv, export_phase

    if csv is None and phase is None:
        raise ConfigError("nothing to export: give --csv DIR, --phase FILE or both")
    if csv is not None:
        for f in export_csv(run, csv):
            typer.echo(str(f))
    if phase is not None:
        path, n, tau0 = export_phase(run, phase)
        typer.echo(f"{path}: {n} phase points (s) at tau0 = {tau0:.12f} s; give Stable32 or "
                   "TimeLab this tau")


@app.command()
def certificate(
    runs: Annotated[list[Path], typer.Argument(help="Run files (HDF5) of the test, in any "
                                               "order: they are taken in the order recorded.")],
    day: Annotated[str, typer.Option("--day", help="Length of a test day, with a unit "
                                     "(the standard's: 24h).")] = "24h",
    nominal_period: Annotated[float | None, typer.Option(
        "--nominal-period", help="The clock's nominal period (s), against which the daily "
        "rates are taken; without it the mean daily rate is not determined.")] = None,
    limits: Annotated[Path | None, typer.Option("--limits", help="TOML file of limits "
                                                "(name = [low, high], s/day) replacing "
                                                "COSC's.")] = None,
    reference_c: Annotated[float, typer.Option("--reference-c", help="The test's reference "
                                               "temperature (C).")] = 23.0,
    as_json: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
    html: Annotated[Path | None, typer.Option("--html", help="Write the report as one HTML "
                                              "page.")] = None,
) -> None:
    """A chronometer-style test report (ISO 3159, COSC's seven criteria) from runs across
    days, positions and temperatures (docs/certificate.md)."""
    from sphbench.certificate import certificate as make
    from sphbench.certificate import format_certificate, write_html
    from sphbench.paths import output_file
    from sphbench.units import parse_duration

    day_s = parse_duration(day, "--day")
    if not math.isfinite(reference_c):
        raise ConfigError(f"--reference-c {reference_c}: must be a temperature in C")
    if html is not None:
        html = output_file(html, "--html")
    cert = make(runs, day_s, nominal_period, limits, reference_c)
    if html is not None:
        write_html(cert, html)
    if as_json:
        from sphbench.results import clean_json

        typer.echo(json.dumps(clean_json(cert.as_dict()), indent=2))
    else:
        typer.echo(format_certificate(cert))


@app.command()
def fit(
    run: Annotated[Path, typer.Argument(help="A sweep's run file (HDF5).")],
    free: Annotated[str | None, typer.Option("--free", help="Parameters to fit: some of "
                                             "stiffness_scale, isochronism, coulomb_friction "
                                             "(default the first two).")] = None,
    save: Annotated[Path | None, typer.Option("--save", help="Write the fitted parameters as "
                                              "a file sphbench design --config reads.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """Identify the model's parameters from a sweep: least squares on its steady periods."""
    from sphbench.fit import fit_run, format_fit, write_parameters
    from sphbench.paths import output_file

    names = None if free is None else [x.strip() for x in free.split(",") if x.strip()]
    if save is not None:
        save = output_file(save, "--save")
    result = fit_run(run, names)
    if save is not None:
        from sphbench.sim.model.flexure import FlexureParams

        write_parameters(result, save, FlexureParams().E)
    if as_json:
        from sphbench.results import clean_json

        typer.echo(json.dumps(clean_json(result.as_dict()), indent=2))
    else:
        typer.echo(format_fit(result))


@study_app.command("tolerance")
def study_tolerance(
    n: Annotated[int, typer.Option("--n", help="Number of variants.")] = 1000,
    tolerances: Annotated[Path | None, typer.Option(
        "--tolerances", help="TOML file: one table a parameter, distribution normal (sigma) "
        "or uniform (pm), with units (docs/study.md). Default: a good workshop's.")] = None,
    seed: Annotated[int, typer.Option(help="Seed of the draws (the same rows whatever the "
                                      "workers).")] = 0,
    output: Annotated[Path, typer.Option("-o", "--output", help="Parquet file of the rows.")
                      ] = Path("study.parquet"),
    scheduler: Annotated[str | None, typer.Option(
        "--scheduler", help="A running Dask scheduler (tcp://HOST:8786); default: a "
        "LocalCluster on this machine's cores.")] = None,
    workers: Annotated[int | None, typer.Option(help="Workers of the LocalCluster (default: "
                                                "the cores).")] = None,
    batch: Annotated[int, typer.Option(help="Variants a task.")] = 200,
    set_: SetOption = None,
    plots: Annotated[Path | None, typer.Option("--plots", help="Directory for the histograms "
                                               "and the tornado plot.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Monte-Carlo study of the design over machining and material tolerances, on Dask."""
    from sphbench import study
    from sphbench.design import design_params
    from sphbench.paths import output_dir, output_file

    text = study.DEFAULT_TOLERANCES
    if tolerances is not None:
        try:
            text = tolerances.read_text()
        except OSError as exc:
            raise ConfigError(f"--tolerances {tolerances}: cannot read ({exc.strerror})") from None
    tol = study.parse_tolerances(text, f"--tolerances {tolerances}" if tolerances else "defaults")
    if not 1 <= n <= 10_000_000:
        raise ConfigError(f"--n {n}: give 1 to 10,000,000 variants")
    if not 1 <= batch <= 100_000:
        raise ConfigError(f"--batch {batch}: give 1 to 100,000 variants a task")
    if workers is not None and not 1 <= workers <= 256:
        raise ConfigError(f"--workers {workers}: give 1 to 256")
    output = output_file(output, "-o")
    if plots is not None:
        plots = output_dir(plots, "--plots")
    base = design_params(set_)
    show = None
    if not as_json:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        bar = Progress(TextColumn("variants"), BarColumn(), MofNCompleteColumn(),
                       TextColumn("{task.fields[rate]}"), TimeRemainingColumn(),
                       transient=True)
        task = bar.add_task("study", total=n, rate="")
        t0 = [None]

        def show(done, total):
            import time as _t

            if t0[0] is None:
                t0[0] = _t.monotonic()
            el = max(_t.monotonic() - t0[0], 1e-9)
            bar.update(task, completed=done, rate=f"{done / el:.0f}/s")
    try:
        if show is not None:
            bar.start()
        result = study.run_study(tol, n, seed, base, scheduler, workers, batch, show)
    finally:
        if show is not None:
            bar.stop()
    study.write_parquet(result, output, text)
    s = study.summary(result)
    if plots is not None:
        study.write_plots(result, s["sensitivities"], plots)
    if as_json:
        from sphbench.results import clean_json

        typer.echo(json.dumps(clean_json(s), indent=2))
    else:
        typer.echo(study.format_summary(s))
        typer.echo(f"rows in {output}")
    if not result.complete:
        raise typer.Exit(EXIT_INTERRUPTED)


@app.command("calibrate-rtc")
def calibrate_rtc(
    config: Annotated[Path | None, typer.Option(help="Bench configuration (bench.toml): its "
                                                "counter.")] = None,
    sim: Annotated[bool, typer.Option("--sim", help="Calibrate the simulated bench's RTC.")] = False,
    measure: Annotated[str, typer.Option("--measure", help="Counter time of each of the two "
                                         "measurements, with a unit (15m, 1h).")] = "15m",
    seed: Annotated[int, typer.Option(help="Simulator seed (integer).")] = 0,
    set_: SetOption = None,
    sim_faults: Annotated[str | None, typer.Option("--sim-faults", help="Faults to inject, "
                                                   "see docs/reliability.md.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """Measure the DS3231 against the GPS 1 PPS, write its aging register to cancel the
    offset, and measure again (docs/firmware.md, "Calibrating the RTC")."""
    from sphbench.calibrate_rtc import run_calibrate_rtc
    from sphbench.config import load_config
    from sphbench.units import parse_duration

    seconds = parse_duration(measure, "--measure")
    echo = (lambda *_: None) if as_json else typer.echo
    if sim == (config is not None):
        raise ConfigError("calibrate-rtc: give --config bench.toml (a real bench) or --sim")
    if not sim and (set_ or sim_faults):
        raise ConfigError("--set and --sim-faults change the simulated bench: add --sim")
    if sim:
        from sphbench.simsession import start_child_sim_session

        session = start_child_sim_session("max", seed, set_ or [], sim_faults)
        try:
            cal = run_calibrate_rtc(session.counter_port, seconds, echo)
        finally:
            session.stop()
    else:
        cfg = load_config(config)
        if not cfg.counter:
            raise ConfigError(f"--config {config}: no [instruments] counter")
        cal = run_calibrate_rtc(cfg.counter, seconds, echo, cfg.baudrate)
    if as_json:
        typer.echo(json.dumps(cal.as_dict(), indent=2))
    else:
        for note in cal.notes:
            typer.echo(f"note: {note}")


@app.command()
def instruments(
    config: Annotated[Path | None, typer.Option(help="bench.toml: its visa_backend is used.")] = None,
    visa_backend: Annotated[str | None, typer.Option(
        "--visa-backend", help="VISA backend: @py (pyvisa-py) or @ivi (NI-VISA).")] = None,
    probe_all: Annotated[bool, typer.Option("--all", help="Probe every serial port, not only "
                                            "those with an Arduino's USB IDs.")] = False,
) -> None:
    """List VISA resources and serial ports (with their by-id paths), and identify what answers."""
    from sphbench.config import BenchConfig, load_config
    from sphbench.discover import serial_lines, visa_lines

    backend = visa_backend or (load_config(config) if config else BenchConfig()).visa_backend
    for line in visa_lines(backend) + serial_lines(probe_all):
        typer.echo(line)


@sim_app.command("serve")
def sim_serve(
    speed: Annotated[str, typer.Option(help="Simulated time per wall second, or max.")] = "1",
    seed: Annotated[int, typer.Option(help="Simulator seed (integer).")] = 0,
    set_: SetOption = None,
    profile: ProfileOption = "default",
    sim_faults: Annotated[str | None, typer.Option("--sim-faults", help="Faults to inject, "
                                                   "see docs/reliability.md.")] = None,
    port: Annotated[int, typer.Option(help="TCP port for the SCPI twin (0: any free).")] = 0,
    firmware: Annotated[bool, typer.Option("--firmware", help="Run the compiled counter "
                                           "firmware in simavr.")] = False,
) -> None:
    """Start the simulated bench and print its resource strings; Ctrl-C stops it."""
    import signal
    import threading

    from sphbench.simsession import start_sim_session

    session = start_sim_session(speed, seed, set_ or [], sim_faults, firmware, keithley_port=port,
                                profile=profile)
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    typer.echo(f"keithley {session.keithley_resource}")
    typer.echo(f"counter  {session.counter_port}")
    typer.echo("simulated bench running; Ctrl-C stops it", err=True)
    try:
        done.wait()
    finally:
        session.stop()


QUICK_EXIT = "quick_exit"  # ctx.obj key: the command asks main() to exit without teardown


def main(state: dict | None = None) -> None:
    """Entry point: run the app, turning user errors into one-line messages and distinct
    exit statuses (``sphbench.errors``: 2 usage, 3 data, 4 instrument, 130 interrupted)."""
    state = {} if state is None else state  # what the command tells its caller (QUICK_EXIT)
    try:
        app(standalone_mode=False, obj=state)
    except SphbenchError as exc:
        typer.echo(f"sphbench: error: {exc}", err=True)
        sys.exit(exc.exit_code)
    except InstrumentError as exc:  # an instrument that cannot be reached or answers wrong
        typer.echo(f"sphbench: error: {exc}", err=True)
        sys.exit(EXIT_INSTRUMENT)
    except KeyboardInterrupt:
        typer.echo("sphbench: interrupted", err=True)
        sys.exit(EXIT_INTERRUPTED)
    except (typer.Exit, SystemExit) as exc:
        code = getattr(exc, "exit_code", getattr(exc, "code", 0))
        sys.exit(code)
    except Exception as exc:  # the command-line parser's usage errors come through here
        # typer carries its own copy of click; recognise its exceptions by their interface
        if type(exc).__name__ == "NoArgsIsHelpError":
            # a bare `sphbench` (or `sphbench sim`): its help, as asked
            typer.echo(exc.format_message())
            sys.exit(EXIT_OK)
        if hasattr(exc, "format_message") and hasattr(exc, "exit_code"):
            typer.echo(f"sphbench: error: {exc.format_message()}", err=True)
            sys.exit(EXIT_USAGE)
        if type(exc).__name__ == "Abort":
            typer.echo("sphbench: aborted", err=True)
            sys.exit(EXIT_INTERRUPTED)
        raise


def entry() -> None:
    """The console script (and ``python -m sphbench.cli``): :func:`main`, and after a
    read-only command whose output is written, an exit without the interpreter's teardown
    (matplotlib's, pandas' and h5py's modules take a few tenths of a second to tear down,
    with nothing left to close)."""
    state: dict = {}
    main(state)
    if state.get(QUICK_EXIT):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(EXIT_OK)


if __name__ == "__main__":
    entry()
