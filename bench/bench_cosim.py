"""bench_cosim.py -- the co-simulation benchmark: lockstep steps per second beside the
offline simulator, and soft real time at 1 kHz beside a bare cyclictest-style loop, all
measured side by side in one invocation (this machine is noisy: read the ratios).

  PYTHONPATH=tools .venv/bin/python bench/bench_cosim.py [--seconds N] [--period-us N]
                                                         [--skip-rt] [--json FILE] ...
  ./grind bench --cosim [the same options]

1. Lockstep.  The paper's reference cut (params/default.toml with the workpiece 57 mm wide,
   as wide as the wheel, and 260 mm long: 26,495 steps of one stroke), once on the rigid
   machine and once on the two-mode machine of examples/machine_paper.toml.  Each runs
   through the offline simulator (grindtools.sim.run, one process) and through the two
   daemons over LCM in lockstep (grindtools.cosim.run, its own network namespace) on the
   same configuration and the same build's libgrind; printed: steps, wall s, steps/s of
   both, the ratio cosim wall / sim wall and whether the forces are bit-equal.
2. Real time.  First grind-bench-rt --bare-only (bench_rt.c): the bare clock_nanosleep
   loop, SCHED_FIFO and mlockall, for N seconds at the period; then the real-time
   co-simulation (cosim.run mode="realtime", hold 100 periods) on a programme of 260 mm
   strokes long enough for at least N seconds.  Printed: the bare loop beside each
   daemon's final status: wake-up latency p50/p99/max, deadline misses, periods, lost
   and late messages, and the latencies' ratios daemon / bare.

Needs root (the co-simulation's network namespace, SCHED_FIFO) and the build (./grind
build).  bench/README.md explains the columns and lists measured figures.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT / "tools") not in sys.path:
    sys.path.insert(0, str(ROOT / "tools"))

MACHINE = ROOT / "examples" / "machine_paper.toml"
# The reference cut: the defaults (the paper's wheel, grid, force model, 200 N/um contact,
# eq. 11 filter) on a workpiece as wide as the 57 mm wheel; 260 mm is the paper's block.
REFERENCE = [("workpiece.width_mm", 57.0), ("workpiece.length_mm", 260.0)]
LOCKSTEP_CASES = [("rigid", "the reference cut, rigid machine (both daemons on one CPU, "
                   "the lockstep default)", [], {}),
                  ("machine_paper", "the same on examples/machine_paper.toml (two modes + "
                   "residual, 30 N/um static)", [("machine.file", str(MACHINE))], {}),
                  ("rigid_unpinned", "the rigid case with the daemons where the scheduler "
                   "puts them (--placement none)", [], {"placement": ""})]
SHORT = [("workpiece.length_mm", 16.0)]   # the short run that measures start and stop
DAEMONS = ("grind-processd", "grind-dynamicsd")


# ---- helpers ----------------------------------------------------------------------------

def cpu_times() -> list[int]:
    """The aggregate cpu line of /proc/stat (user nice system idle iowait irq softirq
    steal ...), in clock ticks."""
    with open("/proc/stat") as f:
        return [int(x) for x in f.readline().split()[1:]]


def machine_load(t0: list[int], t1: list[int]) -> dict:
    """Busy and steal shares of all CPUs between two cpu_times() readings."""
    d = [b - a for a, b in zip(t0, t1)]
    total = max(sum(d[:8]), 1)
    idle = d[3] + d[4]
    return {"busy_pct": 100.0 * (total - idle) / total,
            "steal_pct": 100.0 * (d[7] if len(d) > 7 else 0) / total}


def loadavg() -> float:
    with open("/proc/loadavg") as f:
        return float(f.read().split()[0])


def attempts(what: str, fn, retries: int):
    """fn() with up to `retries` repeats when the co-simulation fails (a daemon rebuilt
    under the run, a stall that ended a real-time run in the safe state ...)."""
    from grindtools.cosim import CosimError
    for i in range(retries + 1):
        try:
            return fn(), i
        except CosimError as e:
            if i == retries:
                raise
            print(f"  ({what} failed, run again in 5 s: {str(e)[:300]})", flush=True)
            time.sleep(5)


def cosim_run(cfg, build: Path, **kw) -> dict:
    """cosim.run in a fresh empty work directory, deleted afterwards."""
    from grindtools import cosim
    work = Path(tempfile.mkdtemp(prefix="grind-bench-cosim-"))
    try:
        return cosim.run(cfg, work, build, **kw)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def load_cfg(pairs):
    from grindtools import config
    return config.load([], [("bench_cosim.py", k, v) for k, v in pairs])


def f_(v, fmt: str = ".1f", none: str = "-") -> str:
    if v is None:
        return none
    if isinstance(v, float) and not math.isfinite(v):
        return "inf" if v > 0 else "nan"
    return format(v, fmt)


def ratio(a, b):
    return None if a is None or b is None or b <= 0 else a / b


def table(rows: list[list[str]], head: list[str], first: int = 34, width: int = 17) -> str:
    out = [f"{head[0]:<{first}}" + "".join(f"{h:>{width}}" for h in head[1:])]
    for r in rows:
        out.append(f"{r[0]:<{first}}" + "".join(f"{c:>{width}}" for c in r[1:]))
    return "\n".join(out)


# ---- 1. lockstep ------------------------------------------------------------------------

def lockstep(build: Path, repeat: int, retries: int) -> list[dict]:
    import numpy as np
    from grindtools import sim
    from grindtools.config import to_si
    # Warm-up (untimed): loads libgrind and touches the step's code and numpy.
    sim.run(load_cfg([("workpiece.width_mm", 57.0), ("workpiece.length_mm", 16.0)]),
            progress=False)
    results = []
    for name, what, extra, kw in LOCKSTEP_CASES:
        cfg = load_cfg(REFERENCE + extra)
        short = load_cfg(REFERENCE + extra + SHORT)
        dt = to_si(cfg)["dt_s"]
        sims, cos, shorts, retried = [], [], [], 0
        equal = True
        steps = None
        print(f"  {name}: ", end="", flush=True)
        for _ in range(repeat):
            # the two side by side, alternating, the offline simulator first
            t = time.perf_counter()
            res = sim.run(cfg, progress=False)
            sims.append(time.perf_counter() - t)
            ref = res.records[:, :16]
            facts, n = attempts(f"lockstep cosim ({name})",
                                lambda: cosim_run(cfg, build, mode="lockstep", timeout_s=900,
                                                  **kw),
                                retries)
            retried += n
            got = facts["records"]
            equal = equal and got.shape == ref.shape and bool(
                np.array_equal(got.view(np.uint64), ref.view(np.uint64)))
            steps = int(ref.shape[0])
            cos.append({"wall_s": float(facts["report"]["wall_s"]),
                        "outer_wall_s": float(facts["wall_s"]),
                        "steps": int(got.shape[0]),
                        "tx_retransmit": facts["status"]["grind-dynamicsd"]["tx_retransmit"],
                        "rx_duplicate": facts["status"]["grind-processd"]["rx_duplicate"]})
            # the same on a 16 mm workpiece: the difference of the two is the step rate
            # without the fixed cost of starting and stopping the daemons
            fs, n = attempts(f"short lockstep cosim ({name})",
                             lambda: cosim_run(short, build, mode="lockstep", timeout_s=300,
                                               **kw),
                             retries)
            retried += n
            shorts.append((int(fs["records"].shape[0]), float(fs["report"]["wall_s"])))
            print(".", end="", flush=True)
        print(flush=True)
        best = min(cos, key=lambda c: c["wall_s"])
        sim_wall = min(sims)
        n_short, w_short = min(shorts, key=lambda x: x[1])
        marginal = ratio(best["steps"] - n_short, best["wall_s"] - w_short)
        fixed = best["wall_s"] - best["steps"] / marginal if marginal else None
        results.append({
            "case": name, "description": what, "overrides": dict(REFERENCE + extra),
            "steps": steps,
            "sim_s": steps * dt, "repeat": repeat, "retried": retried,
            "offline": {"wall_s": sim_wall, "steps_per_s": steps / sim_wall,
                        "wall_s_all": sims},
            "cosim": {"wall_s": best["wall_s"], "steps_per_s": best["steps"] / best["wall_s"],
                      "outer_wall_s": best["outer_wall_s"],
                      "tx_retransmit": sum(c["tx_retransmit"] for c in cos),
                      "rx_duplicate": sum(c["rx_duplicate"] for c in cos),
                      "wall_s_all": [c["wall_s"] for c in cos],
                      "short_run": {"steps": n_short, "wall_s": w_short},
                      "marginal_steps_per_s": marginal, "fixed_s": fixed},
            "ratio_cosim_over_sim_wall": best["wall_s"] / sim_wall,
            "bit_equal": equal})
    return results


def print_lockstep(res: list[dict]) -> None:
    head = ["", *[r["case"] for r in res]]
    rows = [
        ["steps", *[str(r["steps"]) for r in res]],
        ["simulated s", *[f_(r["sim_s"], ".3f") for r in res]],
        ["offline sim: wall s", *[f_(r["offline"]["wall_s"], ".3f") for r in res]],
        ["offline sim: steps/s", *[f_(r["offline"]["steps_per_s"], ".0f") for r in res]],
        ["cosim lockstep: wall s", *[f_(r["cosim"]["wall_s"], ".3f") for r in res]],
        ["cosim lockstep: steps/s", *[f_(r["cosim"]["steps_per_s"], ".0f") for r in res]],
        ["cosim: steps/s without start/stop", *[f_(r["cosim"]["marginal_steps_per_s"], ".0f")
                                                for r in res]],
        ["cosim: start + stop s", *[f_(r["cosim"]["fixed_s"], ".2f") for r in res]],
        ["offline sim: us/step", *[f_(1e6 / r["offline"]["steps_per_s"], ".1f") for r in res]],
        ["cosim: us/step (no start/stop)",
         *[f_(1e6 / r["cosim"]["marginal_steps_per_s"] if r["cosim"]["marginal_steps_per_s"]
              else None, ".1f") for r in res]],
        ["  exchange (round trip, msgs, log)",
         *[f_(1e6 / r["cosim"]["marginal_steps_per_s"] - 1e6 / r["offline"]["steps_per_s"]
              if r["cosim"]["marginal_steps_per_s"] else None, ".1f") for r in res]],
        ["cosim wall / sim wall", *[f_(r["ratio_cosim_over_sim_wall"], ".2f") for r in res]],
        ["cosim simulated s per wall s", *[f_(r["sim_s"] / r["cosim"]["wall_s"], ".3f")
                                        for r in res]],
        ["retransmits (all runs)", *[str(r["cosim"]["tx_retransmit"]) for r in res]],
        ["forces bit-equal to sim", *["yes" if r["bit_equal"] else "NO" for r in res]],
    ]
    print(table(rows, head))
    for r in res:
        print(f"  {r['case']}: {r['description']}; best of {r['repeat']}"
              + (f", {r['retried']} failed run(s) repeated" if r["retried"] else ""))


# ---- 2. real time -----------------------------------------------------------------------

def bare_loop(build: Path, seconds: float, period_us: int) -> dict:
    exe = build / "bench" / "grind-bench-rt"
    if not os.access(exe, os.X_OK):
        raise SystemExit(f"bench_cosim.py: {exe} not found: build first (./grind build)")
    fd, path = tempfile.mkstemp(prefix="grind-bench-rt-", suffix=".json")
    os.close(fd)
    try:
        r = subprocess.run([str(exe), "--bare-only", "--seconds", str(seconds),
                            "--period-us", str(period_us), "--json", path],
                           capture_output=True, text=True, timeout=seconds + 120)
        if r.stderr.strip():
            print("  " + r.stderr.strip().replace("\n", "\n  "), flush=True)
        if r.returncode != 0:
            raise SystemExit(f"bench_cosim.py: {exe} failed ({r.returncode})")
        with open(path) as f:
            return json.load(f)
    finally:
        os.unlink(path)


def rt_programme(seconds: float, period_us: int):
    """The real-time run's configuration: 260 mm strokes on the 57 mm workpiece, the
    fewest infeed levels that make at least `seconds` of periods (a deeper stroke has a
    few more steps: the programme is counted as the daemons will run it); with its
    expected figures."""
    from grindtools import plan as planmod
    from grindtools.config import to_si
    dt = to_si(load_cfg(REFERENCE))["dt_s"]
    nsub = max(1, int(math.floor(period_us * 1e-6 / dt + 0.5)))   # as the daemons round
    target = seconds * 1e6 / period_us

    def plan(passes: int):
        cfg = load_cfg(REFERENCE + [("programme.passes", passes)])
        steps = [job[2] for job in planmod.make(cfg)[1]["jobs"]]
        # a period does not cross a stroke's end
        return cfg, sum(steps), sum(math.ceil(n / nsub) for n in steps)

    first = plan(1)[2]
    passes = max(1, math.ceil(target / first))   # the first stroke is the shortest
    while passes > 1 and plan(passes - 1)[2] >= target:
        passes -= 1
    while plan(passes)[2] < target:
        passes += 1
    cfg, steps, periods = plan(passes)
    return cfg, {"passes": passes, "steps": steps, "steps_per_period": nsub,
                 "periods": periods, "expected_s": periods * period_us * 1e-6}


def realtime(build: Path, seconds: float, period_us: int, hold_ms: float | None,
             hold_periods: int | None, retries: int) -> dict:
    t0 = cpu_times()
    print(f"  bare loop (grind-bench-rt --bare-only) {seconds:g} s at {period_us} us ...",
          flush=True)
    bare = bare_loop(build, seconds, period_us)
    t1 = cpu_times()
    cfg, prog = rt_programme(seconds, period_us)
    print(f"  real-time co-simulation: {prog['passes']} stroke(s) of 260 mm, {prog['steps']} "
          f"steps, {prog['steps_per_period']} a period, ~{prog['expected_s']:.1f} s ...",
          flush=True)
    facts, retried = attempts(
        "real-time cosim",
        lambda: cosim_run(cfg, build, mode="realtime", period_us=period_us,
                          hold_ms=hold_ms, hold_periods=hold_periods,
                          timeout_s=prog["expected_s"] + 120),
        retries)
    t2 = cpu_times()
    st = facts["status"]
    b = bare["bare"]
    daemons = {}
    for name in DAEMONS:
        s = st.get(name) or {}
        g = s.get
        # the latency samples may be capped (processd keeps 600,000: it does not know
        # the run's length, and its loop allocates nothing)
        capped = (g("rt_samples") or 0) < (g("rt_periods") or 0)
        daemons[name] = {
            "state": g("state"), "periods": g("rt_periods"), "samples": g("rt_samples"),
            "latency_p50_us": g("rt_latency_p50_us"), "latency_p99_us": g("rt_latency_p99_us"),
            "latency_max_us": g("rt_latency_max_us"), "deadline_misses": g("deadline_misses"),
            "deadlines_skipped": g("rt_periods_skipped"), "lost": g("lost"), "late": g("late"),
            "rx_ok": g("rx_ok"), "rx_duplicate": g("rx_duplicate"),
            "rx_bad_step": g("rx_bad_step"),
            "rx_bad": (g("rx_bad_decode") or 0) + (g("rx_bad_value") or 0),
            "steps_per_period": g("rt_steps_per_period"), "steps_cut": g("rt_steps_cut"),
            "samples_capped": capped,   # the recount covers the kept samples only
            "misses_recount_agrees": capped
            or g("rt_misses_recounted_from_samples") == g("deadline_misses"),
            "p50_over_bare": ratio(g("rt_latency_p50_us"), b["latency_p50_us"]),
            "p99_over_bare": ratio(g("rt_latency_p99_us"), b["latency_p99_us"]),
            "max_over_bare": ratio(g("rt_latency_max_us"), b["latency_max_us"]),
            "hold_ms": g("rt_hold_ms"), "hold_periods": g("rt_hold_periods"),
            "latency_hist": g("rt_latency_hist"), "peer_gap_hist": g("rt_peer_gap_hist"),
            "peer_silence_ms": g("rt_peer_silence_ms"), "message": g("message")}
    steps = int(facts["records"].shape[0]) if facts.get("records") is not None else None
    wall = float(facts["report"]["wall_s"])
    return {"period_us": period_us, "seconds": seconds, "hold_ms": hold_ms,
            "hold_periods": hold_periods,
            "programme": prog, "retried": retried,
            "bare": dict(b, memory_locked=bare["memory_locked"], sched_fifo=bare["sched_fifo"],
                         prio=bare["prio"], load=machine_load(t0, t1)),
            "cosim": {"wall_s": wall, "steps": steps, "load": machine_load(t1, t2),
                      "exit_status": facts["report"]["exit_status"]},
            "daemons": daemons}


def hold_words(s: dict) -> str:
    """A daemon's hold limit as its status gives it."""
    if s.get("hold_periods") is not None:
        return f"{s['hold_periods']} periods"
    return "-" if s.get("hold_ms") is None else f"{s['hold_ms']:g} ms"


