"""The co-simulation in soft real-time mode (./grind cosim --mode realtime, docs/cosim.md):
a run of about 2 s at 1 kHz completes on an idle machine without losing a message, its
deadline-miss counter agrees with the wake-up latencies the daemon measured, and a daemon
killed with SIGKILL mid-run is detected by the other within 10 periods, which ends in the
safe state (feed hold and wheel retract, or the process no longer cutting).

Like test_cosim.py: needs root (a private network namespace per run, lo only) and the
daemons built (GRIND_BUILD, else build/, else build-lcm/)."""

from __future__ import annotations

import json
import sys
import textwrap
from pathlib import Path

import pytest

from conftest import (COSIM_BUILD, SKIP_TIMING_IF_SANITIZED, check_hostile_counts, cosim_marks,
                      run_json_script)

ROOT = Path(__file__).resolve().parents[2]


BUILD = COSIM_BUILD
pytestmark = cosim_marks(120) + [SKIP_TIMING_IF_SANITIZED]   # real time at 1 kHz

# Two strokes of 75 mm on the 57 mm wide workpiece (the default wheel and grid): 15,990
# steps of dt = 0.12 ms, 8 per 1 ms period, so about 2,000 periods = 2 s at 1 kHz.
OVERRIDES = {"workpiece.length_mm": 75.0, "workpiece.width_mm": 57.0, "programme.passes": 2}
PERIOD_US = 1000
HOLD_MS = 45.0     # the daemons' default hold limit (docs/cosim.md, "Real time")

SCRIPT = textwrap.dedent("""
    import json, sys
    from pathlib import Path
    from grindtools import config, cosim
    args = json.loads(sys.argv[1])
    import numpy as np
    from grindtools import sim
    cfg = config.load([], [("test", k, v) for k, v in args["overrides"].items()])
    facts = cosim.run(cfg, Path(args["work"]), Path(args["build"]), timeout_s=60,
                      mode="realtime", period_us=args["period_us"], kill=args["kill"],
                      kill_after_s=args["kill_after_s"], hold_periods=args["hold"],
                      restart_in_stroke=args["restart_in_stroke"], restart_delay_s=0.4,
                      fuzz=args["fuzz"], stall=args["stall"], hostile=args["hostile"])
    steps = None if facts["records"] is None else int(facts["records"].shape[0])
    total = facts["info"]["total_steps"]
    same_surface = same_poses = None
    if args["compare"] and facts["heights"] is not None:
        offline = sim.run(cfg, progress=False)
        h0 = offline.heights_m
        h = facts["heights"]
        same_surface = bool(np.array_equal(h.view(np.uint64), h0.view(np.uint64)))
        # what of a real-time record does not depend on when a force arrived: time and
        # pose (on the rigid machine the commanded path), the structure's displacement
        cols = [sim.COLUMNS.index(c) for c in ("t_s", "y_m", "z_m", "disp_y_m", "disp_z_m")]
        a, b = facts["records"][:, cols], offline.records[:, cols]
        same_poses = a.shape == b.shape and bool(np.array_equal(a.view(np.uint64), b.view(np.uint64)))
    print(json.dumps({"steps": steps, "total": total, "status": facts["status"],
                      "report": facts["report"], "same_surface": same_surface,
                      "same_poses": same_poses, "log": facts["log"]}))
""")


def _run(tmp_path: Path, kill: str = "", kill_after_s: float = 0.0, hold: int | None = None,
         restart_in_stroke: int = -1, fuzz: int = 0, compare: bool = False,
         overrides: dict | None = None, stall: tuple[float, float] | None = None,
         hostile: int = 0) -> dict:
    arg = json.dumps({"overrides": overrides or OVERRIDES, "work": str(tmp_path / "work"),
                      "build": str(BUILD), "period_us": PERIOD_US, "kill": kill,
                      "kill_after_s": kill_after_s, "hold": hold,
                      "restart_in_stroke": restart_in_stroke, "fuzz": fuzz,
                      "compare": compare, "stall": stall, "hostile": hostile})
    return run_json_script([sys.executable, "-c", SCRIPT, arg], 100)


