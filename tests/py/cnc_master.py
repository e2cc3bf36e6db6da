"""A scripted CANopen master for the tests of grind-dynamicsd --cnc (tests/py/test_cnc_drives.py):
stock canopen 2.4 (BaseNode402, the shipped EDS) over python-can's socketcand client, in
the deterministic clock (the next SYNC once every node's TPDO2 of the last one arrived).

    python cnc_master.py BUS_URL SCENARIO JSON_OUT

It boots and enables the four drives, starts the spindle, lowers the wheel to the depth,
feeds the table over the workpiece at the table speed, lifts the wheel, stops the
spindle and disables the drives; every cycle's targets and the actual values the TPDO2s
reported are written to JSON_OUT with the EMCYs and SDO aborts seen.  SCENARIO:
  stroke     the plain programme
  kill       SIGKILL itself in mid-stroke (the drives must see the heartbeat stop)
  nosync     stop SYNC in mid-stroke, the heartbeat going on (the SYNC watchdog, 0x1006)
  following  a following error beyond the window (the test's servo lags): the Y drive
             faults; the master resets it (BaseNode402.reset_from_fault: controlword bit 7,
             then enabled again) and lifts the wheel
  garbage    wrong DLCs, unknown and extended ids, a SYNC with data, SDOs for missing
             objects, in mid-stroke; the programme goes on
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import signal
import struct
import sys
import threading
import time
from pathlib import Path

import can
import canopen

ROOT = Path(__file__).resolve().parents[2]
EDS = ROOT / "daemons" / "canopen" / "grind-drive.eds"
IDS = (1, 2, 3, 4)                     # X, Y, Z, spindle
MASTER_ID = 0x7F
T = 0.002                              # interpolation period, s
INC_M = 1e-7                           # 0.1 um
LENGTH_M, DEPTH_M, VT_M_PER_S, RPM = 40e-3, 10e-6, 5 / 60, 1322.0
HB_MS, HB_CONSUMER_MS = 50, 200

logging.getLogger("can.interfaces.socketcand").setLevel(logging.ERROR)


def main(url: str, scenario: str, out_path: str) -> int:
    m = re.match(r"socketcand:([\d.]+):(\d+)/(\S+)$", url)
    net = canopen.Network()
    net.connect(interface="socketcand", host=m.group(1), port=int(m.group(2)),
                channel=m.group(3), tcp_tune=True)
    nodes = [canopen.BaseNode402(i, str(EDS)) for i in IDS]
    for n in nodes:
        net.add_node(n)
    got = {"emcy": [], "aborts": {}, "cycles": [], "events": []}
    lock = threading.Condition()
    tpdo2 = {i: [] for i in IDS}

    def on_tpdo2(i):
        def cb(can_id, data, ts):
            pos, vel = struct.unpack("<ii", bytes(data[:8]))
            with lock:
                tpdo2[i].append(pos)
                lock.notify_all()
        return cb
    for i in IDS:
        net.subscribe(0x280 + i, on_tpdo2(i))

    def on_emcy(i):
        def cb(can_id, data, ts):
            code, reg = struct.unpack("<HB", bytes(data[:3]))
            got["emcy"].append({"node": i, "code": code, "register": reg, "t": time.time()})
        return cb
    for i in IDS:
        net.subscribe(0x80 + i, on_emcy(i))

    def save():
        Path(out_path).write_text(json.dumps(got))

    time.sleep(0.2)
    for n in nodes:   # configuration through SDO, as a CNC does it
        n.sdo[0x60C2][1].raw = 2
        n.sdo[0x60C2][2].raw = -3
        n.sdo[0x1017].raw = 100
        n.sdo[0x6007].raw = 3
        n.setup_402_state_machine(read_pdos=True)
    got["device_type"] = nodes[0].sdo[0x1000].raw
    got["supported_modes"] = nodes[0].sdo[0x6502].raw
    got["modes_display"] = [n.sdo[0x6061].raw for n in nodes]
    home = [n.sdo[0x6064].raw for n in nodes[:3]]
    got["home"] = home
    hb_stop = threading.Event()

    def heartbeat():
        while not hb_stop.wait(HB_MS / 1000):
            net.send_message(0x700 + MASTER_ID, bytes([0x05]))
    threading.Thread(target=heartbeat, daemon=True).start()
    for n in nodes:
        n.sdo[0x1016][1].raw = (MASTER_ID << 16) | HB_CONSUMER_MS
    if scenario == "following":   # the 1 mm descent lags too: watch the table only
        nodes[2].sdo[0x6065].raw = 0xFFFFFFFF
    k = [0]

    def cycle(targets, vel, record=True):
        for n, t in zip(nodes[:3], targets):
            n.rpdo[3]["Target position"].raw = int(round(t))
            n.rpdo[3].transmit()
        nodes[3].rpdo[4]["Target velocity"].raw = int(round(vel))
        nodes[3].rpdo[4].transmit()
        net.sync.transmit()
        k[0] += 1
        with lock:
            if not lock.wait_for(lambda: all(len(v) >= k[0] for v in tpdo2.values()), 10.0):
                raise RuntimeError(f"no TPDO2 for SYNC {k[0]}: {[len(v) for v in tpdo2.values()]}")
            actual = [tpdo2[i][k[0] - 1] for i in IDS]
        if record:
            got["cycles"].append({"k": k[0], "target": [int(round(t)) for t in targets],
                                  "vel": int(round(vel)), "actual": actual})

    def in_background(targets, vel, fn):
        """Runs fn while cycles at a fixed target go on (BaseNode402 reads the statusword
        from the SYNC-cyclic TPDO1)."""
        stop = threading.Event()
        err = []

        def run():
            try:
                while not stop.is_set():
                    cycle(targets() if callable(targets) else targets, vel, record=False)
            except Exception as e:   # reported below
                err.append(e)
        th = threading.Thread(target=run)
        th.start()
        try:
            fn()
        finally:
            stop.set()
            th.join()
        if err:
            raise err[0]

    for n in nodes:
        n.nmt.state = "OPERATIONAL"
    x, y, z = home
    in_background([x, y, z], 0, lambda: [setattr(n, "state", "OPERATION ENABLED") for n in nodes])
    got["states_enabled"] = [n.state for n in nodes]
    vs = RPM / 60 * 65536
    for i in range(100):                        # spindle up, 0.2 s
        cycle([x, y, z], vs * (i + 1) / 100)
    zd = -DEPTH_M / INC_M
    for i in range(50):                         # wheel down, 0.1 s
        cycle([x, y, z + (zd - z) * (i + 1) / 50], vs)
    z = zd
    yend = LENGTH_M / INC_M - y                 # as far past the end as home is before it
    vt = VT_M_PER_S / INC_M * T
    n_c = int(math.ceil((yend - y) / vt))
    got["stroke_cycles"] = [k[0] + 1, k[0] + n_c]
    for i in range(n_c):
        if i == n_c // 2:
            got["events"].append({"at_cycle": k[0], "what": scenario, "t": time.time()})
            save()
            if scenario == "kill":
                os.kill(os.getpid(), signal.SIGKILL)
            if scenario == "nosync":
                # the SYNC watchdog armed only now (3 x 20 ms without SYNC: a loaded
                # machine's stall earlier in the programme must not trip it), one more
                # SYNC to arm it, then none; the heartbeat goes on
                for n in nodes:
                    n.sdo[0x1006].raw = 20000
                cycle([x, y + min(vt * (i + 1), yend - y), z], vs)
                time.sleep(1.5)
                got["states_after"] = [n.nmt.state for n in nodes]
                save()
                return 0
            if scenario == "garbage":
                garbage(net, nodes, got)
        cycle([x, y + min(vt * (i + 1), yend - y), z], vs)
        if scenario == "following" and any(e["code"] == 0x8611 for e in got["emcy"]):
            got["events"].append({"at_cycle": k[0], "what": "following error seen"})
            break
    y = yend if scenario != "following" else y
    if scenario == "following":
        hold = [x, got["cycles"][-1]["actual"][1], z]
        def reset():   # once the fault reaction (a stop ramp) has ended, from where it stopped
            end = time.monotonic() + 5
            while nodes[1].state != "FAULT" and time.monotonic() < end:
                nodes[1].check_statusword()
            got["state_before_reset"] = nodes[1].state
            hold[1] = nodes[1].sdo[0x6064].raw
            nodes[1].reset_from_fault()
        in_background(lambda: hold, vs, reset)
        got["states_after_reset"] = [n.state for n in nodes]
        yk = hold[1]
        y = yk                                  # the table stays where it stopped
    for i in range(50):                         # wheel up, 0.1 s
        cycle([x, y, z + (10000 - z) * (i + 1) / 50], vs)
    for i in range(50):
        cycle([x, y, 10000], 0)
    in_background([x, y, 10000], 0, lambda: [setattr(n, "state", "SWITCH ON DISABLED") for n in nodes])
    for n in nodes:
        n.sdo[0x1016][1].raw = 0                # no longer watch the master: it leaves
    got["states_end"] = [n.state for n in nodes]
    hb_stop.set()
    save()
    net.disconnect()
    return 0


def garbage(net, nodes, got):
    """Frames a drive must refuse and count, and SDOs it must answer with abort codes."""
    send = lambda i, d, ext=False: net.bus.send(can.Message(arbitration_id=i, data=d,
                                                            is_extended_id=ext))
    send(0x401, b"\x01\x02")                    # RPDO3 of X, 2 bytes instead of 4
    send(0x7F0, b"\x00")                        # nobody's id
    send(0x12345, b"\x01\x02\x03", ext=True)    # an extended id
    send(0x080, b"\x01\x02\x03")                # a SYNC with data
    send(0x601, b"\x40\x34\x12")                # an SDO request shorter than 8 bytes
    for idx, sub in ((0x1234, 0), (0x6041, 5)):
        try:
            nodes[0].sdo.upload(idx, sub)
        except canopen.SdoAbortedError as e:
            got["aborts"][f"{idx:04X}:{sub}"] = e.code
    try:
        nodes[0].sdo[0x6041].raw = 1            # read-only
    except canopen.SdoAbortedError as e:
        got["aborts"]["6041:write"] = e.code


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:4]))
