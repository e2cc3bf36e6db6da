"""The CANopen master of the CNC emulator: the stock ``canopen`` package (2.4) over
python-can, driving the four CiA 402 drives of daemons/canopen/drives.h (X traverse id 1,
Y table 2, Z infeed 3 in cyclic synchronous position, the spindle 4 in cyclic synchronous
velocity; docs/canopen.md).

What canopen does here: the nodes (BaseNode402 on the drives' EDS), every SDO, the PDO
configuration (PdoMap.save, the CiA 301 procedure), NMT, the 402 power state machine
(``node.state = ...``) and the EMCY consumer.  What the emulator adds, because canopen
has no such thing (docs/cnc.md, "What the stock master expects"):

- a heartbeat producer (0x700 + master id, state 0x05) in a thread of its own: canopen's
  master produces none, and the drives' consumer 0x1016 watches for it;
- one cycle thread that sends, each period, every axis's setpoint RPDO and then SYNC
  (canopen's SYNC producer and its PDO timers are separate threads: their frames would
  drift against each other).  The cyclic frames are packed here with the mapping this
  master wrote (RPDO3 0x607A, RPDO4 0x60FF: one struct.pack each), not through PdoMap;
- the two clocks: ``wall`` sends cycle n at t0 + n T by the monotonic clock (a real CNC);
  ``drives`` sends cycle n + 1 once every node's TPDO1 and TPDO2 answering SYNC n has
  arrived (lockstep with a simulator that may be much slower, or faster, than real time),
  and stops naming the silent node after the time-out.  Idle cycles (while enabling and
  disabling) are paced at T in both;
- timing: the monotonic time each SYNC was sent and each TPDO came back.  Every node in
  Operational answers every SYNC with one TPDO1 and one TPDO2, and the bus keeps order,
  so the m-th TPDO of a stream answers the m-th SYNC since NMT start (checked: none may
  arrive before its SYNC was sent);
- supervision: EMCYs (code, register, node), the statusword's Fault state and following
  error bit 13, drive heartbeats (wall clock); any fault stops the programme by quick stop.
"""

from __future__ import annotations

import logging
import queue
import struct
import sys
import threading
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Callable

import numpy as np

from .errors import CncError

ROOT = Path(__file__).resolve().parents[3]
EDS = ROOT / "daemons" / "canopen" / "grind-drive.eds"

AXES = ("x", "y", "z", "spindle")
AXIS_NAMES = ("X traverse", "Y table", "Z infeed", "spindle")
DEFAULT_IDS = (1, 2, 3, 4)
SPINDLE = 3
DEVICE_TYPE = 0x00020192          # 0x1000: CiA 402, servo drive
MODE_CSP, MODE_CSV = 8, 9
MODE_BITS = {MODE_CSP: 0x80, MODE_CSV: 0x100}   # 0x6502
QUICK_STOP_ABORT = 3              # 0x6007: abort connection -> quick stop

SW_FAULT = ((0x4F, 0x08), (0x4F, 0x0F))   # Fault, Fault reaction active
SW_FOLLOWING = 1 << 13

EMCY_TEXT = {
    0x0000: "error reset",
    0x8611: "following error",
    0x8130: "heartbeat of the master lost",
    0x8100: "SYNC lost",
    0x8240: "SYNC with a wrong length",
    0x8210: "RPDO too short",
    0x8220: "RPDO too long",
}


# The cyclic PDO layouts (docs/cnc.md, "Bus load"): standard = the drives' defaults
# (TPDO1 statusword + mode display, TPDO2 position + velocity actual: 13 frames, 1091 bits
# a cycle); compact = TPDO1 statusword + position actual (spindle: velocity actual), TPDO2
# off (9 frames, 743 bits): what fits a 1 ms cycle on a 1 Mbit/s bus.
PDO_LAYOUTS = ("standard", "compact")


