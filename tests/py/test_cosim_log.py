"""The co-simulation's log check (grindtools.cosim.merge_logs, docs/cosim.md "The log"): the
daemons' own logs merged in time order into one cosim.lcmlog that Python's lcm.EventLog
reads, and everything missing named: an event a daemon logged but its file lacks, a write
that failed, a step or a period without its message.  Synthetic logs written here, with
the counts each daemon would report; no daemon runs (no root needed), but the message
bindings must be built (build/lcmtypes/python)."""

from __future__ import annotations

import struct
import sys
from pathlib import Path

import pytest

from conftest import COSIM_BUILD

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.skipif(COSIM_BUILD is None, reason="the LCM bindings are not built")

CHANNELS = ["GRIND_AXIS_STATE", "GRIND_PROCESS_FORCE", "GRIND_STATUS", "GRIND_RUN_CONTROL",
            "GRIND_SURFACE"]


def msgs():
    sys.path.insert(0, str(COSIM_BUILD / "lcmtypes" / "python"))
    from grindmsg import axis_state_t, daemon_status_t, process_force_t
    return axis_state_t, process_force_t, daemon_status_t


def write(path: Path, events: list[tuple[int, str, bytes]], cut: int = 0) -> None:
    """An LCM log file as the format states it (lcmlog.HEADER), cut bytes short."""
    b = bytearray()
    for i, (ut, ch, data) in enumerate(events):
        c = ch.encode()
        b += struct.pack(">IqqII", 0xEDA1DA01, i, ut, len(c), len(data)) + c + data
    path.write_bytes(bytes(b[:len(b) - cut]))


def axis(step: int, ut: int):
    a = msgs()[0]()
    a.step = step
    a.omega_rad_per_s = 100.0
    return (ut, "GRIND_AXIS_STATE", a.encode())


def force(step: int, ut: int):
    f = msgs()[1]()
    f.step = step
    return (ut, "GRIND_PROCESS_FORCE", f.encode())


def status(ut: int):
    return (ut, "GRIND_STATUS", msgs()[2]().encode())


def daemon_status(events: list, failed: int = 0, error: str = "") -> dict:
    """The final status a daemon would write of a log it was handed these events for."""
    per = {c: sum(1 for e in events if e[1] == c) for c in CHANNELS}
    n = len(events)
    return {"log": {"events": n, "written": n - failed, "failed": failed, "waits": 0,
                    "wait_max_us": 0.0, "error": error, "channels": per}}


