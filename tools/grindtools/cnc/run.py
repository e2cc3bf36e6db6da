"""One run of a part programme: read and check it, boot and configure the drives, plan
from where they are, run the cycles, stop, write what was commanded.

The order is chosen so that nothing moves before everything is known to be right: the
programme is read (and refused) before the bus is opened; the plan is made (and refused:
a target beyond the software limits, a speed beyond the spindle's) from the drives' start
positions before any drive is enabled.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np

from . import gcode, limits as limmod, plan as planmod
from .errors import CncError, CncFault
from .master import AXES, DEFAULT_IDS, EDS, Master, log_stderr

CSV_HEADER = ("k,t_s,x_mm,y_mm,z_mm,spindle_rpm,x_inc,y_inc,z_inc,spindle_inc_s,"
              "x_fb_inc,y_fb_inc,z_fb_inc,spindle_fb_inc_s,line")


def write_trajectory(path: Path, plan: planmod.Plan, cycles: int,
                     fb: np.ndarray | None = None) -> None:
    """trajectory.csv: one row per SYNC of the programme (k = 0 .. cycles-1): the
    commanded position (mm, %.7f: the 0.1 um increment is exact) and spindle speed (rpm),
    the increments sent, what the drives reported in the TPDO2 answering that SYNC (empty
    when none came), and the programme line."""
    inc = plan.pos_inc()[:cycles]
    spd = plan.spindle_inc_s()[:cycles]
    t = plan.t_s[:cycles]
    with path.open("w") as f:
        f.write(CSV_HEADER + "\n")
        for k in range(cycles):
            p = plan.pos_mm[k]
            fbk = ["" if fb is None or fb[k, j] == np.iinfo(np.int64).min else str(int(fb[k, j]))
                   for j in range(4)]
            f.write(f"{k},{t[k]:.6f},{p[0]:.7f},{p[1]:.7f},{p[2]:.7f},{plan.rpm[k]:.4f},"
                    f"{inc[k, 0]},{inc[k, 1]},{inc[k, 2]},{spd[k]},{','.join(fbk)},"
                    f"{int(plan.line[k])}\n")


def write_timing(path: Path, m: Master, n0: int, cycles: int) -> None:
    """timing.csv: per SYNC of the programme, when it was sent (s after the first) and
    each node's TPDO1/TPDO2 latency (us; empty when none came)."""
    c = m.cycler
    t0 = c.sync_t[n0]
    cols = [f"{a}_tpdo{p}_us" for a in AXES for p in m.tpdos]
    with path.open("w") as f:
        f.write("k,sync_t_s," + ",".join(cols) + "\n")
        for k in range(cycles):
            n = n0 + k
            vals = []
            for a in m.arrivals:
                vals.append(f"{(a[n] - c.sync_t[n]) * 1e6:.1f}" if len(a) > n else "")
            f.write(f"{k},{c.sync_t[n] - t0:.6f}," + ",".join(vals) + "\n")


def _staged(out: Path, write: Callable[[Path], None]) -> None:
    from ..outputs import staged
    staged(out, write)


