"""``sphbench acquire``: set up the instruments (real or simulated), run, summarize."""

from __future__ import annotations

import json
import logging
import math
import signal
import sys
import time
import warnings
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from sphbench.acquisition.display import (
    LiveDisplay,
    Quiet,
    RunLog,
    StatusLog,
    status_line,
    summary_lines,
)
from sphbench.acquisition.engine import RunEngine
from sphbench.acquisition.protocols import bring_up
from sphbench.acquisition.sinks import LogSink, RunFileSink
from sphbench.commands.simsession import start_child_sim_session
from sphbench.ground.config import BenchConfig, load_config
from sphbench.ground.errors import ConfigError, RunFileError
from sphbench.ground.lock import BenchLock
from sphbench.ground.paths import output_file
from sphbench.ground.plan import (
    Step,
    constant_plan,
    plan_from_json,
    plan_table,
    plan_to_json,
    position_plan,
    resume_point,
    step_at,
    sweep_plan,
)
from sphbench.ground.units import parse_current, parse_current_list, parse_duration
from sphbench.instruments.arduino_counter import ArduinoCounter
from sphbench.instruments.errors import InstrumentError
from sphbench.instruments.keithley2460 import Keithley2460, SafeState, open_resource_manager
from sphbench.runfile import RunWriter, default_name, read_resume_attrs

log = logging.getLogger(__name__)


@dataclass
class AcquireOptions:
    hours: float | None = None
    sim: bool = False
    config: Path | None = None
    output: Path | None = None
    current: str | None = None
    vlim: float | None = None
    sweep: str | None = None
    dwell: str | None = None
    settle: str | None = None
    speed: str | None = None  # None: 1 (real time), or a resumed simulated run's own
    seed: int | None = None  # None: 0, or a resumed simulated run's own
    sets: list[str] = field(default_factory=list)
    profile: str = "default"
    sim_faults: str | None = None
    dry_run: bool = False
    resume: Path | None = None
    quiet: bool = False
    firmware: bool = False
    watch: int | None = None  # port of the live dashboard, or None
    position: str | None = None  # the bench's position for the whole run
    positions: str | None = None  # a position program: A,B,C (with --dwell)
    brackets: bool = True  # a sweep's levels between two steps at the nominal current


def build_config(o: AcquireOptions) -> BenchConfig:
    if o.seed is not None and not 0 <= o.seed < 2**63:
        raise ConfigError(f"--seed {o.seed}: must be a whole number from 0 to 2^63 - 1")
    cfg = load_config(o.config) if o.config else BenchConfig()
    if o.current is not None:
        cfg.current_a = parse_current(o.current, "--current")
    if o.vlim is not None:
        cfg.vlim_v = float(o.vlim)
    if o.hours is not None and not (o.hours > 0 and math.isfinite(o.hours)):
        raise ConfigError(f"--hours {o.hours:g}: must be a positive number of hours")
    cfg.validate()
    if not o.sim and not o.resume:
        for given, name in ((o.sets, "--set"), (o.profile != "default", "--profile"),
                            (o.sim_faults, "--sim-faults"), (o.firmware, "--firmware")):
            if given:
                raise ConfigError(f"{name} changes the simulated bench: add --sim")
    if not o.sim and not o.resume and (not cfg.keithley or not cfg.counter):
        raise ConfigError("no instruments: give --config bench.toml with [instruments] keithley "
                          "and counter, or use --sim")
    return cfg


def parse_positions(o: AcquireOptions) -> list[str]:
    """The run's positions as canonical names (sim.model.positions): one for --position,
    the program for --positions, none for neither. One-line ConfigError otherwise."""
    from sphbench.sim.model.positions import PositionError, parse_position

    if o.position is not None and o.positions is not None:
        raise ConfigError("--position and --positions: give one (a run in one position, or a "
                          "program of several)")
    if o.position is None and o.positions is None:
        return []
    if o.position is not None:
        items = [o.position]
    else:
        # names separate with commas; a program with a vector (which has commas of its own)
        # separates with semicolons: --positions "i-up;0.1,0,-1"
        sep = ";" if ";" in o.positions else ","
        items = [t for t in o.positions.split(sep) if t.strip()]
    if not items:
        raise ConfigError(f"--positions {o.positions!r}: no position given")
    out = []
    for item in items:
        try:
            out.append(parse_position(item)[0])
        except PositionError as exc:
            raise ConfigError(f"--position{'s' if o.positions is not None else ''}: {exc}") from None
    if o.positions is not None and len(out) < 2:
        raise ConfigError(f"--positions {o.positions}: a program needs two positions or more; "
                          "for one, use --position")
    return out


