"""pingpong.py -- one message's round trip between two Python clients, over the userspace
CAN bus (grind-canbus, python-can's socketcand client with tcp_tune) and over LCM
(udpm multicast on lo), measured in one run so the two stand side by side
(bench_cnc.py prints them beside the CNC cycle's figures).  LCM runs in a private network
namespace (lo only, the co-simulation's route: tools/grindtools/cosim.py).

  python bench/pingpong.py can HUB_PORT N        -> JSON: round-trip samples' p50/p99/max (us)
  python bench/pingpong.py lcm URL N             (inside a namespace)
"""

from __future__ import annotations

import json
import sys
import threading
import time

import numpy as np


def stats(us: list[float]) -> dict:
    a = np.asarray(us)
    return {"n": int(len(a)), "p50_us": float(np.percentile(a, 50)),
            "p99_us": float(np.percentile(a, 99)), "max_us": float(a.max())}


def can_rtt(port: int, n: int) -> dict:
    import logging
    import can
    logging.getLogger("can.interfaces.socketcand").setLevel(logging.ERROR)
    kw = dict(interface="socketcand", host="127.0.0.1", port=port, channel="pp", tcp_tune=True)
    a, b = can.Bus(**kw), can.Bus(**kw)
    time.sleep(0.1)
    stop = threading.Event()

    def echo():
        while not stop.is_set():
            m = b.recv(0.1)
            if m is not None and m.arbitration_id == 0x101:
                b.send(can.Message(arbitration_id=0x102, data=m.data, is_extended_id=False))
    th = threading.Thread(target=echo, daemon=True)
    th.start()
    out = []
    for i in range(n + 50):
        t0 = time.perf_counter()
        a.send(can.Message(arbitration_id=0x101, data=i.to_bytes(4, "little"), is_extended_id=False))
        while True:
            m = a.recv(1.0)
            if m is None:
                raise RuntimeError("no echo within 1 s")
            if m.arbitration_id == 0x102 and int.from_bytes(m.data, "little") == i:
                break
        if i >= 50:
            out.append((time.perf_counter() - t0) * 1e6)
    stop.set()
    a.shutdown()
    b.shutdown()
    return stats(out)


def lcm_rtt(url: str, n: int) -> dict:
    import lcm
    a, b = lcm.LCM(url), lcm.LCM(url)
    b.subscribe("PING", lambda ch, data: b.publish("PONG", data))
    got = {}
    a.subscribe("PONG", lambda ch, data: got.__setitem__("v", data))
    stop = threading.Event()

    def serve():
        while not stop.is_set():
            b.handle_timeout(100)
    th = threading.Thread(target=serve, daemon=True)
    th.start()
    time.sleep(0.1)
    out = []
    for i in range(n + 50):
        msg = i.to_bytes(4, "little")
        got.clear()
        t0 = time.perf_counter()
        a.publish("PING", msg)
        while got.get("v") != msg:
            if a.handle_timeout(1000) == 0:
                raise RuntimeError("no echo within 1 s")
        if i >= 50:
            out.append((time.perf_counter() - t0) * 1e6)
    stop.set()
    return stats(out)


if __name__ == "__main__":
    kind, where, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
    print(json.dumps(can_rtt(int(where), n) if kind == "can" else lcm_rtt(where, n)))
