"""./grind cnc: the CNC controller emulator's command line."""

from __future__ import annotations

import argparse
import sys

DESCRIPTION = """\
Run a surface-grinding part programme (a G-code subset in mm, machine coordinates:
docs/cnc.md) on the machine's CiA 402 drives over CAN, as a CNC does: boot and configure
the drives (SDO, PDO mapping), enable them (402 state machine), then one SYNC per
interpolation period with every axis's jerk-limited setpoint.  The drives: X traverse
(node 1), Y table (2), Z infeed (3) in cyclic synchronous position, the spindle (4) in
cyclic synchronous velocity (docs/canopen.md), e.g. grind-dynamicsd --cnc URL or the
test fixture build/tests/c/grind-co-drives URL, on a bus started with ./grind canbus NAME.

Clocks: --clock drives sends cycle k+1 once every drive answered SYNC k (deterministic:
the simulator may be slower or faster than real time); --clock wall sends a cycle every
period by the monotonic clock, as a real CNC.  The setpoints are the same.

Writes into --out: trajectory.csv (per SYNC: k, t_s, commanded X/Y/Z mm and spindle rpm,
the increments sent, the drives' TPDO2 feedback), timing.csv (per SYNC: its send time and
each TPDO's latency) and cnc.json (summary: programme, period, clock, cycles, EMCYs,
faults, duration, limits, SYNC jitter and TPDO latency p50/p99/max).

Exit status: 0 done; 1 stopped by a fault (EMCY, drive fault, silent node: quick stop,
drives disabled; the cause is printed); 2 the programme or the limits refused (nothing
moved); 3 the bus or a drive could not be set up (nothing moved); 130 interrupted."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("cnc", help="run a G-code part programme on the CANopen drives (docs/cnc.md)",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description=DESCRIPTION)
    p.add_argument("programme", metavar="PROGRAM.nc", help="the part programme")
    p.add_argument("--bus", metavar="URL",
                   help="the CAN bus: socketcand:HOST:PORT/BUS (./grind canbus prints it) or "
                        "socketcan:IFNAME; required unless --dry-run")
    p.add_argument("--period-ms", type=float, default=2.0, metavar="MS",
                   help="interpolation period = SYNC period (default 2; 0x60C2)")
    p.add_argument("--clock", choices=("drives", "wall"), default="drives",
                   help="drives: lockstep with the drives' answers (default); wall: real time")
    p.add_argument("--limits", metavar="FILE",
                   help="TOML limits over the defaults (docs/cnc.md, 'Limits')")
    p.add_argument("--out", metavar="DIR", default="out/cnc", help="output folder (out/cnc)")
    p.add_argument("--timeout-s", type=float, metavar="S",
                   help="how long a drive may stay silent (drives clock: per SYNC, default "
                        "5; wall clock: default 0.5)")
    p.add_argument("--pdos", choices=("standard", "compact"), default="standard",
                   help="cyclic TPDOs: standard (TPDO1 statusword + mode, TPDO2 position + "
                        "velocity: 1091 bits a cycle) or compact (TPDO1 statusword + position, "
                        "spindle velocity: 743 bits, fits 1 ms at 1 Mbit/s); docs/cnc.md")
    p.add_argument("--rt-priority", type=int, default=0, metavar="P",
                   help="run the emulator's threads SCHED_FIFO at priority P (root; 0: off, the "
                        "default): a tenth of the SYNC jitter on a loaded machine (docs/cnc.md)")
    p.add_argument("--ids", default="1,2,3,4", metavar="X,Y,Z,S",
                   help="the drives' node ids (default 1,2,3,4)")
    p.add_argument("--eds", metavar="FILE", help="the drives' EDS (default daemons/canopen/grind-drive.eds)")
    p.add_argument("--dry-run", action="store_true",
                   help="plan only, no bus: trajectory.csv and cnc.json from --start")
    p.add_argument("--start", default="0,0,0", metavar="X,Y,Z",
                   help="start position in mm for --dry-run (default 0,0,0)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary line")
    p.set_defaults(func=cmd_cnc)


def _floats(text: str, n: int, what: str) -> list[float]:
    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        v = []
    if len(v) != n:
        raise ValueError(f"{what} {text!r}: expected {n} comma-separated numbers")
    return v


def cmd_cnc(args: argparse.Namespace) -> int:
    from . import CncError, CncFault, ProgrammeError, dry_run, run
    from .master import EDS
    try:
        if args.dry_run:
            start = _floats(args.start, 3, "--start")
            s = dry_run(args.programme, args.out, start_mm=start, period_ms=args.period_ms,
                        limits_path=args.limits)
            if not args.quiet:
                print(f"cnc: planned {s['cycles']} cycles ({s['duration_s']:.3f} s) -> {args.out}/")
            return 0
        if not args.bus:
            print("grind cnc: error: --bus URL is required (or --dry-run)", file=sys.stderr)
            return 2
        ids = tuple(int(x) for x in _floats(args.ids, 4, "--ids"))
        s = run(args.programme, args.bus, args.out, period_ms=args.period_ms, clock=args.clock,
                limits_path=args.limits, timeout_s=args.timeout_s, ids=ids,
                eds=args.eds or EDS, progress=False if args.quiet else None, pdos=args.pdos,
                rt_priority=args.rt_priority)
    except ProgrammeError as e:
        print(f"grind cnc: refused: {e}", file=sys.stderr)
        return 2
    except CncFault as e:
        print(f"grind cnc: stopped: {e.cause}"
              + (f" (cycle {e.summary.get('cycles_sent')} of {e.summary.get('cycles')}; "
                 f"{args.out}/cnc.json)" if e.summary.get("cycles_sent") else ""),
              file=sys.stderr)
        return 130 if e.cause == "interrupted" else 1
    except CncError as e:
        print(f"grind cnc: error: {e}", file=sys.stderr)
        return 3
    except ValueError as e:
        print(f"grind cnc: error: {e}", file=sys.stderr)
        return 2
    if not args.quiet:
        t = s.get("timing") or {}
        lat = t.get("tpdo_latency_ms") or {}
        nan = float("nan")
        if s["clock"] == "wall":
            sync = f"SYNC jitter p99 {(t.get('sync_jitter_ms') or {}).get('p99', nan):.3f} ms"
        else:   # as fast as the drives answer: the interval, not its jitter
            sync = f"SYNC interval p50 {(t.get('sync_interval_ms') or {}).get('p50', nan):.3f} ms"
        print(f"cnc: {s['cycles_sent']} cycles ({s['duration_s']:.3f} s of motion) in "
              f"{s['wall_time_s']:.2f} s, clock {s['clock']}, {len(s['emcy'])} EMCY; "
              f"TPDO latency p50 {lat.get('p50', nan):.3f} / p99 {lat.get('p99', nan):.3f} ms, "
              f"{sync} -> {args.out}/")
    return 0