def bus_kwargs(url: str) -> dict:
    """python-can arguments for a bus URL as the daemons' CAN layer spells it (docs/can.md):
    socketcand:HOST:PORT/BUS (grind-canbus or a real socketcand) or socketcan:IFNAME."""
    if url.startswith("socketcand:"):
        rest = url[len("socketcand:"):]
        hostport, slash, bus = rest.partition("/")
        host, colon, port = hostport.rpartition(":")
        if not (slash and colon and host and bus and port.isdigit()):
            raise CncError(f"--bus {url}: expected socketcand:HOST:PORT/BUS "
                           f"(e.g. socketcand:127.0.0.1:29536/grind)")
        return {"interface": "socketcand", "host": host, "port": int(port), "channel": bus,
                "tcp_tune": True}
    if url.startswith("socketcan:"):
        ifname = url[len("socketcan:"):]
        if not ifname:
            raise CncError(f"--bus {url}: expected socketcan:IFNAME (e.g. socketcan:vcan0)")
        return {"interface": "socketcan", "channel": ifname}
    raise CncError(f"--bus {url}: unknown bus; use socketcand:HOST:PORT/BUS (./grind canbus "
                   f"NAME prints it) or socketcan:IFNAME")


def period_record(period_s: float) -> tuple[int, int]:
    """0x60C2 (value U8, index I8: period = value x 10^index s) for a period in seconds,
    the coarsest exact exponent; ValueError if none of -6..-3 holds it in a U8."""
    us = round(period_s * 1e6)
    if us <= 0 or abs(us - period_s * 1e6) > 1e-6:
        raise ValueError(f"{period_s * 1e3:g} ms is not a whole number of microseconds")
    for exp in (-3, -4, -5, -6):
        unit = 10 ** (exp + 6)          # us per count
        if us % unit == 0 and us // unit <= 255:
            return us // unit, exp
    raise ValueError(f"{period_s * 1e3:g} ms cannot be written to 0x60C2 (U8 x 10^-3..-6 s)")


@dataclass
class Event:
    """Something the operator must see as it happens (printed by the main thread)."""
    t: float                    # monotonic
    kind: str                   # "emcy", "following", "fault", "info"
    node: int                   # axis index 0..3 (-1: none)
    text: str
    data: dict = field(default_factory=dict)


