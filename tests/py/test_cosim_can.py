"""CAN as the daemons' second transport (./grind cosim --transport can, docs/cantransport.md):
the axis states, forces and run controls as classical CAN frames on a grind-canbus in the
run's private network namespace.

- lockstep over CAN equals, bit for bit, an offline run whose exchanged values are
  quantised as the frame layout states (tests/py/quantised_offline.py: the test's own
  rounding, not the transport's code), on the two-mode machine with every effect and the
  returns between strokes; the bus carried exactly the stated frames and bits;
- on a rigid machine with a rigid contact it is within a bound of ./grind sim derived
  from the paper's force law (eqs. 1-5, 13) and the stated position resolution;
- a real-time run over CAN completes, losing nothing;
- hostile frames on the bus (wrong DLCs, unknown ids, sets with a missing or repeated
  member, mixed counters, NaN-like patterns, other users' frames) are counted by both
  daemons and the run ends as an undisturbed one, bit for bit;
- ./grind cosim --transport can writes the bus's report; bad --transport values refused.

Runs need root (unshare --net) and the daemons built, as tests/py/test_cosim.py."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

from conftest import (COSIM_BUILD, SKIP_TIMING_IF_SANITIZED, D_MM, K_N_PER_MM2, N_EXP, cosim_env, cosim_marks,
                      run_json_script)
from cosim_cases import MACHINE, MODE, OVERRIDES

ROOT = Path(__file__).resolve().parents[2]
BUILD = COSIM_BUILD
pytestmark = cosim_marks(300)

# ISO 11898-1 classical data frame, standard id, 8 data bytes (docs/can.md): 47 + 64 bits,
# and with the worst-case stuff bits floor((34 + 64 - 1) / 4) = 24 more.
BITS_8_NOMINAL, BITS_8_WORST = 47 + 8 * 8, 47 + 8 * 8 + (34 + 64 - 1) // 4
# The sets of docs/cantransport.md: 7 frames an axis state, 7 a force, 3 a run control.
AXIS_FRAMES, FORCE_FRAMES, CONTROL_FRAMES = 7, 7, 3

SCRIPT = textwrap.dedent("""
    import json, sys
    from pathlib import Path
    import numpy as np
    sys.path.insert(0, "tests/py")
    import quantised_offline
    from grindtools import config, cosim, native, sim
    args = json.loads(sys.argv[1])
    cfg = config.load([], [("test", k, v) for k, v in args["overrides"].items()])
    facts = cosim.run(cfg, Path(args["work"]), Path(args["build"]), timeout_s=200,
                      transport="can", mode=args["mode"], hold_periods=100,
                      can_fuzz=args["can_fuzz"])
    out = {"status": facts["status"], "report": facts["report"],
           "total": facts["info"]["total_steps"], "si": facts["info"]["si"],
           "steps": None if facts["records"] is None else int(facts["records"].shape[0])}
    if args["mode"] == "lockstep":
        got, h = facts["records"], facts["heights"]
        qrec, qh = quantised_offline.run(cfg)
        out["same_as_quantised"] = bool(got.shape == qrec.shape and
                                        np.array_equal(got.view(np.uint64), qrec.view(np.uint64)))
        out["ndiff_quantised"] = int((got != qrec).sum()) if got.shape == qrec.shape else -1
        out["same_surface_as_quantised"] = bool(np.array_equal(h.view(np.uint64), qh.view(np.uint64)))
        off = sim.run(cfg, progress=False)
        ref = off.records[:, :16]
        cols = native.REC_COLS
        out["sim"] = {c: ref[:, cols.index(c)].tolist() for c in ("fn_raw_N", "fn_N")}
        out["can"] = {c: got[:, cols.index(c)].tolist() for c in ("fn_raw_N", "fn_N")}
        out["max_abs_diff_vs_sim"] = {c: float(np.abs(got[:, i] - ref[:, i]).max())
                                      for i, c in enumerate(cols)}
        out["surface_diff_vs_sim_m"] = float(np.abs(h - off.heights_m).max())
    print(json.dumps(out))