def build_plan(o: AcquireOptions, cfg: BenchConfig):
    """The run's plan: a constant drive, a sweep, either in one position or repeated in each
    of a position program's (--positions: its own length, dwell x steps x positions)."""
    positions = parse_positions(o)
    program = o.positions is not None
    if o.sweep is None and not program:
        if o.dwell or o.settle:
            raise ConfigError("--dwell and --settle belong to --sweep or --positions")
        plan = constant_plan(cfg.current_a, None if o.hours is None else o.hours * 3600.0)
        return position_plan(plan, positions) if positions else plan
    what = "--positions" if program else "--sweep"
    if o.hours is not None:
        raise ConfigError(f"{what} sets its own length (dwell x steps); drop --hours")
    if o.dwell is None:
        raise ConfigError(f"{what} needs --dwell, the time of each step, e.g. --dwell 30m")
    dwell = parse_duration(o.dwell, "--dwell")
    settle = parse_duration(o.settle, "--settle") if o.settle else 0.0
    if dwell <= 0:
        raise ConfigError("--dwell must be longer than zero")
    if settle >= dwell:
        raise ConfigError(f"--settle {o.settle} must be shorter than --dwell {o.dwell}")
    if o.sweep is None:
        plan = [Step(cfg.current_a, dwell, settle)]
    else:
        levels = parse_current_list(o.sweep)
        for c in levels:
            cfg.check_current(c, "--sweep current")
        plan = sweep_plan(cfg.current_a, levels, dwell, settle, brackets=o.brackets)
    return position_plan(plan, positions) if positions else plan


def run_acquire(o: AcquireOptions, echo=print, session=None) -> int:
    """The whole command; returns the exit status. ``session`` may be a SimSession the caller
    started (tests use it to compare the file with the twins' ground truth)."""
    resume_attrs = None
    if o.resume is not None:
        refuse_options_a_resume_ignores(o)
        resume_attrs = read_resume_attrs(o.resume)
    cfg = build_config(o)
    if resume_attrs:
        plan = resumed_plan(o.resume, resume_attrs, cfg)
        o.sim = o.sim or bool(resume_attrs.get("simulated"))
        if o.sim:
            continue_simulated_bench(o, resume_attrs)
            # the simulated bench resumes where it was last turned to, not the first position
            done = (float(resume_attrs.get("elapsed_s", 0.0) or 0.0)
                    - float(resume_attrs.get("held_s", 0.0) or 0.0))
            here = (resume_attrs.get("bench_position")
                    or plan[step_at(plan, max(done, 0.0))].position)
            if here:
                o.sets = [x for x in o.sets if not x.startswith("position=")] + [f"position={here}"]
    else:
        plan = build_plan(o, cfg)
    o.speed = o.speed or "1"
    o.seed = 0 if o.seed is None else o.seed
    if o.resume is None and o.output is not None and not o.dry_run:
        # before any instrument is touched: a bad -o is a one-line error at once
        output_file(o.output, "-o")
        log_path = Path(o.output).with_suffix(".log")
        if log_path.exists() and not log_path.is_file():
            raise ConfigError(f"-o {o.output}: its log would be {log_path}, which is not a "
                              "file; choose another -o")
        if Path(o.output).suffix == ".log":
            raise ConfigError(f"-o {o.output}: the run's text log goes beside the run file as "
                              "RUN.log; give the run file itself, e.g. -o run.h5")
        if o.output.exists():
            raise RunFileError(f"{o.output}: exists; choose another -o or use --resume")
    watch_socket = None
    if o.watch is not None and not o.dry_run:
        from sphbench.dashboard.server import listen

        watch_socket = listen("127.0.0.1", o.watch)  # a busy port: one line, nothing started
    own = session is None
    if session is None and o.sim:
        # a sweep changes the drive: the bench keeps its short step, so that each change
        # lands within a chunk of where the host asked for it
        sweep = len({round(step.current_a, 9) for step in plan}) > 1
        moves = len({step.position for step in plan}) > 1
        sets = list(o.sets)
        if plan[0].position and not any(x.startswith("position=") for x in sets):
            sets.append(f"position={plan[0].position}")  # the bench is set up in the first
        # the counter is checked before the motor is driven: the simulated bench waits
        # for its drive, so a seed gives one bench whatever the host's timing
        session = start_child_sim_session(o.speed, o.seed, sets, o.sim_faults, o.firmware,
                                          profile=o.profile, drive_changes=sweep or moves,
                                          hold_until_driven=True)
    try:
        if session is not None:
            cfg.keithley, cfg.counter = session.keithley_resource, session.counter_port
        # one process owns a bench: the lock comes before any command to either instrument
        with BenchLock(cfg.counter):
            if o.dry_run:
                return _dry_run(cfg, plan, echo)
            return _run(o, cfg, plan, session, resume_attrs, echo, watch_socket)
    finally:
        if watch_socket is not None:
            watch_socket.close()
        if session is not None and own:
            session.stop()


