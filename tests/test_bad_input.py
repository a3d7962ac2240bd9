"""The bad-input catalogue: every command, given nonsense, ends with one line and a
non-zero status, never a traceback."""

import shutil

import h5py
import numpy as np
import pytest

from support.cli import run_cli
from support.synthetic import passages, write_run


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    (d / "text.h5").write_text("not hdf5")
    (d / "folder.h5").mkdir()
    with h5py.File(d / "plain.h5", "w") as f:
        f["x"] = [1]
    (d / "bad.toml").write_text("L = [1, 2\n")
    (d / "names.toml").write_text("wingspan = 3\n")
    (d / "afile").write_text("a file where a directory belongs\n")
    (d / "log.txt").write_text("100\n7650\n15200\n")
    # configs with numbers a "<= 0" check lets through (issue 22, item 7 and 12)
    for name, body in (("nanpoll", "[drive]\ndrive_poll_s = nan\n"),
                       ("infkt", "[motor]\ntorque_constant_nm_per_a = inf\n"),
                       ("nanhz", "[counter]\ncounter_hz = nan\n"),
                       ("baud0", "[instruments]\nbaudrate = 0\n"),
                       ("baudhuge", "[instruments]\nbaudrate = 9223372036854775807\n"),
                       ("hugefreq", "[counter]\ncounter_hz = 1e300\n"),
                       ("backend", '[instruments]\nvisa_backend = "nonsense"\n')):
        (d / f"{name}.toml").write_text(body)
    good = write_run(d / "good.h5", passages(200))
    # every way a dataset can break the schema
    damage = {
        "ticks2d": lambda f: _replace(f, "counter/ticks", np.zeros((200, 2), dtype=np.int64)),
        "ticksfloat": lambda f: _replace(f, "counter/ticks", np.linspace(0, 1e6, 200)),
        "tickstext": lambda f: _replace(f, "counter/ticks", np.array([b"x"] * 200)),
        "sessionshort": lambda f: _replace(f, "counter/session", np.zeros(50, dtype=np.int32)),
        "nofreq": lambda f: f["counter"].attrs.__delitem__("frequency_hz"),
        "textfreq": lambda f: f["counter"].attrs.__setitem__("frequency_hz", "fast"),
        "countergroup": lambda f: (f.__delitem__("counter"), f.create_dataset("counter", data=[1])),
        "eventsnum": lambda f: _replace(f, "events/kind", np.zeros(0)),
        "drive2d": lambda f: _replace(f, "drive/current_a", np.zeros((3, 3))),
        "segnocurrent": lambda f: (_add_segments(f), f["segments"].__delitem__("current_a")),
        "badversion": lambda f: f.attrs.__setitem__("schema_version", "one"),
    }
    for name, change in damage.items():
        shutil.copy(good, d / f"{name}.h5")
        with h5py.File(d / f"{name}.h5", "a") as f:
            change(f)
    return d


def _replace(f, name, data):
    del f[name]
    f[name] = data


def _add_segments(f):
    for col, value in (("start_tick", 0), ("end_tick", 10**6), ("current_a", 0.08),
                       ("settle_tick", 0), ("session", 0)):
        _replace(f, f"segments/{col}", np.array([value, value]))


