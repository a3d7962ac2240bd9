"""A running simulated bench: the bench, its clock and every twin, started together."""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass, field

from sphbench.sim.twins.bench import BenchParams, SimClock, SimulatedBench
from sphbench.sim.twins.counter import CounterFaults, CounterTwin
from sphbench.sim.twins.keithley import KeithleyFaults, KeithleyTwin


@dataclass
class SimFaults:
    """Faults for every twin (see docs/reliability.md for the spec language)."""

    counter: CounterFaults = field(default_factory=CounterFaults)
    keithley: KeithleyFaults = field(default_factory=KeithleyFaults)

    def event_times(self) -> list[float]:
        """The simulated times (s) at which a fault starts (every ``*_at`` list of either
        twin's faults) or a silent sensor answers again."""
        c = self.counter
        starts = [t for faults in (c, self.keithley)
                  for name, times in vars(faults).items() if name.endswith("_at") for t in times]
        return [float(t) for t in (*starts, *(t + c.sensor_silent_s for t in c.sensor_silent_at))]


class SimSession:
    """Bench plus twins; ``counter_port`` and ``keithley_resource`` are what drivers open."""

    def __init__(self, params: BenchParams | None = None, seed: int = 0,
                 speed: float | None = None, faults: SimFaults | None = None,
                 keithley_model: str = "2460", keithley_port: int = 0,
                 counter_preset: int = 0, firmware: bool = False,
                 read_ahead: bool = False, hold_until_driven: bool = True) -> None:
        self.params = params or BenchParams()
        self.seed = seed
        self.faults = faults or SimFaults()
        self.bench = SimulatedBench(self.params, seed)
        self.bench.break_at(self.faults.event_times())
        cf = self.faults.counter
        # the receiver is the bench's: both counter twins see its outages and glitches
        self.bench.gps.outages = [(t, t + cf.pps_lost_s) for t in cf.pps_lost_at]
        self.bench.gps.jumps = list(cf.pps_jump_at)
        self.clock = SimClock(speed)
        # a by-id style link, as udev makes for a real Uno: it follows the pty when the
        # simulated cable is pulled and plugged back
        self._link_dir = tempfile.mkdtemp(prefix="sphbench-serial-")
        if firmware:
            # the compiled sketch in simavr instead of the Python twin (sim/firmware_twin.py)
            from sphbench.sim.twins.firmware import FirmwareTwin

            cf = self.faults.counter
            silent = [(t, t + cf.sensor_silent_s) for t in cf.sensor_silent_at]
            self.counter = FirmwareTwin(self.bench, self.clock, link_dir=self._link_dir,
                                        sensor_silent=silent)
        else:
            self.counter = CounterTwin(self.bench, self.clock, counter_preset=counter_preset,
                                       faults=self.faults.counter, seed=seed,
                                       link_dir=self._link_dir, read_ahead=read_ahead,
                                       hold_until_driven=hold_until_driven)
        self.keithley = KeithleyTwin(self.bench, port=keithley_port, model=keithley_model,
                                     faults=self.faults.keithley)

    def turn_to(self, position: str) -> None:
        """The simulated operator turns the bench to ``position`` (sim.model.positions)
        after the bench's operator_delay_s of simulated time."""
        self.bench.turn_to(position)

    @property
    def position(self) -> str:
        """The bench's position now ("" as set up)."""
        return self.bench.position

    @property
    def counter_port(self) -> str:
        return self.counter.path

    @property
    def keithley_resource(self) -> str:
        return self.keithley.resource

    def start(self) -> SimSession:
        self.keithley.start()
        self.counter.start()
        return self

    def stop(self) -> None:
        self.counter.stop()
        self.keithley.stop()
        shutil.rmtree(self._link_dir, ignore_errors=True)

    def __enter__(self) -> SimSession:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
