"""The log of an unattended run, and the command line's conventions."""

import re
import subprocess
import sys

from support.cli import run_cli

CLI = [sys.executable, "-m", "sphbench"]


def test_every_run_writes_its_log_beside_its_file_and_quiet_prints_its_warnings(tmp_path):
    out = tmp_path / "live.h5"
    r = subprocess.run(CLI + ["acquire", "--sim", "--speed", "max", "--hours", "0.35", "-o",
                              str(out), "--quiet", "--sim-faults", "reset@300"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    log = (tmp_path / "live.log").read_text().splitlines()
    text = "\n".join(log)
    for what in ("started; its plan, 1 step(s)", "step  current", "KEITHLEY INSTRUMENTS", "protocol v3", "segment",
                 "counter reset", "status: counter time 0d 00:10:", "ended complete"):
        assert what in text, what
    stamp = re.compile(r"^\d{4}-\d\d-\d\d \d\d:\d\d:\d\dZ (INFO|WARNING|ERROR) ")
    assert all(stamp.match(line) for line in log), [x for x in log if not stamp.match(x)][:3]
    warnings = [line for line in log if re.match(r"^\S+ \S+ (WARNING|ERROR) ", line)]
    assert warnings and [line for line in r.stdout.splitlines() if line[:2] == "20"] == warnings
    assert "Traceback" not in r.stderr


def test_piped_output_is_plain_lines_never_panel_frames(tmp_path):
    out = tmp_path / "piped.h5"
    r = subprocess.run(CLI + ["acquire", "--sim", "--speed", "max", "--hours", "0.05", "-o",
                              str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "╭" not in r.stdout + r.stderr and "elapsed (counter)" not in r.stderr
    assert "ended complete" in r.stdout and "passages" in r.stdout
    # every line of the log but the status lines (one a minute of host time at most)
    log = (tmp_path / "piped.log").read_text().splitlines()
    shown = [line for line in r.stdout.splitlines() if line[:2] == "20"]
    assert [x for x in shown if "status:" not in x] == [x for x in log if "status:" not in x]


def test_version_module_entry_point_completion_and_flags_as_flags():
    from sphbench import __version__

    rc, out, _ = run_cli("--version")
    assert rc == 0 and out.strip() == f"sphbench {__version__}"
    r = subprocess.run(CLI + ["--version"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and __version__ in r.stdout
    rc, out, _ = run_cli("--help")
    assert "--install-completion" in out
    rc, out, _ = run_cli("analyze", "--help")
    flags = [line for line in out.splitlines() if line.strip().startswith(("--json", "--no-model"))]
    assert flags and all("<bool>" not in line for line in flags)
    rc, _, err = run_cli("analyze", "x.h5", "--json", "true")
    assert rc == 2 and "true" in err  # a flag takes no value
