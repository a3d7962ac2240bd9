"""The simulated bench as the command line starts it (``acquire --sim``, ``sim serve``):
options as the user typed them, checked, into a running SimSession, in this process or
(``acquire --sim``) in a child process of its own, so that the bench and the host each
have a core and never wait for one another's Python."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading

from sphbench.ground.errors import ConfigError
from sphbench.ground.params import split_sets
from sphbench.ground.units import parse_quantity
from sphbench.sim.model.flexure import PARAM_UNITS

# simulated seconds per step of the bench for a run at one current at --speed max, where the
# bench also computes its next step while the host reads the last: no drive change is
# there to place (0.5 s steps in lockstep with the host everywhere else)
MAX_SPEED_CHUNK_S = 30.0
STOP_LIMIT_S = 10.0  # the child's twins stop within this (s), or the process ends anyway
PARENT_POLL_S = 0.5  # how often the child looks whether its parent is still there (s)


def start_sim_session(speed: str = "1", seed: int = 0, sets: list[str] | None = None,
                      sim_faults: str | None = None, firmware: bool = False,
                      keithley_port: int = 0, profile: str = "default",
                      drive_changes: bool = True, hold_until_driven: bool = True):
    """Start the bench and its twins; every bad option is a one-line ConfigError.

    ``speed`` is a factor of real time or ``max``; ``sets`` are ``NAME=VALUE`` overrides of
    the simulator's parameters (docs/simulator.md); ``sim_faults`` the fault spec
    (docs/reliability.md); ``keithley_port`` the SCPI twin's TCP port (0: any free);
    ``profile`` a named set of parameters (sim.twins.bench.PROFILES) that ``sets`` override;
    ``drive_changes`` False (a run at one current) lets the bench step MAX_SPEED_CHUNK_S at
    --speed max, one step ahead of the host; ``hold_until_driven`` (a run's bench) keeps
    the bench's time at zero until its drive is first switched on (False for a counter
    alone: calibrate-rtc, sim serve).
    """
    from sphbench.commands.simfaults import parse_fault_spec
    from sphbench.sim.twins.bench import PROFILES, BenchParams, parse_speed, profile_overrides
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
    for k, v in split_sets(sets or [], "motor.coulomb_friction=2e-5").items():
        group, _, name = k.partition(".")
        if group == "flexure" and name in PARAM_UNITS:
            v = repr(parse_quantity(k, v, PARAM_UNITS[name]))
        values[k] = v
    keithley_model = values.pop("keithley.model", "2460")
    # (the firmware's harness takes at most 65536 edges a step: it keeps the short chunk)
    batch = speed_factor is None and not firmware and not drive_changes
    if batch and "chunk" not in values:
        values["chunk"] = repr(MAX_SPEED_CHUNK_S)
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
        if k not in ("unplug_wall_s", "block_s", "sensor_silent_at", "sensor_silent_s",
                     "pps_lost_at", "pps_lost_s", "pps_jump_at"))
    if firmware and counter_faults:
        raise ConfigError("--firmware runs the real sketch: serial-line faults need the Python "
                          "counter twin (drop --firmware)")
    try:
        return SimSession(params, seed=seed, speed=speed_factor, faults=faults,
                          keithley_model=keithley_model, keithley_port=keithley_port,
                          firmware=firmware, read_ahead=batch,
                          hold_until_driven=hold_until_driven).start()
    except FirmwareMissing as exc:
        raise ConfigError(f"--firmware: {exc}") from None
    except OSError as exc:  # the SCPI twin's port taken, or no pty left
        what = f"--port {keithley_port}" if keithley_port else "the simulated bench"
        raise ConfigError(f"{what}: cannot start ({exc.strerror or exc}); choose another port "
                          "or free this one") from None


class ChildSimSession:
    """A simulated bench running in a child process (``python -m sphbench.commands.simsession``),
    with what the acquisition needs of a SimSession: the resource strings, the parameters
    as dotted names, the seed, and stop(). The child dies with this process (its stdin
    closes; on Linux also PR_SET_PDEATHSIG), and a Ctrl-C at the terminal does not reach it:
    this process stops it once the run is closed."""

    def __init__(self, options: dict) -> None:
        options = {**options, "parent": os.getpid()}  # the child ends when this process does
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "sphbench.commands.simsession", json.dumps(options)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, start_new_session=True)
        line = self.proc.stdout.readline()
        try:
            ready = json.loads(line)
        except ValueError:
            ready = {"error": f"the simulated bench did not start ({line.strip() or 'no output'})"}
        if "error" in ready:
            self.stop()
            raise ConfigError(ready["error"])
        self.keithley_resource: str = ready["keithley"]
        self.counter_port: str = ready["counter"]
        self.seed: int = ready["seed"]
        self._flat: dict = ready["params"]
        self.position: str = ready.get("position", "")  # where the bench is (the child says)
        self._io = threading.Lock()
        threading.Thread(target=self._listen, daemon=True, name="sim-session").start()

    def _listen(self) -> None:
        """The child's reports after the first line: ``{"turned": position}``."""
        for line in self.proc.stdout:
            try:
                msg = json.loads(line)
            except ValueError:
                continue
            if isinstance(msg, dict) and isinstance(msg.get("turned"), str):
                self.position = msg["turned"]

    def turn_to(self, position: str) -> None:
        """The simulated operator turns the bench (a line to the child)."""
        with self._io:
            self.proc.stdin.write(json.dumps({"turn": position}) + "\n")
            self.proc.stdin.flush()

    class _Params:
        def __init__(self, flat: dict) -> None:
            self._flat = flat

        def flat(self) -> dict:
            return dict(self._flat)

    @property
    def params(self) -> ChildSimSession._Params:
        return self._Params(self._flat)

    def stop(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.close()
            except OSError:
                pass
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def start_child_sim_session(speed: str = "1", seed: int = 0, sets: list[str] | None = None,
                            sim_faults: str | None = None, firmware: bool = False,
                            profile: str = "default", drive_changes: bool = True,
                            hold_until_driven: bool = True) -> ChildSimSession:
    """start_sim_session in a child process; the same one-line ConfigError for bad options."""
    return ChildSimSession({"speed": speed, "seed": seed, "sets": list(sets or []),
                            "sim_faults": sim_faults, "firmware": firmware,
                            "profile": profile, "drive_changes": drive_changes,
                            "hold_until_driven": hold_until_driven})


def end_process(session, limit_s: float = STOP_LIMIT_S) -> None:
    """Stop ``session``'s twins and end this process (status 0); twins that do not stop
    within ``limit_s`` (a thread stuck on a port nobody reads) end with it (status 1)
    rather than keep a bench running that nobody can reach."""
    stopper = threading.Thread(target=session.stop, daemon=True, name="stop")
    stopper.start()
    stopper.join(limit_s)
    try:
        sys.stdout.flush()
    except (OSError, ValueError):
        pass
    os._exit(1 if stopper.is_alive() else 0)


def _watch_parent(parent: int, done: threading.Event) -> None:
    """Set ``done`` when the parent is gone: PR_SET_PDEATHSIG misses a parent that died
    before the child asked for it, and a stdin a grandchild still holds never closes."""
    while not done.wait(PARENT_POLL_S):
        if os.getppid() != parent:
            done.set()


def _child_main(options: str) -> int:
    """The child: start the bench, say where it is in one JSON line, run until stdin
    closes (the parent stopped it or died), the parent is gone, or SIGTERM; then end
    within STOP_LIMIT_S, whatever the twins do."""
    try:
        import ctypes

        ctypes.CDLL(None).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    o = json.loads(options)
    parent = o.get("parent")
    if parent is not None and os.getppid() != parent:
        return 0  # the parent died before this process could watch it: start nothing
    done = threading.Event()

    def on_term(*_) -> None:
        if done.is_set():  # a second SIGTERM while stopping: end now
            os._exit(1)
        done.set()

    signal.signal(signal.SIGTERM, on_term)
    if parent is not None:
        threading.Thread(target=_watch_parent, args=(parent, done), daemon=True,
                         name="parent").start()
    # the counter twin computes while the Keithley twin waits for a query: a short switch
    # interval lets the SCPI reply go out within a fraction of a millisecond, not 5 ms
    sys.setswitchinterval(2e-4)
    try:
        session = start_sim_session(o["speed"], o["seed"], o["sets"], o["sim_faults"],
                                    o["firmware"], profile=o["profile"],
                                    drive_changes=o["drive_changes"],
                                    hold_until_driven=o.get("hold_until_driven", True))
    except ConfigError as exc:
        print(json.dumps({"error": str(exc)}), flush=True)
        return 2
    try:
        print(json.dumps({"keithley": session.keithley_resource,
                          "counter": session.counter_port, "seed": session.seed,
                          "params": session.params.flat(), "position": session.position}),
              flush=True)

        def watch_stdin() -> None:
            # one JSON command a line ({"turn": position}); the end of stdin stops the bench
            try:
                for line in sys.stdin:
                    try:
                        cmd = json.loads(line)
                    except ValueError:
                        continue
                    if isinstance(cmd, dict) and isinstance(cmd.get("turn"), str):
                        try:
                            session.turn_to(cmd["turn"])
                        except ValueError as exc:
                            print(json.dumps({"error": str(exc)}), flush=True)
            except (OSError, ValueError):
                pass
            done.set()

        def report_turns() -> None:
            # the bench turns at a chunk's start: say so, for the host's operator
            seen = len(session.bench.turns)
            while not done.wait(0.02):
                turns = session.bench.turns
                while seen < len(turns):
                    print(json.dumps({"turned": turns[seen][1], "t": turns[seen][0]}),
                          flush=True)
                    seen += 1

        threading.Thread(target=watch_stdin, daemon=True).start()
        threading.Thread(target=report_turns, daemon=True).start()
        done.wait()
    finally:
        end_process(session)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    code = _child_main(sys.argv[1])
    sys.stdout.flush()
    # the bench is stopped and its files are gone: skip the interpreter's teardown (a
    # fraction of a second of freeing numpy, scipy and h5py), which the parent would wait for
    os._exit(code)
