"""The ``sphbench`` command line: its options declared and wired to ``sphbench.commands``,
one module a command, which owns the options' rules and calls the library that does the work.

User mistakes end as one line on stderr (``sphbench: error: ...``) and a distinct exit
status: 2 usage, 3 data, 4 instrument (``sphbench.ground.errors``; README, "Exit status").
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Annotated

import typer

from sphbench.ground.errors import (
    EXIT_INSTRUMENT,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_USAGE,
    SphbenchError,
)
from sphbench.ground.quantities import COUNTER_HZ
from sphbench.instruments.errors import InstrumentError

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
    from sphbench.commands.design import run_design

    raise typer.Exit(run_design(set_, config, as_json, plots, tune_, free, target, typer.echo))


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
    from sphbench.commands.design import run_orbits

    raise typer.Exit(run_orbits(law, theta, set_, as_json, typer.echo))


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
                                              "60m,70m,80m or 60mA,70mA (A, or mA); run "
                                              "between a step at the nominal current before "
                                              "and after (--no-brackets: the levels alone).")] = None,
    brackets: Annotated[bool, typer.Option("--brackets/--no-brackets", help="A sweep's levels "
                                           "between two steps at the nominal current, which "
                                           "separate drift from energy.")] = True,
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
    from sphbench.commands.acquire import AcquireOptions, run_acquire

    opts = AcquireOptions(hours=hours, sim=sim, config=config, output=output, current=current,
                          vlim=vlim, sweep=sweep, brackets=brackets, dwell=dwell,
                          settle=settle, speed=speed,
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
    from sphbench.commands.analyze import run_analyze

    code = run_analyze(run, as_json, plots, report, settle, no_model, outlier_sigma, sensor_lag,
                       typer.echo)
    if isinstance(ctx.obj, dict):
        ctx.obj[QUICK_EXIT] = True  # nothing left to close: main() may skip the teardown
    raise typer.Exit(code)


@app.command()
def watch(
    run: Annotated[Path, typer.Argument(help="Run file (HDF5), being recorded or finished.")],
    port: Annotated[int, typer.Option(help="TCP port of the dashboard.")] = 8050,
    host: Annotated[str, typer.Option(help="Address to listen on (loopback by default; "
                                      "0.0.0.0 to let other machines see it).")] = "127.0.0.1",
) -> None:
    """A live web dashboard of a run: rate, e_i, stability, periods, drive, events."""
    from sphbench.commands.watch import run_watch

    raise typer.Exit(run_watch(run, host, port, typer.echo))


@app.command("import")
def import_(
    log: Annotated[Path, typer.Argument(help="Text log: one counter value per line, "
                                        "optionally 'seq value', or 'seq value celsius' with "
                                        "the temperature at that passage.")],
    output: Annotated[Path, typer.Option("-o", "--output", help="Run file to write (HDF5).")],
    frequency: Annotated[float, typer.Option(help="Counter frequency, Hz.")] = COUNTER_HZ,
    temperature: Annotated[Path | None, typer.Option(
        "--temperature", help="A temperature log of its own: 'time_s celsius' per line, the "
        "time in counter seconds from the log's first passage.")] = None,
    pps: Annotated[Path | None, typer.Option(
        "--pps", help="A 1 PPS log: the counter value at each PPS edge, one a line, from the "
        "same counter: the run's rates then come in the reference's seconds.")] = None,
) -> None:
    """Turn a plain text log of counter values into a run file."""
    from sphbench.commands.convert import run_import

    raise typer.Exit(run_import(log, output, frequency, temperature, pps, typer.echo))


@app.command()
def export(
    run: Annotated[Path, typer.Argument(help="Run file (HDF5).")],
    csv: Annotated[Path | None, typer.Option("--csv", help="Directory for one CSV file a table, "
                                             "with the columns of RunData.frames().")] = None,
    phase: Annotated[Path | None, typer.Option("--phase", help="File for phase data (one time "
                                               "error in s a line, tau0 = T*), as Stable32 "
                                               "and TimeLab read it.")] = None,
    segment: Annotated[int | None, typer.Option("--segment", help="The segment (1-based, as "
                                                "analyze numbers them) whose phase data "
                                                "--phase writes; default: the steady one.")] = None,
) -> None:
    """Write a run's tables as CSV, or its phase data for Stable32 or TimeLab."""
    from sphbench.commands.convert import run_export

    raise typer.Exit(run_export(run, csv, phase, typer.echo, segment))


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
    from sphbench.commands.certificate import run_certificate

    raise typer.Exit(run_certificate(runs, day, nominal_period, limits, reference_c, as_json,
                                     html, typer.echo))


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
    from sphbench.commands.fit import run_fit

    raise typer.Exit(run_fit(run, free, save, as_json, typer.echo))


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
    from sphbench.commands.study import run_tolerance

    raise typer.Exit(run_tolerance(n, tolerances, seed, output, scheduler, workers, batch, set_,
                                   plots, as_json, typer.echo))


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
    yes: Annotated[bool, typer.Option("--yes", help="Write the register without asking.")] = False,
) -> None:
    """Measure the DS3231 against the GPS 1 PPS, write its aging register to cancel the
    offset (asking first, or with --yes), and measure again (docs/firmware.md,
    "Calibrating the RTC")."""
    from sphbench.commands.calibrate_rtc import run_calibrate_rtc

    def ask(question: str) -> bool:
        return typer.confirm(question, default=False, err=True)

    raise typer.Exit(run_calibrate_rtc(config, sim, measure, seed, set_, sim_faults, as_json,
                                       typer.echo, yes=yes, ask=ask))


@app.command()
def instruments(
    config: Annotated[Path | None, typer.Option(help="bench.toml: its visa_backend is used.")] = None,
    visa_backend: Annotated[str | None, typer.Option(
        "--visa-backend", help="VISA backend: @py (pyvisa-py) or @ivi (NI-VISA).")] = None,
    probe_all: Annotated[bool, typer.Option("--all", help="Probe every serial port, not only "
                                            "those with an Arduino's USB IDs.")] = False,
) -> None:
    """List VISA resources and serial ports (with their by-id paths), and identify what answers."""
    from sphbench.commands.instruments import run_instruments

    raise typer.Exit(run_instruments(config, visa_backend, probe_all, typer.echo))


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
    from sphbench.commands.sim import run_serve

    raise typer.Exit(run_serve(speed, seed, set_, profile, sim_faults, port, firmware, typer.echo))


QUICK_EXIT = "quick_exit"  # ctx.obj key: the command asks main() to exit without teardown


def main(state: dict | None = None) -> None:
    """Entry point: run the app, turning user errors into one-line messages and distinct
    exit statuses (``sphbench.ground.errors``: 2 usage, 3 data, 4 instrument, 130 interrupted)."""
    state = {} if state is None else state  # what the command tells its caller (QUICK_EXIT)
    try:
        # outside standalone mode click returns a command's typer.Exit code instead of
        # exiting with it: passed on here, or an interrupted study would end with 0
        code = app(standalone_mode=False, obj=state)
        if isinstance(code, int) and code != EXIT_OK:
            sys.exit(code)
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