def print_stalls(rt: dict) -> None:
    """The stall histogram: the bare loop's and each daemon's wake-up latencies, and the
    gaps between two fresh messages from the peer each daemon saw (what the hold limit
    must ride out), in the daemons' buckets (daemons/common/gd_common.c)."""
    b, d = rt["bare"], rt["daemons"]
    p, q = d["grind-processd"], d["grind-dynamicsd"]
    hs = [b.get("latency_hist"), p.get("latency_hist"), q.get("latency_hist"),
          p.get("peer_gap_hist"), q.get("peer_gap_hist")]
    ref = next((h for h in hs if h), None)
    if ref is None:
        return
    edges = ref["edges_ms"]
    labels = [f"<= {e:g} ms" for e in edges] + [f"> {edges[-1]:g} ms"]
    rows = []
    for i, lab in enumerate(labels):
        rows.append([lab, *[("-" if not h else str(h["counts"][i])) for h in hs]])
    rows.append(["max [ms]", *[("-" if not h or "max_ms" not in h else f"{h['max_ms']:.3f}")
                               for h in hs]])
    print("\n  stall histogram: wake-up latency (bare loop, each daemon) and the gaps between "
          "fresh peer messages (each daemon)")
    print(table(rows, ["", "bare wake-up", "processd wake-up", "dynamicsd wake-up",
                       "processd gaps", "dynamicsd gaps"], first=16, width=19))


