"""The daemons as daemons (issue 4, item 2): systemd-style readiness, watchdog and stopping
notifications on $NOTIFY_SOCKET, a heartbeat on GRIND_STATUS at the configured rate, and a
clean shutdown on SIGTERM / SIGINT mid-run with the record, the surface and the status
flushed (complete files, nothing half-written).

The daemons run in a private network namespace (root), started directly, not through
./grind cosim: the test is the supervisor (as systemd would be), listening on a
filesystem unix datagram socket for sd_notify messages."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

from conftest import COSIM_BUILD, cosim_marks, run_json_script

ROOT = Path(__file__).resolve().parents[2]
BUILD = COSIM_BUILD
pytestmark = cosim_marks(200)

SCRIPT = textwrap.dedent("""
    import json, os, signal, socket, subprocess, sys, time
    from pathlib import Path
    sys.path.insert(0, sys.argv[3])
    import lcm
    from grindmsg import daemon_status_t
    from grindtools import config, cosim, plan
    work, build = Path(sys.argv[1]), Path(sys.argv[2])
    cfg = config.load([], [("t", "workpiece.length_mm", 260.0), ("t", "workpiece.width_mm", 57.0),
                           ("t", "programme.passes", 3)])
    text, info, _ = plan.make(cfg)
    (work / "run.conf").write_text(text)
    d = cosim.daemon_paths(build)
    socks, notes = {}, {}
    for name in ("grind-processd", "grind-dynamicsd"):
        path = str(work / f"{name}.notify")
        s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        s.bind(path)
        s.setblocking(False)
        socks[name], notes[name] = (s, path), []
    beats = {"grind-processd": [], "grind-dynamicsd": []}
    lc = lcm.LCM(cosim.LCM_URL)
    def on_status(ch, data):
        m = daemon_status_t.decode(data)
        name = bytes(b & 0xFF for b in m.name).split(b"\\0")[0].decode()
        if name in beats:
            beats[name].append((time.monotonic(), m.state))
    lc.subscribe("GRIND_STATUS", on_status)
    def env(name):
        # as systemd does for a unit with WatchdogSec=0.4
        return dict(os.environ, NOTIFY_SOCKET=socks[name][1], WATCHDOG_USEC="400000")
    procs = {}
    procs["grind-processd"] = subprocess.Popen(
        [str(d["grind-processd"]), "--config", str(work / "run.conf"), "--lcm-url", cosim.LCM_URL,
         "--surface-out", str(work / "surface.f64"), "--status-out", str(work / "processd.json"),
         "--status-hz", "20"], env=env("grind-processd"), stderr=subprocess.DEVNULL)
    procs["grind-dynamicsd"] = subprocess.Popen(
        [str(d["grind-dynamicsd"]), "--config", str(work / "run.conf"), "--lcm-url", cosim.LCM_URL,
         "--record", str(work / "records.f64"), "--status-out", str(work / "dynamicsd.json"),
         "--status-hz", "20", "--peer-timeout-s", "1"], env=env("grind-dynamicsd"),
        stderr=subprocess.DEVNULL)
    def drain(until):
        while time.monotonic() < until:
            lc.handle_timeout(10)
            for name, (s, _) in socks.items():
                try:
                    while True:
                        notes[name].append((time.monotonic(), s.recv(4096).decode()))
                except BlockingIOError:
                    pass
    t0 = time.monotonic()
    drain(t0 + 2.0)                        # 2 s of the run (the programme takes longer)
    t_term = time.monotonic()
    first, sig = sys.argv[4], getattr(signal, sys.argv[5])
    other = ({"grind-processd", "grind-dynamicsd"} - {first}).pop()
    procs[first].send_signal(sig)                          # mid-run
    def wait(p):                       # a supervisor keeps reading its notify socket
        t_end = time.monotonic() + 10
        while p.poll() is None and time.monotonic() < t_end:
            drain(time.monotonic() + 0.05)
        return p.wait(1)
    rc_first = wait(procs[first])
    rc_other = wait(procs[other])      # dynamicsd: peer timeout; processd: the STOP it gets
    drain(time.monotonic() + 0.3)
    rc_dyn, rc_proc = ((rc_first, rc_other) if first == "grind-dynamicsd" else (rc_other, rc_first))
    out = {"rc": {"grind-dynamicsd": rc_dyn, "grind-processd": rc_proc}, "t_term": t_term - t0,
           "notes": {n: [(t - t0, m) for t, m in v] for n, v in notes.items()},
           "beats": {n: [(t - t0, st) for t, st in v] for n, v in beats.items()},
           "nx": info["nx"], "ny": info["ny"],
           "total": info["total_steps"]}
    print(json.dumps(out))
