"""One simulated bench: oscillator, motor, crank, encoder and RTC, observed by every twin.

The bench advances in chunks of simulated time. Each chunk integrates the dynamics at
the current drive, finds the crank's crossings of the encoder grid (``grid`` crossings per
turn, the reference at grid index 0), latches them with the RTC and appends them to the
ground-truth log. Drive changes take effect at the next chunk boundary. The bench's noises
and its temperature hold their values over cells fixed in simulated time, so how the time
is cut into chunks changes the work, not the bench.
"""

from __future__ import annotations

import threading
import time
from array import array
from dataclasses import dataclass, field, replace

import numpy as np

from sphbench.ground.quantities import COUNTS_PER_TURN, SECONDS_PER_DAY
from sphbench.sim.model.dynamics import Oscillator, OscillatorParams, State, method_code, steady_theta
from sphbench.sim.model.flexure import FlexureParams
from sphbench.sim.model.laws import LAWS, law_by_name
from sphbench.sim.model.motor import MotorParams, limited_current, terminal_voltage
from sphbench.sim.model.orbits import circular_phi_dot
from sphbench.sim.model.params import flatten, with_dotted
from sphbench.sim.model.positions import buckled, oriented, parse_position, stiffness_factor
from sphbench.sim.model.thermal import ThermalParams
from sphbench.sim.twins.gps import GpsReceiver, PpsParams
from sphbench.sim.twins.rtc import Rtc, RtcParams, Thermometer


@dataclass(frozen=True)
class BenchParams:
    """Everything that defines a simulated bench (SI units).

    Attributes:
        law: restoring law name (design, scissors, linear, springs).
        theta0_deg: initial tilt (degrees); the bench starts on the circular orbit there.
            0 (the default) starts on the steady orbit that ``start_current_a`` maintains,
            as a bench that has been running for a while.
        start_current_a: the drive the default start is in equilibrium with (A).
        eccentricity: initial relative phi_dot deficit (0 = circular start).
        grid: encoder-grid crossings computed per turn (position samples divide it).
        reference_angle: crank angle of the reference pulse (rad).
        edge_jitter: standard deviation of the reference edge time (s).
        disc_eccentricity: encoder disc eccentricity as an angle error amplitude (rad).
        chunk: simulated seconds computed per step of the bench (s): a unit of work, not
            of physics (see ``noise_cell``); drive changes act at chunk boundaries.
        rtol: integrator relative tolerance; 1e-9 holds every passage within 1e-9 s of a
            solution 10,000 times tighter over 6 h (docs/simulator.md), 3e-5 of a tick.
        method: integrator (see sphbench.sim.model.dynamics.Oscillator): "dop853" is the
            cheapest for the bench, whose drive noise keeps a small nutation going: the
            eighth-order pair takes longer steps on it than "dopri" at the same error.
        noise_v: Keithley voltage reading noise, standard deviation (V).
        current_noise_a: noise of the drive current (A rms), a new value every noise cell:
            the torque it adds and takes changes the orbit, and the period with it (white
            frequency noise through the oscillator's own energy response).
        rate_walk_s_per_day: random walk of the rate (s/day rms after one day): the slow
            wander of a real oscillator (creep and ageing of the springs), applied as a
            stiffness change cell by cell.
        noise_cell: the bench's noises and its temperature hold one value for this long (s),
            on a grid fixed in simulated time: the physics does not depend on ``chunk``, so
            a seed gives the same bench at every speed.
        boot_delay: Uno reset-to-banner delay, in wall seconds (s).
        position: the bench's orientation at the start (sim.model.positions: a name such as
            i-up, or gi,gj,gk); "" keeps the flexure's own gravity (the paper's). The
            bench follows a position through its orbit stiffness (positions.stiffness_factor):
            the isotropy defect gravity adds is not simulated, the central law stays.
        operator_delay_s: simulated seconds the simulated operator takes to turn the bench
            to the next position of a program (s).
        encoder_wired: the encoder's A/B lines wired to the Uno (D3, D4); False for a
            bench without them (the lines held high by the pull-ups): heartbeats carry
            position 0 and no position sample is sent.
        flexure, body, motor, rtc, thermal, pps: the parts' own parameters (see their
            classes; pps is the GPS receiver's 1 PPS on the counter's reference input).
    """

    law: str = "design"
    theta0_deg: float = 0.0
    start_current_a: float = 0.08
    eccentricity: float = 0.0
    grid: int = 8
    reference_angle: float = 0.0
    edge_jitter: float = 0.0
    disc_eccentricity: float = 0.0
    chunk: float = 0.5
    rtol: float = 1e-9
    method: str = "dop853"
    noise_v: float = 1e-5
    current_noise_a: float = 2e-5
    rate_walk_s_per_day: float = 0.02
    noise_cell: float = 0.5
    boot_delay: float = 0.05
    position: str = ""
    operator_delay_s: float = 120.0
    encoder_wired: bool = True
    flexure: FlexureParams = field(default_factory=FlexureParams)
    body: OscillatorParams = field(default_factory=OscillatorParams)
    motor: MotorParams = field(default_factory=MotorParams)
    rtc: RtcParams = field(default_factory=RtcParams)
    thermal: ThermalParams = field(default_factory=ThermalParams)
    pps: PpsParams = field(default_factory=PpsParams)

    def __post_init__(self) -> None:
        if self.law not in LAWS:
            raise ValueError(f"law {self.law!r}: use one of {', '.join(LAWS)}")
        if not self.noise_cell > 0 or not self.chunk > 0:
            raise ValueError("chunk and noise_cell must be positive (s)")
        if not self.operator_delay_s >= 0:
            raise ValueError("operator_delay_s must be zero or positive (s)")
        if self.position:
            check_position(self.flexure, self.position)
        method_code(self.method)

    def flat(self) -> dict[str, float | str]:
        """All parameters as dotted names (``motor.torque_constant``) for run-file metadata."""
        return flatten(self)

    def with_overrides(self, values: dict[str, str]) -> BenchParams:
        """A copy with dotted-name overrides (``motor.coulomb_friction=2e-5``, ``flexure.L=0.1``),
        by the model's one mapper (:func:`sphbench.sim.model.params.with_dotted`).

        Raises KeyError for unknown names and ValueError for bad values.
        """
        return with_dotted(self, values)


