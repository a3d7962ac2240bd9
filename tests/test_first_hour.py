"""What a new user meets in the first hour: help on a bare command, distinct exit statuses,
exports that a notebook or Stable32 can read, a busy port refused in one line, a terminal
that is not flooded with status lines."""

import io
import logging
import socket

import allantools
import numpy as np
import pandas as pd
import pytest

from sphbench.acquisition.display import STATUS_LOGGER, RunLog
from sphbench.analysis.pipeline import analyze_run
from sphbench.ground.errors import EXIT_DATA, EXIT_USAGE
from sphbench.runfile import read_run

from support.cli import run_cli
from support.synthetic import passages, write_run

SAMPLES = __import__("pathlib").Path(__file__).parent.parent / "data_samples"


def test_a_bare_sphbench_prints_its_help():
    rc, out, err = run_cli()
    assert rc == 0 and err == ""
    assert out.startswith("Usage: sphbench") and "acquire" in out and "analyze" in out
    rc, out, _ = run_cli("sim")
    assert rc == 0 and "serve" in out


def test_exit_statuses_tell_usage_from_data(tmp_path):
    assert run_cli("acquire", "--no-such-flag")[0] == EXIT_USAGE
    assert run_cli("analyze", tmp_path / "missing.h5")[0] == EXIT_DATA
    (tmp_path / "text.h5").write_text("not hdf5")
    assert run_cli("analyze", tmp_path / "text.h5")[0] == EXIT_DATA


def test_csv_export_writes_exactly_the_frames(tmp_path):
    run = SAMPLES / "sweep.h5"
    rc, out, err = run_cli("export", run, "--csv", tmp_path / "d")
    assert rc == 0, err
    frames = read_run(run).frames()
    written = sorted(p.name for p in (tmp_path / "d").iterdir())
    assert written == sorted(f"{name.replace('/', '-')}.csv" for name in frames)
    for name, frame in frames.items():
        back = pd.read_csv(tmp_path / "d" / f"{name.replace('/', '-')}.csv")
        assert list(back.columns) == list(frame.columns), name
        assert len(back) == len(frame), name


def test_phase_export_gives_the_analysis_adev_to_allantools(tmp_path):
    """A Stable32 or TimeLab user opens the file at tau0 = T* and gets analyze's numbers."""
    ticks = passages(4000, seed=5)
    run = write_run(tmp_path / "r.h5", ticks)
    rc, out, err = run_cli("export", run, "--phase", tmp_path / "x.txt")
    assert rc == 0, err
    tau0 = float(out.split("tau0 = ")[1].split()[0])
    x = np.loadtxt(tmp_path / "x.txt")
    a = analyze_run(run)
    assert x.size == a.phase.size
    assert tau0 == pytest.approx(a.trend.period, rel=1e-9)
    _, ad, _, _ = allantools.adev(x, rate=1 / tau0, data_type="phase", taus=[tau0])
    assert ad[0] == pytest.approx(a.stability.adev.value[0], rel=1e-6)


def test_export_without_a_target_is_one_line(tmp_path):
    rc, _, err = run_cli("export", SAMPLES / "sweep.h5")
    assert rc == EXIT_USAGE and len(err.strip().splitlines()) == 1 and "--csv" in err


@pytest.fixture
def busy_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(1)
    yield s.getsockname()[1]
    s.close()


def test_watch_on_a_busy_port_is_one_line_and_no_url(busy_port):
    rc, out, err = run_cli("watch", SAMPLES / "chronometry-1h.h5", "--port", busy_port)
    assert rc == EXIT_USAGE
    assert "http://" not in out + err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and str(busy_port) in lines[0] and "in use" in lines[0]


@pytest.mark.parametrize("port", [0, 99999, -5])
def test_watch_on_an_impossible_port_is_one_line(port):
    rc, out, err = run_cli("watch", SAMPLES / "chronometry-1h.h5", "--port", port)
    assert rc == EXIT_USAGE and "http://" not in out and len(err.strip().splitlines()) == 1


def test_acquire_watch_on_a_busy_port_starts_nothing(tmp_path, busy_port):
    out = tmp_path / "run.h5"
    rc, o, err = run_cli("acquire", "--sim", "--speed", "max", "--hours", "0.01", "-o", out,
                         "--quiet", "--watch", busy_port)
    assert rc == EXIT_USAGE and "in use" in err and len(err.strip().splitlines()) == 1
    assert not out.exists() and not out.with_suffix(".log").exists()


def _status(logger, n):
    for k in range(n):
        logger.info("status: line %d", k)


def test_the_terminal_gets_one_status_line_a_minute_and_the_log_every_one(tmp_path):
    stream = io.StringIO()
    with RunLog(tmp_path / "r.log", stream):
        _status(logging.getLogger(STATUS_LOGGER), 50)
        logging.getLogger("sphbench.acquisition").info("segment 2")
    assert stream.getvalue().count("status:") == 1 and "segment 2" in stream.getvalue()
    assert (tmp_path / "r.log").read_text().count("status:") == 50


def test_quiet_shows_only_warnings(tmp_path):
    stream = io.StringIO()
    with RunLog(tmp_path / "r.log", stream, quiet=True):
        _status(logging.getLogger(STATUS_LOGGER), 3)
        logging.getLogger("sphbench.acquisition").info("segment 2")
        logging.getLogger("sphbench.acquisition").warning("counter reset")
    assert stream.getvalue().count("\n") == 1 and "counter reset" in stream.getvalue()
    assert (tmp_path / "r.log").read_text().count("\n") == 5


def test_instruments_probes_only_arduinos_and_prints_by_id_paths():
    from sphbench.acquisition.discover import serial_lines, visa_lines
    from sphbench.instruments.arduino_counter import SerialPort

    uno = SerialPort("/dev/ttyACM0", 0x2341, 0x0043, "Arduino Uno",
                     "/dev/serial/by-id/usb-Arduino_Uno_85735313-if00")
    other = SerialPort("/dev/ttyUSB0", 0x0403, 0x6001, "FT232R", None)
    probed = []
    lines = serial_lines(ports=[uno, other], probe=lambda p: probed.append(p) or "banner")
    assert probed == [uno.by_id]  # the FTDI port is never opened
    assert any(uno.by_id in x and "(/dev/ttyACM0)" in x and "banner" in x for x in lines)
    assert any("ttyUSB0" in x and "--all" in x for x in lines)
    serial_lines(probe_all=True, ports=[uno, other], probe=probed.append)
    assert probed[1:] == [uno.by_id, "/dev/ttyUSB0"]
    assert visa_lines("@py")[0].startswith("VISA backend @py (pyvisa-py):")
    assert "cannot be loaded" in visa_lines("@nonsense")[0]


def test_a_visa_backend_that_cannot_load_is_one_line(tmp_path):
    cfg = tmp_path / "bench.toml"
    cfg.write_text('[instruments]\nvisa_backend = "@nonsense"\n')
    rc, _, err = run_cli("acquire", "--sim", "--config", cfg, "--hours", "0.001",
                         "-o", tmp_path / "r.h5", "--quiet")
    assert rc == 4 and len(err.strip().splitlines()) == 1 and "@nonsense" in err
