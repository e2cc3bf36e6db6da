"""bench_sim.py -- one reference pass end to end, as a user waits for it: `./grind sim`
with every output, the same with --no-pictures, and the plain numpy implementation of the
paper (bench/numpy_pass.py) on the same pass, each a fresh process, run alternately in one
invocation (this machine is noisy: read the ratios).

  PYTHONPATH=tools .venv/bin/python bench/bench_sim.py [--rounds N] [--json FILE]
  ./grind bench --sim [the same options]

The pass: params/default.toml as shipped (a = 0.01 mm, 5 m/min, 1322 rpm, dx = 1 mm,
dy = 0.01 mm, the 260 x 210 mm block, contact stiffness 200 N/um, the eq. 11 filter);
numpy_pass.py grinds it rigid (the contact solve would cost it more).  Each command's wall
time is measured from its start to its exit (for ./grind sim: the script, its check that
the build is current, the interpreter, imports, simulation, every file written; for
numpy_pass.py: the interpreter, imports, simulation, its files); printed: the median and
the best over the rounds, and the ratios numpy / sim.  The goal (issue "Speed where a user waits"): ./grind sim <= 1.5 s and >= 3x
faster than numpy_pass.py.  Needs the build (./grind build).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def cpu_times() -> list[int]:
    with open("/proc/stat") as f:
        return [int(x) for x in f.readline().split()[1:]]


def busy_pct(t0: list[int], t1: list[int]) -> float:
    d = [b - a for a, b in zip(t0, t1)]
    total = max(sum(d[:8]), 1)
    return 100.0 * (total - d[3] - d[4]) / total


def timed(argv: list[str], env: dict) -> float:
    t0 = time.perf_counter()
    r = subprocess.run(argv, env=env, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"bench_sim.py: {' '.join(argv)} failed ({r.returncode}): "
                         f"{r.stderr.strip()[-800:]}")
    return wall


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench_sim.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=5, metavar="N",
                    help="rounds, each running the three commands once (default 5)")
    ap.add_argument("--json", type=Path, default=None, metavar="FILE")
    a = ap.parse_args(argv)
    if a.rounds < 1:
        ap.error("--rounds >= 1")
    py = sys.executable
    env = dict(os.environ, PYTHONPATH=str(ROOT / "tools"))
    work = Path(tempfile.mkdtemp(prefix="grind-bench-sim-"))
    grind = str(ROOT / "grind")   # what a user runs: the script and its build check too
    cases = {
        "./grind sim (every output)": [grind, "sim", "--quiet", "--out", str(work / "sim")],
        "./grind sim --no-pictures": [grind, "sim", "--quiet", "--no-pictures",
                                      "--out", str(work / "nopic")],
        "numpy_pass.py (rigid)": [py, str(ROOT / "bench" / "numpy_pass.py"), "--out",
                                  str(work / "numpy")],
    }
    times: dict[str, list[float]] = {k: [] for k in cases}
    with open("/proc/loadavg") as f:
        load0 = f.read().split()[0]
    t0 = cpu_times()
    try:
        timed(cases["./grind sim (every output)"], env)     # warm the file cache once
        for _ in range(a.rounds):
            for name, cmd in cases.items():
                times[name].append(timed(cmd, env))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    busy = busy_pct(t0, cpu_times())
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"bench_sim: {a.rounds} rounds, {os.cpu_count()} CPUs, load average {load0} at the "
          f"start, CPU busy {busy:.0f} % over the runs")
    print(f"{'command':<30}{'median s':>10}{'best s':>10}{'numpy/this':>12}")
    np_med = med["numpy_pass.py (rigid)"]
    for k, v in times.items():
        print(f"{k:<30}{med[k]:>10.2f}{min(v):>10.2f}{np_med / med[k]:>12.2f}")
    sim = med["./grind sim (every output)"]
    print(f"goal: ./grind sim <= 1.5 s: {'yes' if sim <= 1.5 else 'no'} ({sim:.2f} s); >= 3x "
          f"faster than numpy: {'yes' if np_med / sim >= 3 else 'no'} ({np_med / sim:.2f}x)")
    if a.json:
        a.json.write_text(json.dumps({"rounds": a.rounds, "times_s": times, "median_s": med,
                                      "load_average_start": load0, "cpu_busy_pct": busy},
                                     indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
