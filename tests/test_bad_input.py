"""The bad-input catalogue: every command, given nonsense, ends with one line and a
non-zero status, never a traceback."""

import h5py
import pytest

from tests.cli import run_cli


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    (d / "text.h5").write_text("not hdf5")
    (d / "folder.h5").mkdir()
    with h5py.File(d / "plain.h5", "w") as f:
        f["x"] = [1]
    (d / "bad.toml").write_text("L = [1, 2\n")
    (d / "names.toml").write_text("wingspan = 3\n")
    return d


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
