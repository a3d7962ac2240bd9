"""One process owns a bench: a second acquire (or a dry run) beside a running one is refused
in one line before it sends either instrument anything, and the running run's drive is
untouched (docs/reliability.md, "Who may touch the bench")."""

import fcntl
import os
import signal
import subprocess
import sys

import h5py
import numpy as np
import pytest

from sphbench.ground import lock as benchlock
from sphbench.ground.errors import EXIT_USAGE
from sphbench.ground.lock import BenchBusy, BenchLock, lock_path
from sphbench.sim.twins.bench import BenchParams
from sphbench.sim.twins.session import SimSession

from support.cli import run_cli
from support.waiting import wait_for_rows


def test_the_lock_is_exclusive_and_dies_with_its_holder(tmp_path):
    port = str(tmp_path / "port")
    with BenchLock(port):
        code = ("import sys; from sphbench.ground.lock import BenchLock, BenchBusy\n"
                f"try:\n    BenchLock({port!r}).acquire()\nexcept BenchBusy as e:\n"
                "    print(e); sys.exit(7)")
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert r.returncode == 7 and "in use" in r.stdout, r.stderr
    BenchLock(port).acquire().release()  # free again
    assert lock_path("/dev/serial/by-id/x") == lock_path("/dev/serial/by-id/x")


def test_the_lock_file_is_removed_on_release(tmp_path):
    port = str(tmp_path / "port")
    with BenchLock(port) as lock:
        assert lock.path.exists() and lock.path.read_text() == str(os.getpid())
    assert not lock.path.exists()
    with BenchLock(port):  # and the bench can be taken again
        pass
    assert not lock.path.exists()


def test_a_lock_file_removed_while_it_was_locked_is_not_taken_for_the_bench(tmp_path,
                                                                          monkeypatch):
    """The race of removing a lock file: this acquirer opened the file, its holder released
    (and removed) it, a third process made a new one and owns the bench, and only then did
    this acquirer's flock succeed, on the removed file. It must find that the path names
    another file, start again, and be refused by the third's lock."""
    port = str(tmp_path / "port")
    path = lock_path(port)
    real_flock = fcntl.flock
    third = []
    replaced = []

    def flock_then_replaced(fd, op):
        real_flock(fd, op)
        if not replaced:  # the first flock: the file is replaced under it
            replaced.append(True)
            os.unlink(path)
            third.append(BenchLock(port).acquire())

    monkeypatch.setattr(benchlock.fcntl, "flock", flock_then_replaced)
    try:
        with pytest.raises(BenchBusy, match="in use"):
            BenchLock(port).acquire()
    finally:
        monkeypatch.undo()
        for lock in third:
            lock.release()
    assert not path.exists()


