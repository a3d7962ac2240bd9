"""The command line run in this process: what ``sphbench ARGS`` prints and returns, without
the second or so that a new interpreter spends importing numpy, scipy and h5py. Tests that
need a process of their own (signals, kill -9, limits) start one."""

import io
import sys
from contextlib import redirect_stderr, redirect_stdout

from sphbench.cli import main


def run_cli(*args) -> tuple[int, str, str]:
    """(exit status, stdout, stderr) of ``sphbench *args``. An exception that escapes
    ``main`` (a traceback, for a user) fails the test where it happens."""
    out, err = io.StringIO(), io.StringIO()
    argv = sys.argv
    sys.argv = ["sphbench", *(str(a) for a in args)]
    try:
        with redirect_stdout(out), redirect_stderr(err):
            try:
                main()
                code = 0
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    finally:
        sys.argv = argv
    return code, out.getvalue(), err.getvalue()
