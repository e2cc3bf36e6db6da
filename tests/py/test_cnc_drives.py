"""grind-dynamicsd --cnc: the machine's CiA 402 drives on the userspace CAN bus, driven by
stock canopen 2.4 (BaseNode402 with the shipped EDS; tests/py/cnc_master.py) through the
whole chain (master -> CAN -> dynamics daemon -> LCM -> process daemon), in a private
network namespace (tools/grindtools/cosim_cnc.py).

What is checked, each against something independent of the daemon:
- the records and surface equal an offline run of the motion the drives followed
  (grindtools.motion: the same library, no daemon, no CAN), bit for bit;
- the TPDO2 position of SYNC k is the target the master sent for SYNC k-1 (ideal drives);
- on a rigid contact the removed volume is depth x wheel width x length, and the mid-stroke
  normal force eq. 13's;
- the faults: the master killed (heartbeat consumer, 0x1016), SYNC stopped (0x1006), a
  following error beyond the window (0x6065/0x6066) and its reset, malformed frames and
  SDO requests for missing objects: the EMCY codes of CiA 301/402 on the bus, the abort
  codes, the counters, the wheel retracted, the process daemon's surface kept."""

from __future__ import annotations

import json
import sys
import textwrap
from pathlib import Path

import pytest

from conftest import COSIM_BUILD, cosim_marks, eq13_fn, run_json_script

ROOT = Path(__file__).resolve().parents[2]
BUILD = COSIM_BUILD
pytestmark = cosim_marks(300)

BASE = {"workpiece.length_mm": 40.0, "workpiece.width_mm": 60.0, "grid.dt_s": 1e-4,
        "force.contact_stiffness_N_per_um": "inf"}

SCRIPT = textwrap.dedent("""
    import json, sys
    from pathlib import Path
    import numpy as np
    from grindtools import config, cosim_cnc, plan
    a = json.loads(sys.argv[1])
    cfg = config.load([], [("test", k, v) for k, v in a["overrides"].items()])
    text, info, _ = plan.make(cfg)
    work = Path(a["work"])
    master = [sys.executable, a["master"], "{bus}", a["scenario"], str(work / "master.json")]
    facts = cosim_cnc.run(text, work, master, Path(a["build"]), timeout_s=150,
                          grid=(info["nx"], info["ny"]))
    out = {k: facts[k] for k in ("report", "status", "wall_s")}
    if facts["motion"] is not None and facts["records"] is not None:
        out["offline"] = cosim_cnc.compare_offline(text, facts)
        rec = facts["records"]
        out["z_last_m"] = float(rec[-1, 2])
        out["fn_raw"] = rec[:, 12].tolist()[::10]
        out["removed_m3"] = facts["status"]["grind-processd"]["removed_volume_m3"]
        out["periods"] = int(len(facts["motion"]) - 1)
        out["lost_periods"] = int(facts["motion"][:, 7].sum())
    mj = work / "master.json"
    out["master"] = json.loads(mj.read_text()) if mj.exists() else None
    emcy = []
    for ln in (work / "can.log").read_text().splitlines():
        t, bus, fr = ln.split()
        cid, data = fr.split("#")
        cid = int(cid, 16)
        if 0x81 <= cid <= 0x84 and data:
            emcy.append({"node": cid - 0x80, "code": int(data[2:4] + data[0:2], 16),
                         "t": float(t.strip("()"))})
        if cid == 0x77F:
            out["last_master_heartbeat_t"] = float(t.strip("()"))
    out["emcy_on_bus"] = emcy
    print(json.dumps(out))
""")


def run(tmp_path, scenario: str, **over) -> dict:
    o = dict(BASE)
    o.update(over)
    arg = json.dumps({"overrides": o, "work": str(tmp_path / "work"), "build": str(BUILD),
                      "master": str(ROOT / "tests" / "py" / "cnc_master.py"),
                      "scenario": scenario})
    return run_json_script([sys.executable, "-c", SCRIPT, arg], 280)


