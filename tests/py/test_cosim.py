"""The LCM co-simulation (./grind cosim, daemons/): a lockstep run of grind-processd and
grind-dynamicsd equals the offline simulator bit for bit, its log (the daemons' own,
merged) reads back with Python's lcm.EventLog with contiguous event numbers and holds
every step, and both daemons survive a stream of random, truncated and corrupted payloads
on every channel, counting the drops.

Runs need root (a private network namespace per run: unshare --net, lo only) and the
daemons built (GRIND_BUILD, else build/, else build-lcm/).  The reference simulation runs
on the same build's libgrind.so as the daemons, in a subprocess (GRIND_LIB), so the
comparison is of one library against itself, offline versus split over LCM."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path


from conftest import COSIM_BUILD, SKIP_TIMING_IF_SANITIZED, check_hostile_counts, cosim_env, cosim_marks, run_json_script
from cosim_cases import MACHINE, MODE, OVERRIDES

ROOT = Path(__file__).resolve().parents[2]


BUILD = COSIM_BUILD
pytestmark = cosim_marks(300)



SCRIPT = textwrap.dedent("""
    import json, sys
    from pathlib import Path
    import numpy as np
    from grindtools import config, cosim, sim
    args = json.loads(sys.argv[1])
    over = [("test", k, v) for k, v in args["overrides"].items()]
    cfg = config.load([], over)
    offline = sim.run(cfg, progress=False)
    ref = offline.records[:, :16]
    import os, subprocess, time
    # load: a busy loop on every core for the whole co-simulation (another job on the machine)
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
            for _ in range(os.cpu_count() if args["load"] else 0)]
    t_load = time.monotonic()
    try:
        facts = cosim.run(cfg, Path(args["work"]), Path(args["build"]), timeout_s=240,
                          fuzz=args["fuzz"], restart_in_stroke=args["restart_in_stroke"],
                          restart_delay_s=args["restart_delay_s"], hostile=args["hostile"])
    finally:
        alive = all(b.poll() is None for b in busy)
        for b in busy:
            b.kill()
            b.wait()
    loaded = {"busy_loops": len(busy), "alive_to_the_end": alive,
              "seconds": time.monotonic() - t_load}
    got = facts["records"]
    same = got.shape == ref.shape and bool(np.array_equal(got.view(np.uint64), ref.view(np.uint64)))
    ndiff = int((got.view(np.uint64) != ref.view(np.uint64)).sum()) if got.shape == ref.shape else -1
    res = cosim.result_of(cfg, facts)
    h, h0 = facts["heights"], offline.heights_m
    same_surface = h.shape == h0.shape and bool(np.array_equal(h.view(np.uint64), h0.view(np.uint64)))
    bits = lambda v: None if v is None else float(v).hex()
    infeed = [[bits(a.means.get("actual_infeed_m")), bits(b.means.get("actual_infeed_m"))]
              for a, b in zip(res.passes, offline.passes)]
    profiles = all(a.profile_m is not None and np.array_equal(a.profile_m, b.profile_m)
                   for a, b in zip(res.passes, offline.passes))
    np.save(Path(args["work"]) / "offline_profiles.npy", np.array([b.profile_m for b in offline.passes]))
    back = offline.records[:, sim.COLUMNS.index("returning")] == 1
    same_series = bool(np.array_equal(res.records.view(np.uint64), offline.records.view(np.uint64)))
    print(json.dumps({"same": same, "ndiff": ndiff, "steps": int(ref.shape[0]),
                      "status": facts["status"], "report": facts["report"],
                      "removed": res.removed_volume_m3, "same_surface": same_surface,
                      "infeed": infeed, "same_profiles": bool(profiles),
                      "strokes": len(offline.passes), "return_rows": int(back.sum()),
                      "return_cut": bool(offline.records[back][:, 12:14].any()),
                      "return_steps": [p.return_steps for p in offline.passes],
                      "stroke_steps": [p.steps for p in offline.passes],
                      "same_series": same_series, "log": facts["log"], "load": loaded}))
