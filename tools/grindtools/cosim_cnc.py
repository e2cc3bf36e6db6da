"""./grind cosim --cnc PROGRAM.nc: the whole chain, a CNC over CAN driving the co-simulation.

    CNC emulator (grindtools.cnc, canopen over python-can)
        -> CAN (grind-canbus, the userspace bus, logged in candump format)
        -> grind-dynamicsd --cnc (the four CiA 402 drives, the structure, the effects)
        -> LCM -> grind-processd (the z-buffer and force model, unchanged)

Everything runs in the co-simulation's private network namespace (cosim.netns_command:
lo only).  The dynamics daemon writes the drives' demand of every interpolation period
(--cnc-log); grindtools.motion runs that motion offline through the same library, and the
run's records and surface are compared with it (lockstep: equal bit for bit).  docs/cnc.md
and docs/canopen.md.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from . import children, cosim, motion, native

BUS = "cnc"
PORT = 29536            # grind-canbus's default (docs/can.md); the namespace has its own lo
BUS_URL = f"socketcand:127.0.0.1:{PORT}/{BUS}"


def emulator_argv(programme: Path, out: Path, clock: str, period_ms: float) -> list[str]:
    """The CNC emulator's command line (`./grind cnc`), on this run's bus."""
    return [sys.executable, "-m", "grindtools", "cnc", str(programme), "--bus", BUS_URL,
            "--clock", clock, "--period-ms", f"{period_ms:g}", "--out", str(out)]


def inside(work: Path, build: Path, master: list[str], timeout_s: float,
           dyn_extra: list[str], checkpoints: bool = True) -> int:
    """In the namespace: the bus, both daemons (each logging what it sends: --log) and the
    master; writes run.json."""
    d = cosim.daemon_paths(build)
    hub_bin = build / "daemons" / "can" / "grind-canbus"
    env = dict(os.environ)
    env.pop("NOTIFY_SOCKET", None)
    procs: dict[str, subprocess.Popen] = {}
    t0 = time.monotonic()
    report: dict = {"bus": BUS_URL, "lcm_url": cosim.LCM_URL,
                    "namespace": "private (unshare --net), lo only"}
    hub_out = open(work / "canbus.txt", "w+")
    try:
        procs["grind-canbus"] = children.popen(
            [str(hub_bin), BUS, "--port", str(PORT), "--log", str(work / "can.log")],
            stdout=hub_out, stderr=subprocess.STDOUT, env=env)
        report["logs"] = {n: [str(work / f"{n.split('-')[1]}.lcmlog")]
                          for n in ("grind-processd", "grind-dynamicsd")}
        time.sleep(0.2)   # the hub listens
        ckdir = work / "checkpoints"
        ckdir.mkdir(exist_ok=True)
        with open(work / "processd.txt", "w") as po:
            procs["grind-processd"] = children.popen(
                [str(d["grind-processd"]), "--config", str(work / "run.conf"),
                 "--lcm-url", cosim.LCM_URL, "--surface-out", str(work / "surface.f64"),
                 "--status-out", str(work / "processd.json"),
                 "--log", report["logs"]["grind-processd"][0],
                 *(["--checkpoint-dir", str(ckdir), "--keep-checkpoints", "0"]
                   if checkpoints else [])], stdout=po, stderr=subprocess.STDOUT, env=env)
        with open(work / "dynamicsd.txt", "w") as do:
            procs["grind-dynamicsd"] = children.popen(
                [str(d["grind-dynamicsd"]), "--config", str(work / "run.conf"),
                 "--lcm-url", cosim.LCM_URL, "--record", str(work / "records.f64"),
                 "--status-out", str(work / "dynamicsd.json"), "--cnc", BUS_URL,
                 "--cnc-log", str(work / "cnc_periods.csv"),
                 "--log", report["logs"]["grind-dynamicsd"][0], *dyn_extra],
                stdout=do, stderr=subprocess.STDOUT, env=env)
        time.sleep(0.2)   # the drives' boot-up messages go out as they join the bus
        with open(work / "master.txt", "w") as mo:
            procs["master"] = children.popen([a.replace("{bus}", BUS_URL) for a in master],
                                               stdout=mo, stderr=subprocess.STDOUT, env=env)
        left = lambda: max(1.0, timeout_s - (time.monotonic() - t0))
        for name in ("master", "grind-dynamicsd"):
            try:
                procs[name].wait(left())
            except subprocess.TimeoutExpired:
                report["timeout"] = name
                cosim._stop(procs[name], signal.SIGTERM, 10)
        try:   # the dynamics daemon's STOP ends the process daemon
            procs["grind-processd"].wait(5)
        except subprocess.TimeoutExpired:
            cosim._stop(procs["grind-processd"], signal.SIGTERM, 10)
    finally:
        for name in ("master", "grind-dynamicsd", "grind-processd", "grind-canbus"):
            if name in procs:
                cosim._stop(procs[name], signal.SIGTERM, 10)
    hub_out.seek(0)
    lines = [ln for ln in hub_out.read().splitlines() if ln.startswith("{")]
    hub_out.close()
    report["canbus"] = json.loads(lines[-1]) if lines else None
    report["exit_status"] = {n: p.returncode for n, p in procs.items()}
    report["wall_s"] = time.monotonic() - t0
    (work / "run.json").write_text(json.dumps(report, indent=2) + "\n")
    return 0


def run(conf_text: str, work: Path, master: list[str], build: Path | None = None,
        timeout_s: float = 600, dyn_extra: list[str] = (), checkpoints: bool = True,
        grid: tuple[int, int] | None = None) -> dict:
    """Runs the chain with conf_text as the run configuration in work and master as the
    CNC ("{bus}" in it becomes the bus's URL); returns the facts: the records, the final
    heights, the motion, the daemons' status, the run report, and the offline run of the
    motion compared with them.  grid = (nx, ny) of the z-buffer (the heights' shape)."""
    build = build or cosim.build_dir()
    cosim.daemon_paths(build)
    if os.geteuid() != 0:
        raise cosim.CosimError("./grind cosim creates a private network namespace "
                               "(unshare --net) and needs root")
    work.mkdir(parents=True, exist_ok=True)
    (work / "run.conf").write_text(conf_text)
    argv = [sys.executable, "-m", "grindtools.cosim_cnc", "--inside", str(work), "--build",
            str(build), "--timeout-s", str(timeout_s), "--dyn-extra", json.dumps(list(dyn_extra)),
            "--master", json.dumps(list(master)), *([] if checkpoints else ["--no-checkpoints"])]
    env = dict(os.environ)
    env["PYTHONPATH"] = str(cosim.ROOT / "tools") + (":" + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    t0 = time.perf_counter()
    r = children.run(cosim.netns_command(argv), timeout=timeout_s + 90, env=env)
    wall = time.perf_counter() - t0
    if r.returncode != 0 or not (work / "run.json").exists():
        raise cosim.CosimError(f"the namespace runner failed ({r.returncode}): "
                               f"{r.stderr.strip()[-2000:]}")
    report = json.loads((work / "run.json").read_text())
    status = {}
    for n, f in (("grind-processd", "processd.json"), ("grind-dynamicsd", "dynamicsd.json")):
        p = work / f
        status[n] = json.loads(p.read_text()) if p.exists() else None
    facts = {"report": report, "status": status, "wall_s": wall, "records": None,
             "heights": None, "motion": None, "offline": None}
    rec_path = work / "records.f64"
    if rec_path.exists():
        facts["records"] = np.fromfile(rec_path, dtype=np.float64).reshape(-1, len(native.REC_COLS))
    if (work / "surface.f64").exists() and grid:
        facts["heights"] = np.fromfile(work / "surface.f64", dtype=np.float64).reshape(grid)
    if (work / "cnc_periods.csv").exists():
        facts["motion"] = motion.read(work / "cnc_periods.csv")
    facts["log"] = cosim.merge_logs(work, report, status, "lockstep",
                                    None if facts["records"] is None else len(facts["records"]))
    return facts


def compare_offline(conf_text: str, facts: dict, heights0: np.ndarray | None = None) -> dict:
    """The motion the drives followed, run offline (grindtools.motion), against the
    co-simulation: how many record doubles and surface cells differ, and by how much."""
    p = motion.poses(facts["motion"])
    rec, h, vol = motion.run_offline(conf_text, p, heights=heights0)
    got, hs = facts["records"], facts["heights"]
    out = {"steps_offline": int(len(rec)), "steps_cosim": None if got is None else int(len(got)),
           "removed_volume_offline_m3": vol}
    if got is not None and got.shape == rec.shape:
        diff = got.view(np.uint64) != rec.view(np.uint64)
        out["record_doubles_differing"] = int(diff.sum())
        out["record_max_abs_diff"] = {c: float(np.abs(got[:, i] - rec[:, i]).max(initial=0))
                                      for i, c in enumerate(native.REC_COLS)}
    if hs is not None and hs.shape == h.shape:
        out["surface_cells_differing"] = int((hs.view(np.uint64) != h.view(np.uint64)).sum())
        out["surface_max_abs_diff_m"] = float(np.abs(hs - h).max(initial=0))
    facts["offline"] = {"records": rec, "heights": h}
    return out


def _main(argv: list[str]) -> int:
    import argparse
    ap = argparse.ArgumentParser(prog="grindtools.cosim_cnc")
    ap.add_argument("--inside", type=Path, required=True)
    ap.add_argument("--build", type=Path, required=True)
    ap.add_argument("--timeout-s", type=float, default=600)
    ap.add_argument("--master", required=True)
    ap.add_argument("--dyn-extra", default="[]")
    ap.add_argument("--no-checkpoints", action="store_true")
    a = ap.parse_args(argv)
    return children.runner(a.inside, lambda: inside(
        a.inside, a.build, json.loads(a.master), a.timeout_s, json.loads(a.dyn_extra),
        not a.no_checkpoints))


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))


def cmd(args, cfg) -> int:
    """./grind cosim --cnc PROGRAM.nc --out DIR: the chain with the CNC emulator; DIR gets
    what ./grind sim --motion writes, the CAN log (can.log, candump format), the
    commanded trajectory and the emulator's summary, the drives' motion (cnc_periods.csv),
    the daemons' status and the comparison with the offline run of the motion."""
    import shutil
    import tempfile
    from . import outputs, plan
    from .config import ConfigError
    prog = Path(args.cnc)
    if not prog.is_file():
        raise ConfigError(f"--cnc {prog}: no such file (a G-code part programme; docs/cnc.md)")
    period_s = args.cnc_period_ms * 1e-3
    text, info, heights0 = plan.make(cfg)
    dt = info["si"]["dt_s"]
    ratio = period_s / dt
    if not (ratio >= 1 - 1e-9 and abs(ratio - round(ratio)) <= 1e-6 * ratio):
        raise ConfigError(f"--cnc-period-ms {args.cnc_period_ms:g}: the interpolation period must "
                          f"be a whole multiple of the time step grid.dt_s = {dt:g} s (the drives "
                          f"refuse it, SDO abort 0x06090030); set grid.dt_s, e.g. 1e-4")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".{out.name}.cnc-", dir=out.parent))
    master = emulator_argv(prog.resolve(), work / "cnc", args.cnc_clock, args.cnc_period_ms)
    try:
        facts = run(text, work, master, timeout_s=args.timeout_s,
                    grid=(info["nx"], info["ny"]))
    except cosim.CosimError as e:
        print(f"grind cosim: error: {e} (files kept in {work})", file=sys.stderr)
        return 1
    except BaseException:   # an interrupt: the chain is stopped, its staging goes
        shutil.rmtree(work, ignore_errors=True)
        raise
    rc = facts["report"]["exit_status"]
    failed = {n: c for n, c in rc.items() if c not in (0, None)}
    if facts["records"] is None or facts["motion"] is None or facts["heights"] is None:
        print(f"grind cosim: error: the chain left no records (exit status {rc}); files kept in "
              f"{work}", file=sys.stderr)
        return 1
    cmp = compare_offline(text, facts, heights0)
    summ = motion.summary(facts["records"], facts["status"]["grind-processd"]["removed_volume_m3"], dt)
    emu = work / "cnc" / "cnc.json"
    summ["cnc"] = {"programme": str(prog), "clock": args.cnc_clock,
                   "period_ms": args.cnc_period_ms, "bus": BUS_URL,
                   "drives": facts["status"]["grind-dynamicsd"].get("cnc"),
                   "emulator": json.loads(emu.read_text()) if emu.exists() else None,
                   "canbus": facts["report"].get("canbus"),
                   "offline": cmp, "exit_status": rc, "log": facts["log"]}
    summ["wall_time_s"] = facts["wall_s"]

    def write(tmp: Path) -> None:
        motion.write_outputs(tmp, cfg, info["si"], info["tau"], facts["records"],
                             facts["heights"], summ, ", CNC over CAN", not args.no_pictures)
        outputs.write_json(tmp / "status.json", {"daemons": facts["status"], "run": facts["report"]})
        for f in ("can.log", "cnc_periods.csv", "run.conf", "cosim.lcmlog", "master.txt"):
            if (work / f).exists():
                shutil.copy2(work / f, tmp / f)
        for f in ("trajectory.csv", "cnc.json"):
            if (work / "cnc" / f).exists():
                shutil.copy2(work / "cnc" / f, tmp / f)
    outputs.staged(out, write)
    shutil.rmtree(work, ignore_errors=True)
    same = cmp.get("record_doubles_differing") == 0 and cmp.get("surface_cells_differing") == 0
    for line in cosim.log_warnings(facts["log"]):
        print(f"grind cosim: warning: {line}", file=sys.stderr)
    if not args.quiet:
        d = summ["cnc"]["drives"] or {}
        print(f"cosim --cnc: {summ['steps']} steps, {d.get('syncs', 0)} SYNCs of "
              f"{args.cnc_period_ms:g} ms in {facts['wall_s']:.1f} s; removed "
              f"{summ['removed_volume_mm3']:.3f} mm^3; offline run of the motion: "
              f"{'the same, bit for bit' if same else 'DIFFERS: ' + json.dumps(cmp)} -> {out}/")
    if failed:
        msg = (facts["status"].get("grind-dynamicsd") or {}).get("message", "")
        print(f"grind cosim: error: exit status {failed}: {msg} (see {out}/master.txt, "
              f"{out}/status.json)", file=sys.stderr)
        return 1
    return 0 if same else 1
