"""The simulated bench's child process (acquire --sim): it ends whenever its parent does,
however the parent dies, and a SIGTERM ends it cleanly, even with its ports unread."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from sphbench.commands.simsession import ChildSimSession

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="PR_SET_PDEATHSIG is Linux's")

OPTIONS = {"speed": "max", "seed": 5, "sets": [], "sim_faults": None, "firmware": False,
           "profile": "default", "drive_changes": False}


def gone(pid: int, limit: float = 30.0) -> bool:
    """Whether ``pid`` ends within ``limit`` s (a zombie of ours is reaped, one of init's
    counts as ended)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < limit:
        try:
            done, _ = os.waitpid(pid, os.WNOHANG)
            if done == pid:
                return True
        except ChildProcessError:  # not ours: ask the kernel whether it is still there
            try:
                with open(f"/proc/{pid}/stat") as f:
                    if f.read().split(") ")[-1].startswith("Z"):
                        return True
            except FileNotFoundError:
                return True
        time.sleep(0.05)
    return False


def test_a_sigterm_ends_the_child_even_with_its_counter_port_unread():
    child = ChildSimSession(OPTIONS)  # the twin floods a pty nobody reads (--speed max)
    try:
        os.kill(child.proc.pid, signal.SIGTERM)
        assert child.proc.wait(timeout=30) == 0
    finally:
        if child.proc.poll() is None:
            child.proc.kill()


@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGTERM])
def test_the_child_ends_with_its_parent_however_the_parent_dies(how):
    parent = subprocess.Popen(
        [sys.executable, "-c",
         "import json, sys, threading\n"
         "from sphbench.commands.simsession import ChildSimSession\n"
         f"c = ChildSimSession(json.loads({json.dumps(json.dumps(OPTIONS))}))\n"
         "print(c.proc.pid, flush=True)\n"
         "threading.Event().wait()\n"],
        stdout=subprocess.PIPE, text=True)
    pid = int(parent.stdout.readline())
    parent.send_signal(how)
    parent.wait(timeout=30)
    assert gone(pid), f"the simulated bench (pid {pid}) outlived its parent"


def test_a_child_whose_parent_is_gone_ends_though_its_stdin_stays_open():
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()  # a parent that died before the child could watch it (PDEATHSIG misses it)
    child = subprocess.Popen(
        [sys.executable, "-m", "sphbench.commands.simsession",
         json.dumps({**OPTIONS, "parent": dead.pid})],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert child.wait(timeout=30) == 0  # stdin still open: the pid told it
    finally:
        if child.poll() is None:
            child.kill()
        child.stdin.close()
        child.stdout.close()


def test_twins_that_never_stop_do_not_keep_the_process_alive():
    stuck = subprocess.run(
        [sys.executable, "-c",
         "import threading\n"
         "from sphbench.commands.simsession import end_process\n"
         "class Stuck:\n"
         "    def stop(self):\n"
         "        threading.Event().wait()  # a twin blocked on a port nobody reads\n"
         "end_process(Stuck(), limit_s=0.5)\n"], capture_output=True, text=True, timeout=60)
    assert stuck.returncode == 1 and stuck.stderr == ""  # ended by the limit, no traceback
