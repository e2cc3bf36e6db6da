"""./grind gap MEASURED... --out DIR: the command, one dataset in process or several on
Dask distributed (a local cluster of one single-threaded worker per core, or
--scheduler ADDRESS), each with its own folder DIR/NAME and one table of all."""

from __future__ import annotations

import argparse
import csv
import os
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "gap", help="find where simulation and measurement disagree and name the missing effect",
        description="Compares measured passes (a measured-dataset folder, docs/gapdata.md; "
        "a ./grind cosim LCM log or run folder; a ./grind sim run folder) with the same passes "
        "simulated on the nominal model of their metadata, localises the gap, fits each "
        "candidate effect, names the one that removes the held-out gap (or none), and writes "
        "gap.json, model.toml and pictures (docs/gap.md).")
    p.add_argument("measured", nargs="+", help="dataset folders, LCM logs or run folders")
    p.add_argument("--out", required=True, help="output folder (one subfolder per dataset "
                   "when there are several)")
    p.add_argument("--config", action="append", default=[], metavar="FILE",
                   help="a ./grind sim config whose [force], [machine], [effects], [filter] "
                   "replace the metadata's nominal model (repeatable)")
    p.add_argument("--machine", default=None, metavar="FILE",
                   help="a machine file (docs/machine.md) instead of the metadata's modes")
    p.add_argument("--scheduler", default=None, help="address of a Dask scheduler "
                   "(default: a local cluster when there are several datasets)")
    p.add_argument("--workers", type=int, default=0, help="local cluster workers (default: cores)")
    p.set_defaults(func=cmd_gap)


def _one(path: str, out: str, config_files=(), machine=None) -> dict:
    from .. import config as cfgmod
    from . import run
    from .dataset import DatasetError
    try:
        return run.analyse(path, out, config_files=config_files, machine_file=machine)
    except (DatasetError, cfgmod.ConfigError) as e:
        return {"dataset": path, "error": str(e)}


def cmd_gap(args: argparse.Namespace) -> int:
    from .dataset import DatasetError
    if not args.out.strip():
        print("grind gap: error: --out is empty: name an output folder", file=sys.stderr)
        return 2
    out = Path(args.out)
    if len(args.measured) == 1 and not args.scheduler:
        try:
            from . import run
            run.analyse(args.measured[0], out, config_files=args.config,
                        machine_file=args.machine)
        except DatasetError as e:
            print(f"grind gap: error: {e}", file=sys.stderr)
            return 2
        return 0
    names = [Path(m).name or Path(m).resolve().name for m in args.measured]
    if len(set(names)) != len(names):
        print("grind gap: error: two inputs share a folder name: " + ", ".join(names),
              file=sys.stderr)
        return 2
    from distributed import Client, LocalCluster, as_completed
    cluster = None
    if args.scheduler:
        client = Client(args.scheduler)
    else:
        n = args.workers or os.cpu_count() or 1
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
    results = []
    try:
        futs = {client.submit(_one, m, str(out / nm), args.config, args.machine, pure=False): m
                for m, nm in zip(args.measured, names)}
        for fut in as_completed(futs):
            try:
                r = fut.result()
            except Exception as e:            # a crashed analysis is recorded, the rest go on
                r = {"dataset": futs[fut], "error": f"{type(e).__name__}: {e}"}
            results.append(r)
            msg = r.get("error") or (f"verdict {r['verdict']}, gap {r['gap_before']:.3g} -> "
                                     f"{r['gap_after']:.3g} {r['gap_unit']}, {r['wall_s']:.0f} s")
            print(f"gap: [{len(results)}/{len(futs)}] {futs[fut]}: {msg}", file=sys.stderr,
                  flush=True)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    out.mkdir(parents=True, exist_ok=True)
    cols = ["dataset", "verdict", "gap_before", "gap_after", "noise_floor", "gap_unit", "wall_s",
            "error"]
    with open(out / "gaps.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in sorted(results, key=lambda r: r["dataset"]):
            w.writerow({c: r.get(c, "") for c in cols})
    print(f"gap: {len(results)} datasets; table in {out / 'gaps.csv'}", file=sys.stderr)
    return 1 if any("error" in r for r in results) else 0