def _live_bench(tmp_path, drive_poll_s):
    """A simulated bench at 20x, a bench.toml naming its instruments, and a run of 2 h on it
    in a process of its own: (session, config, run file, process)."""
    session = SimSession(BenchParams(boot_delay=0.05), seed=2, speed=20.0).start()
    cfg = tmp_path / "bench.toml"
    cfg.write_text(f'[instruments]\nkeithley = "{session.keithley_resource}"\n'
                   f'counter = "{session.counter_port}"\n[drive]\ndrive_poll_s = {drive_poll_s}\n')
    out = tmp_path / "first.h5"
    p = subprocess.Popen([sys.executable, "-m", "sphbench", "acquire", "--config", str(cfg),
                          "--hours", "2", "-o", str(out), "--quiet"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return session, cfg, out, p


def test_a_second_acquire_is_refused_and_the_first_keeps_its_drive(tmp_path):
    session, cfg, first, p = _live_bench(tmp_path, 2.0)
    try:
        try:
            wait_for_rows(first, 50)
            before = (session.bench.output_on, session.bench.setpoint)
            for extra in ((), ("--dry-run",)):
                second = tmp_path / f"second{len(extra)}.h5"
                rc, out, err = run_cli("acquire", "--config", cfg, "--hours", "1", "-o", second,
                                       *extra)
                lines = err.strip().splitlines()
                assert rc == EXIT_USAGE and len(lines) == 1 and "in use" in lines[0], err
                assert not second.exists()
            assert (session.bench.output_on, session.bench.setpoint) == before == (True, 0.08)
            rows = _drive_rows(first)
            wait_for_rows(first, 200)  # the first run goes on, drive readings after the refusal
        finally:
            p.send_signal(signal.SIGINT)
            out, err = p.communicate(timeout=60)
        assert p.returncode == 0, err
        with h5py.File(first, "r") as f:
            current = f["drive/current_a"][...]
            kinds = list(f["events/kind"].asstr()[...])
        assert current.size > rows
        assert np.allclose(current, 0.08, rtol=1e-3)  # never 0 mA
        assert "source-error" not in kinds
    finally:
        session.stop()


def _drive_rows(path) -> int:
    with h5py.File(path, "r", locking=False) as f:
        return f["drive/current_a"].shape[0]


def _interrupted_run(path):
    from support.synthetic import passages, write_run

    write_run(path, passages(100))
    with h5py.File(path, "a") as f:
        f.attrs["plan"] = '[{"current_a": 0.08, "dwell_s": 3600.0, "settle_s": 0.0}]'
        f.attrs["status"] = "running"
        f.attrs["simulated"] = True
    return path


def test_resume_rechecks_the_stored_plan_against_todays_limits(tmp_path):
    """A plan edited to 5 A is refused before anything is driven, and so is a plan that is
    not a plan; both in one line."""
    for plan, words in (('[{"current_a": 5.0, "dwell_s": 3600.0, "settle_s": 0.0}]',
                         "max_current_a"),
                        ("not json", "not a valid plan"),
                        ('[{"current_a": "lots", "dwell_s": 1}]', "not a valid plan"),
                        ("[]", "empty")):
        path = _interrupted_run(tmp_path / f"r{len(plan)}.h5")
        with h5py.File(path, "a") as f:
            f.attrs["plan"] = plan
        rc, out, err = run_cli("acquire", "--resume", path, "--quiet", "--speed", "max")
        lines = err.strip().splitlines()
        assert rc != 0 and len(lines) == 1 and words in lines[0], (plan, err)
        assert "Traceback" not in err


def test_a_flipped_bit_is_an_error_naming_the_dataset(tmp_path):
    """Run files carry fletcher32 checksums: damage on disk is found, never fitted."""
    from support.synthetic import passages, write_run

    path = write_run(tmp_path / "r.h5", passages(3000))
    with h5py.File(path, "r") as f:
        ds = f["counter/ticks"]
        assert ds.fletcher32 and ds.attrs["units"] == "counter ticks"
        offset = ds.id.get_chunk_info(0).byte_offset
    with open(path, "r+b") as fh:
        fh.seek(offset + 100)
        byte = fh.read(1)
        fh.seek(offset + 100)
        fh.write(bytes([byte[0] ^ 0x10]))
    rc, out, err = run_cli("analyze", path)
    lines = err.strip().splitlines()
    assert rc == 3 and len(lines) == 1 and "/counter/ticks fails its checksum" in lines[0], err


def test_a_resumed_simulated_run_continues_the_same_simulated_bench(tmp_path):
    path = tmp_path / "sim.h5"
    rc, _, err = run_cli("acquire", "--sim", "--speed", "max", "--hours", "0.02", "-o", path,
                         "--set", "flexure.L=105mm", "--seed", "5", "--quiet")
    assert rc == 0, err
    with h5py.File(path, "a") as f:  # as if it had been stopped half way
        f.attrs["status"] = "running"
        f.attrs["plan"] = '[{"current_a": 0.08, "dwell_s": 144.0, "settle_s": 0.0}]'
        stored = f.attrs["sim_params"]
    for extra, word in ((("--set", "flexure.L=112mm"), "--set"), (("--seed", "2"), "--seed"),
                        (("--hours", "1"), "--hours"), (("-o", tmp_path / "x.h5"), "-o")):
        rc, _, err = run_cli("acquire", "--resume", path, "--quiet", *extra)
        assert rc == 2 and word in err and len(err.strip().splitlines()) == 1, err
    rc, _, err = run_cli("acquire", "--resume", path, "--quiet")  # its own speed: max
    assert rc == 0, err
    from sphbench.analysis.pipeline import analyze_run

    a = analyze_run(path, with_stability=False, predict=False)
    assert len(a.indexed.pieces) == 2
    # one oscillator in both parts (flexure.L = 105 mm, not the default 112 mm): the shared
    # period fits both to microseconds, where another bench would leave milliseconds
    assert max(float(np.abs(r).max()) for r in a.chrono.residuals) < 1e-4
    with h5py.File(path, "r") as f:
        assert f.attrs["sim_params"] == stored


def test_a_drive_switched_off_behind_the_runs_back_ends_the_run(tmp_path):
    import socket

    session, _, out, p = _live_bench(tmp_path, 1.0)
    try:
        try:
            wait_for_rows(out, 50)
            with socket.create_connection(("127.0.0.1", session.keithley.port), timeout=5) as s:
                s.sendall(b":OUTP OFF\n*OPC?\n")
                assert s.recv(16).strip() == b"1"
            _, err = p.communicate(timeout=120)
        finally:
            if p.poll() is None:
                p.kill()
        assert p.returncode == 4 and "measured current" in err and "Traceback" not in err, err
        with h5py.File(out, "r") as f:
            assert f.attrs["status"] == "failed"
            kinds = list(f["events/kind"].asstr()[...])
        assert "drive-mismatch" in kinds
    finally:
        session.stop()
