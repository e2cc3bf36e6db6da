"""The CAN layer (docs/can.md): grind-canbus, the userspace bus, with stock python-can
socketcand clients and the C backend (grind-can-peer, a gd_can member driven on stdin).

Expected values come from the protocol and the standard, never from the code under test:
which frames each member must see (every other member's, in each sender's order, never its
own), the frames' fields as sent, and the bits of each frame counted by hand from the
ISO 11898-1 field list."""

from __future__ import annotations

import errno
import json
import os
import re
import signal
import socket
import subprocess
import threading
import time
from pathlib import Path

import pytest

can = pytest.importorskip("can")

ROOT = Path(__file__).resolve().parents[2]
BUILD = Path(os.environ.get("GRIND_BUILD") or ROOT / "build")
HUB = BUILD / "daemons" / "can" / "grind-canbus"
PEER = BUILD / "tests" / "c" / "grind-can-peer"
pytestmark = pytest.mark.skipif(not (HUB.exists() and PEER.exists()),
                                reason=f"grind-canbus / grind-can-peer not built in {BUILD}")


# -- hand counts (ISO 11898-1, classical data frame) ----------------------------------
STD_FIELDS = [1, 11, 1, 1, 1, 4]            # SOF, identifier, RTR, IDE, r0, DLC
EXT_FIELDS = [1, 11, 1, 1, 18, 1, 1, 1, 4]  # SOF, base id, SRR, IDE, id ext, RTR, r1, r0, DLC
TAIL = [15, 1, 1, 1, 7, 3]                  # CRC, CRC delimiter, ACK slot, ACK delim, EOF, IFS


def bits(ext: bool, dlc: int, worst: bool) -> int:
    head = sum(EXT_FIELDS if ext else STD_FIELDS)
    n = head + 8 * dlc + sum(TAIL)
    if worst:
        stuffable = head + 8 * dlc + 15     # SOF to the end of the CRC sequence
        n += (stuffable - 1) // 4           # a stuff bit after the first 5, then every 4
    return n