""")


def _machine(tmp_path: Path, machine: str = MACHINE) -> Path:
    mfile = tmp_path / "machine.toml"
    mfile.write_text(machine)
    return mfile


def _run(tmp_path: Path, fuzz: int = 0, restart_in_stroke: int = -1, machine: str = MACHINE,
         restart_delay_s: float = 0.15, hostile: int = 0, load: bool = False,
         **extra) -> dict:
    mfile = _machine(tmp_path, machine)
    over = dict(OVERRIDES, **{"machine.file": str(mfile)}, **extra)
    arg = json.dumps({"overrides": over, "work": str(tmp_path / "work"), "build": str(BUILD),
                      "fuzz": fuzz, "restart_in_stroke": restart_in_stroke,
                      "restart_delay_s": restart_delay_s, "hostile": hostile, "load": load})
    return run_json_script([sys.executable, "-c", SCRIPT, arg], 280)


TABLE_SCRIPT = textwrap.dedent("""
    import json, sys
    from pathlib import Path
    import numpy as np
    from grindtools import config, cosim, plan, sim
    args = json.loads(sys.argv[1])
    cfg = config.load([], [("test", k, v) for k, v in args["overrides"].items()])
    offline = sim.run(cfg, progress=False)
    text, info, _ = plan.make(cfg)
    (s, p, n, y0), = info["jobs"]
    # The stroke's poses written out by hand, as grind_pass_pose computes them
    # (y = y_start + (dir v dt) k), as a table: no programme in the run configuration.
    vstep = (1.0 if p.direction >= 0 else -1.0) * p.table_speed_m_per_s * info["si"]["dt_s"]
    poses = [f"pose = {p.x_m.hex()} {(y0 + vstep * k).hex()} {p.z_m.hex()} "
             f"{p.omega_rad_per_s.hex()}" for k in range(n)]
    keep = [ln for ln in text.splitlines() if not ln.startswith("pass =")]
    every = args["every"]
    table = "\\n".join(keep + [f"source.datum_z_m = {p.z_m.hex()}",
                               f"checkpoint.every_steps = {every}"] + poses) + "\\n"
    assert "pass =" not in table
    facts = cosim.run(cfg, Path(args["work"]), Path(args["build"]), timeout_s=120,
                      conf_text=table, restart_after=args["restart_after"],
                      restart_delay_s=0.05)
    ref, got = offline.records[:, :16], facts["records"]
    same = got.shape == ref.shape and bool(np.array_equal(got.view(np.uint64), ref.view(np.uint64)))
    h, h0 = facts["heights"], offline.heights_m
    print(json.dumps({"same": same, "steps": int(n), "status": facts["status"],
                      "same_surface": bool(np.array_equal(h.view(np.uint64), h0.view(np.uint64))),
                      "ckpts": sorted(q.name for q in (Path(args["work"]) / "checkpoints").glob("*"))}))