def operator_for(plan, session, o: AcquireOptions):
    """Who turns the bench in a position program: the simulated operator on a simulated
    bench, else the person at the terminal (None for a run in one position)."""
    if len({step.position for step in plan}) <= 1:
        return None
    from sphbench.acquisition.operators import SimulatedOperator, TerminalOperator

    if session is not None:
        return SimulatedOperator(session)
    return TerminalOperator()


def resumed_awaiting_step(attrs: dict) -> int:
    """The plan step whose turn a stopped run awaited (-1: none), from its file."""
    try:
        return int(attrs.get("awaiting_step", -1))
    except (TypeError, ValueError):
        return -1


def refuse_options_a_resume_ignores(o: AcquireOptions) -> None:
    """--resume continues the file's own plan into the file itself: options that would
    change them are refused in one line, not ignored without a word."""
    given = [name for name, value in (("--hours", o.hours), ("--current", o.current),
                                      ("--vlim", o.vlim), ("--sweep", o.sweep),
                                      ("--dwell", o.dwell), ("--settle", o.settle),
                                      ("--position", o.position),
                                      ("--positions", o.positions),
                                      ("-o", o.output)) if value is not None]
    if given:
        raise ConfigError(f"--resume {o.resume} continues the file's own plan in the file "
                          f"itself; drop {', '.join(given)}")


def continue_simulated_bench(o: AcquireOptions, attrs: dict) -> None:
    """A resumed simulated run continues the same simulated bench: the file's parameters
    (its --set and --profile baked in), seed and speed. Options that would make it another
    bench are refused; faults are not injected again unless given."""
    given = [name for name, value in (("--set", o.sets), ("--profile", o.profile != "default"),
                                      ("--seed", o.seed is not None)) if value]
    if given:
        raise ConfigError(f"--resume {o.resume}: a simulated run continues with the simulated "
                          f"bench it was recorded with; drop {', '.join(given)}")
    try:
        flat = json.loads(attrs.get("sim_params") or "{}")
        seed = int(attrs.get("sim_seed", 0))
    except (ValueError, TypeError):
        raise RunFileError(f"{o.resume}: its sim_params or sim_seed attribute is not what "
                           "sphbench wrote; cannot continue its simulated bench") from None
    if not isinstance(flat, dict):
        raise RunFileError(f"{o.resume}: its sim_params attribute is not a table of parameters")
    # the chunk is pacing, not physics (a run stepped 30 s is the run stepped 0.5 s): it is
    # chosen again for the resumed part's own speed and plan
    # (an empty text, a position never set, is the default: not given again)
    o.sets = [f"{k}={v}" for k, v in flat.items() if k != "chunk" and v != ""]
    o.seed = seed
    o.speed = o.speed or str(attrs.get("sim_speed") or "1")


def resumed_plan(path: Path, attrs: dict, cfg: BenchConfig) -> list:
    """The plan stored in a file to resume, checked against today's limits: a file is input
    like any other, and an edited or damaged plan must not drive what the config forbids."""
    try:
        plan = plan_from_json(json.loads(attrs["plan"]))
    except (ValueError, TypeError, KeyError, AttributeError) as exc:
        raise RunFileError(f"{path}: its stored plan is not a valid plan ({exc}); cannot "
                           "resume") from None
    if not plan:
        raise RunFileError(f"{path}: its stored plan is empty; cannot resume")
    for j, step in enumerate(plan):
        try:
            cfg.check_current(step.current_a, f"segment {j + 1} of the stored plan:")
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}; not resumed (raise max_current_a in the config "
                              "only if the bench allows it)") from None
        if not (step.dwell_s > 0 and 0 <= step.settle_s < step.dwell_s):
            raise RunFileError(f"{path}: segment {j + 1} of the stored plan has dwell "
                               f"{step.dwell_s!r} s and settle {step.settle_s!r} s; cannot resume")
    return plan