""")



# test_cosim.py's run with every path: two strokes, the two-mode machine, every effect,
# an initial waviness; here with 50 ms returns between the strokes as well (the lift and
# descent lines, the segment ends).
EVERYTHING = {**OVERRIDES, **MODE, "programme.return_stroke_s": 0.05,
              "programme.alternate": False}

# The default (rigid) machine, no effect, a rigid contact, a flat workpiece exactly as
# wide as the wheel: two strokes of 0.01 mm, the second against the first's surface.
RIGID = {"workpiece.length_mm": 16.0, "workpiece.width_mm": 57.0, "programme.passes": 2,
         "programme.infeed_mm": 0.01, "force.contact_stiffness_N_per_um": "inf"}


def _run(tmp_path: Path, overrides: dict, mode: str = "lockstep", can_fuzz: int = 0) -> dict:
    arg = json.dumps({"overrides": overrides, "work": str(tmp_path / "work"),
                      "build": str(BUILD), "mode": mode, "can_fuzz": can_fuzz})
    return run_json_script([sys.executable, "-c", SCRIPT, arg], 280)


def _bus(out: dict) -> dict:
    buses = out["report"]["canbus"]["buses"]
    assert [b["name"] for b in buses] == ["grind"], buses
    return buses[0]


def _clean(st: dict) -> None:
    """A daemon that finished without refusing anything, every frame on CAN."""
    assert st["state"] == "done", st
    assert st["rx_bad_decode"] == st["rx_bad_value"] == st["rx_bad_step"] == 0, st
    c = st["can"]
    assert c["bad_frame"] == c["bad_sequence"] == c["sets_dropped"] == c["bad_payload"] == 0, c
    assert c["tx_refused"] == c["tx_errors"] == 0 and not c["broken"], c


def test_lockstep_over_can_equals_an_offline_run_on_quantised_messages(tmp_path):
    out = _run(tmp_path, dict(EVERYTHING, **{"machine.file": _machine(tmp_path)}))
    assert out["report"]["exit_status"] == {"grind-processd": 0,
                                            "grind-dynamicsd": 0}
    assert out["steps"] == out["total"] > 4000
    # every record of the run (forces, the structure's response, the effects' doing) and
    # the surface are those of libgrind run offline on the quantised messages
    assert out["same_as_quantised"], f"{out['ndiff_quantised']} doubles differ"
    assert out["same_surface_as_quantised"]
    p, d = out["status"]["grind-processd"], out["status"]["grind-dynamicsd"]
    _clean(p)
    _clean(d)
    # the bus carried the stated sets: one axis state and one force a step, the STOP,
    # and a set again for every re-sent axis state and every answer to a repeat
    again = d["tx_retransmit"] * AXIS_FRAMES + p["rx_duplicate"] * FORCE_FRAMES
    frames = out["steps"] * (AXIS_FRAMES + FORCE_FRAMES) + CONTROL_FRAMES + again
    bus = _bus(out)
    assert bus["frames"] == frames == d["can"]["tx_frames"] + p["can"]["tx_frames"], (bus, frames)
    assert d["can"]["rx_frames"] == p["can"]["tx_frames"] and \
        p["can"]["rx_frames"] == d["can"]["tx_frames"]          # nothing lost or added
    assert bus["bits_nominal"] == BITS_8_NOMINAL * frames
    assert bus["bits_worst"] == BITS_8_WORST * frames
    assert p["can"]["rx_messages"] == out["steps"] + d["tx_retransmit"] + 1   # + the STOP


def _machine(tmp_path: Path) -> str:
    f = tmp_path / "machine.toml"
    f.write_text(MACHINE)
    return str(f)


def _force_law_bound(out: dict, fn_sim: "np.ndarray", rpm: float, infeed_m: float):
    """The largest raw Fn difference a step can have between a run whose process sees the
    poses quantised to the stated position resolution and the offline run, on a rigid
    machine with a rigid contact, a flat workpiece as wide as the wheel (all strips alike),
    X fixed, dt = dy / v (the wheel advances one row a step).

    Per strip j of width dx the force law is fn_j = K h_ref^n h_j^(1-n) dx with the chip
    thickness h_j = v_j / (dx dt vs) (eqs. 1-5; summed, eq. 13), v_j the strip's volume
    removed in the step.  The process sees y and z within u = 2^-31 m (half of 2^-30) of
    the offline pose, the first stroke's surface within u as well (a cut is a minimum of
    wheel profiles: 1-Lipschitz in them), plus float32 rounding of the z-buffer's heights
    (below 2^-38 m at these depths).  Within a stroke z is the same every step, so on the
    rows already cut the error of v_j is the slope of the wheel arc times the error of the
    advance (at most 2u), summed: at most 2u a dx (the arc rises by the depth a over its
    engaged part); a row cut for the first time (at most two a step) adds (1 + s) 2u dy
    dx, s = sqrt(2 a / R) the arc's steepest slope.  So |dv_j| <= dV = (2 u a + 4 (1 + s)
    u dy) dx and |dh_j| <= dh = dV / (dx dt vs).  The concave h^(1-n) then bounds the
    force change by min(eps h_min^(eps-1) dh, dh^eps) per strip (eps = 1 - n, h_min =
    h - dh: the mean value theorem, and subadditivity where h is small, at a stroke's
    entry), times the strips; the wheel speed (2^-20 rad/s) adds eps dw/w Fn, the force
    frame half its resolution, 2^-11 N.  h comes from the offline Fn by the same law."""
    import math
    import numpy as np
    si = out["si"]
    eps = 1.0 - N_EXP                                   # Table 2
    k_si = K_N_PER_MM2 * 1e6                            # N/m^2 = J/m^3
    h_ref = 1e-3                                        # eq. 13's mm
    R = 0.5e-3 * D_MM
    omega = rpm * 2 * math.pi / 60
    dx, dy, dt = si["dx_m"], si["dy_m"], si["dt_s"]
    strips = round(57.0e-3 / dx)
    coef = strips * k_si * h_ref ** N_EXP * dx          # Fn = coef h^eps
    u = 2.0 ** -31 + 2.0 ** -38
    s = math.sqrt(2 * infeed_m / R)
    dV = (2 * u * infeed_m + 4 * (1 + s) * u * dy) * dx
    dh = dV / (dx * dt * omega * R)
    h = (np.maximum(fn_sim, 0) / coef) ** (1 / eps)
    h_min = np.maximum(h - dh, 0)
    with np.errstate(divide="ignore"):
        linear = np.where(h_min > 0, eps * h_min ** (eps - 1) * dh, np.inf)
    return coef * np.minimum(linear, dh ** eps) + eps * 2.0 ** -20 / omega * fn_sim + 2.0 ** -11


def test_lockstep_over_can_on_a_rigid_machine_is_within_the_force_law_bound_of_sim(tmp_path):
    import numpy as np
    out = _run(tmp_path, RIGID)
    assert out["same_as_quantised"] and out["same_surface_as_quantised"]
    fs, fc = np.array(out["sim"]["fn_raw_N"]), np.array(out["can"]["fn_raw_N"])
    B = _force_law_bound(out, fs, rpm=1322.0, infeed_m=1e-5)
    ratio = np.abs(fc - fs) / B
    assert ratio.max() <= 1.0, (ratio.max(), int(ratio.argmax()), fs[ratio.argmax()])
    # the filtered Fn (eq. 11: a convex combination of the raw ones) within the bound's
    # running maximum
    fo_s, fo_c = np.array(out["sim"]["fn_N"]), np.array(out["can"]["fn_N"])
    Bo = np.maximum.accumulate(B - 2.0 ** -11) + 2.0 ** -11
    assert (np.abs(fo_c - fo_s) <= Bo).all()
    # the quantisation shows (a transport carrying doubles would give 0 here) but is far
    # inside the bound in the steady cut: about 1.5e-4 of Fn against 2.5e-4
    steady = fs > 0.5 * fs.max()
    assert 0 < np.abs(fc - fs)[steady].max() < 2.5e-4 * fs.max()
    # the surface: within half a resolution of Z plus the arc's slope times half one of Y
    s = (2 * 1e-5 / (0.5e-3 * D_MM)) ** 0.5
    assert 0 < out["surface_diff_vs_sim_m"] <= (1 + s) * 2.0 ** -31 + 2.0 ** -37


@SKIP_TIMING_IF_SANITIZED
def test_realtime_over_can_completes(tmp_path):
    # test_cosim_rt.py's run: two 75 mm strokes, ~2,000 periods of 1 ms (hold 100, as
    # there: this VM's hypervisor stalls would otherwise end it in the safe state)
    out = _run(tmp_path, {"workpiece.length_mm": 75.0, "workpiece.width_mm": 57.0,
                          "programme.passes": 2}, mode="realtime")
    assert out["report"]["exit_status"] == {"grind-processd": 0,
                                            "grind-dynamicsd": 0}
    assert out["steps"] == out["total"] > 15000
    p, d = out["status"]["grind-processd"], out["status"]["grind-dynamicsd"]
    for st in (p, d):
        _clean(st)
        assert st["mode"] == "realtime" and st["lost"] == 0, st
        assert 1900 <= st["rt_periods"] <= 2600, st
    assert p["rt_steps_cut"] == out["total"]
    # one axis state a period one way, one force a period the other, then the STOP
    bus = _bus(out)
    assert bus["frames"] == d["can"]["tx_frames"] + p["can"]["tx_frames"]
    assert p["can"]["tx_frames"] == FORCE_FRAMES * p["rt_forces_sent"]
    # (processd's messages: the axis states and the STOP, every one received)
    assert d["can"]["tx_frames"] == AXIS_FRAMES * (p["can"]["rx_messages"] - 1) + CONTROL_FRAMES
    # every force but the last one or two (sent after the dynamics daemon's last period)
    assert d["can"]["rx_frames"] == FORCE_FRAMES * d["can"]["rx_messages"]
    assert 0 <= p["rt_forces_sent"] - d["can"]["rx_messages"] <= 3, (p, d)


def test_hostile_frames_are_counted_and_the_run_ends_as_an_undisturbed_one(tmp_path):
    out = _run(tmp_path, RIGID, can_fuzz=140)
    sent = out["report"]["can_fuzz_sent"]
    assert set(sent) == {"wrong_dlc", "unknown_id", "missing_member", "repeated_member",
                         "mixed_counters", "nan_pattern", "foreign"} and min(sent.values()) >= 15
    assert out["report"]["exit_status"] == {"grind-processd": 0,
                                            "grind-dynamicsd": 0}
    # the same records and surface as the undisturbed run: the quantised offline one,
    # bit for bit (a set broken by a hostile frame is sent again)
    assert out["same_as_quantised"], f"{out['ndiff_quantised']} doubles differ"
    assert out["same_surface_as_quantised"]
    for name in ("grind-processd", "grind-dynamicsd"):
        st = out["status"][name]
        c = st["can"]
        assert st["state"] == "done", st
        assert c["bad_frame"] > 0 and c["bad_sequence"] > 0 and c["sets_dropped"] > 0, c
        assert c["ignored"] > 0, c                         # other users' frames
        assert c["bad_payload"] + st["rx_bad_value"] + st["rx_bad_step"] > 0, st
        assert st["rx_bad_decode"] == c["bad_frame"] + c["bad_sequence"] + \
            c["sets_dropped"] + c["bad_payload"], st
    bus = _bus(out)
    assert bus["frames"] > 14 * out["steps"]


def test_cosim_command_over_can_reports_the_bus(tmp_path):
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "grindtools", "cosim", "--transport", "can",
                        "--out", str(out), "--set", "workpiece.length_mm=16",
                        "--set", "workpiece.width_mm=57", "--set", "programme.passes=1",
                        "--no-pictures"], capture_output=True, text=True, env=cosim_env(),
                       timeout=250, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "CAN bus:" in r.stdout and "bits a step" in r.stdout, r.stdout
    summ = json.loads((out / "summary.json").read_text())
    can = summ["cosim"]["can"]
    assert summ["cosim"]["transport"] == "can"
    steps = summ["steps"]
    assert can["frames"] == 14 * steps + CONTROL_FRAMES, can          # no re-sends here
    assert abs(can["bits_per_step_nominal"] - can["frames"] * BITS_8_NOMINAL / steps) < 1e-9
    assert json.loads((out / "canbus.json").read_text())["buses"][0]["frames"] == can["frames"]
    assert (out / "forces.csv").stat().st_size > 0


def test_bad_transport_values_are_refused(tmp_path):
    sys.path.insert(0, str(ROOT / "tools"))
    from grindtools import config, plan
    text, _, _ = plan.make(config.load([], [("t", "workpiece.length_mm", 16.0)]))
    conf = tmp_path / "run.conf"
    conf.write_text(text)
    for spec, says in (("udp:x", "expected lcm, can:BUS or can:URL"),
                       ("can:", "expected lcm, can:BUS or can:URL"),
                       ("can:nosuch:x", "unknown CAN URL"),
                       ("can:socketcand:127.0.0.1:1/grind", "connect")):
        for d in ("grind-processd", "grind-dynamicsd"):
            r = subprocess.run([str(BUILD / "daemons" / d), "--config", str(conf),
                                "--transport", spec], capture_output=True, text=True, timeout=20)
            assert r.returncode != 0 and says in r.stderr, (d, spec, r.returncode, r.stderr)