def print_realtime(rt: dict) -> None:
    b, d = rt["bare"], rt["daemons"]
    p, q = d["grind-processd"], d["grind-dynamicsd"]
    cols = [b, p, q]

    def row(label, key, fmt=".1f", bare_dash=False):
        return [label, *[("-" if (bare_dash and c is b) else f_(c.get(key), fmt)) for c in cols]]

    rows = [
        row("periods (wake-ups)", "periods", "d"),
        row("wake-up latency p50 [us]", "latency_p50_us"),
        row("wake-up latency p99 [us]", "latency_p99_us"),
        row("wake-up latency max [us]", "latency_max_us"),
        row("deadline misses", "deadline_misses", "d"),
        row("deadlines skipped", "deadlines_skipped", "d"),
        row("messages lost", "lost", "d", True),
        row("late (held peer value)", "late", "d", True),
        row("duplicate / out of order", "rx_duplicate", "d", True),
        row("p50 / bare p50", "p50_over_bare", ".2f", True),
        row("p99 / bare p99", "p99_over_bare", ".2f", True),
        row("max / bare max", "max_over_bare", ".2f", True),
        ["final state", "-", str(p["state"]), str(q["state"])],
    ]
    rows[8][2:] = [f"{c['rx_duplicate']} / {c['rx_bad_step']}" for c in (p, q)]
    print(table(rows, ["", "bare loop", "grind-processd", "grind-dynamicsd"]))
    print_stalls(rt)
    c = rt["cosim"]
    print(f"  bare loop: {rt['seconds']:g} s, memory {'locked' if b['memory_locked'] else 'NOT locked'}, "
          f"{'SCHED_FIFO prio ' + str(b['prio']) if b['sched_fifo'] else 'SCHED_OTHER'}; "
          f"CPU busy {b['load']['busy_pct']:.1f} %, steal {b['load']['steal_pct']:.2f} %")
    print(f"  cosim: {rt['programme']['steps']} steps in the programme "
          f"({rt['programme']['steps_per_period']} a period), {c['steps']} recorded by "
          f"grind-dynamicsd, {f_(p['steps_cut'], 'd')} cut by grind-processd, in "
          f"{c['wall_s']:.1f} s wall, "
          f"period {rt['period_us']} us, hold {hold_words(q)}; CPU busy "
          f"{c['load']['busy_pct']:.1f} %, steal {c['load']['steal_pct']:.2f} %"
          + (f"; {rt['retried']} failed run(s) repeated" if rt["retried"] else ""))
    for name, s in d.items():
        if not s["misses_recount_agrees"]:
            print(f"  warning: {name}: deadline misses disagree with its latency samples")
        if s["samples_capped"]:
            print(f"  note: {name} kept latency samples for its first {s['samples']} of "
                  f"{s['periods']} wake-ups: its p50 and p99 are theirs; the misses, the "
                  "histogram and the max count every one")