class Master:
    """The master of one bus: construct, then connect(), boot(), configure(), start(),
    enable(); run a plan with run_cycles(); finish() (or stop_quick() on a fault); close().
    run.py strings these together; tests call them one by one."""

    def __init__(self, url: str, period_s: float, clock: str, limits, *,
                 ids=DEFAULT_IDS, eds: str | Path = EDS, timeout_s: float | None = None,
                 pdos: str = "standard"):
        if clock not in ("wall", "drives"):
            raise CncError(f"--clock {clock}: 'wall' or 'drives'")
        if pdos not in PDO_LAYOUTS:
            raise CncError(f"--pdos {pdos}: one of {', '.join(PDO_LAYOUTS)}")
        self.pdos = pdos
        # the TPDOs every node sends at each SYNC (standard: 1 and 2; compact: 1)
        self.tpdos = (1, 2) if pdos == "standard" else (1,)
        if len(ids) != 4 or len(set(ids)) != 4 or not all(1 <= i <= 127 for i in ids):
            raise CncError(f"node ids {ids}: four distinct ids 1..127 (X, Y, Z, spindle)")
        if limits.drives.master_id in ids:
            raise CncError(f"master_id {limits.drives.master_id} is a drive's id {tuple(ids)}")
        self.url, self.T, self.clock, self.L = url, float(period_s), clock, limits
        try:
            self.rec_60c2 = period_record(self.T)
        except ValueError as e:
            raise CncError(f"--period-ms {self.T * 1e3:g}: {e}") from None
        self.ids = tuple(int(i) for i in ids)
        self.eds = str(eds)
        self.timeout_s = timeout_s if timeout_s is not None else (5.0 if clock == "drives" else 0.5)
        self.network = None
        self.nodes = []
        self.events: "queue.Queue[Event]" = queue.Queue()
        self.emcys: list[dict] = []
        self.fault_cause: str | None = None
        self.fault_event = threading.Event()
        self.armed = False                      # drives enabled: faults count
        self.configured: dict = {}
        # streams: node i's TPDOs, i * len(tpdos) + j for its j-th
        self.arrivals: list[list[float]] = [[] for _ in range(4 * len(self.tpdos))]
        self.sw: list[list[int]] = [[] for _ in range(4)]
        self.fb: list[list[int]] = [[] for _ in range(4)]     # position (spindle: velocity)
        self.bad_tpdo = 0
        self.hb_last = [0.0] * 4
        self.hb_state = [-1] * 4
        self._wait_target = 0
        self._wait_ev = threading.Event()
        self._follow = [False] * 4
        self._faulted = [False] * 4
        self._hb_stop = threading.Event()
        self._hb_thread: threading.Thread | None = None
        self.cycler: _Cycler | None = None
        self.start_inc: tuple[int, int, int, int] | None = None

    # -- connection ---------------------------------------------------------------------
    def connect(self) -> None:
        import can
        import canopen
        # python-can's socketcand client warns whenever TCP splits a line ("Got incomplete
        # message => waiting for more data"): normal on a stream, not a problem
        logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.ERROR)
        logging.getLogger("can.interfaces.socketcand").setLevel(logging.ERROR)
        kw = bus_kwargs(self.url)
        if kw["interface"] == "socketcand":
            # python-can retries a refused connection for 10 s, warning each time: ask once
            import socket
            try:
                socket.create_connection((kw["host"], kw["port"]), timeout=2.0).close()
            except OSError as e:
                raise CncError(f"--bus {self.url}: cannot connect to {kw['host']}:{kw['port']}: "
                               f"{e.strerror or e} (is the bus running? ./grind canbus NAME)") \
                    from None
        self.network = canopen.Network()
        try:
            self.network.connect(**kw)
        except (OSError, can.CanError, TimeoutError) as e:
            self.network = None
            raise CncError(f"--bus {self.url}: cannot open: {e}") from None
        for i, nid in enumerate(self.ids):
            node = canopen.BaseNode402(nid, self.eds)
            self.network.add_node(node)
            node.emcy.add_callback(partial(self._on_emcy, i))
            self.network.subscribe(0x180 + nid, partial(self._on_tpdo1, i))
            if 2 in self.tpdos:
                self.network.subscribe(0x280 + nid, partial(self._on_tpdo2, i))
            self.network.subscribe(0x700 + nid, partial(self._on_heartbeat, i))
            self.nodes.append(node)
        self._hb_thread = threading.Thread(target=self._heartbeat, name="cnc-heartbeat",
                                           daemon=True)
        self._hb_thread.start()

    def close(self) -> None:
        if self.cycler is not None:
            self.cycler.stop()
        self._hb_stop.set()
        if self._hb_thread is not None:
            self._hb_thread.join(1.0)
        if self.network is not None:
            try:
                self.network.disconnect()
            except Exception:        # a broken bus at exit: nothing more to do
                pass
            self.network = None

    def name(self, i: int) -> str:
        return f"node {self.ids[i]} ({AXIS_NAMES[i]})"

    # -- callbacks (python-can's notifier thread: record and return) ---------------------
    def _heartbeat(self) -> None:
        """The master's heartbeat: 0x700 + id, [0x05] (Operational), every period."""
        cob = 0x700 + self.L.drives.master_id
        period = self.L.drives.master_heartbeat_ms / 1000.0
        nxt = time.monotonic()
        while not self._hb_stop.is_set():
            try:
                self.network.send_message(cob, b"\x05")
            except Exception:       # the bus went away: close() follows
                return
            nxt += period
            self._hb_stop.wait(max(0.0, nxt - time.monotonic()))

    def _on_tpdo1(self, i: int, can_id: int, data: bytearray, ts: float) -> None:
        """TPDO1: statusword and mode display (standard), or statusword and the actual
        value, position (spindle: velocity), compact."""
        t = time.monotonic()
        compact = len(self.tpdos) == 1
        if len(data) != (6 if compact else 3):
            self.bad_tpdo += 1
            return
        sw = data[0] | data[1] << 8
        if compact:
            self.fb[i].append(struct.unpack_from("<i", data, 2)[0])
        self.arrivals[len(self.tpdos) * i].append(t)
        self.sw[i].append(sw)
        if self.armed:
            fault = any(sw & m == v for m, v in SW_FAULT)
            if fault and not self._faulted[i]:
                self._faulted[i] = True
                self.fault(f"{self.name(i)} in Fault (statusword 0x{sw:04X})", i)
            follow = bool(sw & SW_FOLLOWING)
            if follow and not self._follow[i]:
                self.events.put(Event(t, "following", i,
                                      f"{self.name(i)}: following error (statusword bit 13, "
                                      f"0x{sw:04X}) at SYNC {len(self.sw[i]) - 1}"))
            self._follow[i] = follow
        self._check_wait()

    def _on_tpdo2(self, i: int, can_id: int, data: bytearray, ts: float) -> None:
        t = time.monotonic()
        if len(data) != 8:
            self.bad_tpdo += 1
            return
        pos, vel = struct.unpack_from("<ii", data)
        self.arrivals[2 * i + 1].append(t)
        self.fb[i].append(vel if i == SPINDLE else pos)
        self._check_wait()

    def _check_wait(self) -> None:
        tgt = self._wait_target
        if tgt and min(len(a) for a in self.arrivals) >= tgt:
            self._wait_ev.set()

    def _on_heartbeat(self, i: int, can_id: int, data: bytearray, ts: float) -> None:
        self.hb_last[i] = time.monotonic()
        if data:
            self.hb_state[i] = data[0] & 0x7F

    def _on_emcy(self, i: int, entry) -> None:
        t = time.monotonic()
        text = EMCY_TEXT.get(entry.code) or entry.get_desc() or "?"
        rec = {"node": self.ids[i], "axis": AXES[i], "code": f"0x{entry.code:04X}",
               "register": f"0x{entry.register:02X}", "data": bytes(entry.data).hex(),
               "text": text, "sync": len(self.sw[i]) - 1,
               "t_mono": t}
        self.emcys.append(rec)
        self.events.put(Event(t, "emcy", i, f"EMCY {self.name(i)}: code {rec['code']} "
                              f"({text}), error register {rec['register']}, data {rec['data']}",
                              rec))
        if entry.code != 0:
            self.fault(f"EMCY {rec['code']} ({text}) from {self.name(i)}", i, announce=False)

    def fault(self, cause: str, node: int = -1, announce: bool = True) -> None:
        """Records a fault (the first cause is kept) and wakes the main thread; announce:
        print it (an EMCY is printed as itself)."""
        if self.fault_cause is None:
            self.fault_cause = cause
        if announce:
            self.events.put(Event(time.monotonic(), "fault", node, cause))
        self.fault_event.set()

    # -- boot and configuration ---------------------------------------------------------
    def _sdo(self, i: int, what: str, fn: Callable):
        import canopen
        try:
            return fn()
        except canopen.SdoAbortedError as e:
            raise CncError(f"{self.name(i)}: {what}: SDO abort 0x{e.code:08X}") from None
        except canopen.SdoCommunicationError as e:
            raise CncError(f"{self.name(i)}: {what}: no SDO answer ({e}); is the drive host "
                           f"on {self.url} with node id {self.ids[i]}?") from None

    def boot(self) -> dict:
        """Every node to Pre-operational; checks what it is (0x1000 device type, 0x6502
        supported modes, 0x2000 axis role); reads the start (0x6064, the spindle's 0x606C).
        Returns what was read."""
        seen = {}
        for i, node in enumerate(self.nodes):
            node.nmt.state = "PRE-OPERATIONAL"
        for i, node in enumerate(self.nodes):
            dev = self._sdo(i, "read 0x1000", lambda: node.sdo[0x1000].raw)
            modes = self._sdo(i, "read 0x6502", lambda: node.sdo[0x6502].raw)
            role = self._sdo(i, "read 0x2000", lambda: node.sdo[0x2000].raw)
            want = MODE_CSV if i == SPINDLE else MODE_CSP
            if dev != DEVICE_TYPE:
                raise CncError(f"{self.name(i)}: device type 0x1000 = 0x{dev:08X}, not a CiA 402 "
                               f"servo drive (0x{DEVICE_TYPE:08X})")
            if not modes & MODE_BITS[want]:
                raise CncError(f"{self.name(i)}: 0x6502 = 0x{modes:X} lacks mode {want}")
            if role != i:
                raise CncError(f"{self.name(i)}: axis role 0x2000 = {role}, expected {i} "
                               f"({AXIS_NAMES[i]}): wrong node ids?")
            seen[AXES[i]] = {"node": self.ids[i], "device_type": f"0x{dev:08X}",
                             "supported_modes": f"0x{modes:X}", "role": role}
        for i, node in enumerate(self.nodes):
            sw = self._sdo(i, "read 0x6041", lambda: node.sdo[0x6041].raw)
            if any(sw & m == v for m, v in SW_FAULT):
                code = self._sdo(i, "read 0x603F", lambda: node.sdo[0x603F].raw)
                raise CncError(f"{self.name(i)} is in Fault (statusword 0x{sw:04X}, error code "
                               f"0x603F = 0x{code:04X}): reset it first (a fault reset: "
                               f"grindtools.cnc.fault_reset)")
            seen[AXES[i]]["statusword"] = f"0x{sw:04X}"
        pos = []
        for i, node in enumerate(self.nodes):
            idx = 0x606C if i == SPINDLE else 0x6064
            pos.append(int(self._sdo(i, f"read 0x{idx:04X}", lambda: node.sdo[idx].raw)))
        self.start_inc = tuple(pos)
        return seen

    def configure(self) -> dict:
        """Writes everything the cycle relies on (docs/cnc.md, "Boot"), then reads the PDO
        configuration back (BaseNode402.setup_402_state_machine) and checks it."""
        d = self.L.drives
        val, exp = self.rec_60c2
        for i, node in enumerate(self.nodes):
            linear = i != SPINDLE
            writes: list[tuple[int, int, int]] = [
                (0x60C2, 1, val), (0x60C2, 2, exp),
                (0x1017, 0, d.heartbeat_ms),
                (0x1016, 1, (d.master_id << 16) | d.master_heartbeat_timeout_ms),
                (0x6007, 0, QUICK_STOP_ABORT),
                (0x6060, 0, MODE_CSP if linear else MODE_CSV),
                (0x1006, 0, round(self.T * 1e6) if d.sync_watchdog else 0),
            ]
            if linear:
                ax = self.L.axes[i]
                writes += [(0x6065, 0, int(round(d.following_error_window_mm * 10_000))),
                           (0x6066, 0, d.following_error_timeout_ms),
                           (0x607D, 1, int(round(ax.min_mm * 10_000))),
                           (0x607D, 2, int(round(ax.max_mm * 10_000)))]
            done = {}
            for idx, sub, v in writes:
                def w(idx=idx, sub=sub, v=v):
                    obj = node.sdo[idx][sub] if sub else node.sdo[idx]
                    obj.raw = v
                self._sdo(i, f"write 0x{idx:04X}:{sub} = {v}", w)
                done[f"0x{idx:04X}:{sub}"] = v
            self._sdo(i, "PDO mapping", partial(self._map_pdos, i, node))
            p402 = logging.getLogger("canopen.profiles.p402")
            level = p402.level
            if self.pdos == "compact":      # 0x6061 not in a TPDO: read by SDO, on purpose
                p402.setLevel(logging.ERROR)
            try:
                self._sdo(i, "read the PDOs back",
                          lambda: node.setup_402_state_machine(read_pdos=True))
            finally:
                p402.setLevel(level)
            self._check_pdos(i, node)
            self.configured[AXES[i]] = done
        return self.configured

    def _want_pdos(self, i: int) -> dict:
        """(kind, n) -> (enabled, transmission type, [(index, sub, bits)])."""
        lin = i != SPINDLE
        want = {
            ("rpdo", 1): (True, 255, [(0x6040, 0, 16)]),
            ("rpdo", 2): (True, 255, [(0x6060, 0, 8)]),
            ("rpdo", 3): (lin, 1, [(0x607A, 0, 32)] if lin else []),
            ("rpdo", 4): (not lin, 1, [] if lin else [(0x60FF, 0, 32)]),
            ("tpdo", 1): (True, 1, [(0x6041, 0, 16), (0x6061, 0, 8)]),
            ("tpdo", 2): (True, 1, [(0x6064, 0, 32), (0x606C, 0, 32)]),
            ("tpdo", 3): (False, 254, []),
            ("tpdo", 4): (False, 254, []),
        }
        if self.pdos == "compact":
            want[("tpdo", 1)] = (True, 1, [(0x6041, 0, 16), (0x6064 if lin else 0x606C, 0, 32)])
            want[("tpdo", 2)] = (False, 254, [])
        return want

    def _map_pdos(self, i: int, node) -> None:
        nid = self.ids[i]
        base = {"rpdo": (0x200, 0x300, 0x400, 0x500), "tpdo": (0x180, 0x280, 0x380, 0x480)}
        for (kind, n), (enabled, ttype, entries) in self._want_pdos(i).items():
            m = (node.rpdo if kind == "rpdo" else node.tpdo)[n]
            m.clear()
            for idx, sub, bits in entries:
                m.add_variable(idx, sub, bits)
            m.cob_id = base[kind][n - 1] + nid
            m.trans_type = ttype
            m.enabled = enabled
            m.rtr_allowed = kind == "rpdo"      # TPDOs: bit 30 (no RTR: socketcand has none)
            m.inhibit_time = m.event_timer = m.sync_start_value = None
            m.save()

    def _check_pdos(self, i: int, node) -> None:
        for (kind, n), (enabled, ttype, entries) in self._want_pdos(i).items():
            m = (node.rpdo if kind == "rpdo" else node.tpdo)[n]
            got = [(v.index, v.subindex, v.length) for v in m.map]
            if m.enabled != enabled or (enabled and (m.trans_type != ttype or got != entries)):
                raise CncError(f"{self.name(i)}: {kind.upper()}{n} reads back as enabled="
                               f"{m.enabled} type {m.trans_type} {got}, written enabled="
                               f"{enabled} type {ttype} {entries}")

    # -- NMT start, the cycle, enable -----------------------------------------------------
    def start(self) -> None:
        """NMT start of every node, then the cycle thread (SYNC only until enabled); waits
        for the first TPDOs of every node."""
        for node in self.nodes:
            node.nmt.state = "OPERATIONAL"
        self.cycler = _Cycler(self)
        self.cycler.start()
        end = time.monotonic() + max(1.0, self.timeout_s)
        while min(len(a) for a in self.arrivals) < 1:
            if self.cycler.error:
                raise CncError(self.cycler.error)
            if time.monotonic() > end:
                raise CncError(f"no TPDO after NMT start from {self.silent(1)}")
            time.sleep(0.005)

    def silent(self, count: int) -> str:
        """The nodes (and PDOs) with fewer than count TPDOs."""
        out = []
        for s, a in enumerate(self.arrivals):
            if len(a) < count:
                per = len(self.tpdos)
                out.append(f"{self.name(s // per)} TPDO{self.tpdos[s % per]}")
        return ", ".join(out) or "none"

    def enable(self) -> None:
        """Each drive through the 402 state machine to Operation enabled (BaseNode402),
        then the cycle sends the start position as setpoint."""
        for i, node in enumerate(self.nodes):
            want = MODE_CSV if i == SPINDLE else MODE_CSP
            mode = node.tpdo_values.get(0x6061) if self.pdos == "standard" else \
                self._sdo(i, "read 0x6061", lambda: node.sdo[0x6061].raw)
            if mode != want:
                raise CncError(f"{self.name(i)}: mode display 0x6061 = {mode}, written {want}")
            try:
                node.state = "OPERATION ENABLED"
            except RuntimeError as e:
                sw = self.sw[i][-1] if self.sw[i] else None
                raise CncError(f"{self.name(i)}: not enabled ({e}); statusword "
                               f"{'none' if sw is None else f'0x{sw:04X}'}") from None
        self.cycler.hold = self.start_inc
        self.armed = True

    def quick_stop(self) -> None:
        """Quick stop (controlword 0x02) to every drive that is enabled; the setpoints
        freeze.  Waits (up to 2 s) until none is still ramping, then disables voltage on
        those not in Fault (they stay there until a fault reset)."""
        if self.cycler is not None:
            self.cycler.freeze = True
        for i, node in enumerate(self.nodes):
            if node.state == "OPERATION ENABLED":
                node.controlword = 0x0002
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            if all(n.state not in ("OPERATION ENABLED", "QUICK STOP ACTIVE",
                                   "FAULT REACTION ACTIVE") for n in self.nodes):
                break
            time.sleep(0.01)
        for node in self.nodes:
            if node.state not in ("FAULT", "FAULT REACTION ACTIVE"):
                node.controlword = 0x0000
        self.armed = False

    def disable(self) -> None:
        """Every drive to Switch on disabled (disable voltage, BaseNode402)."""
        self.armed = False
        for i, node in enumerate(self.nodes):
            try:
                node.state = "SWITCH ON DISABLED"
            except RuntimeError as e:
                raise CncError(f"{self.name(i)}: not disabled ({e})") from None

    def states(self) -> dict:
        """Every node's 402 state from its last TPDO1 statusword (None: none came)."""
        from canopen.profiles.p402 import State402
        out = {}
        for i in range(len(self.nodes)):
            sw = self.sw[i][-1] if self.sw[i] else None
            out[AXES[i]] = None if sw is None else next(
                (name for name, (mask, v) in State402.SW_MASK.items() if sw & mask == v),
                f"0x{sw:04X}")
        return out

    def velocities(self) -> dict:
        """Every node's velocity actual (0x606C, SDO), inc/s."""
        return {AXES[i]: int(self._sdo(i, "read 0x606C", lambda: n.sdo[0x606C].raw))
                for i, n in enumerate(self.nodes)}

    def release(self) -> None:
        """The drives stop watching this master (0x1016 sub 1 = 0, 0x1006 = 0) before its
        heartbeat and SYNC end, so that a programme's end is not taken for a lost master;
        NMT stays Operational."""
        for i, node in enumerate(self.nodes):
            self._sdo(i, "write 0x1016:1 = 0", lambda: setattr(node.sdo[0x1016][1], "raw", 0))
            if self.L.drives.sync_watchdog:
                self._sdo(i, "write 0x1006 = 0", lambda: setattr(node.sdo[0x1006], "raw", 0))

    # -- what came back ------------------------------------------------------------------
    def timing(self, n0: int, n1: int) -> dict:
        """p50/p99/max of the SYNC intervals and jitter (|interval - T|) and of the TPDO
        latencies (SYNC sent -> TPDO received, every node's TPDO1 and TPDO2; and the
        cycle's last one) over SYNCs n0..n1-1, in ms."""
        c = self.cycler
        sync = np.array(c.sync_t[n0:n1])
        out: dict = {"syncs": int(len(sync))}

        def stats(x: np.ndarray) -> dict | None:
            if len(x) == 0:
                return None
            return {"p50": float(np.percentile(x, 50)) * 1e3,
                    "p99": float(np.percentile(x, 99)) * 1e3, "max": float(np.max(x)) * 1e3}
        iv = np.diff(sync)
        out["sync_interval_ms"] = stats(iv)
        if out["sync_interval_ms"] is not None:
            out["sync_interval_ms"]["min"] = float(np.min(iv)) * 1e3
        out["sync_jitter_ms"] = stats(np.abs(iv - self.T))
        lat, last, missing, early = [], [], 0, 0
        for n in range(n0, min(n1, len(c.sync_t))):
            worst = None
            for a in self.arrivals:
                if len(a) <= n:
                    missing += 1
                    continue
                d = a[n] - c.sync_t[n]
                if d < 0:
                    early += 1
                lat.append(d)
                worst = d if worst is None else max(worst, d)
            if worst is not None:
                last.append(worst)
        out["tpdo_latency_ms"] = stats(np.array(lat))
        out["cycle_latency_ms"] = stats(np.array(last))
        out["tpdo_missing"] = missing
        out["tpdo_before_sync"] = early     # > 0: the SYNC/TPDO pairing is off
        out["tpdo_bad_length"] = self.bad_tpdo
        out["overruns"] = c.overruns
        return out


