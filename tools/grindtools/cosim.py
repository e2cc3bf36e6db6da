"""./grind cosim: the two-daemon co-simulation over LCM, in lockstep, confined to a private
network namespace.

The offline simulator (sim.py) runs grind_loop_begin, grind_step_compliant and
grind_loop_end in one process.  Here grind-dynamicsd runs the two loop halves and the pass
programme, grind-processd the process step, and the two exchange every step's pose and
force over LCM (doubles travel bit-exact), so the force series equals `./grind sim` on
the same configuration bit for bit.  This module:

  1. resolves and checks the configuration exactly as sim.py does and writes its one
     description, the run configuration (plan.make: key = value, doubles as hexadecimal
     floats so that no value changes on the way; see docs/cosim.md), which sim.py hands
     to the library in process and both daemons read;
  2. creates a network namespace for the run (``unshare --net``) with only ``lo`` up, a
     multicast route for 239.255.76.0/24 on it and ``?ttl=0`` in the URL, so no datagram
     can leave the machine; inside it starts grind-processd and grind-dynamicsd, each
     writing its own LCM event log of what it sends (--log), waits for the programme,
     stops everything cleanly;
  3. merges the daemons' logs into one cosim.lcmlog in time order and checks that it is
     complete (every step's axis state and force, every event each daemon logged:
     check_log; what is missing is said in summary.json and on the terminal);
  4. writes under --out: the LCM log, forces.csv and summary.json in sim's formats, the
     surface (surface.gsf), the daemons' status reports (status.json) and pictures.

With --transport can the per-step messages (axis states, forces, run controls) travel as
CAN frames (docs/cantransport.md) on a grind-canbus started in the same namespace (lo
only), and the bus's frame counts and load go into the summary; status and surface
snapshots stay on LCM.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from . import config as cfgmod
from . import children, native, plan
from .config import ROOT

LCM_URL = "udpm://239.255.76.67:7667?ttl=0&recv_buf_size=4194304"
LCM_GROUP, LCM_PORT = "239.255.76.67", 7667     # LCM_URL's
MCAST_ROUTE = "239.255.76.0/24"
CHANNELS = ["GRIND_AXIS_STATE", "GRIND_PROCESS_FORCE", "GRIND_STATUS", "GRIND_RUN_CONTROL",
            "GRIND_SURFACE"]
CAN_BUS = "grind"                    # the bus grind-canbus carries in the namespace
CAN_PORT = 29536                     # grind-canbus's (and socketcand's) default port
TRANSPORTS = ("lcm", "can")


class CosimError(RuntimeError):
    """The co-simulation could not run or a daemon failed; the message says which."""


def build_dir() -> Path:
    """The build holding the daemons: $GRIND_BUILD, else build/ (./grind build)."""
    env = os.environ.get("GRIND_BUILD")
    return Path(env) if env else ROOT / "build"


def daemon_paths(build: Path) -> dict[str, Path]:
    paths = {n: build / "daemons" / n for n in ("grind-processd", "grind-dynamicsd")}
    for n, p in paths.items():
        if not os.access(p, os.X_OK):
            raise CosimError(f"{p} not found: build the daemons first (./grind build; they need "
                             "liblcm-dev)")
    return paths


def lcmtypes_path(build: Path) -> Path:
    """Where the build put the generated Python package grindmsg."""
    return build / "lcmtypes" / "python"


# ---- inside the namespace -------------------------------------------------------------

def netns_command(argv: list[str]) -> list[str]:
    """argv run in a fresh network namespace with only lo up and the LCM multicast route."""
    setup = (f"ip link set lo up && ip link set lo multicast on && "
             f"ip route add {MCAST_ROUTE} dev lo && exec \"$@\"")
    return ["unshare", "--net", "--", "sh", "-c", setup, "sh", *argv]


def _stop(p: subprocess.Popen, sig: int, timeout: float) -> int:
    if p.poll() is None:
        p.send_signal(sig)
        try:
            p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
    return p.returncode


def _fuzz(build: Path, count: int, seed: int, stop_at: float) -> dict[str, int]:
    """Sends count bad payloads spread over the channels: random bytes, truncated and
    corrupted encodings, and well-formed messages with NaN or out-of-range values."""
    sys.path.insert(0, str(lcmtypes_path(build)))
    import lcm
    from grindmsg import (axis_state_t, daemon_status_t, process_force_t, run_control_t,
                          surface_snapshot_t)
    rng = np.random.default_rng(seed)
    lc = lcm.LCM(LCM_URL)
    a = axis_state_t(); a.step = 10**12; a.omega_rad_per_s = 100.0   # in range, wrong step
    a.segment_end = -1
    nan_a = axis_state_t(); nan_a.step = 0; nan_a.z_m = float("nan"); nan_a.omega_rad_per_s = 1.0
    f = process_force_t(); f.step = 10**12
    nan_f = process_force_t(); nan_f.raw[4] = float("inf")
    s = daemon_status_t(); s.name = list(b"fuzz".ljust(32, b"\0")); s.state = 99
    rc = run_control_t(); rc.command = run_control_t.CMD_STOP; rc.config_hash = 12345
    snap = surface_snapshot_t()
    valid = {"GRIND_AXIS_STATE": [a.encode(), nan_a.encode()],
             "GRIND_PROCESS_FORCE": [f.encode(), nan_f.encode()],
             "GRIND_STATUS": [s.encode()], "GRIND_RUN_CONTROL": [rc.encode()],
             "GRIND_SURFACE": [snap.encode()]}
    sent = {c: 0 for c in CHANNELS}
    for i in range(count):
        if time.monotonic() > stop_at:
            break
        ch = CHANNELS[i % len(CHANNELS)]
        good = valid[ch][int(rng.integers(len(valid[ch])))]
        kind = i // len(CHANNELS) % 4
        if kind == 0:
            data = rng.bytes(int(rng.integers(0, 400)))
        elif kind == 1:
            data = good[:int(rng.integers(0, len(good)))]          # truncated
        elif kind == 2:
            b = bytearray(good)                                     # one byte flipped
            j = int(rng.integers(len(b)))
            b[j] ^= 0xFF
            data = bytes(b)
        else:
            data = good                                             # decodes; bad values
        lc.publish(ch, data)
        sent[ch] += 1
        time.sleep(0.0005)
    return sent


# The kinds of malformed datagram _hostile sends (each refused by the daemons for its own
# reason: daemons/common/gd_udpm.h, docs/cosim.md "Untrusted input").
HOSTILE_KINDS = ("crafted_fragment", "fragments", "bad_magic", "no_terminator", "oversize",
                 "truncated", "bad_channel", "short_payload", "other_fingerprint")


def _mcast_socket(listen: bool = False):
    """A UDP socket on the run's LCM group (the namespace's lo only; TTL 0): to send to it,
    or (listen) joined to it and bound to its port."""
    import socket
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
    s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
    if listen:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((LCM_GROUP, LCM_PORT))
        s.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                     socket.inet_aton(LCM_GROUP) + socket.inet_aton("0.0.0.0"))
    return s


def _wait_for_statuses(build: Path, names: set[str], stop_at: float,
                       alive=lambda: True) -> bool:
    """Listens on the group (its own socket, LCM's small-message format parsed here) until
    a GRIND_STATUS of each daemon in names came: their sockets are open.  False if not by
    stop_at or once alive() is false."""
    import select
    sys.path.insert(0, str(lcmtypes_path(build)))
    from grindmsg import daemon_status_t
    s = _mcast_socket(listen=True)
    seen: set[str] = set()
    try:
        while seen < names and time.monotonic() < stop_at and alive():
            if not select.select([s], [], [], 0.05)[0]:
                continue
            d = s.recv(65536)
            if d[:4] != b"LC02" or b"\0" not in d[8:72]:
                continue
            ch, _, payload = d[8:].partition(b"\0")
            if ch == b"GRIND_STATUS":
                try:
                    m = daemon_status_t.decode(payload)
                except (ValueError, struct.error):
                    continue
                seen.add(bytes(b & 0xFF for b in m.name).split(b"\0")[0].decode("ascii", "replace"))
    finally:
        s.close()
    return seen >= names


def _hostile(build: Path, rounds: int, seed: int, stop_at: float,
             alive=lambda: True) -> dict:
    """Sends rounds x (every kind of HOSTILE_KINDS on every channel) malformed datagrams to
    the group, from its own socket (never through liblcm, whose reassembly the first kind
    crashes): the crafted fragment of issue 12 (LC03, message size 1000, offset
    0xFFFFFF00, fragment 0 of 2, 400 bytes), a well-formed message split into two
    fragments, another magic, a channel without its NUL, an oversize datagram, a header
    cut short, an empty or control-character channel, a payload cut short, and a payload
    of the right size with another type's fingerprint.  None decodes to a message, so a
    run must end as if undisturbed.  Returns what was sent ({kind: {channel: datagrams}})
    and whether it was all sent while both daemons ran."""
    sys.path.insert(0, str(lcmtypes_path(build)))
    from grindmsg import (axis_state_t, daemon_status_t, process_force_t, run_control_t,
                          surface_snapshot_t)
    rng = np.random.default_rng(seed)
    good = {"GRIND_AXIS_STATE": axis_state_t(), "GRIND_PROCESS_FORCE": process_force_t(),
            "GRIND_STATUS": daemon_status_t(), "GRIND_RUN_CONTROL": run_control_t(),
            "GRIND_SURFACE": surface_snapshot_t()}
    other = {"GRIND_AXIS_STATE": "GRIND_PROCESS_FORCE", "GRIND_PROCESS_FORCE": "GRIND_AXIS_STATE",
             "GRIND_STATUS": "GRIND_RUN_CONTROL", "GRIND_RUN_CONTROL": "GRIND_STATUS",
             "GRIND_SURFACE": "GRIND_AXIS_STATE"}
    sock = _mcast_socket()
    sent: dict[str, dict[str, int]] = {k: {c: 0 for c in CHANNELS} for k in HOSTILE_KINDS}
    seq = 1 << 30

    def short(ch: str, body: bytes) -> bytes:
        return struct.pack(">II", 0x4C433032, seq) + ch.encode() + b"\0" + body

    def datagrams(kind: str, ch: str) -> list[bytes]:
        payload = good[ch].encode()
        c = ch.encode()
        if kind == "crafted_fragment":
            return [struct.pack(">IIIIHH", 0x4C433033, seq, 1000, 0xFFFFFF00, 0, 2) + c + b"\0"
                    + rng.bytes(400)]
        if kind == "fragments":
            cut = len(payload) // 2
            n = len(payload)
            return [struct.pack(">IIIIHH", 0x4C433033, seq, n, 0, 0, 2) + c + b"\0" + payload[:cut],
                    struct.pack(">IIIIHH", 0x4C433033, seq, n, cut, 1, 2) + payload[cut:]]
        if kind == "bad_magic":
            magic = [b"LC01", b"LC04", b"lc02", b"\0\0\0\0", b"\xed\xa1\xda\x01"]
            return [magic[int(rng.integers(len(magic)))] + short(ch, payload)[4:]]
        if kind == "no_terminator":
            return [struct.pack(">II", 0x4C433032, seq) + c + b"X" * int(rng.integers(0, 200))]
        if kind == "oversize":
            return [short(ch, payload + rng.bytes(5000))]
        if kind == "truncated":
            return [short(ch, payload)[:int(rng.integers(0, 8))]]
        if kind == "bad_channel":
            bad = [b"", c[:3] + b"\x01" + c[4:], c + b"\x7f", c.replace(b"_", b"\xff", 1)]
            return [struct.pack(">II", 0x4C433032, seq) + bad[int(rng.integers(len(bad)))]
                    + b"\0" + payload]
        if kind == "short_payload":
            return [short(ch, payload[:int(rng.integers(0, len(payload)))])]
        # other_fingerprint: the right size for ch, another type's fingerprint first
        fp = good[other[ch]].encode()[:8]
        return [short(ch, fp + payload[8:])]

    groups = [(kind, ch) for _ in range(rounds) for kind in HOSTILE_KINDS for ch in CHANNELS]
    try:
        for kind, ch in groups:
            if time.monotonic() > stop_at or not alive():
                break
            for d in datagrams(kind, ch):
                sock.sendto(d, (LCM_GROUP, LCM_PORT))
                sent[kind][ch] += 1
                seq += 1
            time.sleep(0.0002)
        else:
            return {"sent": sent, "all_while_running": alive()}
    finally:
        sock.close()
    return {"sent": sent, "all_while_running": False}


def _start_canbus(build: Path, work: Path, env: dict) -> tuple[subprocess.Popen, str]:
    """grind-canbus with the bus CAN_BUS on 127.0.0.1:CAN_PORT (inside the namespace: lo
    only), its stdout in work/canbus.txt; returns it and the gd_can URL it printed."""
    hub = build / "daemons" / "can" / "grind-canbus"
    if not os.access(hub, os.X_OK):
        raise CosimError(f"{hub} not found: build first (./grind build)")
    out = open(work / "canbus.txt", "w")
    p = children.popen([str(hub), CAN_BUS, "--port", str(CAN_PORT)], stdout=out,
                         stderr=subprocess.STDOUT, env=env)
    out.close()
    t0 = time.monotonic()
    while time.monotonic() - t0 < 5:
        text = (work / "canbus.txt").read_text()
        for word in text.split():
            if word.startswith("socketcand:127.0.0.1:"):
                return p, word
        if p.poll() is not None:
            break
        time.sleep(0.01)
    _stop(p, signal.SIGTERM, 5)
    raise CosimError(f"grind-canbus did not start: {(work / 'canbus.txt').read_text()[-500:]}")


def _stop_canbus(p: subprocess.Popen, work: Path) -> dict | None:
    """Stops the hub (SIGINT: it prints its JSON report at exit) and returns the report."""
    _stop(p, signal.SIGINT, 5)
    for line in reversed((work / "canbus.txt").read_text().splitlines()):
        if line.startswith("{"):
            try:
                return json.loads(line)
            except json.JSONDecodeError:
                return None
    return None


def _can_fuzz(url: str, count: int, seed: int, stop_at: float) -> dict[str, int]:
    """Joins the bus as a stock python-can client and sends count hostile frame groups,
    a kind each in turn (docs/cantransport.md, "Untrusted frames"): wrong DLCs, unknown
    identifiers in the transport's block, sets with a member missing or repeated, sets
    whose members carry two counters, whole sets of NaN-like byte patterns (0xFF.., the
    IEEE quiet NaN 7FF8..) at a step no daemon is at, and frames of other users of a bus
    (CANopen SYNC, heartbeat, a PDO, an extended id).  Nothing it sends can be taken for a
    message of the run."""
    import can
    hostport, bus_name = url[len("socketcand:"):].split("/")
    host, port = hostport.rsplit(":", 1)
    rng = np.random.default_rng(seed)
    bus = can.Bus(interface="socketcand", host=host, port=int(port), channel=bus_name,
                  tcp_tune=True)
    time.sleep(0.05)   # the hub's join hold
    nan = bytes.fromhex("000000000000f87f")
    kinds = ["wrong_dlc", "unknown_id", "missing_member", "repeated_member", "mixed_counters",
             "nan_pattern", "foreign"]
    sent = {k: 0 for k in kinds}

    def frame(i: int, data: bytes, ext: bool = False) -> None:
        bus.send(can.Message(arbitration_id=i, data=data, is_extended_id=ext))

    def members(base: int, n: int, ctr: int) -> list[tuple[int, bytes]]:
        # a set at a step of 0x7FFFFF00 + ctr (no run gets there), random values
        return [(base + j, bytes([ctr]) + (b"\xff\xff\x7f" + rng.bytes(4) if j == 0
                                          else rng.bytes(7))) for j in range(n)]
    try:
        for i in range(count):
            if time.monotonic() > stop_at:
                break
            kind = kinds[i % len(kinds)]
            base, n = [(0x110, 7), (0x120, 7), (0x130, 3)][int(rng.integers(3))]
            ctr = int(rng.integers(256))
            if kind == "wrong_dlc":
                dlc = int(rng.integers(0, 8))
                frame(base + int(rng.integers(n)), rng.bytes(dlc))
            elif kind == "unknown_id":
                frame(base + int(rng.integers(n, 16)), rng.bytes(8))
            elif kind == "missing_member":
                m = members(base, n, ctr)
                del m[int(rng.integers(1, n))]
                for j, d in m:
                    frame(j, d)
            elif kind == "repeated_member":
                m = members(base, n, ctr)
                k = int(rng.integers(n - 1))
                m.insert(k + 1, m[k])
                for j, d in m:
                    frame(j, d)
            elif kind == "mixed_counters":
                for q, (j, d) in enumerate(members(base, n, ctr)):
                    frame(j, bytes([(ctr + (q >= n // 2)) & 0xFF]) + d[1:])
            elif kind == "nan_pattern":
                pattern = (b"\xff" * 8) if i % 2 else nan
                body = (pattern * 7)[:7 * n]
                body = b"\xff\xff\x7f" + body[3:]        # at step 0x7FFFFFxx
                for j in range(n):
                    frame(base + j, bytes([ctr]) + body[7 * j:7 * j + 7])
            else:
                for j, d, ext in ((0x080, b"", False), (0x701, b"\x05", False),
                                  (0x181, rng.bytes(8), False), (0x110, rng.bytes(8), True)):
                    frame(j, d, ext)
            sent[kind] += 1
            time.sleep(0.002 + 0.02 * float(rng.random()))
    finally:
        bus.shutdown()
    return sent


def _idlest(cpus: list[int], window_s: float = 0.05) -> int:
    """The CPU of cpus that was idle longest over window_s (/proc/stat), the last on a tie
    or when it cannot be read."""
    def idle() -> dict[int, int]:
        out = {}
        try:
            with open("/proc/stat") as f:
                for line in f:
                    if line.startswith("cpu") and line[3].isdigit():
                        v = line.split()
                        out[int(v[0][3:])] = int(v[4]) + int(v[5])
        except (OSError, ValueError, IndexError):
            pass
        return out
    a = idle()
    time.sleep(window_s)
    b = idle()
    return max(reversed(cpus), key=lambda c: b.get(c, 0) - a.get(c, 0))


def _place(procs: dict, placement: str) -> dict:
    """Pins the daemons to CPUs (sched_setaffinity): "same" both on one CPU (lockstep
    alternates, so they never need two; their round trip stays on one core), "split" each
    on its own; "" leaves them to the scheduler.  Returns the CPUs each may use."""
    cpus = sorted(os.sched_getaffinity(0))
    if placement == "same":
        one = _idlest(cpus)
        want = {n: {one} for n in procs}
    elif placement == "split" and len(cpus) >= 2:
        want = {"grind-processd": {cpus[-1]}, "grind-dynamicsd": {cpus[-2]}}
    else:
        want = {}
    for n, c in want.items():
        try:
            os.sched_setaffinity(procs[n].pid, c)
        except OSError:
            pass
    return {n: sorted(os.sched_getaffinity(p.pid)) if p.poll() is None else None
            for n, p in procs.items()}


class _Tee:
    """A daemon's stdout and stderr (one pipe) copied line by line into a text file in
    work by a thread, its last lines kept in memory: what the daemon said reaches the
    user even when the file cannot be written (a full disk)."""

    def __init__(self, proc: subprocess.Popen, path: Path, keep: int = 40):
        self.path, self.error = path, ""
        self._last = collections.deque(maxlen=keep)
        try:
            self._f = open(path, "w")
        except OSError as e:
            self._f, self.error = None, f"{path}: {e.strerror}"
        self.follow(proc)

    def follow(self, proc: subprocess.Popen) -> None:
        self._t = threading.Thread(target=self._copy, args=(proc.stdout,), daemon=True)
        self._t.start()

    def line(self, text: str) -> None:
        self._last.append(text)
        if self._f is not None:
            try:
                self._f.write(text + "\n")
                self._f.flush()
            except OSError as e:
                self.error = self.error or f"{self.path}: {e.strerror}"

    def _copy(self, pipe) -> None:
        for raw in iter(pipe.readline, b""):
            self.line(raw.decode("utf-8", "replace").rstrip("\n"))
        pipe.close()

    def join(self) -> None:
        self._t.join(10)

    def tail(self) -> str:
        return "\n".join(self._last)


def inside(work: Path, build: Path, timeout_s: float, fuzz: int, mode: str = "lockstep",
           period_us: int = 1000, kill: str = "", kill_after_s: float = 0.0,
           hold_periods: int | None = None, restart_in_stroke: int = -1,
           restart_delay_s: float = 0.3, stall: tuple[float, float] | None = None,
           checkpoints: bool = True, restart_after: str = "", transport: str = "lcm",
           can_fuzz: int = 0, hostile: int = 0, log_fail: str = "",
           hold_ms: float | None = None, spin_us: float | None = None,
           placement: str = "") -> int:
    """Runs in the namespace: process daemon, dynamics daemon, each with its own LCM event
    log (--log: DAEMON.lcmlog in work, a restarted process daemon's processd-1.lcmlog);
    writes run.json (with "logs": the files, per daemon, in the order written).
    hostile = N: once both daemons' statuses are on the group, N rounds of malformed
    datagrams of every kind on every channel (_hostile; what was sent in run.json's
    "hostile").  log_fail names a daemon whose log goes to /dev/full (every write fails:
    a test of the log's failure report).
    transport="can": a grind-canbus first, and both daemons with --transport can:URL
    (the per-step messages on it); can_fuzz hostile frame groups sent on that bus during
    the run (_can_fuzz); the hub's report (frames, bits, load) in run.json's "canbus".
    In real-time mode (mode="realtime") both daemons get --mode realtime --period-us N;
    kill names a daemon to SIGKILL kill_after_s seconds after the start (a test of the
    peer-loss policy).  restart_in_stroke = N >= 0: once the process daemon's checkpoint
    of stroke N is on disk and restart_delay_s more have passed (so it dies mid-stroke),
    it is SIGKILLed and a new one started with --resume (a test of the checkpoints);
    restart_after = a checkpoint's file name does the same after that file (e.g. one
    written every checkpoint.every_steps steps inside a segment).
    stall = (at_s, for_s): at_s seconds after the process daemon's first checkpoint (its
    first axis state) it is stopped (SIGSTOP) for for_s seconds (a test of the hold
    policy: a stalled peer)."""
    d = daemon_paths(build)
    hold = (["--hold-periods", str(hold_periods)] if hold_periods is not None and hold_periods >= 0
            else ["--hold-ms", repr(hold_ms)] if hold_ms is not None and hold_ms >= 0 else [])
    rt = (["--mode", "realtime", "--period-us", str(period_us), *hold]
          if mode == "realtime" else
          ["--spin-us", repr(float(spin_us))] if spin_us is not None and spin_us >= 0 else [])
    logs: dict[str, list[str]] = {"grind-processd": [], "grind-dynamicsd": []}

    def log_arg(name: str) -> list[str]:
        short = name.split("-")[1]
        n = len(logs[name])
        path = "/dev/full" if log_fail == name else str(work / (
            f"{short}.lcmlog" if n == 0 else f"{short}-{n}.lcmlog"))
        logs[name].append(path)
        return ["--log", path]
    env = dict(os.environ)
    env.pop("NOTIFY_SOCKET", None)
    procs: dict[str, subprocess.Popen] = {}
    t0 = time.monotonic()
    report: dict = {"lcm_url": LCM_URL, "namespace": "private (unshare --net), lo only",
                    "transport": transport}
    hub = None
    tx: list[str] = []
    tees: dict[str, _Tee] = {}
    try:
        if transport == "can":
            hub, can_url = _start_canbus(build, work, env)
            tx = ["--transport", f"can:{can_url}"]
            report["can_url"] = can_url
        ckdir = work / "checkpoints"
        ckdir.mkdir(exist_ok=True)
        pargv = [str(d["grind-processd"]), "--config", str(work / "run.conf"),
                 "--lcm-url", LCM_URL, "--surface-out", str(work / "surface.f64"),
                 "--status-out", str(work / "processd.json"), *rt, *tx,
                 *(["--checkpoint-dir", str(ckdir), "--keep-checkpoints", "0"]
                   if checkpoints else [])]
        procs["grind-processd"] = children.popen(pargv + log_arg("grind-processd"),
                                                   stdout=subprocess.PIPE,
                                                   stderr=subprocess.STDOUT, env=env)
        tees["grind-processd"] = _Tee(procs["grind-processd"], work / "processd.txt")
        procs["grind-dynamicsd"] = children.popen(
            [str(d["grind-dynamicsd"]), "--config", str(work / "run.conf"),
             "--lcm-url", LCM_URL, "--record", str(work / "records.f64"),
             "--status-out", str(work / "dynamicsd.json"), *rt, *tx,
             *(["--await-resume-s", "10"] if rt and (restart_in_stroke >= 0 or restart_after)
               else []), *log_arg("grind-dynamicsd")], stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, env=env)
        tees["grind-dynamicsd"] = _Tee(procs["grind-dynamicsd"], work / "dynamicsd.txt")
        report["placement"] = _place(procs, placement)
        if hostile:
            running = lambda: all(p.poll() is None for p in procs.values())
            ready = _wait_for_statuses(build, {"grind-processd", "grind-dynamicsd"},
                                       t0 + min(timeout_s, 20), running)
            report["hostile"] = (_hostile(build, hostile, 3, t0 + timeout_s, running) if ready
                                 else {"sent": {}, "all_while_running": False,
                                       "error": "no status of both daemons on the group"})
        if fuzz:
            report["fuzz_sent"] = _fuzz(build, fuzz, 1, t0 + timeout_s)
        if can_fuzz and hub is not None:
            time.sleep(0.3)   # let the run begin
            report["can_fuzz_sent"] = _can_fuzz(report["can_url"], can_fuzz, 2, t0 + timeout_s)
        dyn = procs["grind-dynamicsd"]
        if stall:
            ck = ckdir / "stroke-0000.ckpt"
            while not ck.exists() and dyn.poll() is None and time.monotonic() - t0 < timeout_s:
                time.sleep(0.001)
            t_ck = time.monotonic()
            time.sleep(max(0.0, t_ck + stall[0] - time.monotonic()))
            procs["grind-processd"].send_signal(signal.SIGSTOP)
            t_stop = time.monotonic()
            time.sleep(stall[1])
            procs["grind-processd"].send_signal(signal.SIGCONT)
            report["stalled"] = {"daemon": "grind-processd", "after_first_checkpoint_s": t_stop - t_ck,
                                 "for_s": time.monotonic() - t_stop}
        if restart_in_stroke >= 0 or restart_after:
            ck = ckdir / (restart_after or f"stroke-{restart_in_stroke:04d}.ckpt")
            while not ck.exists() and dyn.poll() is None and time.monotonic() - t0 < timeout_s:
                time.sleep(0.005)
            time.sleep(restart_delay_s)
            first = procs["grind-processd"]
            first.kill()
            first.wait()
            killed_at = time.monotonic() - t0
            time.sleep(0.2)
            tees["grind-processd"].join()
            tees["grind-processd"].line(f"--- SIGKILLed at {killed_at:.3f} s; restarted with "
                                        "--resume ---")
            procs["grind-processd"] = children.popen(
                pargv + ["--resume"] + log_arg("grind-processd"), stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT, env=env)
            tees["grind-processd"].follow(procs["grind-processd"])
            report["restarted"] = {"daemon": "grind-processd", "killed_after_s": killed_at,
                                   "exit_status_of_killed": first.returncode,
                                   "waited_for": ck.name,
                                   "checkpoints_then": sorted(p.name for p in ckdir.glob("*.ckpt"))}
        if kill:
            while time.monotonic() - t0 < kill_after_s and dyn.poll() is None:
                time.sleep(0.01)
            procs[kill].kill()
            report["killed"] = {"daemon": kill, "after_s": time.monotonic() - t0}
        try:
            dyn.wait(max(1.0, timeout_s - (time.monotonic() - t0)))
        except subprocess.TimeoutExpired:
            report["timeout"] = True
            _stop(dyn, signal.SIGTERM, 10)
        try:   # the dynamics daemon's STOP ends the process daemon; SIGTERM if it was lost
            procs["grind-processd"].wait(3)
        except subprocess.TimeoutExpired:
            _stop(procs["grind-processd"], signal.SIGTERM, 10)
    finally:
        for name in ("grind-dynamicsd", "grind-processd"):
            if name in procs:
                _stop(procs[name], signal.SIGTERM, 10)
        if hub is not None:
            report["canbus"] = _stop_canbus(hub, work)
            report["canbus_exit_status"] = hub.returncode
    report["exit_status"] = {n: p.returncode for n, p in procs.items()}
    report["wall_s"] = time.monotonic() - t0
    report["logs"] = logs
    for name, t in tees.items():
        t.join()
        report.setdefault("output", {})[name] = t.tail()
        if t.error:
            report.setdefault("output_errors", {})[name] = t.error
        if procs[name].returncode not in (0, None) and name != kill:
            # a daemon that failed says why on the terminal, also when its text file (on
            # the same disk as everything else) could not be written
            for ln in t.tail().splitlines():
                print(ln if ln.startswith(name) else f"{name}: {ln}", file=sys.stderr)
    try:
        (work / "run.json").write_text(json.dumps(report, indent=2) + "\n")
    except OSError as e:
        print(f"cannot write {work / 'run.json'}: {e.strerror}", file=sys.stderr)
        return 1
    return 0


# ---- outside: run and write -----------------------------------------------------------

def run(cfg: cfgmod.Config, work: Path, build: Path | None = None, timeout_s: float = 600,
        fuzz: int = 0, mode: str = "lockstep", period_us: int = 1000, kill: str = "",
        kill_after_s: float = 0.0, hold_periods: int | None = None,
        hold_ms: float | None = None, restart_in_stroke: int = -1,
        restart_delay_s: float = 0.3, stall: tuple[float, float] | None = None,
        checkpoints: bool = True, conf_text: str | None = None, restart_after: str = "",
        transport: str = "lcm", can_fuzz: int = 0, hostile: int = 0,
        log_fail: str = "", spin_us: float | None = None,
        placement: str | None = None) -> dict:
    """Runs the co-simulation of cfg with its files in work; returns the run's facts:
    records (rows of native.REC_COLS), heights, daemon statuses, the run report.  With
    kill (a daemon's name) that daemon is SIGKILLed after kill_after_s and the facts are
    returned without records or heights (the survivor's status says how it ended).
    conf_text replaces the run configuration written from cfg (e.g. another setpoint
    source: docs/cosim.md); cfg still gives the grid.  transport="can" carries the per-step
    messages on a CAN bus (docs/cantransport.md), can_fuzz hostile frames on it; hostile
    rounds of malformed datagrams on the group (_hostile), log_fail a daemon whose log
    cannot be written (inside).  The daemons' logs are merged into work/cosim.lcmlog and
    checked (facts["log"]: check_log), whatever the end."""
    if mode not in ("lockstep", "realtime"):
        raise CosimError(f"mode {mode!r}: expected lockstep or realtime")
    if transport not in TRANSPORTS:
        raise CosimError(f"transport {transport!r}: expected one of {', '.join(TRANSPORTS)}")
    build = build or build_dir()
    daemon_paths(build)
    if os.geteuid() != 0:
        raise CosimError("./grind cosim creates a private network namespace (unshare --net) "
                         "and needs root")
    text, info, heights = plan.make(cfg)
    text = conf_text if conf_text is not None else text
    work.mkdir(parents=True, exist_ok=True)
    (work / "run.conf").write_text(text)
    if heights is not None:
        heights.tofile(work / "initial_heights.f64")
        with (work / "run.conf").open("a") as f:
            f.write(f"initial_heights = {work / 'initial_heights.f64'}\n")
    argv = [sys.executable, "-m", "grindtools.cosim", "--inside", str(work),
            "--build", str(build), "--timeout-s", str(timeout_s), "--fuzz", str(fuzz),
            "--mode", mode, "--period-us", str(int(period_us)), "--kill", kill,
            "--kill-after-s", str(kill_after_s),
            "--hold-periods", str(-1 if hold_periods is None else int(hold_periods)),
            "--hold-ms", repr(-1.0 if hold_ms is None else float(hold_ms)),
            "--restart-in-stroke", str(int(restart_in_stroke)), "--restart-after", restart_after,
            "--restart-delay-s", str(restart_delay_s),
            *(["--stall", str(stall[0]), str(stall[1])] if stall else []),
            *([] if checkpoints else ["--no-checkpoints"]),
            "--transport", transport, "--can-fuzz", str(int(can_fuzz)),
            "--hostile", str(int(hostile)), "--log-fail", log_fail,
            "--spin-us", repr(-1.0 if spin_us is None else float(spin_us)),
            "--placement", (("same" if mode == "lockstep" else "") if placement is None
                            else placement)]
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT / "tools") + (":" + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    t0 = time.perf_counter()
    r = children.run(netns_command(argv), timeout=timeout_s + 60, env=env)
    wall = time.perf_counter() - t0
    if r.returncode != 0 or not (work / "run.json").exists():
        said = "\n  ".join(r.stderr.strip().splitlines()[-20:])
        raise CosimError(f"the namespace runner failed ({r.returncode}):\n  {said}\n")
    report = json.loads((work / "run.json").read_text())
    status = {}
    for n, f in (("grind-processd", "processd.json"), ("grind-dynamicsd", "dynamicsd.json")):
        p = work / f
        status[n] = json.loads(p.read_text()) if p.exists() else None
    rc = report["exit_status"]
    if not kill and (rc.get("grind-dynamicsd") != 0 or rc.get("grind-processd") != 0):
        said = "; ".join(f"{n}: {t.strip()[-500:]}" for n, t in report.get("output", {}).items()
                         if t.strip())
        raise CosimError(f"a daemon failed: exit status {rc}; {said}")
    logcheck = merge_logs(work, report, status, mode, info["total_steps"], _segments(info),
                          ended_early=bool(kill))
    if kill:
        return {"records": None, "heights": None, "status": status, "report": report,
                "info": info, "wall_s": wall, "log": logcheck}
    rec = np.fromfile(work / "records.f64", dtype=np.float64).reshape(-1, len(native.REC_COLS))
    h = np.fromfile(work / "surface.f64", dtype=np.float64).reshape(info["nx"], info["ny"])
    ckpts = {int(p.stem.split("-")[1]): p for p in (work / "checkpoints").glob("stroke-*.ckpt")
             if "-step-" not in p.name}   # the surfaces at stroke starts, not inside one
    return {"records": rec, "heights": h, "status": status, "report": report, "info": info,
            "conf_text": text,
            "wall_s": wall, "checkpoints": ckpts, "log": logcheck}


def _segments(info: dict) -> list[tuple[int, int]]:
    """The setpoint source's segments as [first, end) steps: a stroke and its return."""
    out, k = [], 0
    for (_s, _p, n, _y0), nret in zip(info["jobs"], info["returns"]):
        out.append((k, k + n + nret))
        k += n + nret
    return out


def _missing(want: set[int], have: set[int]) -> str:
    gone = sorted(want - have)
    return f"{len(gone)} (the first: {gone[0]})" if gone else "0"


def merge_logs(work: Path, report: dict, status: dict, mode: str,
               total_steps: int | None = None, segments: list[tuple[int, int]] | None = None,
               ended_early: bool = False) -> dict:
    """Merges the daemons' own event logs (run.json's "logs") into work/cosim.lcmlog, in
    time order (each event's utime is its send time; a daemon's own events keep their
    order), event numbers 0, 1, 2, ... (written by LCM's Python EventLog), and checks
    that it is complete:

      - every daemon that wrote a final status says its log took every event it was
        handed (no write failed) and its file holds exactly those, channel by channel,
        undamaged (a killed incarnation's file may end in a cut event: noted, dropped);
      - lockstep over LCM: every step 0 .. total_steps - 1 has its axis state and its
        force; real time: every period's axis state (the periods' first steps, from the
        segments [first, end) and the steps a period) and, in each process daemon's file,
        its forces of periods 0, 1, ... without a gap.

    Returns {"file", "events", "channels", "complete", "problems", "notes", "daemons"};
    problems lists what is missing (complete is False then).  ended_early (a daemon was
    killed): the content checks are left out (the run did not reach its end)."""
    import heapq
    import lcm
    from . import lcmlog
    axis_t, force_t = lcmlog._grindmsg()
    problems: list[str] = []
    notes: list[str] = []
    daemons: dict[str, list[dict]] = {}
    streams: list[list[tuple[int, str, bytes]]] = []     # per file, in the order written
    per_file: dict[str, list[tuple[str, bytes]]] = {}
    for name, paths in (report.get("logs") or {}).items():
        st = status.get(name) or {}
        daemons[name] = []
        for i, p in enumerate(paths):
            path = Path(p)
            final = i == len(paths) - 1 and bool(st)   # the incarnation whose status we have
            shown = path.name if path.parent == work else str(path)
            entry: dict = {"file": shown, "events": 0}
            daemons[name].append(entry)
            if final and "log" in st:
                lg = st["log"]
                entry.update(handed=lg["events"], written=lg["written"], failed=lg["failed"],
                             waits=lg["waits"], wait_max_us=lg["wait_max_us"])
                if lg["failed"] or lg["error"] or lg["written"] != lg["events"]:
                    problems.append(f"{name}: {lg['failed']} of its {lg['events']} events were "
                                    f"not written to its log {shown}"
                                    + (f" ({lg['error']})" if lg["error"] else ""))
            if not path.is_file():
                problems.append(f"{name}: its log {shown} is not a file: nothing of it merged")
                continue
            try:
                ev = lcmlog.read_events(path)
            except lcmlog.LogError as e:
                problems.append(f"{name}: {e}")
                continue
            entry["events"] = len(ev.events)
            per_file[str(path)] = [(ch, data) for _n, ch, data, _o in ev.events]
            streams.append([(ut, ch, data) for (_n, ch, data, _o), ut
                            in zip(ev.events, ev.utimes)])
            cut = "; ".join(([ev.truncated] if ev.truncated else []) + [d.what for d in ev.damage])
            if not final:   # killed (no final status): what it wrote, as far as it got
                notes.append(f"{name}: {shown} ({len(ev.events)} events) is the log of an "
                             "incarnation that wrote no final status (killed): no count to "
                             "check it against" + (f"; {cut}: left out" if cut else ""))
            elif cut:
                problems.append(f"{name}: its log {shown} is damaged: {cut}")
            if final and "log" in st:
                counts = {c: 0 for c in CHANNELS}
                for ch, _d in per_file[str(path)]:
                    counts[ch] = counts.get(ch, 0) + 1
                for ch, n in st["log"]["channels"].items():
                    if counts.get(ch, 0) != n:
                        problems.append(f"{name}: its log {shown} holds {counts.get(ch, 0)} "
                                        f"{ch} events, it logged {n}")
    # by send time; heapq.merge keeps each file's own order, whatever its clock did
    out = work / "cosim.lcmlog"
    channels: dict[str, int] = {}
    n_events = 0
    try:
        w = lcm.EventLog(str(out), "w", overwrite=True)
        for ut, ch, data in heapq.merge(*streams, key=lambda e: e[0]):
            w.write_event(ut, ch, data)
            channels[ch] = channels.get(ch, 0) + 1
            n_events += 1
        w.close()
    except OSError as e:   # lcm's errors name no file
        raise OSError(e.errno, e.strerror or str(e), str(out)) from None

    def steps(ch: str, decode, files=None) -> set[int]:
        got = set()
        for f in per_file if files is None else files:
            for chan, data in per_file.get(f, []):
                if chan == ch:
                    try:
                        got.add(decode(data).step)
                    except (ValueError, struct.error):
                        continue           # not a message of ours: its step is missing
        return got

    if ended_early:
        notes.append("a daemon was killed: the log's steps are not checked against the programme")
    elif report.get("transport", "lcm") != "lcm":
        notes.append("the per-step messages travelled on CAN: the log holds the status and "
                     "surface channels only")
    elif mode == "lockstep" and total_steps is not None:
        want = set(range(int(total_steps)))
        axis = steps("GRIND_AXIS_STATE", axis_t.decode)
        force = steps("GRIND_PROCESS_FORCE", force_t.decode)
        if not want <= axis or not want <= force:
            problems.append(f"steps without an axis state in the log: {_missing(want, axis)}; "
                            f"without a force: {_missing(want, force)} (of {len(want)})")
    else:
        nsub = int((status.get("grind-dynamicsd") or {}).get("rt_steps_per_period") or 0)
        if nsub > 0 and segments:
            want = {k for a, b in segments for k in range(a, b, nsub)}
            axis = steps("GRIND_AXIS_STATE", axis_t.decode)
            if not want <= axis:
                problems.append(f"periods without an axis state in the log: "
                                f"{_missing(want, axis)} (of {len(want)})")
        for p in (report.get("logs") or {}).get("grind-processd", []):
            got = steps("GRIND_PROCESS_FORCE", force_t.decode, [p])
            if got and got != set(range(max(got) + 1)):
                problems.append(f"grind-processd: {Path(p).name}: periods without a force: "
                                f"{_missing(set(range(max(got) + 1)), got)}")
    return {"file": out.name, "events": n_events, "channels": channels,
            "complete": not problems, "problems": problems, "notes": notes, "daemons": daemons}


def result_of(cfg: cfgmod.Config, facts: dict):
    """A sim.Result built from the co-simulation's records, with sim.run's per-pass
    post-processing (steady windows, means, the 40 Hz view) and, from the process
    daemon's checkpoints (the surface each stroke started from) and its final surface,
    each stroke's profile and actual infeed exactly as sim.run computes them."""
    from . import sim
    info, rec_all = facts["info"], facts["records"]
    si, tau = info["si"], info["tau"]
    recorder = sim.Recorder(cfg, si, tau)
    k = 0
    if len(rec_all) != info["total_steps"]:
        raise CosimError(f"the dynamics daemon recorded {len(rec_all)} steps, the programme "
                         f"has {info['total_steps']}")
    ckpts = facts.get("checkpoints") or {}
    proc = native.Process(si, filter_tau_s=tau) if ckpts else None

    def surface_before(i: int) -> np.ndarray | None:
        if i not in ckpts:
            return None
        proc.read_checkpoint(ckpts[i])
        return proc.heights()

    before = surface_before(0)
    t_col = native.REC_COLS.index("t_s")
    for i, ((s, p, n, y0), nret) in enumerate(zip(info["jobs"], info["returns"])):
        pr = recorder.add(s, y0, float(rec_all[k, t_col]), rec_all[k:k + n])
        recorder.add_return(pr, rec_all[k + n:k + n + nret])   # in the stroke's segment
        after = facts["heights"] if i + 1 == len(info["jobs"]) else surface_before(i + 1)
        if before is not None and after is not None:
            sim.stroke_surface(pr, s, y0, before, after, si, proc.model.wheel_cols)
        elif pr.window[1] > pr.window[0]:
            pr.means["actual_infeed_m"] = float("nan")   # a checkpoint is missing
        before = after
        k += n + nret
    if proc:
        proc.close()
    st = facts["status"]["grind-processd"]
    res = sim.Result(cfg, si, tau, info["ratio"], recorder.records(), recorder.passes, facts["heights"],
                     st["removed_volume_m3"], list(st["warnings"]), info["return_time_s"])
    rc = native.RunConf.from_text(facts["conf_text"], sim.description_name(cfg))
    res._dyn = rc.structure(rc.model())        # owns what res.structure describes
    res.structure = sim.structure_of(cfg, res._dyn.handle if res._dyn else None)
    return res


def register(sub: argparse._SubParsersAction) -> None:
    from .cli import add_config_arguments
    p = sub.add_parser(
        "cosim", help="co-simulate over LCM: grind-processd + grind-dynamicsd (lockstep or "
                      "soft real time)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Run the programme as a co-simulation of the two daemons (docs/cosim.md), in\n"
            "lockstep: every step waits for the peer's message of that step, so the forces\n"
            "equal ./grind sim on the same configuration bit for bit.  Everything runs in a\n"
            "private network namespace (lo only, multicast route, ttl=0; needs root); each\n"
            "daemon logs every message it sends itself.  --mode realtime runs both daemons on a\n"
            "fixed period instead (--period-us, 1 kHz default; the latest peer message held\n"
            "for at most --hold-ms ms, then a safe stop).  Writes to DIR:\n"
            "  cosim.lcmlog       the LCM log (lcm-logplayer, Python lcm.EventLog): every\n"
            "                     step's axis state and force, every status; checked, and\n"
            "                     anything missing said in summary.json and here\n"
            "  forces.csv, summary.json, surface.gsf, waviness.csv, *.png   as ./grind sim\n"
            "  status.json        the daemons' final status (counters, exit status)\n"
            "  run.conf           the run configuration the daemons read\n"
            "  canbus.json        --transport can: the bus's report (frames, bits, load)\n"
            "Configuration: params/default.toml, then each --config FILE, then flags."))
    add_config_arguments(p)
    p.add_argument("--timeout-s", type=float, default=3600,
                   help="stop the daemons after this many seconds (default 3600)")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                   help="lockstep (default: equals ./grind sim bit for bit) or realtime (a "
                        "fixed period, the latest peer message, see docs/cosim.md)")
    p.add_argument("--period-us", type=int, default=1000, metavar="N",
                   help="real-time period in microseconds (default 1000 = 1 kHz)")
    p.add_argument("--hold-ms", type=float, default=None, metavar="MS",
                   help="real time: use a held peer message for at most MS ms, then a safe "
                        "stop (default: the daemons' 45 ms, chosen from this machine's "
                        "stalls: docs/cosim.md)")
    p.add_argument("--hold-periods", type=int, default=None, metavar="H",
                   help="real time: the hold limit in periods instead of --hold-ms")
    p.add_argument("--placement", choices=("same", "split", "none"), default=None,
                   help="the daemons' CPUs: same (both on the idlest one: the lockstep "
                        "default, they alternate and their round trip stays on one core), "
                        "split (one each), none (the scheduler's: the real-time default)")
    p.add_argument("--transport", choices=TRANSPORTS, default="lcm",
                   help="how the per-step messages travel: lcm (default) or can (CAN frames "
                        "on a grind-canbus in the namespace, docs/cantransport.md; the bus "
                        "load in summary.json)")
    p.add_argument("--no-pictures", action="store_true", help="skip the PNG pictures (drawn by gnuplot)")
    p.add_argument("--no-checkpoints", action="store_true",
                   help="no surface checkpoints (they cost a z-buffer of disk per stroke; "
                        "without them summary.json has no per-stroke actual infeed)")
    p.add_argument("--quiet", action="store_true", help="no summary line")
    c = p.add_argument_group("a CNC over CAN (docs/cnc.md, docs/canopen.md)")
    c.add_argument("--cnc", metavar="PROGRAM.nc",
                   help="the CNC emulator runs this part programme and drives the machine's "
                        "CiA 402 drives over the userspace CAN bus (the programme of the "
                        "configuration is not used; grid.dt_s must divide the period)")
    c.add_argument("--cnc-clock", choices=("drives", "wall"), default="drives",
                   help="drives (default): the next SYNC once the drives answered the last, "
                        "deterministic; wall: SYNC every period by the clock, as a real CNC")
    c.add_argument("--cnc-period-ms", type=float, default=2.0, metavar="MS",
                   help="the interpolation period, SYNC's (default 2)")
    p.set_defaults(func=cmd_cosim)


def cmd_cosim(args: argparse.Namespace) -> int:
    from . import outputs
    from .cli import overrides_from, write_run_files
    cfg = cfgmod.load(args.config, overrides_from(args))
    out = outputs.check_out(args.out)   # before anything runs
    if not args.no_pictures:
        from . import plots
        plots.gnuplot()                 # so is a missing gnuplot
    if args.cnc:
        from . import cosim_cnc
        return cosim_cnc.cmd(args, cfg)
    out.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".{out.name}.cosim-", dir=out.parent))
    try:
        if args.hold_periods is not None and args.hold_periods < 0:
            raise cfgmod.ConfigError(f"--hold-periods {args.hold_periods}: expected >= 0")
        if args.hold_ms is not None and not 0 <= args.hold_ms <= 1e6:
            raise cfgmod.ConfigError(f"--hold-ms {args.hold_ms}: expected 0..1000000")
        if args.hold_ms is not None and args.hold_periods is not None:
            raise cfgmod.ConfigError("--hold-ms and --hold-periods: give one of them")
        if not 10 <= args.period_us <= 1_000_000:
            raise cfgmod.ConfigError(f"--period-us {args.period_us}: expected 10..1000000")
        facts = run(cfg, work, timeout_s=args.timeout_s, mode=args.mode,
                    period_us=args.period_us, hold_periods=args.hold_periods,
                    hold_ms=args.hold_ms,
                    placement=(None if args.placement is None else
                               "" if args.placement == "none" else args.placement),
                    checkpoints=not args.no_checkpoints, transport=args.transport)
        res = result_of(cfg, facts)
        summ = outputs.summary(res)
        summ["wall_time_s"] = facts["wall_s"]
        summ["cosim"] = {"mode": args.mode, "transport": args.transport, "lcm_url": LCM_URL,
                         "steps_per_s": summ["steps"] / max(facts["report"]["wall_s"], 1e-9),
                         "status": facts["status"], "run": facts["report"],
                         "log": facts["log"]}
        bus = can_bus_summary(facts, args.mode, args.period_us)
        if bus:
            summ["cosim"]["can"] = bus

        def write(tmp: Path) -> None:
            write_run_files(tmp, res, summ, cfg, ", co-simulation", not args.no_pictures)
            outputs.write_json(tmp / "status.json", {"daemons": facts["status"],
                                                     "run": facts["report"]})
            for f in ("cosim.lcmlog", "run.conf"):
                shutil.copy2(work / f, tmp / f)
            if bus:
                outputs.write_json(tmp / "canbus.json", facts["report"]["canbus"])
        outputs.staged(out, write)
    except CosimError as e:
        print(f"grind cosim: error: {e} (files kept in {work})", file=sys.stderr)
        return 1
    except OSError as e:   # a full disk or a folder that cannot be written, after the run
        shutil.rmtree(work, ignore_errors=True)
        where = e.filename or work
        print(f"grind cosim: error: cannot write {where}: {e.strerror}; the run's files in "
              f"{work} were removed, an earlier result in {out} is untouched", file=sys.stderr)
        return 1
    except BaseException:   # an interrupt (the daemons are stopped), a bad value, a full disk
        shutil.rmtree(work, ignore_errors=True)
        raise
    shutil.rmtree(work, ignore_errors=True)
    for line in log_warnings(facts["log"]):   # said even with --quiet
        print(f"grind cosim: warning: {line}", file=sys.stderr)
    if not args.quiet:
        fmt = lambda v, f: "n/a" if v is None else format(v, f)
        print(f"cosim: {summ['steps']} {args.mode} steps in {facts['report']['wall_s']:.2f} s "
              f"({summ['cosim']['steps_per_s']:.0f} steps/s); Fn = {fmt(summ['fn_mean_N'], '.2f')} N, "
              f"Ft = {fmt(summ['ft_mean_N'], '.2f')} N -> {out}/")
        if bus:
            per = "period" if args.mode == "realtime" else "step"
            print(f"cosim: CAN bus: {bus['frames']} frames, {bus['bits_per_exchange_nominal']:.0f}"
                  f"..{bus['bits_per_exchange_worst']:.0f} bits a {per}; load "
                  f"{100 * bus['load_avg_nominal']:.1f} % average, "
                  f"{100 * bus['load_peak_window_worst']:.1f} % peak (worst-case stuffing) of "
                  f"{bus['bitrate'] / 1e6:g} Mbit/s; {bus['overload_windows']} overloaded "
                  f"windows")
    return 0