""")


def _run(tmp_path: Path, first: str, sig: str) -> dict:
    sys.path.insert(0, str(ROOT / "tools"))
    from grindtools import cosim
    argv = cosim.netns_command([sys.executable, "-c", SCRIPT, str(tmp_path), str(BUILD),
                                str(BUILD / "lcmtypes" / "python"), first, sig])
    return run_json_script(argv, 120)


NCOLS = 16   # GRIND_REC_NCOLS


def _check_notify_and_heartbeat(out: dict) -> None:
    # systemd Type=notify: READY=1 first, STOPPING=1 at the end, WATCHDOG=1 every half
    # WatchdogSec (0.4 s: 0.2 s apart, not at the 20 Hz status rate)
    for name, notes in out["notes"].items():
        msgs = [m for _, m in notes]
        assert msgs and msgs[0] == "READY=1", (name, msgs[:3])
        assert "STOPPING=1" in msgs[-3:], (name, msgs[-3:])
        wd = [t for t, m in notes if m == "WATCHDOG=1" and t < out["t_term"]]
        assert 7 <= len(wd) <= 12, (name, len(wd))      # 2 s / 0.2 s = 10
        gaps = [b - a for a, b in zip(wd, wd[1:])]
        assert max(gaps) < 0.4, (name, gaps)             # the watchdog would never fire
    # the heartbeat on GRIND_STATUS: --status-hz 20 while running (until the signal)
    for name, beats in out["beats"].items():
        n = sum(1 for t, _ in beats if 0.5 <= t <= out["t_term"])
        span = out["t_term"] - 0.5
        assert 0.7 * 20 * span <= n <= 1.3 * 20 * span + 2, (name, n, span)


def _check_record(tmp_path: Path, out: dict) -> dict:
    rec = (tmp_path / "records.f64").stat().st_size
    assert rec % (8 * NCOLS) == 0 and 0 < rec // (8 * NCOLS) < out["total"], rec
    sd = json.loads((tmp_path / "dynamicsd.json").read_text())
    assert sd["steps"] == rec // (8 * NCOLS)             # every step run is in the record
    assert sd["state"] == "safe_stop", sd
    return sd


def test_sigterm_to_dynamicsd_mid_run_flushes_everything(tmp_path):
    # SIGTERM: dynamicsd announces the safe stop (feed hold, retract), flushes whole record
    # rows and its status, tells processd to stop (which writes its whole surface) and
    # exits 1 (interrupted)
    out = _run(tmp_path, "grind-dynamicsd", "SIGTERM")
    _check_notify_and_heartbeat(out)
    assert out["rc"] == {"grind-dynamicsd": 1, "grind-processd": 0}, out["rc"]
    sd = _check_record(tmp_path, out)
    assert sd["interrupted"] is True
    assert (tmp_path / "surface.f64").stat().st_size == 8 * out["nx"] * out["ny"]
    sp = json.loads((tmp_path / "processd.json").read_text())
    assert sp["state"] == "done" and sp["removed_volume_m3"] > 0, sp


def test_sigint_to_processd_mid_run_flushes_its_surface(tmp_path):
    # SIGINT: processd writes its whole surface and status and exits 0; dynamicsd finds
    # its peer gone (--peer-timeout-s 1), stops safely with a whole record, exits 3
    out = _run(tmp_path, "grind-processd", "SIGINT")
    _check_notify_and_heartbeat(out)
    assert out["rc"] == {"grind-dynamicsd": 3, "grind-processd": 0}, out["rc"]
    assert (tmp_path / "surface.f64").stat().st_size == 8 * out["nx"] * out["ny"]
    sp = json.loads((tmp_path / "processd.json").read_text())
    assert sp["interrupted"] is True and sp["state"] == "done", sp
    assert sp["removed_volume_m3"] > 0
    sd = _check_record(tmp_path, out)
    assert "peer lost" in sd["message"], sd


def _fnv1a(data: bytes) -> int:
    """FNV-1a-64 with the published offset basis and prime (run_control_t.config_hash)."""
    h = 14695981039346656037
    for b in data:
        h = ((h ^ b) * 1099511628211) & 0xFFFFFFFFFFFFFFFF
    return h


def test_resume_refuses_bad_checkpoints_with_a_clear_message(tmp_path):
    # Bad input before any network: a checkpoint of another run configuration, a truncated
    # one, a flipped byte, --resume without a folder.  Each: exit 2, the file named, and
    # the checkpoint left as it was.  A good one (this run's hash, an independent FNV-1a
    # of run.conf's bytes) is taken: the daemon says it resumes and reaches its loop (it
    # is stopped with SIGTERM: exit 0).
    import signal
    import time
    sys.path.insert(0, str(ROOT / "tools"))
    from grindtools import config, cosim, native, plan
    cfg = config.load([], [("t", "workpiece.length_mm", 30.0), ("t", "workpiece.width_mm", 57.0)])
    text, info, _ = plan.make(cfg)
    conf = tmp_path / "run.conf"
    conf.write_text(text)
    ck = tmp_path / "ck"
    ck.mkdir()
    proc = native.Process(info["si"], filter_tau_s=info["tau"])
    daemon = str(BUILD / "daemons" / "grind-processd")

    def resume(*extra: str) -> subprocess.CompletedProcess:   # in a namespace of its own
        return subprocess.run(cosim.netns_command([daemon, "--config", str(conf), "--lcm-url",
                                                   cosim.LCM_URL, *extra]),
                              capture_output=True, text=True, timeout=20)

    path = ck / "stroke-0001.ckpt"
    proc.write_checkpoint(path, step=1234, pass_index=1, tag=12345)
    r = resume("--checkpoint-dir", str(ck), "--resume")
    assert r.returncode == 2 and str(path) in r.stderr and "another run configuration" in r.stderr, r.stderr
    good = path.read_bytes()
    for name, data, says in (("truncated", good[:-100], "truncated"),
                             ("flipped", good[:200] + bytes([good[200] ^ 1]) + good[201:], "checksum")):
        path.write_bytes(data)
        r = resume("--checkpoint-dir", str(ck), "--resume")
        assert r.returncode == 2 and str(path) in r.stderr and says in r.stderr, (name, r.stderr)
        assert path.read_bytes() == data
    r = resume("--resume")
    assert r.returncode == 2 and "--resume needs --checkpoint-dir" in r.stderr, r.stderr
    # the right hash: accepted (LCM opens on the namespace's lo)
    proc.write_checkpoint(path, step=1234, pass_index=1, tag=_fnv1a(conf.read_bytes()))
    p = subprocess.Popen(cosim.netns_command([daemon, "--config", str(conf), "--lcm-url",
                                              cosim.LCM_URL, "--checkpoint-dir", str(ck),
                                              "--resume"]), stderr=subprocess.PIPE, text=True)
    time.sleep(0.5)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=10)
    assert "resuming from " + str(path) + " (stroke 1, step 1234)" in err, err
    assert p.returncode == 0, (p.returncode, err)