def run(programme_path: str | Path, bus_url: str, out_dir: str | Path, *,
        period_ms: float = 2.0, clock: str = "drives", limits_path: str | Path | None = None,
        timeout_s: float | None = None, ids=DEFAULT_IDS, eds: str | Path = EDS,
        progress: bool | None = None, log: Callable[[str], None] = log_stderr,
        hook: Callable[[str], None] | None = None, pdos: str = "standard",
        rt_priority: int = 0) -> dict:
    """Runs the part programme at programme_path on the drives at bus_url and writes
    out_dir/trajectory.csv, timing.csv and cnc.json; returns the summary (cnc.json).

    Raises ProgrammeError (outside the subset or the limits; nothing sent, nothing
    written), CncError (the bus or a node: nothing moved), CncFault (stopped while
    running: quick stop, drives disabled; the files are written, the summary is in the
    exception).  progress: a tqdm bar (None: on a terminal only).  hook("motion") is
    called just before the programme's first cycle, hook("stopped") after its last (or
    the fault): e.g. to read the bus load of the cycles alone.  rt_priority > 0: the
    emulator's threads (the bus's receiver, the cycle, the heartbeat) run SCHED_FIFO at
    that priority (root or CAP_SYS_NICE), the calling thread's policy is restored after."""
    t_wall0 = time.monotonic()
    programme_path = Path(programme_path)
    out = Path(out_dir)
    lim = limmod.load(limits_path)
    commands = gcode.read(programme_path)
    period_s = period_ms / 1000.0
    m = Master(bus_url, period_s, clock, lim, ids=ids, eds=eds, timeout_s=timeout_s, pdos=pdos)
    summary: dict = {
        "programme": str(programme_path), "bus": bus_url, "period_ms": period_ms,
        "clock": clock, "pdos": pdos, "rt_priority": rt_priority,
        "node_ids": dict(zip(AXES, m.ids)),
        "master_id": lim.drives.master_id,
        "limits_source": lim.source, "limits": lim.table,
    }
    plan = None
    n0 = None
    sent = 0
    fault = None
    end_vel = None
    switch = sys.getswitchinterval()
    sched = _realtime(rt_priority)
    try:
        m.connect()
        summary["drives"] = m.boot()
        start_mm = [v / planmod.INC_PER_MM for v in m.start_inc[:3]]
        start_rpm = m.start_inc[3] * 60.0 / planmod.SPINDLE_INC_PER_REV
        plan = planmod.make(commands, start_mm, lim, period_s, str(programme_path), start_rpm)
        for w in plan.warnings:
            log(f"cnc: warning: {w}")
        summary["configured"] = m.configure()
        # the cycle thread and the notifier share the GIL: hand it over often
        sys.setswitchinterval(min(switch, period_s / 10))
        m.start()
        m.enable()
        if m.fault_event.is_set():
            raise CncFault(m.fault_cause or "fault while enabling")
        if hook:
            hook("motion")
        m.cycler.load(np.column_stack([plan.pos_inc(), plan.spindle_inc_s()]))
        fault = _monitor(m, plan, progress, log, programme_path.name)
        if hook:
            hook("stopped")
        n0 = m.cycler.plan_n0
        sent = m.cycler.k
        if fault is None:
            _settle(m)
            m.disable()
            end_vel = m.velocities()
            m.release()
        else:
            log(f"cnc: stopping: {fault}")
            _stop(m, log)
    except KeyboardInterrupt:
        fault = "interrupted"
        _stop(m, log)
        n0, sent = (m.cycler.plan_n0, m.cycler.k) if m.cycler else (None, 0)
    except CncFault as e:
        fault = e.cause
        _stop(m, log)
    finally:
        sys.setswitchinterval(switch)
        if sched is not None:
            os.sched_setscheduler(0, *sched)
        # a drive-side trouble first seen while stopping is reported too
        _drain(m, log)
        timing = m.timing(n0, n0 + sent) if n0 is not None and sent else None
        fb = _feedback(m, n0, sent) if n0 is not None else None
        states = m.states()
        m.close()
    summary.update({
        "cycles": plan.cycles if plan is not None else 0,
        "cycles_sent": sent,
        "duration_s": (plan.cycles - 1) * period_s if plan is not None else 0.0,
        "wall_time_s": time.monotonic() - t_wall0,
        "start_mm": dict(zip(AXES[:3], map(float, plan.pos_mm[0]))) if plan is not None else None,
        "end_mm": dict(zip(AXES[:3], map(float, plan.pos_mm[sent - 1]))) if sent else None,
        "blocks": len(plan.blocks) if plan is not None else 0,
        "strokes": [s.__dict__ for s in plan.strokes] if plan is not None else [],
        "warnings": plan.warnings if plan is not None else [],
        "emcy": [{k: v for k, v in e.items() if k != "t_mono"} for e in m.emcys],
        "faults": [fault] if fault else [],
        "ok": fault is None,
        "error": fault,
        "end_states": states,
        "end_velocity_inc_s": end_vel,
        "timing": timing,
    })
    if plan is not None and sent:
        def write(tmp: Path) -> None:
            write_trajectory(tmp / "trajectory.csv", plan, sent, fb)
            write_timing(tmp / "timing.csv", m, n0, sent)
            (tmp / "cnc.json").write_text(json.dumps(summary, indent=1) + "\n")
        _staged(out, write)
    if fault is not None:
        raise CncFault(fault, summary)
    return summary


def _stop(m: Master, log: Callable[[str], None]) -> None:
    """A fault's stop: quick stop (if the drives were enabled), then the drives released
    as at a normal end; a drive that is gone cannot be, which is said and not raised."""
    try:
        if m.armed and m.cycler is not None:
            m.quick_stop()
        if m.cycler is not None:
            m.release()
    except CncError as e:
        log(f"cnc: {e}")


