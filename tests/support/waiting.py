"""Waiting on what a run has written, never on the clock alone."""

import time

import h5py


def wait_for_rows(path, rows: int = 100, timeout: float = 120.0) -> None:
    """Until the run file at ``path`` holds more than ``rows`` flushed passages (read without
    HDF5's lock, as another process writes it). The timeout only bounds a broken run."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        try:
            with h5py.File(path, "r", locking=False) as f:
                if f["counter/ticks"].shape[0] > rows:
                    return
        except (OSError, KeyError):
            pass  # not created, or not flushed yet
        time.sleep(0.05)
    raise AssertionError(f"{path}: the run wrote no more than {rows} passages in {timeout:g} s")