# ---- main -------------------------------------------------------------------------------

def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="bench_cosim.py", description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0, metavar="N",
                    help="real time: seconds of the bare loop and at least as long a "
                         "co-simulation (default 60)")
    ap.add_argument("--period-us", type=int, default=1000, metavar="N",
                    help="real-time period in microseconds (default 1000 = 1 kHz)")
    ap.add_argument("--hold-ms", type=float, default=None, metavar="MS",
                    help="real time: the daemons' hold limit in ms (default: theirs, "
                         "GD_HOLD_MS_DEFAULT, docs/cosim.md)")
    ap.add_argument("--hold-periods", type=int, default=None, metavar="H",
                    help="real time: the hold limit in periods instead")
    ap.add_argument("--repeat", type=int, default=3, metavar="N",
                    help="lockstep: run sim and cosim N times each, alternating; best of N "
                         "(default 3)")
    ap.add_argument("--retries", type=int, default=2, metavar="N",
                    help="repeat a failed co-simulation run up to N times (default 2)")
    ap.add_argument("--skip-rt", action="store_true", help="lockstep part only")
    ap.add_argument("--skip-lockstep", action="store_true", help="real-time part only")
    ap.add_argument("--build", type=Path, default=None, metavar="DIR",
                    help="the build with the daemons, libgrind and grind-bench-rt "
                         "(default $GRIND_BUILD, else build/)")
    ap.add_argument("--json", type=Path, default=None, metavar="FILE",
                    help="also write every figure to FILE as JSON")
    a = ap.parse_args(argv)
    if not 0 < a.seconds <= 86400:
        ap.error("--seconds: expected 0 < N <= 86400")
    if not 10 <= a.period_us <= 1_000_000:
        ap.error("--period-us: expected 10..1000000")
    if a.repeat < 1 or a.retries < 0 or (a.hold_periods is not None and a.hold_periods < 0) \
            or (a.hold_ms is not None and a.hold_ms < 0):
        ap.error("--repeat >= 1, --retries >= 0, --hold-periods >= 0, --hold-ms >= 0")

    from grindtools import cosim
    build = (a.build or cosim.build_dir()).resolve()
    # the offline simulator on the same build's library as the daemons
    os.environ.setdefault("GRIND_LIB", str(build / "libgrind" / "libgrind.so"))
    if os.geteuid() != 0:
        print("bench_cosim.py: the co-simulation needs root (a private network namespace "
              "per run; SCHED_FIFO)", file=sys.stderr)
        return 2
    try:
        cosim.daemon_paths(build)
    except cosim.CosimError as e:
        print(f"bench_cosim.py: {e}", file=sys.stderr)
        return 2

    out: dict = {"machine": {"nproc": os.cpu_count(), "loadavg_1min_start": loadavg(),
                             "uname": " ".join(os.uname())},
                 "build": str(build), "lib": os.environ["GRIND_LIB"],
                 "started": time.strftime("%Y-%m-%d %H:%M:%S %z")}
    t_start = time.monotonic()
    print(f"bench_cosim: build {build}, {os.cpu_count()} CPUs, load average "
          f"{out['machine']['loadavg_1min_start']:.2f}", flush=True)
    try:
        if not a.skip_lockstep:
            print("\n== lockstep: co-simulation over LCM beside the offline simulator ==",
                  flush=True)
            t0 = cpu_times()
            out["lockstep"] = lockstep(build, a.repeat, a.retries)
            out["lockstep_load"] = machine_load(t0, cpu_times())
            print()
            print_lockstep(out["lockstep"])
            ld = out["lockstep_load"]
            print(f"  CPU busy {ld['busy_pct']:.1f} %, steal {ld['steal_pct']:.2f} % "
                  "during the lockstep runs")
        if not a.skip_rt:
            print(f"\n== real time: {1e6 / a.period_us:g} Hz, bare loop beside the daemons ==",
                  flush=True)
            out["realtime"] = realtime(build, a.seconds, a.period_us, a.hold_ms, a.hold_periods,
                                       a.retries)
            print()
            print_realtime(out["realtime"])
    except cosim.CosimError as e:
        print(f"bench_cosim.py: the co-simulation failed: {e}", file=sys.stderr)
        return 1
    out["wall_s"] = time.monotonic() - t_start
    out["machine"]["loadavg_1min_end"] = loadavg()
    print(f"\nbench_cosim: done in {out['wall_s']:.0f} s; load average "
          f"{out['machine']['loadavg_1min_end']:.2f}")
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(out, indent=2) + "\n")
        print(f"figures in {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