class _Cycler(threading.Thread):
    """The cycle thread: per cycle the setpoint RPDOs (once enabled), then SYNC."""

    def __init__(self, m: Master):
        super().__init__(name="cnc-cycle", daemon=True)
        self.m = m
        self.sync_t: list[float] = []          # monotonic as each SYNC is sent
        self.hold: tuple[int, int, int, int] | None = None   # setpoint held (None: SYNC only)
        self.plan_inc: np.ndarray | None = None              # [N, 4] to send, k = 0..N-1
        self.plan_n0: int | None = None        # SYNC number of plan cycle 0
        self.k = 0                             # plan cycles sent
        self.freeze = False
        self.plan_done = threading.Event()
        self.error: str | None = None
        self.overruns = 0
        self._halt = threading.Event()

    def load(self, inc: np.ndarray) -> None:
        self.plan_inc = np.ascontiguousarray(inc, dtype=np.int64)
        self.plan_done.clear()

    def stop(self) -> None:
        self._halt.set()
        if self.is_alive() and threading.current_thread() is not self:
            self.join(2.0)

    def _answered(self, count: int) -> bool:
        """Waits (up to the time-out) until every stream has count TPDOs."""
        m = self.m
        end = time.monotonic() + m.timeout_s
        while min(len(a) for a in m.arrivals) < count:
            left = end - time.monotonic()
            if left <= 0 or self._halt.is_set():
                return min(len(a) for a in m.arrivals) >= count
            m._wait_ev.wait(left)
            m._wait_ev.clear()
        return True

    def run(self) -> None:
        m, T = self.m, self.m.T
        send = m.network.send_message
        lin_cob = [0x400 + nid for nid in m.ids[:3]]
        spd_cob = 0x500 + m.ids[SPINDLE]
        pack = struct.Struct("<i").pack
        drives = m.clock == "drives"
        deadline = time.monotonic()
        try:
            while not self._halt.is_set():
                active = self.plan_inc is not None and not self.plan_done.is_set() \
                    and not self.freeze
                paced = not (drives and active)
                if paced:
                    now = time.monotonic()
                    if deadline > now:
                        time.sleep(deadline - now)
                n = len(self.sync_t)
                sp = self.hold
                if active:
                    if self.plan_n0 is None:
                        self.plan_n0 = n
                    k = n - self.plan_n0
                    row = self.plan_inc[k]
                    sp = (int(row[0]), int(row[1]), int(row[2]), int(row[3]))
                    self.hold = sp
                if drives:
                    m._wait_target = n + 1      # before the clear: no stale wake-up
                    m._wait_ev.clear()
                if sp is not None:
                    for j in range(3):
                        send(lin_cob[j], pack(sp[j]))
                    send(spd_cob, pack(sp[3]))
                # the time is taken before the send: the notifier thread may take the GIL
                # and record the answers before this thread runs again
                self.sync_t.append(time.monotonic())
                send(0x80, b"")
                if active:
                    self.k = k + 1
                    if self.k >= len(self.plan_inc):
                        self.plan_done.set()
                if drives and not self._answered(n + 1):
                    self.error = (f"drives clock: no answer to SYNC {n} within "
                                  f"{m.timeout_s:g} s from {m.silent(n + 1)}")
                    m.fault(self.error)
                    return
                if paced:
                    deadline += T
                    now = time.monotonic()
                    if now - deadline > 0.5 * T and active:
                        self.overruns += 1
                    if now - deadline > T:
                        deadline = now
                else:
                    deadline = time.monotonic()
        except Exception as e:       # the bus broke: the main thread reports it
            self.error = f"cycle thread: {type(e).__name__}: {e}"
            m.fault(self.error)


