"""Integrator speed and accuracy: 24 h of the driven oscillator and 2 h of a free eccentric
orbit, each against a run with an 8x tighter tolerance.

Prints wall time, periods per second and the largest passage-time difference; for the free
orbit also the difference from its exact solution by quadrature (sim/free_orbit.py).
Usage: python benchmarks/simulate.py [--hours 24] [--free-hours 2] [--rtol 1e-12]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sphbench.sim.model.dynamics import Oscillator, OscillatorParams, circular_state
from sphbench.sim.model.free_orbit import FreeOrbit
from sphbench.sim.model.laws import DesignLaw
from sphbench.sim.model.motor import MotorParams

INERTIA = 1.23e-3


def driven(hours: float, rtol: float, method: str) -> tuple[np.ndarray, float]:
    law = DesignLaw()
    osc = Oscillator(law, OscillatorParams(INERTIA, 100.0), MotorParams(), rtol=rtol,
                     atol=rtol * 1e-3, method=method)
    osc.set_state(circular_state(law, INERTIA, np.radians(4), eccentricity=0.05))
    steps = [(3600.0 * h, 0.08 + 0.01 * ((h // 3) % 3 - 1))
             for h in range(0, max(int(hours), 1), 3)]
    t0 = time.perf_counter()
    p = osc.run(hours * 3600.0, drive=steps)
    return p.times, time.perf_counter() - t0


def free_start():
    law = DesignLaw()
    return law, circular_state(law, INERTIA, np.radians(4), eccentricity=0.05)


def free(hours: float, rtol: float, method: str) -> tuple[np.ndarray, float]:
    law, start = free_start()
    osc = Oscillator(law, OscillatorParams(INERTIA, np.inf),
                     MotorParams(crank_inertia=0.0, coulomb_friction=0.0), rtol=rtol,
                     atol=rtol * 1e-3, method=method)
    osc.set_state(start)
    t0 = time.perf_counter()
    p = osc.run(hours * 3600.0)
    return p.times, time.perf_counter() - t0


def free_exact(hours: float) -> np.ndarray:
    """The free orbit's passages by quadrature (sim.free_orbit), stepping nothing."""
    law, start = free_start()
    return FreeOrbit(law, INERTIA, start).passages(hours * 3600.0).times


# targets: the driven day at 1e6 periods/s at rtol 1e-9 (issue 38, item 6; 300,000 before);
# the free orbit, whose accepted path is the exact quadrature, holds the integrator to
# 30,000 periods/s
TARGET_ERROR = 1e-9  # s
TARGETS = {"driven": 1_000_000.0, "free orbit (integrator)": 30_000.0,
           "free orbit (exact quadrature)": 30_000.0}  # periods/s


def report(name: str, fn, hours: float, rtol: float, exact: np.ndarray | None = None) -> list:
    """Print each method's figures; return (rate periods/s, error s, method) for each."""
    results = []
    for method in ("dopri", "dop853", "gbs"):
        fn(0.01, rtol, method)  # load the compiled kernel outside the timing
        times, wall = fn(hours, rtol, method)
        ref, wall_ref = fn(hours, rtol / 8, method)
        n = min(times.size, ref.size)
        err = float(np.max(np.abs(times[:n] - ref[:n])))
        print(f"{name} [{method}]: {times.size} periods in {wall:.2f} s wall = "
              f"{times.size / wall:,.0f} periods/s (rtol {rtol:g}); max passage-time difference "
              f"against rtol {rtol / 8:g} ({wall_ref:.1f} s): {err:.3e} s")
        if exact is not None:
            n = min(times.size, exact.size)
            err = max(err, float(np.max(np.abs(times[:n] - exact[:n]))))
            print(f"    against the exact solution: {np.max(np.abs(times[:n] - exact[:n])):.3e} s")
        results.append((times.size / wall, err, method))
    return results


def verdict(name: str, results: list) -> None:
    """The fastest method within the accuracy target, and whether it meets its speed target."""
    target = TARGETS[name]
    ok = [r for r in results if r[1] <= TARGET_ERROR]
    if not ok:
        print(f"{name}: no method holds {TARGET_ERROR:g} s at this tolerance")
        return
    rate, err, method = max(ok)
    met = "met" if rate >= target else f"NOT met ({target / rate:.1f}x short)"
    print(f"{name}: {method}, {rate:,.0f} periods/s at {err:.1e} s: target {target:,.0f} {met}")


def exact_rate(hours: float) -> tuple[float, int]:
    """Passages a second of the exact quadrature (the accepted free-orbit path)."""
    free_exact(0.01)
    t0 = time.perf_counter()
    n = free_exact(hours).size
    return n / (time.perf_counter() - t0), n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--hours", type=float, default=24.0)
    ap.add_argument("--free-hours", type=float, default=2.0)
    ap.add_argument("--rtol", type=float, default=1e-12)
    a = ap.parse_args()
    drv = report("driven, eccentric start, drive steps every 3 h", driven, a.hours, a.rtol)
    exact = free_exact(a.free_hours)
    fr = report("free orbit, 5 % eccentricity", free, a.free_hours, a.rtol, exact)
    fr += report("free orbit, 5 % eccentricity, tighter", free, a.free_hours, a.rtol / 10, exact)
    rate, n = exact_rate(a.free_hours)
    print(f"free orbit by exact quadrature: {n} periods at {rate:,.0f} periods/s (no stepping; "
          "exact to rounding)")
    print(f"targets: passage times to {TARGET_ERROR:g} s (error: the larger of the differences "
          "from the tighter run and the exact solution)")
    verdict("driven", drv)
    verdict("free orbit (integrator)", fr)
    verdict("free orbit (exact quadrature)", [(rate, 0.0, "quadrature")])


if __name__ == "__main__":
    main()