def log_warnings(check: dict) -> list[str]:
    """The terminal's lines for an incomplete log (merge_logs' problems); none when the
    log is complete."""
    if check.get("complete"):
        return []
    return [f"the log {check['file']} is incomplete ({check['events']} events): {p}"
            for p in check["problems"]] + ["the per-step data in forces.csv comes from the "
                                           "dynamics daemon's records, not from the log"]


def can_bus_summary(facts: dict, mode: str, period_us: int) -> dict | None:
    """The bus's figures of a --transport can run (grind-canbus's report, docs/can.md):
    frames and bits, and per step (lockstep: a message pair a step) or per period (real
    time: a pair a period), with the load at the hub's bitrate; None for an LCM run."""
    rep = facts["report"].get("canbus")
    if not rep or not rep.get("buses"):
        return None
    b = next((x for x in rep["buses"] if x["name"] == CAN_BUS), rep["buses"][0])
    steps = max(1, int(facts["records"].shape[0]) if facts.get("records") is not None else 1)
    exchanges = steps
    if mode == "realtime":
        st = facts["status"].get("grind-dynamicsd") or {}
        exchanges = max(1, int(st.get("rt_periods", steps)))
    out = {k: b[k] for k in ("frames", "bits_nominal", "bits_worst", "load_avg_nominal",
                             "load_avg_worst", "load_peak_window_nominal",
                             "load_peak_window_worst", "overload_windows", "dropped_slow")}
    out.update({"bitrate": rep["bitrate"], "window_ms": rep["window_ms"],
                "uptime_s": rep["uptime_s"], "steps": steps,
                "bits_per_step_nominal": b["bits_nominal"] / steps,
                "bits_per_step_worst": b["bits_worst"] / steps,
                "exchanges": exchanges,
                "bits_per_exchange_nominal": b["bits_nominal"] / exchanges,
                "bits_per_exchange_worst": b["bits_worst"] / exchanges})
    if mode == "realtime":
        # the load the exchange alone puts on the bus at this period
        out["load_at_period_nominal"] = out["bits_per_exchange_nominal"] / (1e-6 * period_us) / rep["bitrate"]
        out["load_at_period_worst"] = out["bits_per_exchange_worst"] / (1e-6 * period_us) / rep["bitrate"]
    return out


