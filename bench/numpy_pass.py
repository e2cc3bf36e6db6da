"""numpy_pass.py -- the paper's model in plain numpy, for one reference pass: the baseline
that bench/bench_sim.py times `./grind sim` against (issue: "one pass end to end ... >= 3x
faster than the numpy implementation measured in the same run").

  .venv/bin/python bench/numpy_pass.py [--out DIR] [--check]

What a user with numpy and the paper would write, independently of libgrind (it imports
nothing of it): the z-buffer as a float64 array [nx, ny] (dx = 1 mm along X, dy = 0.01 mm
along Y) of the 260 x 210 mm block, the 400 x 57 mm wheel at X = 0, a = 0.01 mm, Vw =
5 m/min, 1322 rpm, dt = dy / Vw, rigid contact; one Python iteration per step, each step
vectorised over the wheel's footprint (the rows ahead of the lowest point within the arc's
reach, about 200, times the 57 columns):

- the wheel's height over each row (a circle of radius R about the lowest point), the
  segments cut down to it and their shortening (§2.2; eq. 6 summed over a column is the
  column's sum of shortenings times dx dy);
- per traverse strip (a column) eqs. 2-5 and 1 with the equivalent chip thickness
  (docs/model.md, "Force"): MRR_j = dV_j / dt, h_j = MRR_j / (dx Vs),
  fn_j = K h_ref^n h_j^(1-n) dx, ft_j = fn_j / mu;
- each element's force projected at its contact angle (eq. 7) onto Y and Z.

It records Fn, Ft, Fy, Fz and the MRR per step and writes them (np.savetxt) with the final
surface (np.save) to --out; --check prints the mid-pass Fn beside eq. 13's.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

K = 25.99e9            # J/m^3 (Table 2: 25.99 J/mm^3)
N_EXP = 0.11569        # Table 2
MU = 1.8572            # Table 2
H_REF = 1e-3           # m: the paper's K is for lengths in mm (docs/model.md)
R = 0.2                # m, wheel radius (400 mm)
B = 0.057              # m, wheel width
L, W = 0.260, 0.210    # m, workpiece length (Y) and width (X)
DX, DY = 1e-3, 1e-5    # m
A = 1e-5               # m, infeed
VW = 5.0 / 60          # m/s
VS = math.pi * 2 * R * 1322 / 60   # m/s


def run() -> tuple[np.ndarray, np.ndarray]:
    nx, ny = round(W / DX), round(L / DY)
    cols = round(B / DX)
    h = np.zeros((nx, ny))                     # heights, m (top face at 0)
    dt = DY / VW
    reach = math.sqrt(R * R - (R - 2 * A) ** 2)           # the arc's reach, with margin
    half = int(math.ceil(reach / DY)) + 2
    y_row = (np.arange(ny) + 0.5) * DY
    z_bottom = -A
    y0 = -reach                                 # the lowest point enters before the block
    steps = int(math.ceil((L + 2 * reach) / (VW * dt)))
    rec = np.zeros((steps, 5))                  # fn, ft, fy, fz, mrr
    eps = 1 - N_EXP
    for k in range(steps):
        yc = y0 + (k + 1) * VW * dt
        # the rows ahead of the lowest point within the arc's reach: behind it the wheel
        # rises over what its lowest point has already cut (one pass at one depth)
        i0 = max(0, int(yc / DY))
        i1 = min(ny, int((yc + reach) / DY) + 2)
        if i1 <= i0:
            continue
        d = y_row[i0:i1] - yc
        zw = z_bottom + R - np.sqrt(R * R - d * d)  # the wheel over each row
        seg = h[:cols, i0:i1]
        dz = np.maximum(seg - zw, 0.0)              # shortening of each segment
        seg -= dz                                   # cut to the wheel
        dzs = dz.sum(axis=1)
        dv = dzs * (DX * DY)                        # per column (eq. 6 summed)
        mrr = dv / dt                               # eq. 2
        fn_j = K * H_REF ** N_EXP * np.power(mrr / (DX * VS), eps) * DX   # eqs. 4, 3, 5, 1
        ft_j = fn_j / MU
        # eq. 7: each element's share of its strip's force at its contact angle
        sb = d / R
        cb = np.sqrt(1 - sb * sb)
        share = np.divide(fn_j, dzs, out=np.zeros_like(dzs), where=dzs > 0)
        pn = share @ dz                             # normal force per row
        pt = pn / MU
        fy = float(pn @ sb + pt @ cb)
        fz = float(pn @ cb - pt @ sb)
        rec[k] = (fn_j.sum(), ft_j.sum(), fy, fz, mrr.sum())
    return rec, h


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--check", action="store_true")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    rec, h = run()
    t1 = time.perf_counter()
    if a.out:
        a.out.mkdir(parents=True, exist_ok=True)
        np.savetxt(a.out / "forces.csv", rec, fmt="%.9g", delimiter=",",
                   header="fn_N,ft_N,fy_N,fz_N,mrr_m3_per_s", comments="")
        np.save(a.out / "surface.npy", h.astype(np.float32))
    if a.check:
        fn13 = K * B * H_REF ** N_EXP * (VW * A / VS) ** (1 - N_EXP)
        mid = rec[len(rec) // 2, 0]
        print(f"numpy_pass: {len(rec)} steps in {t1 - t0:.2f} s; Fn mid-pass {mid:.2f} N, "
              f"eq. 13 {fn13:.2f} N ({100 * (mid / fn13 - 1):+.3f} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