def test_realtime_run_completes_loses_nothing_and_counts_misses(tmp_path):
    # This machine is a VM: the hypervisor steals the CPU now and then for some ms, even
    # from a SCHED_FIFO thread.  Such a stall is counted (deadline misses, late periods);
    # the default hold limit (45 ms in time, chosen from this VM's measured stalls:
    # docs/cosim.md) rides it out.
    out = _run(tmp_path)
    assert out["report"]["exit_status"] == {"grind-processd": 0,
                                            "grind-dynamicsd": 0}
    assert out["steps"] == out["total"] > 15000
    for name in ("grind-processd", "grind-dynamicsd"):
        st = out["status"][name]
        assert st["state"] == "done" and st["mode"] == "realtime", st
        assert st["lost"] == 0, (name, st)
        assert st["rx_bad_decode"] == st["rx_bad_value"] == st["rx_bad_step"] == 0, st
        assert st["rt_steps_per_period"] == 8
        # about 2 s at 1 kHz (the programme's 2,000 periods plus start and end)
        assert 1900 <= st["rt_periods"] <= 2600, st
        assert st["rt_hold_periods"] is None and st["rt_hold_ms"] == HOLD_MS
        # the stall statistics: every wake-up's latency in one bucket of the histogram,
        # every gap between two fresh peer messages in one of the other, none past the
        # hold limit (or the run would have stopped)
        lh, gh = st["rt_latency_hist"], st["rt_peer_gap_hist"]
        assert sum(lh["counts"]) == st["rt_periods"], lh
        assert abs(lh["max_ms"] - 1e-3 * st["rt_latency_max_us"]) < 1e-3, (lh, st)
        assert 0.9 * st["rt_periods"] <= sum(gh["counts"]) <= st["rt_periods"], gh
        assert gh["max_ms"] <= HOLD_MS + 1.0, gh
        assert st["rt_samples"] == st["rt_periods"] and st["rt_periods_skipped"] >= 0
        # every period whose wake-up came after the next deadline is counted, once
        assert st["deadline_misses"] == st["rt_deadline_misses"] == \
            st["rt_misses_recounted_from_samples"] >= 0, st
        if st["rt_latency_max_us"] <= st["rt_period_us"]:
            assert st["deadline_misses"] == 0
        assert 0 <= st["rt_latency_p50_us"] <= st["rt_latency_p99_us"] <= st["rt_latency_max_us"]
        assert st["rx_ok"] >= 0.95 * st["rt_periods"] - 30, st
    p, d = out["status"]["grind-processd"], out["status"]["grind-dynamicsd"]
    assert p["rt_steps_cut"] == out["total"]
    # every force the process daemon sent reached the dynamics daemon, but for the last
    # one or two, sent after the dynamics daemon's final period
    assert 0 <= p["rt_forces_sent"] - d["rx_ok"] <= 3, (d["rx_ok"], p["rt_forces_sent"])


@pytest.mark.parametrize("victim", ["grind-processd", "grind-dynamicsd"])
def test_sigkill_of_one_daemon_ends_the_other_in_the_safe_state(tmp_path, victim):
    # The default hold limit, in time (docs/cosim.md): a stall of this VM longer than it
    # would end the run in the safe state before the kill, as the policy says, and leave
    # nothing to test.  Such runs (the victim wrote its own final status: it was not killed
    # first) are repeated, at most twice.
    for attempt in range(3):
        work = tmp_path / f"attempt{attempt}"
        work.mkdir()
        out = _run(work, kill=victim, kill_after_s=1.0)
        if out["status"][victim] is None:
            break
    assert out["report"]["killed"]["daemon"] == victim
    survivor = ({"grind-processd", "grind-dynamicsd"} - {victim}).pop()
    st = out["status"][survivor]
    assert out["report"]["exit_status"][survivor] == 3, out["report"]
    assert out["status"][victim] is None          # SIGKILL: no final status written
    assert st["state"] == "safe_stop", st
    assert "peer lost" in st["message"], st
    # the default hold limit is 45 ms in time (docs/cosim.md, the daemons' --help), and the
    # dead peer is detected within 50 ms of its last message: past the limit, by at most a
    # period (1 ms) and a wake-up's lateness
    assert st["rt_hold_periods"] is None and st["rt_hold_ms"] == HOLD_MS, st
    assert HOLD_MS < st["rt_peer_silence_ms"] <= 50.0, st
    # in periods: one a millisecond, less those a late wake-up skipped (no catch-up
    # burst, gd_rt_wait) -- a loaded VM skips some
    assert HOLD_MS - 1 - st["rt_periods_skipped"] <= st["rt_detect_periods"] <= 50, st
    assert st["late"] >= st["rt_detect_periods"] - 1
    assert st["step"] < out["total"] - 1           # stopped mid-run, not at the end
    if survivor == "grind-dynamicsd":              # the safe state entered once, and counted
        assert st["safe_stops"] == 1, st


def test_restarted_process_daemon_resumes_in_real_time_on_the_same_surface(tmp_path):
    # Three strokes on the rigid machine.  The process daemon is SIGKILLed 0.4 s after its
    # checkpoint of stroke 1 is on disk (mid-stroke); the dynamics daemon detects the loss,
    # stops safely (feed hold, wheel retract) and, run with --await-resume-s, keeps the
    # wheel retracted until a process daemon restarted with --resume announces its
    # checkpoint; it then rolls back to the start of stroke 1 and grinds on.  On a rigid
    # machine the process cuts the commanded path whatever the forces' one-period lag, so
    # the final surface must equal the uninterrupted offline run's bit for bit: nothing of
    # stroke 0 lost, stroke 1 not ground twice.  (Hold limit 50 periods, so that one of
    # this VM's 20 ms stalls is not taken for the kill.)
    over = dict(OVERRIDES, **{"programme.passes": 3})
    out = _run(tmp_path, hold=50, restart_in_stroke=1, compare=True, overrides=over)
    rs = out["report"]["restarted"]
    assert rs["exit_status_of_killed"] == -9 and rs["waited_for"] == "stroke-0001.ckpt"
    assert out["report"]["exit_status"] == {"grind-processd": 0,
                                            "grind-dynamicsd": 0}, out["report"]
    p, d = out["status"]["grind-processd"], out["status"]["grind-dynamicsd"]
    assert d["safe_stops"] == 1 and d["rollbacks"] == 1, d
    assert 1 <= d["rt_detect_periods"] <= 51, d
    assert d["steps_redone"] > 0, d
    assert p["resumed_stroke"] == 1 and p["state"] == d["state"] == "done", p
    assert out["steps"] == out["total"]
    assert out["same_surface"] is True