def check_counter_hz(cfg: BenchConfig, reported_hz: float) -> None:
    """The counter's banner and the config must agree on what one tick is: a run timed
    with the wrong one would be wrong by their ratio. ConfigError when they differ."""
    if not abs(reported_hz - cfg.counter_hz) <= 1e-9 * cfg.counter_hz:  # (NaN differs)
        raise ConfigError(f"counter {cfg.counter}: it counts {reported_hz:g} Hz, the config's "
                          f"counter_hz is {cfg.counter_hz:g} Hz; set counter_hz to what the "
                          "counter's crystal is, or flash the firmware that matches it")


def _dry_run(cfg: BenchConfig, plan, echo) -> int:
    echo("dry run: nothing will be changed")
    rm = open_resource_manager(cfg.visa_backend)
    src = Keithley2460(cfg.keithley, rm=rm)
    try:
        with warnings.catch_warnings(record=True) as caught:
            ident = src.open()
        echo(f"  source   {cfg.keithley}: {ident}")
        for w in caught:
            echo(f"  warning  {w.message}")
        echo(f"           output now {'ON' if src.output_is_on() else 'off'}")
    finally:
        src.close()  # it drove nothing, so this only lets go
        rm.close()
    with ArduinoCounter(cfg.counter, cfg.baudrate) as counter:
        b = counter.banner
        check_counter_hz(cfg, b.counter_hz)
        echo(f"  counter  {cfg.counter}: protocol v{b.protocol}, firmware {b.firmware}, "
             f"{b.counter_hz:g} Hz")
    echo("  would run:")
    for line in plan_table(plan):
        echo("  " + line)
    echo(f"  voltage limit {cfg.vlim_v:g} V, exit state {cfg.exit_state}")
    return 0