""")


def test_a_table_of_poses_drives_both_daemons_without_the_programme(tmp_path):
    # The setpoint source seam: a run configuration with no pass line, only the stroke's
    # poses one per step.  The process daemon cuts what it is sent; the forces, the
    # structure's response and the surface are sim's for that stroke, bit for bit.
    over = {"effects.servo.enabled": True, "effects.unbalance.enabled": True,
            "effects.unbalance.eccentricity_um": 80.0, "workpiece.length_mm": 16.0,
            "workpiece.width_mm": 57.0, "programme.infeed_mm": 0.01,
            "machine.file": str(_machine(tmp_path))}
    arg = json.dumps({"overrides": over, "work": str(tmp_path / "work"), "build": str(BUILD),
                      "every": 500, "restart_after": ""})
    out = run_json_script([sys.executable, "-c", TABLE_SCRIPT, arg], 280)
    assert out["same"] and out["same_surface"], out
    p, d = out["status"]["grind-processd"], out["status"]["grind-dynamicsd"]
    assert d["source"] == "table" and d["steps"] == out["steps"] and p["segments"] == 1, d
    # checkpoints every 500 steps inside the one segment: the newest kept beside its start
    assert p["checkpoints_written"] == 1 + (out["steps"] - 1) // 500, p
    assert out["ckpts"] == ["stroke-0000-step-%012d.ckpt" % (500 * ((out["steps"] - 1) // 500)),
                            "stroke-0000.ckpt"], out["ckpts"]


def test_restart_from_a_checkpoint_inside_a_segment_ends_as_offline(tmp_path):
    # A source without strokes (the table: one segment) checkpoints every 1000 steps.  The
    # process daemon is SIGKILLed just after its checkpoint of step 2000 and restarted with
    # --resume: it loads the newest one (inside the segment: no rebase), the dynamics
    # daemon rolls back to its snapshot of that step, and the run ends as ./grind sim.
    over = {"effects.servo.enabled": True, "effects.thermal.enabled": True,
            "workpiece.length_mm": 60.0, "workpiece.width_mm": 57.0,
            "programme.infeed_mm": 0.01, "machine.file": str(_machine(tmp_path))}
    arg = json.dumps({"overrides": over, "work": str(tmp_path / "work"), "build": str(BUILD),
                      "every": 1000, "restart_after": "stroke-0000-step-%012d.ckpt" % 2000})
    out = run_json_script([sys.executable, "-c", TABLE_SCRIPT, arg], 280)
    assert out["same"] and out["same_surface"], out
    p, d = out["status"]["grind-processd"], out["status"]["grind-dynamicsd"]
    assert d["rollbacks"] == 1 and d["steps_redone"] > 0, d
    assert p["resumed_step"] >= 2000 and p["resumed_step"] % 1000 == 0, p
    assert "-step-" in p["resumed_from"], p


def test_lockstep_equals_offline_bit_for_bit_and_log_reads_back(tmp_path):
    out = _run(tmp_path, **MODE)
    assert out["steps"] > 1000
    assert out["same"], f"{out['ndiff']} doubles differ from ./grind sim"
    # The surface, each stroke's profile and actual infeed (from the checkpoints the
    # process daemon wrote at every stroke start) are sim's too, bit for bit.
    assert out["same_surface"] and out["same_profiles"]
    assert all(a == b and a is not None for a, b in out["infeed"]), out["infeed"]
    for name in ("grind-processd", "grind-dynamicsd"):
        st = out["status"][name]
        assert st["state"] == "done", st
        assert st["rx_bad_decode"] == st["rx_bad_value"] == st["rx_bad_step"] == 0
    assert out["report"]["exit_status"] == {"grind-processd": 0,
                                            "grind-dynamicsd": 0}
    # The log: Python's lcm.EventLog reads it; event numbers are contiguous from 0; it
    # holds every step's axis state and process force and both daemons' status.
    sys.path.insert(0, str(BUILD / "lcmtypes" / "python"))
    import lcm
    from grindmsg import axis_state_t, daemon_status_t, process_force_t, surface_snapshot_t
    import numpy as np
    log = lcm.EventLog(str(tmp_path / "work" / "cosim.lcmlog"), "r")
    nums, force_steps, axis_steps, names = [], set(), set(), set()
    profiles = np.load(tmp_path / "work" / "offline_profiles.npy")
    tiles_ok = tiles_bad = 0
    for ev in log:
        nums.append(ev.eventnum)
        if ev.channel == "GRIND_SURFACE":
            # each stroke's profile under its wheel centre, published by grind-processd
            # when the stroke is done: the offline run's profile_m, bit for bit
            m = surface_snapshot_t.decode(ev.data)
            want = profiles[m.pass_index][m.offset:m.offset + m.n]
            got = np.array(m.z_m[:m.n])
            if m.ny == profiles.shape[1] and np.array_equal(got.view(np.uint64), want.view(np.uint64)):
                tiles_ok += 1
            else:
                tiles_bad += 1
        if ev.channel == "GRIND_PROCESS_FORCE":
            force_steps.add(process_force_t.decode(ev.data).step)
        elif ev.channel == "GRIND_AXIS_STATE":
            axis_steps.add(axis_state_t.decode(ev.data).step)
        elif ev.channel == "GRIND_STATUS":
            raw = bytes(b & 0xFF for b in daemon_status_t.decode(ev.data).name)
            names.add(raw.split(b"\0")[0].decode())
    log.close()
    assert nums == list(range(len(nums)))
    # The daemons log what they send themselves (docs/cosim.md, "The log"): every step of
    # the offline run (its record count, not the daemons' own) has its axis state and its
    # force, nothing else is there, and so is every profile tile.
    every = set(range(out["steps"]))
    assert force_steps == every and axis_steps == every, (
        len(every - force_steps), len(every - axis_steps))
    assert names == {"grind-processd", "grind-dynamicsd"}
    n_tiles = -(-profiles.shape[1] // 256) * profiles.shape[0]
    assert tiles_bad == 0 and tiles_ok == n_tiles, (tiles_ok, tiles_bad, n_tiles)
    assert out["status"]["grind-processd"]["surface_snapshots_sent"] == profiles.shape[0]
    assert out["log"]["complete"] and not out["log"]["problems"], out["log"]
    # lcm-logplayer (Debian's 1.3.1) reads it whole: played onto LCM's file provider it
    # gives the same events, in the same order
    replayed = tmp_path / "replayed.lcmlog"
    r = subprocess.run(["lcm-logplayer", "-s", "1000", "-l", f"file://{replayed}?mode=w",
                        str(tmp_path / "work" / "cosim.lcmlog")], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    ours = [(e.channel, e.data) for e in lcm.EventLog(str(tmp_path / "work" / "cosim.lcmlog"), "r")]
    played = [(e.channel, e.data) for e in lcm.EventLog(str(replayed), "r")]
    assert len(played) == len(ours) == len(nums) and played == ours


def test_the_log_is_complete_under_load(tmp_path):
    # Issue 12: with one core busy lcm-logger lost 10 % of a lockstep run's axis states,
    # silently.  Now the daemons log what they send themselves: with a busy loop on every
    # core for the whole run, the log (read with Python's lcm.EventLog) holds an axis
    # state and a force for every step of the offline run (its count, not the daemons'),
    # each daemon's statuses as many as it sent, and the run says it is complete.
    out = _run(tmp_path, load=True, **{"programme.passes": 3, "workpiece.length_mm": 60.0})
    assert out["load"]["busy_loops"] >= 2 and out["load"]["alive_to_the_end"], out["load"]
    assert out["same"], f"{out['ndiff']} doubles differ from ./grind sim under load"
    sys.path.insert(0, str(BUILD / "lcmtypes" / "python"))
    import lcm
    from grindmsg import axis_state_t, daemon_status_t, process_force_t
    axis, force, status, nums = set(), set(), {}, []
    for ev in lcm.EventLog(str(tmp_path / "work" / "cosim.lcmlog"), "r"):
        nums.append(ev.eventnum)
        if ev.channel == "GRIND_AXIS_STATE":
            axis.add(axis_state_t.decode(ev.data).step)
        elif ev.channel == "GRIND_PROCESS_FORCE":
            force.add(process_force_t.decode(ev.data).step)
        elif ev.channel == "GRIND_STATUS":
            m = daemon_status_t.decode(ev.data)
            n = bytes(b & 0xFF for b in m.name).split(b"\0")[0].decode()
            status[n] = status.get(n, 0) + 1
    every = set(range(out["steps"]))
    assert axis == every and force == every, (len(every - axis), len(every - force))
    assert nums == list(range(len(nums)))
    for name in ("grind-processd", "grind-dynamicsd"):
        lg = out["status"][name]["log"]
        assert lg["failed"] == 0 and lg["written"] == lg["events"], lg
        assert status[name] == lg["channels"]["GRIND_STATUS"] >= 10, (name, status, lg)
    assert out["log"]["complete"] and not out["log"]["problems"], out["log"]
    print(json.dumps({"steps": out["steps"], "load": out["load"],
                      "log": {n: out["status"][n]["log"] for n in status}}))


def test_lockstep_with_returns_between_strokes_equals_offline_bit_for_bit(tmp_path):
    # A measured campaign's programme: three +Y passes with a return of 50 ms between
    # them (the wheel lifted 1 mm above the waviness, the table back at the start), on the
    # two-mode machine with every effect on (the drives follow the lift, traverse and
    # descent; thermal growth, droop and the structure evolve over the return).  The
    # returns are steps of the dynamics daemon's source that the process daemon cuts (at
    # the clearance: nothing) like any other: records, surface, profiles and every
    # stroke's actual infeed are sim's bit for bit, and so is the time series sim.Recorder
    # makes of them (the returns' rows in it, the per-stroke figures the cuts').
    out = _run(tmp_path, **{"programme.passes": 3, "programme.alternate": False,
                            "programme.return_stroke_s": 0.05})
    assert out["same"], f"{out['ndiff']} doubles differ from ./grind sim"
    assert out["same_surface"] and out["same_profiles"] and out["same_series"]
    assert all(a == b and a is not None for a, b in out["infeed"]), out["infeed"]
    nret = out["return_steps"][0]
    assert nret > 400 and out["return_steps"] == [nret, nret, 0]
    assert out["return_rows"] == 2 * nret and not out["return_cut"]
    p, d = out["status"]["grind-processd"], out["status"]["grind-dynamicsd"]
    assert p["state"] == d["state"] == "done"
    assert d["steps"] == out["steps"] and p["segments"] == d["passes"] == 3, (p, d)
    assert p["checkpoints_written"] == 3, p      # one a stroke: the returns are in them


@SKIP_TIMING_IF_SANITIZED   # the kill is timed to land in the return
def test_restart_during_a_return_rolls_back_to_the_stroke_and_ends_as_offline(tmp_path):
    # The return is the tail of its stroke's segment: a process daemon killed in it
    # resumes from that stroke's checkpoint, the dynamics daemon rolls back to the
    # stroke's start, and the run still ends as ./grind sim bit for bit.  Stroke 0 has
    # about 2,170 steps, its 4 s return 33,333: killed 1 s after the checkpoint of stroke 0
    # (its first step) is inside the return at any lockstep rate from 2,200 to 35,000
    # steps/s (measured here: 3,000 on a loaded machine to 17,000 since the daemons read
    # their own sockets and log themselves; a 2 s return and 1.5 s no longer held).
    out = _run(tmp_path, restart_in_stroke=0, restart_delay_s=1.0,
               **{"programme.passes": 2, "programme.alternate": False,
                  "programme.return_stroke_s": 4.0})
    assert out["report"]["restarted"]["waited_for"] == "stroke-0000.ckpt"
    p, d = out["status"]["grind-processd"], out["status"]["grind-dynamicsd"]
    assert p["resumed_stroke"] == 0 and d["rollbacks"] == 1, (p, d)
    n0, r0 = out["stroke_steps"][0], out["return_steps"][0]
    assert n0 < d["steps_redone"] < n0 + r0, (d["steps_redone"], n0, r0)   # in the return
    assert out["same"], f"{out['ndiff']} doubles differ from ./grind sim after the restart"
    assert out["same_surface"] and out["same_profiles"] and out["same_series"]
    assert all(a == b and a is not None for a, b in out["infeed"]), out["infeed"]


def test_fuzz_every_channel_daemons_survive_and_count(tmp_path):
    out = _run(tmp_path, fuzz=1500)
    sent = out["report"]["fuzz_sent"]
    assert set(sent) == {"GRIND_AXIS_STATE", "GRIND_PROCESS_FORCE", "GRIND_STATUS",
                         "GRIND_RUN_CONTROL", "GRIND_SURFACE"} and min(sent.values()) > 0
    # Both daemons kept running to the end of the programme, on the right numbers.
    assert out["report"]["exit_status"]["grind-processd"] == 0
    assert out["report"]["exit_status"]["grind-dynamicsd"] == 0
    assert out["same"], f"{out['ndiff']} doubles differ from ./grind sim under fuzzing"
    p, d = out["status"]["grind-processd"], out["status"]["grind-dynamicsd"]
    assert p["rx_bad_decode"] > 0 and p["rx_bad_value"] > 0 and p["rx_bad_step"] > 0, p
    assert d["rx_bad_decode"] > 0 and d["rx_bad_value"] > 0, d


def test_hostile_datagrams_on_every_channel_are_refused_before_liblcm(tmp_path):
    # Issue 12: one LCM fragment (LC03, message size 1000, offset 0xFFFFFF00, fragment 0
    # of 2, 400 bytes) made grind-processd, grind-dynamicsd and lcm-logger die with
    # SIGSEGV in liblcm's reassembly.  Sent on every channel during a lockstep run, with
    # well-formed fragments, other magics, channels without their NUL or of control
    # characters, oversize datagrams, headers cut short, payloads cut short and payloads
    # with another type's fingerprint: both daemons finish the programme with records and
    # surface bit for bit ./grind sim's (what an undisturbed run gives: the test above),
    # every datagram counted under its reason by each daemon, and a complete log.
    out = _run(tmp_path, hostile=20, **{"workpiece.length_mm": 30.0})
    assert out["report"]["exit_status"] == {"grind-processd": 0, "grind-dynamicsd": 0}
    assert out["same"], f"{out['ndiff']} doubles differ from ./grind sim under hostile datagrams"
    assert out["same_surface"] and out["same_profiles"]
    counts = check_hostile_counts(out["report"], out["status"])
    for name, c in counts.items():
        assert c["refused"]["fragment"] >= 3 * 20 * 5 - c["kernel_dropped"], (name, c)
        st = out["status"][name]
        # nothing hostile reached a handler: no message was refused for its values
        assert st["rx_bad_value"] == 0 and st["rx_bad_step"] == 0, st
    assert out["log"]["complete"], out["log"]
    print(json.dumps(counts))


def test_restarted_process_daemon_resumes_on_the_same_surface(tmp_path):
    # Three strokes of 60 mm (6,500 steps, 0.8-3 s of lockstep each on this machine).  The
    # process daemon is SIGKILLed 0.15 s after its checkpoint of stroke 1 is on disk, i.e.
    # inside stroke 1,
    # and a new one is started with --resume: it loads that checkpoint (the surface after
    # stroke 0), the dynamics daemon rolls back to its own snapshot of stroke 1's start,
    # and the run goes on.  Nothing ground is lost or ground twice: the records, the final
    # surface and every stroke's actual infeed equal the uninterrupted offline run, bit for
    # bit (the reference is sim.run, which never stops).
    out = _run(tmp_path, restart_in_stroke=1, **{"programme.passes": 3,
                                                 "workpiece.length_mm": 60.0}, **MODE)
    rs = out["report"]["restarted"]
    assert rs["exit_status_of_killed"] == -9 and rs["waited_for"] == "stroke-0001.ckpt"
    assert out["strokes"] == 3
    p, d = out["status"]["grind-processd"], out["status"]["grind-dynamicsd"]
    assert p["resumed_stroke"] == 1 and p["resumed_from"].endswith("stroke-0001.ckpt"), p
    assert d["rollbacks"] == 1, d
    assert d["steps_redone"] > 0, d             # it died mid-stroke: steps were re-run
    assert p["state"] == d["state"] == "done"
    assert out["report"]["exit_status"]["grind-dynamicsd"] == 0
    assert out["report"]["exit_status"]["grind-processd"] == 0
    assert out["same"], f"{out['ndiff']} doubles differ from ./grind sim after the restart"
    assert out["same_surface"] and out["same_profiles"]
    assert all(a == b and a is not None for a, b in out["infeed"]), out["infeed"]
    # the log: the killed daemon's file as far as it got, the restarted one's, merged;
    # every step is in it (the re-run steps' too)
    assert out["log"]["complete"], out["log"]
    assert [e["file"] for e in out["log"]["daemons"]["grind-processd"]] == [
        "processd.lcmlog", "processd-1.lcmlog"], out["log"]


LOG_FAIL_SCRIPT = textwrap.dedent("""
    import sys
    from grindtools import cli, cosim
    run = cosim.run      # ./grind cosim with the process daemon's log on a full disk
    cosim.run = lambda *a, **k: run(*a, **dict(k, log_fail="grind-processd"))
    sys.exit(cli.main(["cosim", *sys.argv[1:]]))
