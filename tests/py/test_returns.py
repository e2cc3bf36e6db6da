"""The return between strokes ([programme] return_stroke_s, docs/machine.md "The
programme"): a measured campaign's unidirectional passes with the wheel lifted and the
table back at the start in a stated time, the loop stepping all along.

Expected values are closed forms or the programme without a return, never the code under
test: the thermal growth decays over the return as delta_end exp(-T / tau) and the spindle
droop's speed deficit as exp(-T / (J d)) (T = ceil(return_stroke_s / dt) dt, read from the
library's state), the wheel wear keeps what it lost, nothing is cut; return_stroke_s = 0
is the programme as it was run before returns existed (grind_loop_run_pass stroke by
stroke after a rebase, the Python-accumulated clock), bit for bit; bad values are refused
naming the key, the value and what is allowed."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from conftest import grind_cli, run_sim

# Three +Y passes of 10 um on a 20 mm workpiece as wide as the wheel (2,400 steps each).
BASE = {"workpiece.length_mm": 20.0, "workpiece.width_mm": 57.0, "programme.passes": 3,
        "programme.alternate": False}


def _cfg(**over):
    from grindtools import config
    return config.load([], [("test", k, v) for k, v in dict(BASE, **over).items()])


def _stepwise(cfg):
    """The run configuration's source through the loop stroke by stroke, as sim.run steps
    it, with the named effects' states read from the library at the end of each stroke
    and at the end of the return after it."""
    from grindtools import native, plan
    text, info, _ = plan.make(cfg)
    rc = native.RunConf.from_text(text, "test")
    proc = native.Process.from_runconf(rc)
    loop = native.ClosedLoop(proc, rc)
    src = rc.source(proc.model)
    names = ("thermal", "droop", "wear")
    out, step = [], 0
    for (s, p, n, y0), nret in zip(info["jobs"], info["returns"]):
        loop.run_source(src, step, step + n)
        end = {k: loop.effect_state(k) for k in names}
        removed, heights = proc.removed_volume_m3(), proc.heights()
        rows = loop.run_source(src, step + n, step + n + nret) if nret else None
        back = {k: loop.effect_state(k) for k in names}
        out.append({"end": end, "back": back, "rows": rows, "removed": removed,
                    "heights": heights, "removed_after": proc.removed_volume_m3(),
                    "heights_after": proc.heights(), "nret": nret})
        step += n + nret
    return info, out


def test_thermal_growth_decays_over_the_return_as_its_closed_form():
    tau = 0.2
    cfg = _cfg(**{"programme.return_stroke_s": 0.5, "effects.thermal.enabled": True,
                  "effects.thermal.tau_s": tau, "effects.thermal.gain_um_per_kW": 1.0})
    info, strokes = _stepwise(cfg)
    T = info["returns"][0] * info["si"]["dt_s"]
    assert info["returns"] == [math.ceil(0.5 / info["si"]["dt_s"])] * 2 + [0]
    assert T == pytest.approx(info["return_time_s"]) and 0.5 <= T < 0.5 + info["si"]["dt_s"]
    for st in strokes[:2]:
        d_end, d_next = st["end"]["thermal"][0], st["back"]["thermal"][0]
        assert d_end > 1e-8                 # the stroke heated the workpiece
        assert d_next == pytest.approx(d_end * math.exp(-T / tau), rel=1e-9)
        assert st["end"]["droop"] is None   # not enabled: not in the loop


def test_droop_recovers_and_wear_is_kept_over_the_return():
    d_rpm_per_Nm, J = 3.0, 0.5
    cfg = _cfg(**{"programme.return_stroke_s": 0.3, "effects.droop.enabled": True,
                  "effects.droop.rpm_per_Nm": d_rpm_per_Nm, "effects.droop.inertia_kg_m2": J,
                  "effects.wear.enabled": True, "effects.wear.G_ratio": 5.0})
    info, strokes = _stepwise(cfg)
    T = info["return_time_s"]
    tau = J * d_rpm_per_Nm * 2 * math.pi / 60      # J d, d in rad/s per N m
    for st in strokes[:2]:
        w_end, w_next = st["end"]["droop"][0], st["back"]["droop"][0]
        assert w_end > 1e-3
        assert w_next == pytest.approx(w_end * math.exp(-T / tau), rel=1e-9)
        assert st["end"]["wear"][0] > 0
        assert st["back"]["wear"][0] == st["end"]["wear"][0]      # carried unchanged
        # nothing is cut over the return: no force, no volume, the surface as it was
        from grindtools.native import REC_COLS
        rows = st["rows"]
        for c in ("fn_raw_N", "ft_raw_N", "engaged_cells"):
            assert not rows[:, REC_COLS.index(c)].any(), c
        assert st["removed_after"] == st["removed"]
        assert np.array_equal(st["heights_after"], st["heights"])


def test_return_zero_is_the_programme_without_returns_bit_for_bit():
    # The runs' reference is the way sim.run stepped a programme before returns existed:
    # per stroke a rebase to its depth, then grind_loop_run_pass from the stroke's start
    # time accumulated in Python (t += n dt).  The run configuration has no return line.
    from grindtools import native, plan, sim
    over = {"programme.return_stroke_s": 0.0, "effects.thermal.enabled": True,
            "effects.servo.enabled": True, "effects.droop.enabled": True,
            "workpiece.initial_waviness_um": 0.5}
    for alternate in (False, True):
        cfg = _cfg(**over, **{"programme.alternate": alternate})
        res = sim.run(cfg, progress=False)
        text, info, heights = plan.make(cfg)
        assert "return." not in text and info["returns"] == [0, 0, 0]
        rc = native.RunConf.from_text(text, "test")
        proc = native.Process.from_runconf(rc)
        loop = native.ClosedLoop(proc, rc)
        native.set_heights(proc, heights)
        t, blocks = 0.0, []
        for s, p, n, y0 in info["jobs"]:
            proc.rebase(p.z_m)
            blocks.append(loop.run_pass(p, 0, n, t))
            t += n * info["si"]["dt_s"]
        ref = np.vstack(blocks)
        got = res.records[:, :len(native.REC_COLS)]
        assert got.shape == ref.shape
        assert np.array_equal(got.view(np.uint64), ref.view(np.uint64)), alternate
        assert np.array_equal(res.heights_m.view(np.uint64), proc.heights().view(np.uint64))
        assert not res.records[:, sim.COLUMNS.index("returning")].any()
        assert res.return_time_s == 0 and all(pr.return_steps == 0 for pr in res.passes)


def test_returns_join_the_time_series_and_the_results_stay_per_stroke():
    # A rigid machine without effects: the return changes nothing of the cut, so every
    # stroke's figures are those of the programme without a return; the time series has
    # the return's rows between the strokes, forces 0, the clock going on.
    from grindtools import sim
    from grindtools.native import REC_COLS
    none = run_sim(BASE)
    res = run_sim(dict(BASE, **{"programme.return_stroke_s": 0.25}))
    dt = res.si["dt_s"]
    nret = math.ceil(0.25 / dt)
    rec, col = res.records, sim.COLUMNS.index
    back = rec[:, col("returning")] == 1
    assert back.sum() == 2 * nret and len(rec) == len(none.records) + 2 * nret
    assert not rec[back][:, [col("fn_raw_N"), col("ft_raw_N"), col("engaged_cells")]].any()
    assert np.allclose(np.diff(rec[:, col("t_s")]), dt, rtol=1e-9, atol=0)
    assert list(rec[back][:, col("pass")][[0, -1]]) == [0, 1]   # the stroke it follows
    # the return: the wheel at the clearance (1 mm) while the table goes back to y start
    z, y = rec[back][:, col("z_m")], rec[back][:, col("y_m")]
    assert z.max() == pytest.approx(1e-3, abs=1e-15) and (z >= -3e-5).all()
    first_y = [rec[rec[:, col("pass")] == i][0, col("y_m")] for i in (1, 2)]
    assert y[nret - 1 - nret // 10] == pytest.approx(first_y[0], abs=1e-12)
    for a, b in zip(res.passes, none.passes):
        assert (a.steps, a.window) == (b.steps, b.window)
        for k in ("fn_N", "ft_N", "actual_infeed_m"):
            assert a.means[k] == pytest.approx(b.means[k], rel=1e-6), k
        assert np.allclose(a.profile_m, b.profile_m, rtol=0, atol=1e-12)
    assert [p.return_steps for p in res.passes] == [nret, nret, 0]
    assert res.passes[1].t0_s == pytest.approx(res.passes[0].return_t0_s + nret * dt)
    assert res.removed_volume_m3 == pytest.approx(none.removed_volume_m3, rel=1e-9)


def test_alternating_strokes_get_a_dwell_with_the_wheel_lifted():
    # alternate = true: the return is a dwell at each reversal (lift, the overrun's
    # change, lower); the thermal closed form holds as for a return stroke.
    cfg = _cfg(**{"programme.alternate": True, "programme.return_stroke_s": 0.1,
                  "effects.thermal.enabled": True, "effects.thermal.tau_s": 0.05})
    info, strokes = _stepwise(cfg)
    T = info["return_time_s"]
    for st in strokes[:2]:
        d_end = st["end"]["thermal"][0]
        assert st["back"]["thermal"][0] == pytest.approx(d_end * math.exp(-T / 0.05), rel=1e-9)
        assert not st["rows"][:, 12].any()   # fn_raw_N
    ys = [st["rows"][:, 1] for st in strokes[:2]]
    assert all(np.ptp(y) < 1e-3 for y in ys)   # the table barely moves: no return stroke


def test_cli_summary_states_the_return_and_forces_csv_holds_it(tmp_path):
    out = tmp_path / "o"
    r = grind_cli("sim", "--set", "workpiece.length_mm=20", "--set", "workpiece.width_mm=57",
                  "--set", "programme.passes=2", "--set", "programme.alternate=false",
                  "--set", "programme.return_stroke_s=0.2", "--quiet", "--out", str(out))
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    nret = math.ceil(0.2 / s["dt_s"])
    assert s["return_stroke_s"] == 0.2 and s["return_steps"] == nret
    assert s["return_time_s"] == pytest.approx(nret * s["dt_s"])
    assert [p["return_steps"] for p in s["passes"]] == [nret, 0]
    assert s["passes"][1]["t_start_s"] == pytest.approx(s["passes"][0]["return_t_start_s"]
                                                        + s["return_time_s"])
    assert s["steps"] == sum(p["steps"] + p["return_steps"] for p in s["passes"])
    csv = np.loadtxt(out / "forces.csv", delimiter=",", skiprows=1)
    assert len(csv) == s["steps"]
    assert s["simulated_time_s"] == pytest.approx(csv[-1, 0] + s["dt_s"])


@pytest.mark.parametrize("value, why", [
    ("-1", "programme.return_stroke_s = -1.0 is out of range: allowed is a number >= 0"),
    ("nan", "programme.return_stroke_s = nan is out of range: allowed is a number >= 0"),
    ("inf", "programme.return_stroke_s = inf is out of range"),
    ("soon", "programme.return_stroke_s = 'soon': expected a number >= 0"),
    ("1e-4", "return.time_s = 0.0001: the return after stroke 0 would move"),
])
def test_bad_return_times_are_refused_naming_key_value_and_what_is_allowed(tmp_path, value, why):
    r = grind_cli("sim", "--set", "programme.passes=2", "--set", "workpiece.length_mm=20",
                  "--set", "programme.alternate=false",
                  "--set", f"programme.return_stroke_s={value}", "--out", str(tmp_path / "o"))
    assert r.returncode == 2, r.stderr
    assert why in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()


def test_bad_clearance_and_toml_types_are_refused(tmp_path):
    r = grind_cli("sim", "--set", "programme.return_clearance_mm=0", "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    assert "programme.return_clearance_mm = 0.0 is out of range: allowed is a number > 0" in r.stderr
    p = tmp_path / "c.toml"
    p.write_text("[programme]\nreturn_stroke_s = \"2 s\"\n")
    r = grind_cli("sim", "--config", str(p), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and str(p) in r.stderr
    assert "programme.return_stroke_s = '2 s': expected a number >= 0" in r.stderr