def fault_reset(master: Master | None = None, index: int = 0, *, url: str | None = None,
                node_id: int | None = None, eds: str | Path = EDS,
                timeout_s: float = 1.0) -> int:
    """The master's fault reset of one drive: controlword 0x0000 then 0x0080 (the 0 -> 1
    edge of bit 7, transition 15), written by SDO (so it needs neither SYNC nor NMT
    Operational), then the statusword (SDO 0x6041) polled until the drive is in Switch on
    disabled.  Either on a connected master (index: the axis 0..3) or on its own bus
    connection (url and node_id).  Returns the statusword; CncError if the drive stays in
    Fault."""
    own = None
    if master is None:
        import canopen
        logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.ERROR)
        own = canopen.Network()
        own.connect(**bus_kwargs(url))
        node = own.add_node(canopen.RemoteNode(node_id, str(eds)))
        label = f"node {node_id}"
    else:
        node = master.nodes[index]
        label = master.name(index)
    try:
        node.sdo[0x6040].raw = 0x0000
        node.sdo[0x6040].raw = 0x0080
        end = time.monotonic() + timeout_s
        while True:
            sw = node.sdo[0x6041].raw
            if sw & 0x4F == 0x40:
                node.sdo[0x6040].raw = 0x0000
                return sw
            if time.monotonic() > end:
                raise CncError(f"{label}: still not Switch on disabled after the fault reset "
                               f"(statusword 0x{sw:04X})")
            time.sleep(0.01)
    finally:
        if own is not None:
            own.disconnect()


def log_stderr(text: str) -> None:
    print(text, file=sys.stderr, flush=True)