def test_a_stock_master_drives_the_chain_and_offline_equals_it(tmp_path):
    out = run(tmp_path, "stroke")
    m, d = out["master"], out["status"]["grind-dynamicsd"]
    assert out["report"]["exit_status"]["grind-dynamicsd"] == 0, d["message"]
    assert m["device_type"] == 0x00020192 and m["supported_modes"] == 0x180
    assert m["modes_display"] == [8, 8, 8, 9]
    assert m["states_enabled"] == ["OPERATION ENABLED"] * 4
    assert m["states_end"] == ["SWITCH ON DISABLED"] * 4
    # the drives' position actual at SYNC k is the target of SYNC k-1 (ideal drives)
    cyc = m["cycles"]
    assert len(cyc) > 500
    for prev, cur in zip(cyc, cyc[1:]):
        assert cur["actual"][:3] == prev["target"], (prev, cur)
    # offline, the same motion through the same library: bit for bit
    off = out["offline"]
    assert off["steps_offline"] == off["steps_cosim"] == d["steps"]
    assert off["record_doubles_differing"] == 0, off["record_max_abs_diff"]
    assert off["surface_cells_differing"] == 0
    # rigid contact: depth x wheel width (57 mm) x workpiece length, within the z-buffer's
    # row at each end (dy = 10 um of 40 mm: 0.05 %); and eq. 13's normal force mid-stroke
    assert out["removed_m3"] == pytest.approx(10e-6 * 57e-3 * 40e-3, rel=2e-3)
    fn = out["fn_raw"]
    mid = fn[len(fn) // 2 - 20:len(fn) // 2 + 20]
    assert max(mid) == pytest.approx(eq13_fn(0.01, 5.0, 1322.0), rel=0.01)
    c = d["cnc"]
    assert c["emcy"] == 0 and c["master_lost"] is False and c["unknown"] == 0
    assert c["rx_bad_dlc"] == c["sdo_aborts"] == c["rpdo_bad"] == 0
    assert out["report"]["canbus"]["dropped_slow"] == 0


def test_master_killed_heartbeat_loss_quick_stop_retract_surface_kept(tmp_path):
    out = run(tmp_path, "kill")
    d = out["status"]["grind-dynamicsd"]
    assert out["report"]["exit_status"]["grind-dynamicsd"] == 3, d["message"]
    assert "master is lost" in d["message"] and d["cnc"]["master_lost"] is True
    # every drive: EMCY 0x8130 (heartbeat), within the consumer time (200 ms) of the
    # master's last heartbeat (its heartbeat period is 50 ms)
    hb = [e for e in out["emcy_on_bus"] if e["code"] == 0x8130]
    assert sorted(e["node"] for e in hb) == [1, 2, 3, 4], out["emcy_on_bus"]
    late = max(e["t"] for e in hb) - out["last_master_heartbeat_t"]
    assert 0.19 < late < 0.2 + 0.1, late   # + busy periods after it, slower under load
    # the wheel went up by the retract's 1 mm from the depth, the drives on their own
    assert out["lost_periods"] > 0
    assert out["z_last_m"] == pytest.approx(-10e-6 + 1e-3, abs=1e-9)
    # the process daemon kept its surface: the offline run of the motion is it
    off = out["offline"]
    assert off["record_doubles_differing"] == 0 and off["surface_cells_differing"] == 0
    p = out["status"]["grind-processd"]
    assert p["state"] == "done" and p["checkpoints_written"] >= 1


def test_sync_stopped_emcy_and_quick_stop(tmp_path):
    out = run(tmp_path, "nosync")
    d = out["status"]["grind-dynamicsd"]
    assert out["report"]["exit_status"]["grind-dynamicsd"] == 3, d["message"]
    codes = {(e["node"], e["code"]) for e in out["emcy_on_bus"]}
    assert codes >= {(n, 0x8100) for n in (1, 2, 3, 4)}, out["emcy_on_bus"]
    assert not any(e["code"] == 0x8130 for e in out["emcy_on_bus"])   # the heartbeat lived
    assert out["z_last_m"] == pytest.approx(-10e-6 + 1e-3, abs=1e-9)
    assert out["offline"]["record_doubles_differing"] == 0


def test_following_error_faults_and_the_fault_reset_recovers(tmp_path):
    # no velocity feed-forward: the table lags v/Kv = (5 m/min) / (30 1/s) = 2.8 mm,
    # beyond the 0.1 mm window for longer than 10 ms: the Y drive faults (0x8611)
    out = run(tmp_path, "following", **{"effects.servo.enabled": True,
                                        "effects.servo.feedforward": 0.0})
    m = out["master"]
    fe = [e for e in out["emcy_on_bus"] if e["code"] == 0x8611]
    assert [e["node"] for e in fe] == [2], out["emcy_on_bus"]
    assert m["states_after_reset"][1] == "OPERATION ENABLED", m
    clears = [e for e in out["emcy_on_bus"] if e["node"] == 2 and e["code"] == 0x0000]
    assert clears and clears[0]["t"] > fe[0]["t"]                       # the reset's EMCY
    assert out["report"]["exit_status"]["grind-dynamicsd"] == 0
    assert out["offline"]["record_doubles_differing"] == 0


def test_malformed_frames_and_missing_objects_refused_and_counted(tmp_path):
    out = run(tmp_path, "garbage")
    m, d = out["master"], out["status"]["grind-dynamicsd"]
    assert out["report"]["exit_status"]["grind-dynamicsd"] == 0, d["message"]
    assert m["aborts"] == {"1234:0": 0x06020000, "6041:5": 0x06090011,
                           "6041:write": 0x06010002}
    c = d["cnc"]
    assert c["unknown"] >= 1 and c["refused_ext"] == 1
    assert c["rpdo_bad"] == 1 and c["rx_bad_dlc"] >= 2   # the SYNC with data, the short SDO
    codes = [(e["node"], e["code"]) for e in out["emcy_on_bus"]]
    assert (1, 0x8210) in codes                           # the short RPDO, CiA 301
    assert all(cd == 0x8240 for n, cd in codes if n != 1)  # the SYNC with data
    assert out["offline"]["record_doubles_differing"] == 0
    assert out["offline"]["surface_cells_differing"] == 0
