"""bench_cnc.py -- the CNC emulator's cycle timing (docs/cnc.md, "Timing"): the emulator
(grindtools.cnc.run, wall clock) drives grind-co-drives (the four C drive nodes, ideal
plant) over grind-canbus for about N seconds of motion at each period, and prints per
period: the SYNC interval and its jitter (|interval - T|), the TPDO latency (SYNC sent ->
each node's TPDO1/TPDO2 received by the emulator, monotonic) and the cycle latency (the
cycle's last TPDO), p50/p99/max; the late cycles; and the bus load during the motion
(the hub's bits over its bitrate, nominal and with worst-case stuffing, and its 10 ms
windows that would not fit a real bus).

  PYTHONPATH=tools .venv/bin/python bench/bench_cnc.py [--seconds 5] [--periods 2,1]
                            [--pdos standard,compact] [--clock wall] [--rt-priority P]
                            [--json FILE]

Needs the build (./grind build: grind-canbus, grind-co-drives).  This is a 2-core
machine shared with other work and Python on both ends of a TCP hub: read the figures
as soft real time on a general-purpose kernel, not as a drive bus.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))

from grindtools.cnc import gcode, limits, plan, run  # noqa: E402
from grindtools.cnc.testbus import DrivesOnBus  # noqa: E402

# the data bytes of one cycle's frames: SYNC (0), 3 x RPDO3 and 1 x RPDO4 (4 each), then
# standard: 4 x TPDO1 (3) and 4 x TPDO2 (8); compact: 4 x TPDO1 (6)
CYCLE_FRAMES = {"standard": [0] + [4] * 4 + [3] * 4 + [8] * 4,
                "compact": [0] + [4] * 4 + [6] * 4}


def cycle_bits(pdos: str, worst: bool) -> int:
    """docs/can.md: 47 + 8n bits a standard-id frame, + floor((34 + 8n - 1) / 4) stuff bits
    at worst."""
    n = 0
    for d in CYCLE_FRAMES[pdos]:
        n += 47 + 8 * d
        if worst:
            n += (34 + 8 * d - 1) // 4
    return n


def programme(seconds: float) -> str:
    """The wheel on, then 300 mm table strokes at 5 m/min until the plan lasts >= seconds."""
    head = "G90 G21\nG0 Z2\nG0 Y-20\nM3 S1322\n"
    strokes = []
    lim = limits.load()
    while True:
        text = head + "".join(strokes) + "M5\nM30\n"
        p = plan.make(gcode.parse(text), (0.0, 0.0, 1.0), lim, 0.002)
        if p.cycles * 0.002 >= seconds:
            return text
        strokes.append("G1 Y280 F5000\n" if len(strokes) % 2 == 0 else "G1 Y-20\n")


def measure(period_ms: float, seconds: float, clock: str, pdos: str, rt: int, build: Path,
            work: Path) -> dict:
    prog = work / "bench.nc"
    prog.write_text(programme(seconds))
    marks = {}
    with DrivesOnBus(build) as b:
        def hook(what: str) -> None:
            marks[what] = (time.monotonic(), b.bus_status())
        s = run(prog, b.url, work / f"out_{period_ms:g}_{pdos}", period_ms=period_ms,
                clock=clock, progress=False, hook=hook, pdos=pdos, rt_priority=rt)
        bitrate = b.status()["bitrate"]
    (t0, a), (t1, z) = marks["motion"], marks["stopped"]
    dt = t1 - t0
    tm = s["timing"]
    return {
        "period_ms": period_ms, "clock": clock, "pdos": pdos, "rt_priority": rt,
        "cycles": s["cycles_sent"],
        "motion_wall_s": dt, "timing": tm,
        "bus": {
            "bitrate": bitrate,
            "frames_per_cycle": (z["frames"] - a["frames"]) / max(1, s["cycles_sent"]),
            "bits_per_cycle_nominal": (z["bits_nominal"] - a["bits_nominal"]) / max(1, s["cycles_sent"]),
            "load_nominal": (z["bits_nominal"] - a["bits_nominal"]) / (bitrate * dt),
            "load_worst": (z["bits_worst"] - a["bits_worst"]) / (bitrate * dt),
            "overload_windows": z["overload_windows"] - a["overload_windows"],
            "cycle_bits_nominal": cycle_bits(pdos, False),
            "cycle_bits_worst": cycle_bits(pdos, True),
            "cycle_load_nominal": cycle_bits(pdos, False) / (bitrate * period_ms * 1e-3),
            "cycle_load_worst": cycle_bits(pdos, True) / (bitrate * period_ms * 1e-3),
        },
    }


def fmt(st: dict | None) -> str:
    if not st:
        return "n/a"
    return f"{st['p50']:.3f} / {st['p99']:.3f} / {st['max']:.3f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="motion per period (5 s)")
    ap.add_argument("--periods", default="2,1", help="periods in ms (2,1)")
    ap.add_argument("--clock", choices=("wall", "drives"), default="wall")
    ap.add_argument("--pdos", default="standard,compact",
                    help="the PDO layouts to run (standard,compact)")
    ap.add_argument("--rt-priority", type=int, default=0, metavar="P",
                    help="the emulator's threads SCHED_FIFO at P (root; 0: off, the default)")
    ap.add_argument("--json", metavar="FILE", help="write the figures as JSON too")
    args = ap.parse_args(argv)
    build = Path(os.environ.get("GRIND_BUILD") or ROOT / "build")
    results = []
    with tempfile.TemporaryDirectory(prefix="bench_cnc.") as tmp:
        for per in (float(x) for x in args.periods.split(",")):
            for pdos in args.pdos.split(","):
                results.append(measure(per, args.seconds, args.clock, pdos, args.rt_priority,
                                       build, Path(tmp)))
    for r in results:
        t, bus = r["timing"], r["bus"]
        rt = f", SCHED_FIFO {r['rt_priority']}" if r["rt_priority"] else ""
        print(f"period {r['period_ms']:g} ms, clock {r['clock']}, PDOs {r['pdos']}{rt}: "
              f"{r['cycles']} cycles in "
              f"{r['motion_wall_s']:.2f} s")
        print(f"  SYNC interval  p50/p99/max ms  {fmt(t['sync_interval_ms'])}"
              f"  (min {t['sync_interval_ms']['min']:.3f})")
        print(f"  SYNC jitter    p50/p99/max ms  {fmt(t['sync_jitter_ms'])}")
        print(f"  TPDO latency   p50/p99/max ms  {fmt(t['tpdo_latency_ms'])}")
        print(f"  cycle latency  p50/p99/max ms  {fmt(t['cycle_latency_ms'])}  (last TPDO)")
        print(f"  late cycles {t['overruns']} (> T/2 behind), TPDOs missing {t['tpdo_missing']}")
        print(f"  bus {bus['bitrate'] / 1e6:g} Mbit/s during the motion: load "
              f"{bus['load_nominal']:.3f} nominal, {bus['load_worst']:.3f} worst-case stuffing; "
              f"{bus['overload_windows']} overloaded 10 ms windows; "
              f"{bus['frames_per_cycle']:.2f} frames, {bus['bits_per_cycle_nominal']:.0f} bits "
              f"per cycle (the cycle's frames: {bus['cycle_bits_nominal']}..{bus['cycle_bits_worst']}"
              f" bits = {bus['cycle_load_nominal']:.3f}..{bus['cycle_load_worst']:.3f} of the bus)")
    rtt = round_trips(build, 2000)
    print("one message's round trip between two Python clients, in the same run "
          "(bench/pingpong.py; 2000 each):")
    for k, v in rtt.items():
        print(f"  {k:<34} p50/p99/max us  {v['p50_us']:.0f} / {v['p99_us']:.0f} / {v['max_us']:.0f}")
    if args.json:
        Path(args.json).write_text(json.dumps({"cycles": results, "round_trips": rtt}, indent=1) + "\n")
    return 0


def round_trips(build: Path, n: int) -> dict:
    """A frame's round trip over the userspace CAN bus beside an LCM message's on lo."""
    import re
    import subprocess
    from grindtools import cosim
    hub = subprocess.Popen([str(build / "daemons" / "can" / "grind-canbus"), "pp", "--port", "0"],
                           stdout=subprocess.PIPE, text=True)
    try:
        port = int(re.search(r":(\d+)/", hub.stdout.readline()).group(1))
        py = [sys.executable, str(ROOT / "bench" / "pingpong.py")]
        can_r = json.loads(subprocess.run(py + ["can", str(port), str(n)], capture_output=True,
                                          text=True, check=True).stdout)
    finally:
        hub.terminate()
        hub.wait()
    lcm_r = json.loads(subprocess.run(cosim.netns_command(py + ["lcm", cosim.LCM_URL, str(n)]),
                                      capture_output=True, text=True, check=True).stdout)
    return {"CAN (grind-canbus, socketcand)": can_r, "LCM (udpm on lo)": lcm_r}


if __name__ == "__main__":
    sys.exit(main())