def check_position(flexure: FlexureParams, position: str) -> str:
    """The canonical name of ``position``; ValueError (a PositionError) for one the model
    does not know or the design cannot hold (a beam past its buckling load)."""
    name, g = parse_position(position)
    why = buckled(oriented(flexure, g))
    if why:
        raise ValueError(f"position {name}: {why}; the design cannot hold the sphere so")
    return name


@dataclass
class Crossings:
    """Grid crossings of one chunk: true time (s), edge time (s), latched tick, grid index."""

    t_true: np.ndarray
    t_edge: np.ndarray
    tick: np.ndarray
    index: np.ndarray


class SimulatedBench:
    """The shared world of the twins. Thread-safe; deterministic for a seed and drive."""

    def __init__(self, params: BenchParams | None = None, seed: int = 0) -> None:
        self.params = params or BenchParams()
        self.seed = seed
        p = self.params
        self.law = law_by_name(p.law, p.flexure)
        body = replace(p.body, inertia=p.flexure.I)
        self.oscillator = Oscillator(self.law, body, p.motor, rtol=p.rtol, atol=p.rtol * 1e-3,
                                     method=p.method)
        if p.theta0_deg > 0:
            theta0 = np.radians(p.theta0_deg)
        else:
            theta0 = steady_theta(self.law, body, p.motor, p.start_current_a)
        w = circular_phi_dot(self.law, body.inertia, theta0) * (1 - p.eccentricity)
        self.oscillator.set_state(State(theta0, 0.0, p.reference_angle + 0.5, w))
        self.rtc = Rtc(p.rtc, seed)
        self.thermometer = Thermometer(p.thermal, p.rtc, seed)
        self.gps = GpsReceiver(p.pps, seed)
        # the bench's orientation: its name and the factor on the restoring stiffness
        self.position = check_position(p.flexure, p.position) if p.position else ""
        self._orientation = stiffness_factor(p.flexure, p.position) if p.position else 1.0
        self._turn: tuple[float, str] | None = None  # (sim time due, position) of a turn
        self.turns: list[tuple[float, str]] = []  # (sim time, position) of every turn made
        self._rng = np.random.default_rng([seed, 0xBE7C])
        # the oscillator's own noises draw from their own stream, so that switching them
        # off leaves every other random draw of a seed as it was
        self._noise_rng = np.random.default_rng([seed, 0x401E])
        self.rate_walk = 0.0  # fractional period offset of the rate's random walk
        # the noise cells drawn so far: index of the last one, its rate walk and drive noise
        self._cell = -1
        self._cell_walk = np.zeros(0)
        self._cell_noise = np.zeros(0)
        self.lock = threading.RLock()  # the bench as the twins see it
        self._stepping = threading.Lock()  # one chunk integrates at a time
        self.state = self.oscillator.state  # the oscillator at the end of the last chunk
        self.t = 0.0  # simulated time integrated so far (s)
        self.setpoint = 0.0  # current asked of the source (A)
        self.vlim = 2.0  # source voltage limit (V)
        self.output_on = False
        self.driven = False  # whether the drive's output was ever switched on
        self.actual_current = 0.0
        self.tripped = False
        self.blocked = False
        self.blocked_until = -1.0
        self._breaks: list[float] = []  # simulated times a chunk must end at (s)
        # every reference passage as flat rows (t_true, t_edge, tick, k): 32 bytes a passage,
        # so a simulated week stays small
        self._truth = array("d")
        # (fractional) grid index and time of the latest crossings, from the start position
        g0 = (self.oscillator.state.phi - p.reference_angle) / (2 * np.pi) * p.grid
        self._grid = (np.array([g0]), np.array([0.0]))

    # drive -----------------------------------------------------------------
    def set_drive(self, setpoint: float | None = None, vlim: float | None = None,
                  output: bool | None = None) -> None:
        """Change the source; takes effect from the next chunk."""
        with self.lock:
            if setpoint is not None:
                self.setpoint = float(setpoint)
            if vlim is not None:
                self.vlim = float(vlim)
            if output is not None:
                self.output_on = bool(output)
                self.driven = self.driven or self.output_on
            self._update_current()

    def _update_current(self) -> None:
        self.actual_current, self.tripped = limited_current(
            self.params.motor, self.setpoint, self.vlim, self.output_on,
            self.state.phi_dot)

    def terminal_voltage(self) -> float:
        """Voltage across the motor now (V): R i + k_e omega + reading noise."""
        with self.lock:
            noise = float(self.params.noise_v * self._rng.standard_normal())
            if not self.output_on:  # output relay open: the instrument sees no motor
                return noise
            return terminal_voltage(self.params.motor, self.actual_current,
                                    self.state.phi_dot) + noise

    def block_until(self, t: float) -> None:
        """Block the crank (a jammed pin) until simulated time t (s)."""
        with self.lock:
            self.blocked = True
            self.blocked_until = t

    def break_at(self, times: list[float]) -> None:
        """End chunks at these simulated times (s), so that an event scheduled there (a
        fault) happens when it is due rather than at the end of a chunk."""
        with self.lock:
            self._breaks = sorted(set(self._breaks) | {float(t) for t in times})

    # time ------------------------------------------------------------------
    def advance(self, t_end: float | None = None) -> Crossings:
        """Integrate one chunk (or to ``t_end``) and return its grid crossings. A chunk
        ends early at a time given to :meth:`break_at` and where a blocked crank frees.

        The integration itself runs outside ``lock``: a twin reading the source meanwhile
        sees the bench as the last chunk left it, and a drive it sets acts from the next
        chunk, as it would if it had come a moment later.
        """
        with self._stepping:
            with self.lock:
                p = self.params
                self._apply_turn()
                t1 = self.t + p.chunk if t_end is None else t_end
                if t_end is None:
                    while self._breaks and self._breaks[0] <= self.t:
                        self._breaks.pop(0)
                    if self._breaks:
                        t1 = min(t1, self._breaks[0])
                    if self.blocked and self.blocked_until > self.t:
                        t1 = min(t1, self.blocked_until)
                if self.blocked and t1 > self.blocked_until >= 0:
                    self.blocked = False
                    self.blocked_until = -1.0
                blocked = self.blocked
                if not blocked:
                    cells, drive, scale = self._cells(self.t, t1)
            if blocked:
                self.oscillator.set_state(replace(self.oscillator.state, phi_dot=0.0,
                                                  theta_dot=0.0, t=t1))
                res_t, res_k = np.zeros(0), np.zeros(0, dtype=np.int64)
            else:
                res = self.oscillator.run(t1, drive=np.column_stack([cells, drive]),
                                          ref=p.reference_angle, div=p.grid, stiffness=scale)
                res_t, res_k = res.times, res.index
            with self.lock:
                return self._publish(t1, res_t, res_k)

    def _publish(self, t1: float, res_t: np.ndarray, res_k: np.ndarray) -> Crossings:
        """The chunk to ``t1`` is integrated: latch its crossings, log the passages and make
        the new state what the twins see (called with ``lock`` held)."""
        p = self.params
        self.t = t1
        self.state = self.oscillator.state
        edge = res_t.copy()
        if p.edge_jitter > 0:
            edge = edge + p.edge_jitter * self._rng.standard_normal(edge.size)
        if p.disc_eccentricity > 0 and res_k.size:
            # an eccentric disc shifts each grid line by a fixed angle error
            w = max(abs(self.state.phi_dot), 1e-9)
            shift = p.disc_eccentricity * np.sin(2 * np.pi * (res_k % p.grid) / p.grid)
            edge = edge + shift / w
        ticks = self.rtc.ticks(np.maximum(edge, 0.0))
        out = Crossings(res_t, edge, ticks, res_k)
        if res_k.size:
            pi, pt = self._grid
            keep = slice(-1, None) if pi.size else slice(0, 0)
            self._grid = (np.concatenate([pi[keep], res_k.astype(np.float64)]),
                          np.concatenate([pt[keep], res_t]))
        ref = res_k % p.grid == 0
        n_ref = int(np.count_nonzero(ref))
        if n_ref:
            rows = np.empty((n_ref, 4))
            rows[:, 0], rows[:, 1] = res_t[ref], edge[ref]
            rows[:, 2], rows[:, 3] = ticks[ref], res_k[ref]
            self._truth.frombytes(rows.tobytes())
        self._update_current()
        return out

    def _cells(self, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The noise cells over [t0, t1) s: start times (s, the first at t0), drive current
        (A) and factor on the restoring torque, each cell's noises drawn once, in order."""
        p = self.params
        cell = p.noise_cell
        k0 = int(np.floor(t0 / cell))
        k1 = max(int(np.ceil(t1 / cell)) - 1, k0)
        if k1 > self._cell:
            # every cell draws its two normals whatever the settings, so that the stream
            # does not depend on how the run is cut into chunks
            n = k1 - self._cell
            z = self._noise_rng.standard_normal((n, 2))
            step = p.rate_walk_s_per_day / SECONDS_PER_DAY * np.sqrt(cell / SECONDS_PER_DAY)
            walk = self.rate_walk + step * np.cumsum(z[:, 0])
            keep = max(self._cell - k0 + 1, 0)  # cells of this span drawn before
            self._cell_walk = np.concatenate([self._cell_walk[-keep:] if keep else [], walk])
            self._cell_noise = np.concatenate([self._cell_noise[-keep:] if keep else [],
                                               p.current_noise_a * z[:, 1]])
            self._cell = k1
            self.rate_walk = float(walk[-1])
        m = k1 - k0 + 1
        walk, noise = self._cell_walk[-m:], self._cell_noise[-m:]
        k = np.arange(k0, k1 + 1)
        starts = k * cell
        starts[0] = t0
        # the period goes as k^-1/2: a fractional period offset y is a stiffness factor
        # (1 + y)^-2; the temperature is taken at the middle of the cell
        scale = (self._orientation * p.thermal.stiffness_scale((k + 0.5) * cell)
                 / (1.0 + walk) ** 2)
        drive = np.full(m, self.actual_current)
        if self.output_on and not self.tripped and self.actual_current:
            drive += noise
        return starts, drive, scale

    def turn_to(self, position: str, delay_s: float | None = None) -> str:
        """The simulated operator turns the bench to ``position`` ``delay_s`` simulated
        seconds from now (default operator_delay_s): from the first chunk after it, the
        restoring stiffness follows. Returns the position's name; ValueError for one the
        design cannot hold."""
        with self.lock:
            name = check_position(self.params.flexure, position)
            delay = self.params.operator_delay_s if delay_s is None else delay_s
            self._turn = (self.t + delay, position)
            self.break_at([self.t + delay])
            return name

    def _apply_turn(self) -> None:
        """Called with ``lock`` held at a chunk's start: a turn that is due takes effect."""
        if self._turn is not None and self.t >= self._turn[0] - 1e-9:
            _, position = self._turn
            self._turn = None
            self.position = check_position(self.params.flexure, position)
            self._orientation = stiffness_factor(self.params.flexure, position)
            self.turns.append((self.t, self.position))

    def pps_edges(self, t0: float, t1: float) -> np.ndarray:
        """True times (s) of the GPS receiver's pulses in (t0, t1]."""
        with self.lock:
            return self.gps.edges(t0, t1)

    def set_aging(self, value: int, t: float | None = None) -> int:
        """Write the DS3231's aging register (LSB) at bench time ``t`` (default now): the
        RTC's frequency follows from the next 64 s boundary after the bench's current
        chunk (the chunk's latches are already made)."""
        with self.lock:
            t = self.t if t is None else max(t, self.t)
            return self.rtc.set_aging(t, int(value))

    def temperature_register(self, t: float) -> int:
        """The DS3231's temperature register at bench time ``t`` (s): quarter degrees C."""
        with self.lock:
            return int(self.thermometer.register(t))

    def encoder_counts(self, t: np.ndarray) -> np.ndarray:
        """encoder_count for times ``t`` (s) within the last chunk, as int64: the same
        arithmetic, element by element."""
        with self.lock:
            idx, tt = self._grid
            t = np.asarray(t, dtype=float)
            p = self.params
            s = self.state
            g = (s.phi + s.phi_dot * (t - s.t) - p.reference_angle) / (2 * np.pi) * p.grid
            if idx.size >= 2:
                inside = (tt[0] <= t) & (t <= tt[-1])
                g = np.where(inside, np.interp(t, tt, idx), g)
            return np.floor(g * COUNTS_PER_TURN / p.grid + 1e-9).astype(np.int64)

    def encoder_count(self, t: float) -> int:
        """Encoder position (counts from the reference) at time t within the last chunk.

        The crank angle between grid crossings is interpolated linearly; the firmware
        harness places the quadrature edges the same way, so both twins agree.
        """
        return int(self.encoder_counts(np.array([t]))[0])

    def ground_truth(self) -> np.ndarray:
        """All reference passages so far: columns t_true, t_edge, tick, grid index."""
        with self.lock:
            return np.frombuffer(self._truth, dtype=np.float64).reshape(-1, 4).copy()


class SimClock:
    """Simulated time against wall time: ``speed`` times real time, or as fast as possible."""

    def __init__(self, speed: float | None) -> None:
        self.speed = speed  # None = max
        self._w0 = time.monotonic()

    @property
    def is_max(self) -> bool:
        return self.speed is None

    def now(self) -> float:
        """Simulated seconds since start (inf at max speed: nothing waits)."""
        if self.speed is None:
            return float("inf")
        return (time.monotonic() - self._w0) * self.speed

    def delay_until(self, t_sim: float) -> float:
        """Wall seconds until simulated time ``t_sim`` is due (0 at max speed)."""
        if self.speed is None:
            return 0.0
        return t_sim / self.speed - (time.monotonic() - self._w0)

    def wait_until(self, t_sim: float, stop: threading.Event) -> None:
        if self.speed is None:
            return
        delay = t_sim / self.speed - (time.monotonic() - self._w0)
        if delay > 0:
            stop.wait(delay)


PROFILES: dict[str, dict[str, str]] = {
    # the bench as shipped: a small daily swing and the oscillator's own modest noises
    "default": {},
    # a deterministic bench: no noise of its own and a lab held at constant temperature
    "quiet": {"thermal.amplitude_k": "0", "current_noise_a": "0", "rate_walk_s_per_day": "0",
              "rtc.temperature_noise_k": "0"},
    # a lab without climate control: a 2 K daily swing (1 K amplitude), a noisier drive and
    # a wandering rate; a day's e_i spans a few s/day, like the paper's fig. 29
    "lab": {"thermal.amplitude_k": "1.0", "thermal.sensor_lag_s": "300",
            "current_noise_a": "5e-5", "rate_walk_s_per_day": "0.1"},
}


def profile_overrides(name: str) -> dict[str, str]:
    """The parameter overrides of a named bench profile (``default``, ``quiet``, ``lab``);
    KeyError for an unknown one."""
    return dict(PROFILES[name])


def parse_speed(text: str) -> float | None:
    """``max`` -> None, else a positive float of real time."""
    if text.strip().lower() == "max":
        return None
    value = float(text)
    if not value > 0:
        raise ValueError("speed must be positive or max")
    return value