def test_realtime_with_returns_between_strokes_grinds_the_offline_surface(tmp_path):
    # Unidirectional strokes with a 0.3 s return between them on the rigid machine: the
    # dynamics daemon runs the returns' steps in its periods, the process daemon steps
    # along their paths (lifted: nothing cut), every step is cut once, and the surface is
    # the offline run's bit for bit (a rigid machine cuts the commanded path).
    over = dict(OVERRIDES, **{"workpiece.length_mm": 40.0, "programme.alternate": False,
                              "programme.return_stroke_s": 0.3})
    out = _run(tmp_path, hold=100, compare=True, overrides=over)
    assert out["report"]["exit_status"] == {"grind-processd": 0,
                                            "grind-dynamicsd": 0}
    assert out["steps"] == out["total"] and out["same_surface"], out
    p, d = out["status"]["grind-processd"], out["status"]["grind-dynamicsd"]
    assert p["rt_steps_cut"] == out["total"] and p["segments"] == 2, p
    assert d["state"] == p["state"] == "done"


def test_fuzz_in_real_time_daemons_keep_running_and_count(tmp_path):
    # The fuzz of test_cosim.py (random, truncated, bit-flipped and out-of-range payloads on
    # every channel) during a real-time run: both daemons finish the programme, on the
    # same (rigid-machine) surface as offline, and count what they dropped.
    out = _run(tmp_path, hold=100, fuzz=1500, compare=True)
    assert out["report"]["exit_status"] == {"grind-processd": 0,
                                            "grind-dynamicsd": 0}, out["report"]
    sent = out["report"]["fuzz_sent"]
    assert min(sent.values()) > 0 and len(sent) == 5
    p, d = out["status"]["grind-processd"], out["status"]["grind-dynamicsd"]
    assert p["state"] == d["state"] == "done"
    assert p["rx_bad_decode"] > 0 and p["rx_bad_value"] > 0 and p["rx_bad_step"] > 0, p
    assert d["rx_bad_decode"] > 0 and d["rx_bad_value"] > 0, d
    assert out["steps"] == out["total"]
    assert out["same_surface"] is True


def test_hostile_datagrams_in_real_time_are_refused_and_counted(tmp_path):
    # The hostile datagrams of test_cosim.py (the crafted fragment of issue 12 among
    # them) on every channel during a real-time run on the rigid machine: both daemons
    # finish the programme; the surface, and every record's time, pose and displacement
    # (what of a real-time record does not depend on when a force arrived), are the
    # offline run's bit for bit, as an undisturbed run's are; every datagram is counted
    # under its reason by each daemon; the log is complete.
    out = _run(tmp_path, hold=100, hostile=40, compare=True)
    assert out["report"]["exit_status"] == {"grind-processd": 0,
                                            "grind-dynamicsd": 0}, out["report"]
    assert out["steps"] == out["total"]
    assert out["same_surface"] is True and out["same_poses"] is True
    p, d = out["status"]["grind-processd"], out["status"]["grind-dynamicsd"]
    assert p["state"] == d["state"] == "done"
    assert p["rt_steps_cut"] == out["total"], p
    check_hostile_counts(out["report"], out["status"])
    for st in (p, d):
        assert st["rx_bad_value"] == 0 and st["lost"] == 0, st
    assert out["log"]["complete"], out["log"]


def test_a_stall_across_a_stroke_end_is_held_and_caught_up(tmp_path):
    # The process daemon is stopped (SIGSTOP) for 0.1 s from 40 ms before the end of
    # stroke 0 (7,995 steps = 1,000 periods of 8 from its first axis state): the dynamics
    # daemon holds the last force (hold limit 1000, no safe stop), goes on into stroke 1,
    # and when the process daemon wakes the newest axis state in its slot is stroke 1's.
    # Policy: the rest of stroke 0 is cut first with the axis state in use, then stroke 1
    # begins; no step is left uncut.  On the rigid machine the process cuts the commanded
    # path whatever the forces' lag, so the surface must equal the offline one bit for bit.
    out = _run(tmp_path, hold=1000, compare=True, stall=(0.96, 0.1))
    assert out["report"]["stalled"]["for_s"] >= 0.1
    assert out["report"]["exit_status"] == {"grind-processd": 0,
                                            "grind-dynamicsd": 0}, out["report"]
    p, d = out["status"]["grind-processd"], out["status"]["grind-dynamicsd"]
    assert p["rt_steps_cut"] == out["total"], p
    assert d["late"] >= 50, d                        # ~100 periods with a held force
    assert out["same_surface"] is True