def lockstep_logs(n: int):
    """n steps: the dynamics daemon's axis state of step k at 10 k + 1 us, the process
    daemon's force at 10 k + 5; a status of each every 25 steps."""
    dyn = [axis(k, 10 * k + 1) for k in range(n)] + [status(250 * j + 2) for j in range(n // 25)]
    proc = [force(k, 10 * k + 5) for k in range(n)] + [status(250 * j + 3) for j in range(n // 25)]
    return sorted(dyn), sorted(proc)


def merge(work: Path, dyn, proc, mode="lockstep", total=None, segments=None, statuses=None,
          logs=None, ended_early=False):
    from grindtools import cosim
    write(work / "dynamicsd.lcmlog", dyn)
    write(work / "processd.lcmlog", proc)
    report = {"logs": logs or {"grind-processd": [str(work / "processd.lcmlog")],
                               "grind-dynamicsd": [str(work / "dynamicsd.lcmlog")]},
              "transport": "lcm"}
    st = statuses or {"grind-processd": daemon_status(proc), "grind-dynamicsd": daemon_status(dyn)}
    return cosim.merge_logs(work, report, st, mode, total, segments, ended_early)


def test_a_complete_log_merges_in_time_order_and_reads_back(tmp_path):
    import lcm
    dyn, proc = lockstep_logs(100)
    r = merge(tmp_path, dyn, proc, total=100)
    assert r["complete"] and r["problems"] == [] and r["events"] == len(dyn) + len(proc), r
    assert r["channels"] == {"GRIND_AXIS_STATE": 100, "GRIND_PROCESS_FORCE": 100,
                             "GRIND_STATUS": 8}
    ev = list(lcm.EventLog(str(tmp_path / "cosim.lcmlog"), "r"))
    assert [e.eventnum for e in ev] == list(range(208))
    assert [e.timestamp for e in ev] == sorted(e[0] for e in dyn + proc)
    # axis state k, then its force, then axis state k + 1
    steps = [(e.channel[6], msgs()[0 if e.channel == "GRIND_AXIS_STATE" else 1].decode(e.data).step)
             for e in ev if e.channel != "GRIND_STATUS"]
    assert steps[:4] == [("A", 0), ("P", 0), ("A", 1), ("P", 1)]


def test_a_daemons_own_order_is_kept_whatever_its_clock_did(tmp_path):
    import lcm
    dyn, proc = lockstep_logs(4)
    dyn = [axis(0, 10), axis(1, 30), axis(2, 20), axis(3, 40)]   # the clock stepped back
    proc = [force(0, 15), force(1, 35), force(2, 36), force(3, 45)]
    r = merge(tmp_path, dyn, proc, total=4)
    assert r["complete"], r
    ev = list(lcm.EventLog(str(tmp_path / "cosim.lcmlog"), "r"))
    a = [msgs()[0].decode(e.data).step for e in ev if e.channel == "GRIND_AXIS_STATE"]
    assert a == [0, 1, 2, 3]


def test_missing_events_and_steps_are_named(tmp_path):
    dyn, proc = lockstep_logs(100)
    st = {"grind-processd": daemon_status(proc), "grind-dynamicsd": daemon_status(dyn)}
    lost = [e for e in dyn if e[1] == "GRIND_AXIS_STATE"
            and msgs()[0].decode(e[2]).step in range(40, 45)]
    r = merge(tmp_path, [e for e in dyn if e not in lost], proc, total=100, statuses=st)
    assert not r["complete"]
    assert ("grind-dynamicsd: its log dynamicsd.lcmlog holds 95 GRIND_AXIS_STATE events, it "
            "logged 100") in r["problems"], r["problems"]
    assert ("steps without an axis state in the log: 5 (the first: 40); without a force: 0 "
            "(of 100)") in r["problems"], r["problems"]
    # a write that failed (the daemon's own count), though the file looks whole
    st = {"grind-processd": daemon_status(proc, failed=3, error="writing the log: Input/output "
                                                              "error"),
          "grind-dynamicsd": daemon_status(dyn)}
    r = merge(tmp_path, dyn, proc, total=100, statuses=st)
    assert r["problems"] == [f"grind-processd: 3 of its {len(proc)} events were not written to "
                             "its log processd.lcmlog (writing the log: Input/output error)"]
    # the programme had 120 steps: the last 20 are in no file
    r = merge(tmp_path, dyn, proc, total=120)
    assert r["problems"] == ["steps without an axis state in the log: 20 (the first: 100); "
                             "without a force: 20 (the first: 100) (of 120)"]
    # a damaged file (the last event cut): named
    st = {"grind-processd": daemon_status(proc), "grind-dynamicsd": daemon_status(dyn)}
    from grindtools import cosim
    write(tmp_path / "dynamicsd.lcmlog", dyn, cut=7)
    write(tmp_path / "processd.lcmlog", proc)
    r = cosim.merge_logs(tmp_path, {"logs": {"grind-processd": [str(tmp_path / "processd.lcmlog")],
                                             "grind-dynamicsd": [str(tmp_path / "dynamicsd.lcmlog")]}},
                         st, "lockstep", 100)
    assert any(p.startswith("grind-dynamicsd: its log dynamicsd.lcmlog is damaged: the last "
                            "event") for p in r["problems"]), r["problems"]


def test_a_killed_incarnations_cut_tail_is_a_note(tmp_path):
    # a process daemon killed at step 60 (its file cut inside its last event), restarted
    # from step 50: the steps are all there, the cut event is noted, not a problem
    dyn, proc = lockstep_logs(100)
    first = [e for e in proc if e[1] != "GRIND_PROCESS_FORCE" or msgs()[1].decode(e[2]).step < 60]
    second = [e for e in proc if e[1] != "GRIND_PROCESS_FORCE" or msgs()[1].decode(e[2]).step >= 50]
    write(tmp_path / "processd.lcmlog", first, cut=11)
    from grindtools import cosim
    write(tmp_path / "processd-1.lcmlog", second)
    write(tmp_path / "dynamicsd.lcmlog", dyn)
    report = {"logs": {"grind-processd": [str(tmp_path / "processd.lcmlog"),
                                          str(tmp_path / "processd-1.lcmlog")],
                       "grind-dynamicsd": [str(tmp_path / "dynamicsd.lcmlog")]}}
    st = {"grind-processd": daemon_status(second), "grind-dynamicsd": daemon_status(dyn)}
    r = cosim.merge_logs(tmp_path, report, st, "lockstep", 100)
    assert r["complete"], r
    assert any(n.startswith("grind-processd: processd.lcmlog (") and "(killed)" in n
               and "is cut short" in n and n.endswith("left out") for n in r["notes"]), r["notes"]


def test_real_time_periods_and_forces(tmp_path):
    # segments [0, 20) and [20, 45), 8 steps a period: axis states at 0 8 16 | 20 28 36 44
    seg = [(0, 20), (20, 45)]
    starts = [0, 8, 16, 20, 28, 36, 44]
    dyn = [axis(s, 100 * i + 1) for i, s in enumerate(starts)]
    proc = [force(k, 100 * k + 50) for k in range(7)]
    st = {"grind-processd": daemon_status(proc),
          "grind-dynamicsd": dict(daemon_status(dyn), rt_steps_per_period=8)}
    r = merge(tmp_path, dyn, proc, mode="realtime", segments=seg, statuses=st)
    assert r["complete"], r
    dyn2 = [e for e in dyn if msgs()[0].decode(e[2]).step != 28]
    proc2 = [e for e in proc if msgs()[1].decode(e[2]).step not in (2, 3)]
    st = {"grind-processd": daemon_status(proc2),
          "grind-dynamicsd": dict(daemon_status(dyn2), rt_steps_per_period=8)}
    r = merge(tmp_path, dyn2, proc2, mode="realtime", segments=seg, statuses=st)
    assert r["problems"] == ["periods without an axis state in the log: 1 (the first: 28) (of 7)",
                             "grind-processd: processd.lcmlog: periods without a force: 2 (the "
                             "first: 2)"], r["problems"]
