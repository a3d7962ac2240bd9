"""``sphbench sim serve``: the simulated bench alone, its resource strings printed, until
Ctrl-C or SIGTERM."""

from __future__ import annotations

from collections.abc import Callable


def run_serve(speed: str, seed: int, sets: list[str] | None, profile: str,
              sim_faults: str | None, port: int, firmware: bool, echo: Callable[..., None]) -> int:
    import signal
    import threading

    from sphbench.commands.simsession import start_sim_session

    # any client may connect, a counter alone too: the bench's time runs from the start
    session = start_sim_session(speed, seed, sets or [], sim_faults, firmware, keithley_port=port,
                                profile=profile, hold_until_driven=False)
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    echo(f"keithley {session.keithley_resource}")
    echo(f"counter  {session.counter_port}")
    echo("simulated bench running; Ctrl-C stops it", err=True)
    try:
        done.wait()
    finally:
        session.stop()
    return 0