CASES = [
    # wrong types
    ["acquire", "--sim", "--hours", "abc"],
    ["acquire", "--sim", "--seed", "x"],
    ["design", "--set", "L=long"],
    ["orbits", "--theta", "one,two"],
    ["import", "{d}/text.h5", "-o", "{d}/o.h5", "--frequency", "fast"],
    # missing and unreadable files
    ["analyze", "{d}/missing.h5"],
    ["analyze", "{d}/text.h5"],
    ["analyze", "{d}/folder.h5"],
    ["analyze", "{d}/plain.h5"],
    ["export", "{d}/missing.h5", "--csv", "{d}/csv"],
    ["import", "{d}/missing.log", "-o", "{d}/o.h5"],
    ["design", "--config", "{d}/missing.toml"],
    ["design", "--config", "{d}/bad.toml"],
    ["design", "--config", "{d}/names.toml"],
    ["acquire", "--config", "{d}/bad.toml"],
    ["acquire", "--resume", "{d}/plain.h5"],
    ["acquire", "--resume", "{d}/missing.h5"],
    # wrong instruments: the twin answers as another model
    ["acquire", "--sim", "--speed", "max", "--hours", "0.01", "--set", "keithley.model=2400",
     "-o", "{d}/wrong.h5"],
    # absurd values
    ["acquire", "--sim", "--hours", "-3"],
    ["acquire", "--sim", "--hours", "0"],
    ["acquire", "--sim", "--current", "8"],
    ["acquire", "--sim", "--current", "-80m"],
    ["acquire", "--sim", "--vlim", "0"],
    ["acquire", "--sim", "--vlim", "1000"],
    ["acquire", "--sim", "--speed", "0"],
    ["acquire", "--sim", "--sweep", "60m,9", "--dwell", "5m"],
    ["acquire", "--sim", "--sweep", "60m", "--dwell", "0m"],
    ["acquire", "--sim", "--sim-faults", "drop=7"],
    ["acquire", "--sim", "--sim-faults", "reset@soon"],
    ["acquire", "--sim", "--set", "method=rk4", "-o", "{d}/method.h5"],
    ["acquire", "--sim", "--set", "law=hooke", "-o", "{d}/law.h5"],
    ["design", "--set", "L=-1"],
    ["design", "--set", "nu=0.7"],
    ["design", "--set", "E=inf"],
    ["orbits", "--theta", "100"],
    ["orbits", "--law", "hooke"],
    ["sim", "serve", "--speed", "-1"],
    ["analyze", "{d}/plain.h5", "--settle", "5"],
    ["analyze", "{d}/good.h5", "--outlier-sigma", "-1"],
    ["analyze", "{d}/good.h5", "--outlier-sigma", "nan"],
    # every path argument of every command, pointing somewhere it cannot go
    ["analyze", "{d}/good.h5", "--plots", "{d}/afile"],
    ["analyze", "{d}/good.h5", "--plots", "{d}/afile/sub"],
    ["analyze", "{d}/good.h5", "--report", "{d}/nodir/r.html"],
    ["analyze", "{d}/good.h5", "--report", "{d}"],
    ["export", "{d}/good.h5", "--csv", "{d}/afile"],
    ["export", "{d}/good.h5", "--csv", "{d}/afile/sub"],
    ["import", "{d}/log.txt", "-o", "{d}/good.h5"],
    ["import", "{d}/log.txt", "-o", "{d}/nodir/x.h5"],
    ["import", "{d}/log.txt", "-o", "{d}"],
    ["import", "{d}", "-o", "{d}/y.h5"],
    ["acquire", "--sim", "-o", "{d}/nodir/x.h5"],
    ["acquire", "--sim", "-o", "{d}/good.h5"],
    ["acquire", "--sim", "-o", "{d}"],
    ["acquire", "--resume", "{d}/folder.h5"],
    ["acquire", "--resume", "{d}/good.h5"],
    ["acquire", "--config", "{d}"],
    ["design", "--config", "{d}"],
    ["design", "--plots", "{d}/afile"],
    ["orbits", "--set", "L=long"],
    # an instrument that is not there, on the dry run too
    ["acquire", "--config", "bench.example.toml", "--dry-run"],
    # every dataset of the schema with a wrong shape, type or length
    *[["analyze", "{d}/" + name + ".h5"] for name in (
        "ticks2d", "ticksfloat", "tickstext", "sessionshort", "nofreq", "textfreq",
        "countergroup", "eventsnum", "drive2d", "segnocurrent", "badversion")],
    ["export", "{d}/ticks2d.h5", "--csv", "{d}/csv2"],
    ["acquire", "--resume", "{d}/ticks2d.h5"],
    # numbers that are not numbers, on the dry run too; ports and seeds out of range; the log
    # given as the run file
    *[["acquire", "--sim", "--dry-run", "--config", "{d}/" + name + ".toml"] for name in (
        "nanpoll", "infkt", "nanhz", "baud0", "baudhuge", "hugefreq", "backend")],
    ["acquire", "--sim", "--seed", "-1", "--hours", "0.01"],
    ["acquire", "--sim", "--seed", "100000000000000000000000", "--hours", "0.01"],
    ["acquire", "--sim", "--watch", "99999", "--hours", "0.01", "-o", "{d}/w.h5"],
    ["acquire", "--sim", "--watch", "-5", "--hours", "0.01", "-o", "{d}/w2.h5"],
    ["acquire", "--sim", "--hours", "0.01", "-o", "{d}/run.log"],
    ["watch", "{d}/good.h5", "--port", "99999"],
    ["acquire", "--sim", "--hours", "0.01", "-o", "{d}/" + "x" * 300 + ".h5"],
    ["analyze", "{d}/good.h5", "--report", "{d}/" + "r" * 300 + ".html"],
    ["import", "{d}/log.txt", "-o", "{d}/f.h5", "--frequency", "1e300"],
    ["import", "{d}/log.txt", "-o", "{d}/f2.h5", "--frequency", "nan"],
    # calibrate-rtc: no bench named, two named, a time that is no time, sim options without
    # --sim, a parameter that does not exist, a bench without a receiver, a bad config
    ["calibrate-rtc"],
    ["calibrate-rtc", "--sim", "--config", "bench.example.toml"],
    ["calibrate-rtc", "--sim", "--measure", "soon"],
    ["calibrate-rtc", "--sim", "--measure", "0s"],
    ["calibrate-rtc", "--config", "bench.example.toml", "--set", "pps.enabled=0"],
    ["calibrate-rtc", "--sim", "--set", "pps.nope=1"],
    ["calibrate-rtc", "--sim", "--measure", "1m", "--set", "pps.enabled=0"],
    ["calibrate-rtc", "--config", "{d}/bad.toml"],
    ["calibrate-rtc", "--config", "bench.example.toml", "--measure", "1m"],
    ["acquire", "--sim", "--set", "rtc.aging=300", "-o", "{d}/aging.h5"],
    # positions and the certificate
    ["acquire", "--sim", "--position", "upside", "-o", "{d}/p1.h5"],
    ["acquire", "--sim", "--position", "0,0,0", "-o", "{d}/p2.h5"],
    ["acquire", "--sim", "--positions", "i-up,i-down", "--dwell", "1h", "--settle", "1h",
     "-o", "{d}/p3.h5"],
    ["acquire", "--sim", "--positions", "i-up,i-down", "--hours", "1", "-o", "{d}/p4.h5"],
    ["acquire", "--sim", "--position", "i-up", "--positions", "i-up,k-up", "-o", "{d}/p5.h5"],
    ["acquire", "--sim", "--position", "j-up", "--hours", "0.01", "-o", "{d}/p6.h5"],
    ["design", "--set", "gx=0", "--set", "gy=0", "--set", "gz=0"],
    ["certificate", "{d}/nothere.h5"],
    ["certificate", "{d}/good.h5", "--day", "0s"],
    ["certificate", "{d}/good.h5", "--nominal-period", "-1"],
    ["certificate", "{d}/good.h5", "--limits", "{d}/bad.toml"],
    ["certificate", "{d}/good.h5", "--limits", "{d}/names.toml"],
    ["certificate", "{d}/good.h5", "--html", "{d}/nodir/c.html"],
    # the design side: fit, tune and the tolerance study
    ["fit", "{d}/good.h5"],
    ["fit", "{d}/text.h5"],
    ["fit", "{d}/good.h5", "--free", "charm"],
    ["design", "--tune", "--free", "Ly"],
    ["design", "--tune", "--free", "Ly,wingspan", "--target", "isochronism=0"],
    ["design", "--tune", "--free", "Ly", "--target", "isochronism"],
    ["study", "tolerance", "--n", "-3", "-o", "{d}/s.parquet"],
    ["study", "tolerance", "--tolerances", "{d}/bad.toml", "-o", "{d}/s.parquet"],
    ["study", "tolerance", "--tolerances", "{d}/names.toml", "-o", "{d}/s.parquet"],
    ["study", "tolerance", "-o", "{d}/nodir/s.parquet"],
    ["acquire", "--sim", "--set", "pps.jitter_s=-1", "-o", "{d}/jitter.h5"],
]


