"""Effects from the configuration: [effects.NAME] sections derived from the library's
registry, validated with the library's rules, and a load-dependent effect (thermal growth)
in the simulator against its closed-form fixed point with eq. 13."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from conftest import B_MM, MU, D_MM, eq13_fn, grind_cli, run_sim


def _write(tmp_path, text: str):
    p = tmp_path / "c.toml"
    p.write_text(text)
    return p


def test_effect_out_of_range_names_file_key_value_and_range(tmp_path):
    p = _write(tmp_path, "[effects.thermal]\nenabled = true\ntau_s = -1\n")
    r = grind_cli("sim", "--config", str(p), "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    assert str(p) in r.stderr and "effects.thermal.tau_s = -1.0" in r.stderr
    assert "allowed is a number > 0 and <= 100000 (s)" in r.stderr
    assert not (tmp_path / "o").exists()


def test_unknown_effect_and_moved_section_say_what_is_known(tmp_path):
    r = grind_cli("sim", "--config", str(_write(tmp_path, "[effects.wobble]\nenabled = true\n")),
                  "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "[effects.wobble]" in r.stderr
    for name in ("servo", "unbalance", "runout", "thermal"):
        assert name in r.stderr
    r = grind_cli("sim", "--config", str(_write(tmp_path, "[unbalance]\neccentricity_um = 8\n")),
                  "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "[effects.unbalance]" in r.stderr
    r = grind_cli("sim", "--set", "effects.runout.amplitude=2", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "amplitude_um" in r.stderr


def test_grind_effects_prints_a_config_with_every_effect(tmp_path):
    r = grind_cli("effects")
    assert r.returncode == 0, r.stderr
    doc = tomllib.loads(r.stdout)
    from grindtools import native
    names = [e.name for e in native.effects()]
    assert sorted(doc["effects"]) == sorted(names) and len(names) >= 4
    for e in native.effects():
        sec = doc["effects"][e.name]
        assert sec["enabled"] is False
        assert [sec[q.key] for q in e.params] == [q.choices[int(q.default)] if q.choices
                                                  else q.default for q in e.params]
    # the printed sections, enabled, are a valid configuration as they stand
    for name in names:
        doc["effects"][name]["enabled"] = True
    toml = lambda v: f'"{v}"' if isinstance(v, str) else str(v).lower()
    lines = ["[effects.%s]\n" % n + "".join(f"{k} = {toml(v)}\n"
                                            for k, v in doc["effects"][n].items()) for n in names]
    p = _write(tmp_path, "\n".join(lines))
    from grindtools import config
    cfg = config.load([str(p)])
    assert [ln.split()[0] for ln in config.effect_lines(cfg)] == names


def test_unbalance_flag_switches_the_effect_on(tmp_path):
    import argparse
    from grindtools import cli, config
    ap = argparse.ArgumentParser()
    cli.add_config_arguments(ap)
    ns = ap.parse_args(["--unbalance-um", "80", "--out", str(tmp_path)])
    cfg = config.load([], cli.overrides_from(ns))
    assert cfg["effects.unbalance"]["enabled"] is True
    assert cfg["effects.unbalance"]["eccentricity_um"] == 80.0
    assert config.effect_lines(cfg)[0].startswith("unbalance eccentricity_um=0x1.4")


def test_thermal_growth_reaches_its_fixed_point_with_eq13():
    """Rigid machine and contact, a long pass: the workpiece grows towards the wheel by
    delta = g P with P = Ft R omega = (Fn / mu) R omega, so the steady normal force is the
    fixed point Fn = eq13(a + delta).  Solved here by iteration on eq. 13, independently of
    the library; the simulated force at the end of the pass must match it within 1 %, and
    differ from the force without growth by more than 5 %."""
    a, vw, rpm, g, tau = 0.01, 5.0, 1322.0, 1.0, 0.02       # mm, m/min, rpm, um/kW, s
    omega, R_m = 2 * math.pi * rpm / 60, D_MM / 2000
    fn = eq13_fn(a, vw, rpm)
    for _ in range(200):
        P_kW = fn / MU * R_m * omega / 1000
        fn = eq13_fn(a + g * P_kW * 1e-3, vw, rpm)
    assert fn > 1.05 * eq13_fn(a, vw, rpm)
    res = run_sim({"programme.infeed_mm": a, "programme.table_speed_m_per_min": vw,
                   "wheel.speed_rpm": rpm, "force.contact_stiffness_N_per_um": "inf",
                   "workpiece.length_mm": 120.0, "workpiece.width_mm": B_MM,
                   "effects.thermal.enabled": True, "effects.thermal.gain_um_per_kW": g,
                   "effects.thermal.tau_s": tau})
    from grindtools import native
    rec = res.records
    fn_rec = rec[:, native.REC_COLS.index("fn_N")]
    y = rec[:, native.REC_COLS.index("y_m")]
    late = (y > 0.080) & (y < 0.110)        # > 60 time constants after entry, arc inside
    assert late.sum() > 1000
    assert float(np.mean(fn_rec[late])) == pytest.approx(fn, rel=0.01)


@pytest.mark.parametrize("profile", ["middle", "ends"])
def test_compliance_along_the_table_follows_its_fixed_point(profile):
    """A rigid machine, the contact stiffness k_c and a fixture compliance c(y) = shape(y)/k
    in series: at table position y the steady force is the fixed point of
    Fn = eq13(a - Fn (1/k_c + c(y))) (solved here by bisection, independently of the
    library): within 1 % in the middle and 20 % from an end of a long workpiece (400 mm, so
    that c(y) changes little over one contact length: the fixed point is quasi-static),
    and the two places differ as the profile says."""
    a, vw, rpm, kc, k, L = 0.01, 5.0, 1322.0, 200.0, 20.0, 400.0   # mm, N/um
    res = run_sim({"programme.infeed_mm": a, "programme.table_speed_m_per_min": vw,
                   "wheel.speed_rpm": rpm, "force.contact_stiffness_N_per_um": kc,
                   "workpiece.length_mm": L, "workpiece.width_mm": B_MM,
                   "filter.enabled": False,
                   "effects.compliance.enabled": True, "effects.compliance.k_N_per_um": k,
                   "effects.compliance.profile": profile})
    from grindtools import native
    fn = res.records[:, native.REC_COLS.index("fn_raw_N")]
    y = res.records[:, native.REC_COLS.index("y_m")] * 1e3

    def fixed_point(y_mm: float) -> float:
        u = min(1.0, max(-1.0, (y_mm - L / 2) / (L / 2)))
        c_um_per_N = 1 / kc + (1 - u * u if profile == "middle" else u * u) / k
        lo, hi = 0.0, eq13_fn(a, vw, rpm)
        for _ in range(100):                     # Fn - eq13(a - Fn c) is increasing in Fn
            mid = 0.5 * (lo + hi)
            if mid - eq13_fn(max(a - mid * c_um_per_N * 1e-3, 0.0), vw, rpm) > 0:
                hi = mid
            else:
                lo = mid
        return 0.5 * (lo + hi)

    got = {}
    for y0 in (L / 2, 0.2 * L):   # the middle, and 20 % from the entry end (arc inside)
        sel = np.abs(y - y0) < 0.5
        assert sel.sum() > 50
        got[y0] = float(fn[sel].mean())
        assert got[y0] == pytest.approx(fixed_point(y0), rel=0.01), (y0, got[y0], fixed_point(y0))
    softer_in_middle = got[L / 2] < got[0.2 * L]
    assert softer_in_middle == (profile == "middle")
