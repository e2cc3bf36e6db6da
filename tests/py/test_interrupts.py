"""Interrupting ./grind cosim (LCM, and --cnc over CAN): SIGTERM, SIGHUP or SIGINT to the
front end stop every child (the namespace runner, both daemons, the bus, the CNC
emulator), leave no staging behind and never touch an earlier result; a SIGKILLed front
end takes its children with it (PR_SET_PDEATHSIG) and its staging goes too."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import ROOT, cosim_env, cosim_marks

pytestmark = cosim_marks(200)
# long enough that the signal lands in the run: one pass of this block is 1.1 s of
# lockstep (23,700 steps/s), and the signal comes 1 s after the daemons start
LONG = ["--workpiece-length-mm", "260", "--workpiece-width-mm", "57", "--passes", "6",
        "--no-pictures"]


def ours(tag: str) -> list[str]:
    """The processes whose command line names tag (the run's folder)."""
    out = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit() and int(p.name) != os.getpid():
            try:
                cmd = (p / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if tag in cmd:
                out.append(f"{p.name}: {cmd[:120]}")
    return out


def sigint_default() -> None:
    """In the child before exec: SIGINT as a terminal's Ctrl-C finds it.  A job started
    in the background of a shell without job control (nohup ... &) inherits SIGINT
    ignored, and Python then installs no KeyboardInterrupt for it."""
    import signal
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "grindtools", *args], env=cosim_env(),
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=sigint_default)


def wait_for_daemons(tag: str, p: subprocess.Popen, timeout: float = 30) -> None:
    end = time.monotonic() + timeout
    while not any("grind-dynamicsd" in c for c in ours(tag)):
        assert p.poll() is None, p.communicate()
        assert time.monotonic() < end, "the daemons did not start"
        time.sleep(0.1)
    time.sleep(1.0)


@pytest.mark.parametrize("how", ["SIGTERM", "SIGHUP", "SIGINT", "SIGKILL"])
@pytest.mark.parametrize("cnc", [False, True], ids=["lcm", "cnc"])
def test_an_interrupt_stops_every_child_and_keeps_the_earlier_result(tmp_path, how, cnc):
    out = tmp_path / "r"
    out.mkdir()
    (out / "summary.json").write_text('{"earlier": true}\n')          # an earlier result
    extra = (["--cnc", str(ROOT / "tests" / "cnc" / "surface.nc"), "--set", "grid.dt_s=1e-4"]
             if cnc else [])
    p = start(["cosim", "--out", str(out), *LONG, *extra])
    wait_for_daemons(str(tmp_path), p)
    p.send_signal(getattr(signal, how))
    try:
        _, err = p.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        p.kill()
        raise
    end = time.monotonic() + 20
    while ours(str(tmp_path)) and time.monotonic() < end:
        time.sleep(0.2)
    assert ours(str(tmp_path)) == []
    if how != "SIGKILL":
        assert p.returncode == 130 and "interrupted" in err and "Traceback" not in err, err
    assert (out / "summary.json").read_text() == '{"earlier": true}\n'
    end = time.monotonic() + 10            # after SIGKILL the runner removes the staging
    while len(list(tmp_path.iterdir())) > 1 and time.monotonic() < end:
        time.sleep(0.2)
    assert sorted(q.name for q in tmp_path.iterdir()) == ["r"]