@pytest.mark.parametrize("args", CASES, ids=[" ".join(c)[:60] for c in CASES])
def test_one_line_and_nonzero(files, args):
    argv = [a.format(d=files) for a in args]
    rc, _, err = run_cli(*argv)
    assert rc != 0
    assert "Traceback" not in err
    lines = [x for x in err.strip().splitlines() if x.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("sphbench: error:")


def test_more_bad_input_is_one_line(files, tmp_path):
    """Issue 22, item 12: what still gave a traceback or blocked for ever."""
    import os
    import socket

    fifo = tmp_path / "bench.toml"
    os.mkfifo(fifo)
    big = tmp_path / "big.txt"
    big.write_text("100\n7650\n100000000000000000000000\n")
    (tmp_path / "run.log").mkdir()
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(1)
    try:
        for args in (["acquire", "--config", fifo, "--sim", "--hours", "0.01"],
                     ["import", big, "-o", tmp_path / "big.h5"],
                     ["acquire", "--sim", "--hours", "0.01", "-o", tmp_path / "run.h5"],
                     ["sim", "serve", "--port", s.getsockname()[1]]):
            rc, _, err = run_cli(*args)
            lines = [x for x in err.strip().splitlines() if x.strip()]
            assert rc != 0 and len(lines) == 1 and "Traceback" not in err, (args, err)
    finally:
        s.close()


def test_odd_attributes_are_read_as_text(files, tmp_path):
    path = tmp_path / "odd.h5"
    shutil.copy(files / "good.h5", path)
    with h5py.File(path, "a") as f:
        f.attrs["status"] = 3
        f.attrs["sim_params"] = "not json"
    rc, out, err = run_cli("analyze", path)
    assert rc == 0 and "Traceback" not in err, err
    assert "status         3" in out