# -- the hub ---------------------------------------------------------------------------
class Hub:
    def __init__(self, *args: str, buses=("t",)):
        self.p = subprocess.Popen([str(HUB), *buses, "--port", "0", *args],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.lines = []
        first = self.p.stdout.readline()
        m = re.search(r"socketcand:127\.0\.0\.1:(\d+)/", first)
        assert m, f"no address in {first!r} ({self.p.stderr.read() if self.p.poll() is not None else ''})"
        self.port = int(m.group(1))
        for _ in buses[1:]:
            self.p.stdout.readline()

    def status(self) -> dict:
        with socket.create_connection(("127.0.0.1", self.port), timeout=5) as s:
            assert s.recv(64) == b"< hi >"
            s.sendall(b"< status >")
            buf = b""
            while not buf.endswith(b" >"):
                chunk = s.recv(65536)
                assert chunk, "hub closed the status connection"
                buf += chunk
        assert buf.startswith(b"< status ")
        return json.loads(buf[len(b"< status "):-2])

    def bus(self, name="t") -> dict:
        return next(b for b in self.status()["buses"] if b["name"] == name)

    def wait_members(self, n: int, name="t", timeout=10.0):
        end = time.monotonic() + timeout
        while self.bus(name)["members"] != n:
            assert time.monotonic() < end, f"bus {name}: not {n} members"
            time.sleep(0.01)
        time.sleep(0.05)  # past the hub's join hold (20 ms)

    def usr1(self) -> dict:
        self.p.send_signal(signal.SIGUSR1)
        return json.loads(self.p.stdout.readline())

    def stop(self) -> dict:
        self.p.send_signal(signal.SIGTERM)
        out, err = self.p.communicate(timeout=10)
        assert self.p.returncode == 0, err
        return json.loads(out.strip().splitlines()[-1])


@pytest.fixture
def hub_factory():
    hubs = []

    def make(*args, **kw):
        h = Hub(*args, **kw)
        hubs.append(h)
        return h
    yield make
    for h in hubs:
        if h.p.poll() is None:
            h.p.kill()
            h.p.wait()


def pycan(hub: Hub, channel="t"):
    return can.Bus(interface="socketcand", host="127.0.0.1", port=hub.port, channel=channel,
                   tcp_tune=True)


class Peer:
    """grind-can-peer: the C backend (gd_can.h) as a bus member."""

    def __init__(self, url: str):
        self.p = subprocess.Popen([str(PEER), url], stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = self.p.stdout.readline()
        if line != "open ok\n":
            self.p.wait(timeout=5)
            raise OSError(self.p.stderr.read())

    def cmd(self, s: str) -> str:
        self.p.stdin.write(s + "\n")
        self.p.stdin.flush()
        return self.p.stdout.readline().strip()

    def send(self, ext: bool, fid: int, data: bytes) -> None:
        assert self.cmd(f"send {fid:X} {int(ext)} {data.hex() or '-'}") == "sent 0"

    def recv(self, timeout_s=2.0):
        r = self.cmd(f"recv {int(timeout_s * 1e6)}")
        if r == "timeout":
            return None
        _, fid, ext, hexdata = r.split()
        return (ext == "1", int(fid, 16), b"" if hexdata == "-" else bytes.fromhex(hexdata))

    def counters(self):
        return tuple(int(x) for x in self.cmd("counters").split()[1:])

    def close(self):
        self.cmd("quit") if self.p.poll() is None else None
        self.p.wait(timeout=5)


def as_tuple(m):
    return (m.is_extended_id, m.arbitration_id, bytes(m.data))


def frames_of(sender: int, n: int):
    """n frames of one sender: standard and extended ids, DLC 0..8 (the empty one too)."""
    out = []
    for k in range(n):
        ext = k % 2 == 1
        fid = (0x1F000000 | (sender << 8) | k) if ext else ((sender << 8) | k) & 0x7FF
        dlc = k % 9
        out.append((ext, fid, bytes((sender * 16 + k + i) & 0xFF for i in range(dlc))))
    return out


# -- the tests --------------------------------------------------------------------------
def test_every_frame_to_every_other_member_in_order_never_echoed(hub_factory):
    hub = hub_factory()
    a, b, c = pycan(hub), pycan(hub), pycan(hub)
    peer = Peer(f"socketcand:127.0.0.1:{hub.port}/t")
    try:
        hub.wait_members(4)
        members = {"a": a, "b": b, "c": c, "peer": peer}
        sent = {name: frames_of(i + 1, 27) for i, name in enumerate(members)}
        for name, frames in sent.items():
            for ext, fid, data in frames:
                if name == "peer":
                    peer.send(ext, fid, data)
                else:
                    members[name].send(can.Message(arbitration_id=fid, is_extended_id=ext, data=data))
            # each other member sees the sender's frames, exactly, in order
            for other, m in members.items():
                if other == name:
                    continue
                got = []
                for _ in frames:
                    if other == "peer":
                        f = peer.recv(5.0)
                    else:
                        msg = m.recv(5.0)
                        f = as_tuple(msg) if msg is not None else None
                    assert f is not None, f"{other} missed a frame of {name} after {len(got)}"
                    got.append(f)
                assert got == frames, f"{other} saw {name}'s frames wrong"
        # nothing else is waiting anywhere: in particular no member got its own frames back
        for name, m in members.items():
            if name == "peer":
                assert peer.recv(0.3) is None
            else:
                assert m.recv(0.3) is None, f"{name} got an extra frame (an echo?)"
        tx, rx, dropped, errs = peer.counters()
        assert (tx, rx, dropped, errs) == (27, 81, 0, 0)
        st = hub.bus()
        assert st["frames"] == 4 * 27 and st["dropped_slow"] == 0
    finally:
        for m in (a, b, c):
            m.shutdown()
        peer.close()


def test_ids_and_dlc_limits_both_ways(hub_factory):
    hub = hub_factory()
    py = pycan(hub)
    peer = Peer(f"socketcand:127.0.0.1:{hub.port}/t")
    try:
        hub.wait_members(2)
        cases = [(False, 0x000, b""), (False, 0x7FF, bytes(range(8))), (False, 0x080, b""),
                 (True, 0x00000000, b"\x01"), (True, 0x1FFFFFFF, b"\xff" * 8),
                 (True, 0x00000123, b"")] + [(dlc % 2 == 1, 0x100 + dlc, bytes([0xA0 + dlc] * dlc))
                                             for dlc in range(9)]
        for ext, fid, data in cases:
            py.send(can.Message(arbitration_id=fid, is_extended_id=ext, data=data))
            assert peer.recv(5.0) == (ext, fid, data)
            peer.send(ext, fid, data)
            m = py.recv(5.0)
            assert m is not None and as_tuple(m) == (ext, fid, data) and m.dlc == len(data)
        # gd_can_send refuses what CAN cannot carry, and counts it
        assert peer.cmd("send 800 0 -") == f"sent {-errno.EINVAL}"
        assert peer.cmd("send 20000000 1 -") == f"sent {-errno.EINVAL}"
        assert peer.cmd("send 1 0 000102030405060708") == f"sent {-errno.EINVAL}"
        assert peer.counters()[3] == 3
        assert py.recv(0.3) is None
    finally:
        py.shutdown()
        peer.close()


def test_bus_load_against_hand_counted_bits(hub_factory):
    # 10 kbit/s, 100 ms windows: a window holds 1000 bits
    hub = hub_factory("--bitrate", "10000", "--window-ms", "100")
    a, b = pycan(hub), pycan(hub)
    try:
        hub.wait_members(2)
        frames = [(False, 0x10, b""), (False, 0x11, bytes(8)), (True, 0x12, bytes(8)),
                  (True, 0x13, b"\x01\x02\x03"), (False, 0x14, b"\x55")] * 4
        for ext, fid, data in frames:
            a.send(can.Message(arbitration_id=fid, is_extended_id=ext, data=data))
        for _ in frames:
            assert b.recv(5.0) is not None
        nominal = sum(bits(e, len(d), False) for e, _, d in frames)
        worst = sum(bits(e, len(d), True) for e, _, d in frames)
        assert (nominal, worst) == (4 * (47 + 111 + 131 + 91 + 55), 4 * (55 + 135 + 160 + 110 + 65))
        st = hub.usr1()
        bus = st["buses"][0]
        assert st["bitrate"] == 10000
        assert (bus["frames"], bus["bits_nominal"], bus["bits_worst"]) == (20, nominal, worst)
        assert bus["load_avg_worst"] == pytest.approx(worst / (10000 * st["uptime_s"]), rel=1e-3)
        # 2100 worst-case bits sent in well under 100 ms do not fit a 1000-bit window: however
        # the burst falls across windows, one of them holds at least half of it
        assert bus["load_peak_window_worst"] >= worst / 2 / 1000
        assert bus["overload_windows"] >= 1
        final = hub.stop()
        assert final["buses"][0]["bits_worst"] == worst
    finally:
        a.shutdown()
        b.shutdown()

    # the same burst at the default 1 Mbit/s, 10 ms windows (10000 bits): it fits
    hub = hub_factory()
    a, b = pycan(hub), pycan(hub)
    try:
        hub.wait_members(2)
        for ext, fid, data in frames:
            a.send(can.Message(arbitration_id=fid, is_extended_id=ext, data=data))
        for _ in frames:
            assert b.recv(5.0) is not None
        bus = hub.bus()
        assert bus["bits_worst"] == worst
        assert bus["load_peak_window_worst"] <= worst / 10000 + 1e-9
        assert bus["overload_windows"] == 0
    finally:
        a.shutdown()
        b.shutdown()


def raw_member(hub: Hub, bus="t", rcvbuf: int | None = None) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    if rcvbuf:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    s.connect(("127.0.0.1", hub.port))
    s.settimeout(5)
    assert s.recv(64) == b"< hi >"
    s.sendall(f"< open {bus} >".encode())
    assert s.recv(64) == b"< ok >"
    s.sendall(b"< rawmode >")
    assert s.recv(64) == b"< ok >"
    return s


def test_malformed_lines_and_garbage_counted_and_dropped(hub_factory):
    hub = hub_factory()
    rx = pycan(hub)
    bad = raw_member(hub)
    early = socket.create_connection(("127.0.0.1", hub.port), timeout=5)
    try:
        hub.wait_members(2)
        assert early.recv(64) == b"< hi >"
        early.sendall(b"< send 123 1 01 >")            # before open and rawmode: refused
        malformed = [b"< send 800 0 >", b"< send 123 9 1 2 3 4 5 6 7 8 9 >", b"< send 123 2 1 >",
                     b"< send 12 1 zz >", b"< bogus >", b"<send 123 0>", b"< send 1234 0 >"]
        for line in malformed:
            bad.sendall(line)
        bad.sendall(b"\x00\xffgarbage\n")              # one run of garbage
        bad.sendall(b"<" + b"a" * 500 + b">")          # oversize
        bad.sendall(b"< send 123 1 \x80 >")            # a byte outside 0x20..0x7E
        bad.sendall(b"< send 321 2 aa bb >")           # and then a good frame
        m = rx.recv(5.0)
        assert m is not None and as_tuple(m) == (False, 0x321, b"\xaa\xbb")
        assert rx.recv(0.3) is None                     # nothing of the refused ones came through
        time.sleep(0.1)
        st = hub.status()
        ref = st["refused"]
        assert ref["malformed"] == len(malformed)
        assert ref["garbage"] == 1 and ref["oversize"] == 1 and ref["broken"] == 1
        assert ref["out_of_state"] == 1
        assert st["buses"][0]["frames"] == 1
        # the hub is alive and takes new members
        late = pycan(hub)
        hub.wait_members(3)
        late.send(can.Message(arbitration_id=0x42, is_extended_id=False, data=b"\x01"))
        m = rx.recv(5.0)
        assert m is not None and as_tuple(m) == (False, 0x42, b"\x01")
        late.shutdown()
        # an unknown bus is refused with socketcand's error, which python-can reports
        with pytest.raises(can.CanError, match="error"):
            pycan(hub, channel="nope")
        assert hub.status()["refused"]["unknown_bus"] == 1
        assert hub.p.poll() is None
    finally:
        rx.shutdown()
        bad.close()
        early.close()


def test_stalled_member_does_not_block_the_others(hub_factory):
    hub = hub_factory()  # a 64 KiB output buffer and 64 KiB SO_SNDBUF per member
    stalled = raw_member(hub, rcvbuf=4096)   # handshakes, then never reads again
    fast = raw_member(hub)
    sender = raw_member(hub)
    n = 40000
    got: list[int] = []
    done = threading.Event()

    def reader():
        buf = b""
        fast.settimeout(20)
        try:
            while len(got) < n + 1:
                chunk = fast.recv(1 << 16)
                if not chunk:
                    break
                buf += chunk
                *lines, buf = buf.split(b">")
                for ln in lines:
                    parts = ln.split()
                    if len(parts) == 5 and parts[1] == b"frame":   # < frame ID TS HEX
                        got.append(int(parts[4], 16))
        except OSError:
            pass  # timed out: the assertion below reports how far it got
        finally:
            done.set()

    try:
        hub.wait_members(3)
        t = threading.Thread(target=reader, daemon=True)
        t.start()
        # 1.5 MB of frames in 40 bursts of 1000 (a bus has a rate; the hub does not pace):
        # far more than the stalled member's 64 KiB buffer and its socket buffers hold
        for k0 in range(0, n, 1000):
            sender.sendall(b"".join(b"< send 123 2 %x %x >" % (k >> 8, k & 0xFF)
                                    for k in range(k0, k0 + 1000)))
            time.sleep(0.01)
        # a marker after the flood reaches the reading member promptly
        t0 = time.monotonic()
        sender.sendall(b"< send 7FF 2 ff ff >")
        assert done.wait(30)
        assert len(got) == n + 1, f"the reading member got {len(got)} of {n + 1} frames: {hub.bus()}"
        assert time.monotonic() - t0 < 20
        assert got == list(range(n)) + [0xFFFF], "the reading member lost or reordered frames"
        st = hub.bus()
        assert st["frames"] == n + 1
        assert st["dropped_slow"] > 0, "the stalled member's frames were not dropped"
        assert hub.p.poll() is None
    finally:
        for s in (stalled, fast, sender):
            s.close()


def _af_can_errno():
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
        return 0
    except OSError as e:
        return e.errno


def test_socketcan_refused_clearly_without_af_can():
    e = _af_can_errno()
    if e == 0:
        pytest.skip("this kernel has AF_CAN: the refusal is not what happens here")
    r = subprocess.run([str(PEER), "socketcan:vcan0"], capture_output=True, text=True, timeout=10)
    assert r.returncode == 3
    assert f"errno {e}" in r.stderr
    if e == errno.EAFNOSUPPORT:
        assert "userspace bus" in r.stderr and "./grind canbus" in r.stderr


def test_socketcan_vcan0():
    e = _af_can_errno()
    if e:
        pytest.skip(f"no SocketCAN here: socket(AF_CAN, SOCK_RAW, CAN_RAW) fails with errno {e} "
                    f"({errno.errorcode.get(e, '?')}); the socketcan backend needs a kernel with "
                    "can/vcan (ip link add vcan0 type vcan); the userspace bus is tested instead")
    if not Path("/sys/class/net/vcan0").exists():
        pytest.skip("AF_CAN works but there is no vcan0 (ip link add dev vcan0 type vcan; ip link set up vcan0)")
    py = can.Bus(interface="socketcan", channel="vcan0")
    peer = Peer("socketcan:vcan0")
    try:
        for ext, fid, data in frames_of(3, 18):
            py.send(can.Message(arbitration_id=fid, is_extended_id=ext, data=data))
            assert peer.recv(2.0) == (ext, fid, data)
            peer.send(ext, fid, data)
            m = py.recv(2.0)
            assert m is not None and as_tuple(m) == (ext, fid, data)
        assert peer.recv(0.2) is None   # its own frames are not received back
    finally:
        py.shutdown()
        peer.close()


def test_c_backend_bad_urls():
    for url, words in [("bogus:x", "unknown CAN URL"), ("socketcand:127.0.0.1/x", "HOST:PORT/BUS"),
                       ("socketcand:127.0.0.1:1/t", "connect"),
                       ("socketcand:127.0.0.1:29536/bad name", "bus name")]:
        r = subprocess.run([str(PEER), url], capture_output=True, text=True, timeout=20)
        assert r.returncode == 3 and words in r.stderr, (url, r.stderr)


def test_grind_canbus_command_prints_the_address_and_carries_frames():
    p = subprocess.Popen(["bash", str(ROOT / "grind"), "canbus", "cmdbus", "--port", "0",
                          "--bitrate", "500000"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, cwd=ROOT)
    try:
        line = p.stdout.readline()
        m = re.search(r"socketcand:127\.0\.0\.1:(\d+)/cmdbus .*port=(\d+), channel='cmdbus'.*500000 bit/s",
                      line)
        assert m and m.group(1) == m.group(2), line
        port = int(m.group(1))
        a = can.Bus(interface="socketcand", host="127.0.0.1", port=port, channel="cmdbus")
        peer = Peer(f"socketcand:127.0.0.1:{port}/cmdbus")
        time.sleep(0.1)
        a.send(can.Message(arbitration_id=0x7E0, is_extended_id=False, data=b"\x02\x01\x0c"))
        assert peer.recv(5.0) == (False, 0x7E0, b"\x02\x01\x0c")
        a.shutdown()
        peer.close()
    finally:
        p.send_signal(signal.SIGINT)
        out, _ = p.communicate(timeout=10)
    final = json.loads(out.strip().splitlines()[-1])
    assert final["bitrate"] == 500000 and final["buses"][0]["frames"] == 1