def _main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="grindtools.cosim")
    ap.add_argument("--inside", type=Path, required=True)
    ap.add_argument("--build", type=Path, required=True)
    ap.add_argument("--timeout-s", type=float, default=600)
    ap.add_argument("--fuzz", type=int, default=0)
    ap.add_argument("--mode", default="lockstep")
    ap.add_argument("--period-us", type=int, default=1000)
    ap.add_argument("--kill", default="")
    ap.add_argument("--kill-after-s", type=float, default=0.0)
    ap.add_argument("--hold-periods", type=int, default=-1)
    ap.add_argument("--hold-ms", type=float, default=-1.0)
    ap.add_argument("--spin-us", type=float, default=-1.0)
    ap.add_argument("--placement", default="")
    ap.add_argument("--restart-in-stroke", type=int, default=-1)
    ap.add_argument("--restart-delay-s", type=float, default=0.3)
    ap.add_argument("--restart-after", default="")
    ap.add_argument("--stall", type=float, nargs=2, default=None)
    ap.add_argument("--no-checkpoints", action="store_true")
    ap.add_argument("--transport", choices=TRANSPORTS, default="lcm")
    ap.add_argument("--can-fuzz", type=int, default=0)
    ap.add_argument("--hostile", type=int, default=0)
    ap.add_argument("--log-fail", default="")
    a = ap.parse_args(argv)
    return children.runner(a.inside, lambda: _inside(a))


def _inside(a) -> int:
    return inside(a.inside, a.build, a.timeout_s, a.fuzz, a.mode, a.period_us, a.kill,
                  a.kill_after_s, a.hold_periods, a.restart_in_stroke, a.restart_delay_s,
                  tuple(a.stall) if a.stall else None, not a.no_checkpoints, a.restart_after,
                  a.transport, a.can_fuzz, a.hostile, a.log_fail, a.hold_ms,
                  None if a.spin_us < 0 else a.spin_us, a.placement)


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
