"""./grind gap's wall time on one core: a single-pass dataset and a four-pass campaign
made with ./grind gap-make (grit noise, the measurement chain), analysed one after the
other in this process, as the issue's bars state them (under 60 s per single pass, under
3 min per 4-pass campaign on one core).  Prints, per dataset: the wall time of the
analysis, the simulations it ran, the verdict against what was hidden.

    PYTHONPATH=tools .venv/bin/python bench/bench_gap.py [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

CASES = [
    ("single pass, unbalance", "unbalance", {"eccentricity_um": 60.0, "phase_deg": 10.0},
     dict(infeed_mm=0.01, table_speed_m_per_min=10, wheel_rpm=1322, passes=1)),
    ("4-pass campaign, thermal", "thermal", {"gain_um_per_kW": 1.0, "tau_s": 1.5},
     dict(infeed_mm=0.01, table_speed_m_per_min=5, wheel_rpm=1490, passes=4,
          return_stroke_s=2.0)),
]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", default=None, help="keep the datasets and results here")
    args = ap.parse_args()
    # one core, before numpy loads: the BLAS threads it starts keep the affinity they are
    # born with (set after the import, they used the second core: user time > wall time)
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    from grindtools.gap import make, run
    base = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench-gap-"))
    print(f"{'dataset':28s} {'wall s':>8s} {'sims':>6s}  verdict (hidden)")
    for i, (label, effect, params, op) in enumerate(CASES):
        d = base / f"data{i}"
        make.make(d, effect, params, seed=300 + i, labels=base / "labels.json", **op)
        t0 = time.perf_counter()
        r = run.analyse(d, base / f"out{i}", log=lambda s: None)
        wall = time.perf_counter() - t0
        print(f"{label:28s} {wall:8.1f} {r['simulations']:6d}  {r['verdict']} ({effect})")
    print(f"(one core: {sorted(os.sched_getaffinity(0))}; data and results in {base})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