""")


def test_an_incomplete_log_is_said_on_the_terminal_and_in_the_summary(tmp_path):
    # The process daemon's log goes to /dev/full (every write fails: ENOSPC).  The run
    # completes (its records and surface are whole), and says on the terminal and in
    # summary.json that the log is incomplete, naming the daemon, the count and the cause.
    out = tmp_path / "co"
    r = subprocess.run([sys.executable, "-c", LOG_FAIL_SCRIPT, "--out", str(out),
                        "--set", "workpiece.length_mm=16", "--set", "workpiece.width_mm=57",
                        "--no-pictures"], capture_output=True, text=True, env=cosim_env(),
                       timeout=250, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    lg = json.loads((out / "summary.json").read_text())["cosim"]["log"]
    assert lg["complete"] is False, lg
    st = json.loads((out / "status.json").read_text())["daemons"]["grind-processd"]["log"]
    assert st["written"] == 0 and st["failed"] == st["events"] > 0, st
    assert "No space left on device" in st["error"], st
    want = (f"grind-processd: {st['events']} of its {st['events']} events were not written to "
            f"its log /dev/full")
    assert any(p.startswith(want) for p in lg["problems"]), lg["problems"]
    # the forces are missing from the merged log: the content check says so too
    assert any("without a force" in p for p in lg["problems"]), lg["problems"]
    assert "grind cosim: warning: the log cosim.lcmlog is incomplete" in r.stderr, r.stderr
    assert want in r.stderr, r.stderr


def test_cosim_command_writes_what_sim_writes(tmp_path):
    # `./grind cosim` (what ./grind demo runs) and `./grind sim` on the same small
    # configuration: the same files, forces.csv and waviness.csv byte for byte, the same
    # summary figures (actual infeed included, from the checkpoints), the pictures.
    common = ["--set", "workpiece.length_mm=60", "--set", "workpiece.width_mm=57",
              "--set", "programme.passes=2", "--unbalance-um", "80",
              "--quiet"]
    for cmd in ("sim", "cosim"):
        r = subprocess.run([sys.executable, "-m", "grindtools", cmd, "--out",
                            str(tmp_path / cmd), *common], capture_output=True, text=True,
                           env=cosim_env(), timeout=250, cwd=ROOT)
        assert r.returncode == 0, r.stderr[-2000:]
    s, c = tmp_path / "sim", tmp_path / "cosim"
    for f in ("forces.csv", "waviness.csv"):
        assert (s / f).read_bytes() == (c / f).read_bytes(), f
    for f in ("surface.gsf", "surface.png", "surface_render.png", "forces.png", "waviness.png",
              "cosim.lcmlog", "status.json", "run.conf"):
        assert (c / f).stat().st_size > 0, f
    js, jc = (json.loads((d / "summary.json").read_text()) for d in (s, c))
    for k in ("steps", "fn_mean_N", "ft_mean_N", "removed_volume_mm3", "actual_infeed_um",
              "waviness_wt_um"):
        assert jc[k] == js[k] and js[k] is not None, (k, jc[k], js[k])
    assert [p["actual_infeed_um"] for p in jc["passes"]] == [p["actual_infeed_um"] for p in js["passes"]]
    assert jc["cosim"]["mode"] == "lockstep"


def test_lockstep_on_a_sparse_state_space_machine_equals_offline(tmp_path):
    # A machine given as a sparse state-space model (CSR A, as an FE reduction would be),
    # stepped by SUNDIALS ARKODE with KLU in the dynamics daemon and in sim.run: a
    # wheel-head mass on springs in Y and Z (30 N/um in Z, 100 Hz, 5 % damping).
    import numpy as np
    k_z, k_y, f, zeta = 30e6, 20e6, 100.0, 0.05
    m = k_z / (2 * np.pi * f) ** 2
    c_z, c_y = 2 * zeta * np.sqrt(k_z * m), 2 * zeta * np.sqrt(k_y * m)
    A = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [-k_y / m, 0, -c_y / m, 0],
                  [0, -k_z / m, 0, -c_z / m]])
    nz = np.nonzero(A)
    indptr = np.searchsorted(nz[0], np.arange(5))
    np.savez(tmp_path / "head.npz", A_indptr=indptr, A_indices=nz[1], A_data=A[nz],
             B=np.array([[0, 0], [0, 0], [1 / m, 0], [0, 1 / m]]),
             C=np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]]), D_um_per_N=np.zeros((2, 2)))
    machine = f"""
[machine]
method = "arkode-fixed"
[state_space]
file = "{tmp_path / 'head.npz'}"
"""
    out = _run(tmp_path, machine=machine)
    assert out["same"], f"{out['ndiff']} doubles differ from ./grind sim"
    assert out["same_surface"]
    assert out["status"]["grind-dynamicsd"]["state"] == "done"
