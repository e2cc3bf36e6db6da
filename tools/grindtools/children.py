"""Child processes that never outlive their parent (./grind cosim's namespace runner, the
daemons, the bus, the logger and the CNC emulator inside it).

Each child is started with PR_SET_PDEATHSIG (Linux): when the process that started it
dies, for whatever reason (SIGKILL included), the kernel sends the child SIGTERM, so a
killed front end takes its namespace runner with it and a killed runner its daemons.  A
command interrupted in the ordinary way (Ctrl-C, SIGTERM, SIGHUP: cli.py turns the last
two into KeyboardInterrupt) stops its children itself, politely first (SIGTERM, then
SIGKILL after a grace period), and waits for them.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import signal
import subprocess
from pathlib import Path

PR_SET_PDEATHSIG = 1
_libc = None


def _die_with_parent() -> None:   # runs in the child between fork and exec
    global _libc
    if _libc is None:
        _libc = ctypes.CDLL(None, use_errno=True)
    _libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)


def popen(argv: list[str], also=None, **kw) -> subprocess.Popen:
    """subprocess.Popen(argv) whose child gets SIGTERM when this process dies; also: a
    further function to run in the child before exec (e.g. a priority)."""
    global _libc
    if _libc is None:   # loaded here, before fork, not in the child
        _libc = ctypes.CDLL(None, use_errno=True)

    def pre():
        _die_with_parent()
        if also:
            also()
    return subprocess.Popen(argv, preexec_fn=pre, **kw)


def stop(p: subprocess.Popen, sig: int = signal.SIGTERM, grace_s: float = 10.0) -> int | None:
    """Stops p: sig, then SIGKILL after grace_s; its exit status."""
    if p.poll() is None:
        try:
            p.send_signal(sig)
            p.wait(grace_s)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
    return p.returncode


def run(argv: list[str], timeout: float, grace_s: float = 15.0, **kw) -> subprocess.CompletedProcess:
    """subprocess.run(argv, capture_output=True, text=True) with the child tied to this
    process; on an interrupt or the timeout the child is stopped (SIGTERM, then SIGKILL)
    and waited for before the exception goes on."""
    p = popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)
    try:
        out, err = p.communicate(timeout=timeout)
    except BaseException:
        stop(p, signal.SIGTERM, grace_s)
        raise
    return subprocess.CompletedProcess(argv, p.returncode, out, err)


def interrupt_on_signals() -> None:
    """SIGTERM and SIGHUP raise KeyboardInterrupt in the main thread (a runner's clean-up
    then runs as for Ctrl-C)."""
    def raise_interrupt(signum, frame):
        raise KeyboardInterrupt(signal.Signals(signum).name)
    for s in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(s, raise_interrupt)


def runner(staging: Path, body) -> int:
    """A namespace runner's main: body() with SIGTERM/SIGHUP as interrupts; interrupted,
    130, and when the front end that started it is gone (killed: nobody will read it) the
    staging folder removed too."""
    interrupt_on_signals()
    parent = os.getppid()
    try:
        return body()
    except KeyboardInterrupt:
        if os.getppid() != parent:
            shutil.rmtree(staging, ignore_errors=True)
        return 130