def _realtime(priority: int):
    """SCHED_FIFO at priority for this thread and the threads it starts from now on;
    returns the policy to restore (None: nothing changed)."""
    if not priority:
        return None
    old = (os.sched_getscheduler(0), os.sched_getparam(0))
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as e:
        raise CncError(f"--rt-priority {priority}: {e.strerror or e} (SCHED_FIFO needs root or "
                       f"CAP_SYS_NICE; priorities 1..{os.sched_get_priority_max(os.SCHED_FIFO)})") \
            from None
    return old


def _monitor(m: Master, plan: planmod.Plan, progress: bool | None,
             log: Callable[[str], None], label: str) -> str | None:
    """Runs while the cycle thread sends the plan: the progress bar, the events as they
    happen, the drives' heartbeats (wall clock).  Returns the fault's cause or None."""
    from tqdm import tqdm
    bar = tqdm(total=plan.cycles, unit="cyc", desc=f"cnc {label}", file=sys.stderr,
               disable=(not sys.stderr.isatty()) if progress is None else not progress,
               leave=False, mininterval=0.2)
    emit = bar.write if not bar.disable else log
    hb_limit = 3 * m.L.drives.heartbeat_ms / 1000.0 + 0.1
    try:
        while True:
            _drain(m, emit)
            if m.fault_event.is_set():
                return m.fault_cause
            if m.cycler.error:
                return m.cycler.error
            now = time.monotonic()
            if m.clock == "wall":
                for i in range(4):
                    if m.hb_last[i] and now - m.hb_last[i] > hb_limit:
                        m.fault(f"{m.name(i)}: no heartbeat for {now - m.hb_last[i]:.2f} s "
                                f"(0x1017 = {m.L.drives.heartbeat_ms} ms)", i)
                sent = len(m.cycler.sync_t)
                behind = int(m.timeout_s / m.T)
                if sent > behind + 1 and min(len(a) for a in m.arrivals) < sent - behind:
                    m.fault(f"no TPDO for {m.timeout_s:g} s from {m.silent(sent - behind)}")
            bar.n = m.cycler.k
            bar.refresh()
            if m.cycler.plan_done.is_set():
                return None
            m.fault_event.wait(0.02)
    finally:
        bar.close()


def _settle(m: Master) -> None:
    """After the last setpoint: until every node's TPDOs answered it (up to the time-out)."""
    c = m.cycler
    want = len(c.sync_t) + 2
    end = time.monotonic() + max(m.timeout_s, 0.1)
    while min(len(a) for a in m.arrivals) < want and time.monotonic() < end:
        time.sleep(m.T)


def _drain(m: Master, emit: Callable[[str], None]) -> None:
    while True:
        try:
            ev = m.events.get_nowait()
        except Exception:
            return
        emit(f"cnc: {ev.text}")


def _feedback(m: Master, n0: int, cycles: int) -> np.ndarray:
    """[cycles, 4]: the TPDO2 value answering SYNC n0 + k (position; spindle: velocity),
    int64 min where none came."""
    fb = np.full((cycles, 4), np.iinfo(np.int64).min, dtype=np.int64)
    for i in range(4):
        vals = m.fb[i][n0:n0 + cycles]
        fb[:len(vals), i] = vals
    return fb


def dry_run(programme_path: str | Path, out_dir: str | Path, *, start_mm=(0.0, 0.0, 0.0),
            period_ms: float = 2.0, limits_path: str | Path | None = None) -> dict:
    """The plan alone (no bus): out_dir/trajectory.csv and cnc.json as a run would write
    them without the drives' feedback, from start_mm."""
    lim = limmod.load(limits_path)
    commands = gcode.read(programme_path)
    plan = planmod.make(commands, start_mm, lim, period_ms / 1000.0, str(programme_path))
    summary = {"programme": str(programme_path), "bus": None, "period_ms": period_ms,
               "clock": "dry-run", "cycles": plan.cycles, "cycles_sent": 0,
               "duration_s": (plan.cycles - 1) * period_ms / 1000.0,
               "start_mm": dict(zip(AXES[:3], map(float, plan.pos_mm[0]))),
               "end_mm": dict(zip(AXES[:3], map(float, plan.pos_mm[-1]))),
               "blocks": len(plan.blocks), "strokes": [s.__dict__ for s in plan.strokes],
               "warnings": plan.warnings, "emcy": [], "faults": [], "ok": True,
               "limits_source": lim.source, "limits": lim.table}

    def write(tmp: Path) -> None:
        write_trajectory(tmp / "trajectory.csv", plan, plan.cycles)
        (tmp / "cnc.json").write_text(json.dumps(summary, indent=1) + "\n")
    _staged(Path(out_dir), write)
    return summary