def _run(o, cfg: BenchConfig, plan, session, resume_attrs, echo, watch_socket=None) -> int:
    path = o.resume or o.output or Path(default_name())
    safe = SafeState(output_on=cfg.exit_state == "hold", current_a=cfg.current_a)
    rm = open_resource_manager(cfg.visa_backend)
    source = Keithley2460(cfg.keithley, rm=rm, safe_state=safe)
    counter = ArduinoCounter(cfg.counter, cfg.baudrate)
    writer = None
    run_log = None
    session0, elapsed0, gap, held0, position0 = 0, 0.0, 0.0, 0.0, None
    before = int(resume_attrs.get("passages_before", 0)) if resume_attrs else 0
    if resume_attrs is not None:
        session0 = resume_attrs["next_session"]
        gap = max(time.time() - float(resume_attrs.get("last_host_time", time.time())), 0.0)
        elapsed0, held0 = resume_point(plan, float(resume_attrs.get("elapsed_s", 0.0)),
                                       float(resume_attrs.get("held_s", 0.0) or 0.0), gap,
                                       resumed_awaiting_step(resume_attrs))
        position0 = resume_attrs.get("bench_position") or None
    first = step_at(plan, elapsed0 - held0)  # the segment the run starts (or resumes) in
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            ident = source.open()
        # the counter first: a wrong board, a count in the wrong Hz or a refused CONFIG
        # stops the run before the motor is ever switched on
        banner = counter.open()
        check_counter_hz(cfg, banner.counter_hz)
        counter.configure_positions(cfg.position_div, cfg.position_every)
        # the one bring-up: at the current of the segment the run starts in (a resumed run's
        # own, not the plan's first); the engine does not send it again
        bring_up(source, cfg.vlim_v, plan[first].current_a)
        settings = source.snapshot()  # how the source was set, as it says, for the file
        writer = RunWriter(path, resume=resume_attrs is not None, counter_hz=banner.counter_hz)
        if resume_attrs is None:
            writer.set_attrs(
                plan=plan_to_json(plan), config=cfg.source_text, simulated=bool(session),
                description=cfg.description, keithley_identity=str(ident),
                keithley_resource=cfg.keithley, counter_port=cfg.counter,
                reference=cfg.reference, position=plan[0].position,
                firmware_version=banner.firmware, protocol_version=banner.protocol,
                command=json.dumps(o.__dict__, default=str))
            writer.set_attrs("drive", torque_constant_nm_per_a=cfg.torque_constant_nm_per_a)
            if session is not None:
                writer.set_attrs(sim_params=session.params.flat(), sim_seed=session.seed,
                                 sim_speed=o.speed, sim_faults=o.sim_faults or "")
        else:
            writer.set_attrs(status="running")
        # the source's settings at this part's start, as the instrument reported them
        writer.set_attrs("drive", keithley_settings=settings)
        # a panel only on a terminal; piped, under nohup or systemd: plain lines
        plain = o.quiet or not on_a_terminal()
        display = Quiet() if plain else LiveDisplay()
        run_log = RunLog(Path(path).with_suffix(".log"), sys.stdout if plain else None, quiet=o.quiet)
        run_log.__enter__()
        log.info("run %s: %s; its plan, %d step(s):", path,
                 "resumed" if resume_attrs else "started", len(plan))
        for line in plan_table(plan):
            log.info("%s", line)
        log.info("source %s: %s", cfg.keithley, ident)
        log.info("counter %s: protocol v%d, firmware %s, %g Hz", cfg.counter, banner.protocol,
                 banner.firmware, banner.counter_hz)
        if cfg.description:
            log.info("bench: %s", json.dumps(cfg.description))
        sink = RunFileSink(writer)
        status = StatusLog()
        operator = operator_for(plan, session, o)
        engine = RunEngine(plan, counter, source, [sink, LogSink(), status, display],
                           counter_hz=banner.counter_hz,
                           vlim_v=cfg.vlim_v, drive_poll_s=cfg.drive_poll_s,
                           give_up_s=cfg.give_up_s, session0=session0, elapsed0=elapsed0,
                           driven=True, operator=operator, held0=held0, position0=position0)
        if resume_attrs is not None:
            engine.note("resume", f"gap of about {gap:.1f} s host time; counter restarted")
        for w in caught:
            engine.note("warning", str(w.message))
        dashboard = None
        if watch_socket is not None:
            from sphbench.dashboard.server import Dashboard

            writer.flush()  # the dashboard reads the file from its first second
            dashboard = Dashboard(path, port=o.watch, sock=watch_socket,
                                  operator=operator).start()
            if hasattr(operator, "button"):
                operator.button = True  # its button confirms a turn when stdin cannot
            log.info("dashboard on %s", dashboard.url)
        with display, stop_on_signals(engine):
            try:
                end = engine.run()
            except (InstrumentError, RunFileError) as exc:
                make_safe(source, writer, sink, engine)  # the exit state before anything else
                sink.mark(engine)
                writer.close("failed", str(exc))
                writer = None
                log.error("run %s ended failed: %s", path, exc)
                if isinstance(exc, InstrumentError):
                    for line in summary_lines(engine, path, before):
                        echo(line)
                raise
        if dashboard is not None:
            dashboard.stop()
        make_safe(source, writer, sink, engine)
        sink.mark(engine)
        writer.close(end.status, end.reason)
        log.info("%s", status_line(engine))
        log.info("run %s ended %s: %s", path, end.status, end.reason)
        writer = None
        for line in summary_lines(engine, path, before):
            echo(line)
        return 0
    finally:
        if writer is not None:
            writer.close("failed", "stopped by an error")
        if run_log is not None:
            run_log.__exit__(None, None, None)
        source.close()
        counter.close()
        rm.close()


def make_safe(source: Keithley2460, writer: RunWriter, sink: RunFileSink, engine: RunEngine) -> None:
    """Drive the source to its exit state and keep the outcome in the run file: the
    ``safe_state`` attribute, and an ERROR event when it could not be confirmed (the driver
    has logged it once already, so the record goes to the file alone)."""
    drove = source.driving
    failure = source.close()
    if writer.broken:
        return
    if failure is not None:
        writer.set_attrs(safe_state=f"failed: {failure}")
        sink.emit(engine.reducer.record("safe-state", failure, time.time(), logging.ERROR))
    elif drove:
        writer.set_attrs(safe_state=f"{source.safe_state.describe()}, confirmed")


def on_a_terminal() -> bool:
    """Whether a person watches stderr (the live panel), or a pipe, nohup or systemd does
    (plain log lines)."""
    return sys.stderr.isatty()


@contextmanager
def stop_on_signals(engine: RunEngine):
    """SIGINT and SIGTERM end the run cleanly (the engine stops after its current read)."""
    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, lambda n, _f: engine.stop(signal.Signals(n).name))
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
