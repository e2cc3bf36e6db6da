"""Effects from the configuration: [effects.NAME] sections derived from the library's
registry, validated with the library's rules, and a load-dependent effect (thermal growth)
in the simulator against its closed-form fixed point with eq. 13; the extra structural
mode (the machine file's static compliance kept, the steady force kept, its refusals) and
grit noise (the Ornstein-Uhlenbeck statistics of Fn / Fn_nominal - 1, reproducible by
seed) in ./grind sim."""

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


# ---- the extra structural mode and grit noise (effects/mode.c, effects/grit.c) ----

def _paper_machine():
    from pathlib import Path
    return Path(__file__).resolve().parents[2] / "examples" / "machine_paper.toml"


def _static_zz_of(machine: dict) -> tuple[float, float, float]:
    """G_yy, G_yz, G_zz (um/N) of a machine file's modes and residual, in closed form:
    sum of d d^T / k_r (d the unit direction, k_r the modal stiffness) plus the residual."""
    g = np.array(machine["residual"]["compliance_um_per_N"], float)
    for md in machine["mode"]:
        d = np.array(md["direction_yz"], float)
        d /= np.linalg.norm(d)
        g = g + np.outer(d, d) / md["modal_stiffness_N_per_um"]
    return g[0, 0], g[0, 1], g[1, 1]


def test_mode_and_grit_run_in_sim_on_the_paper_machine(tmp_path):
    """A TOML with [effects.mode] and [effects.grit] runs in ./grind sim --machine
    examples/machine_paper.toml: the structure has the extra mode's two states, its static
    Z compliance is the file's (closed form: sum of d_z^2 / k_r plus the residual) to 1e-9,
    G_yy unchanged, G_yz scaled by sqrt(factor), factor = (G_zz - 1/k) / G_zz."""
    mf = _paper_machine()
    machine = tomllib.loads(mf.read_text())
    gyy, gyz, gzz = _static_zz_of(machine)
    k = 88.34
    factor = (gzz - 1 / k) / gzz
    p = _write(tmp_path, "[workpiece]\nlength_mm = 40.0\n"
               "[effects.mode]\nenabled = true\nf_Hz = 173.57\nzeta = 0.019\n"
               f"k_N_per_um = {k}\n"
               "[effects.grit]\nenabled = true\nsigma = 0.08\ntau_s = 2e-4\nseed = 3\n")
    out = tmp_path / "o"
    r = grind_cli("sim", "--config", str(p), "--machine", str(mf), "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    import json
    s = json.loads((out / "summary.json").read_text())["machine"]
    assert s["states"] == 2 * len(machine["mode"]) + 2
    G = np.array(s["static_compliance_um_per_N"])
    assert G[1, 1] == pytest.approx(gzz, rel=1e-9)
    assert G[0, 0] == pytest.approx(gyy, rel=1e-9)
    assert G[0, 1] == pytest.approx(gyz * math.sqrt(factor), rel=1e-9)
    assert s["static_stiffness_z_N_per_um"] == pytest.approx(1 / gzz, rel=1e-9)


@pytest.mark.parametrize("case", ["rigid", "soft", "dense"])
def test_mode_refusals_name_the_key_and_write_nothing(tmp_path, case):
    """The extra mode needs a modal machine file and must be stiffer than the whole
    machine (1/k < G_zz); each refusal says so, exit 2, nothing written."""
    args = ["--set", "effects.mode.enabled=true"]
    if case == "soft":
        args += ["--machine", str(_paper_machine()), "--set", "effects.mode.k_N_per_um=25"]
        want = ["effects.mode.k_N_per_um = 25", "allowed is k_N_per_um > 30"]
    elif case == "dense":
        m = tmp_path / "dense.toml"
        m.write_text("[machine]\nmethod = \"zoh\"\n[state_space]\n"
                     "A = [[0.0, 1.0], [-4e6, -400.0]]\nB = [[0.0, 0.0], [0.0, 1.0]]\n"
                     "C = [[0.0, 0.0], [1.0e-1, 0.0]]\n")
        args += ["--machine", str(m)]
        want = ["effects.mode", "dense state-space", "allowed: a modal machine file"]
    else:
        want = ["effects.mode", "rigid", "needs a machine file"]
    out = tmp_path / "o"
    r = grind_cli("sim", *args, "--out", str(out))
    assert r.returncode == 2, (r.returncode, r.stderr)
    for w in want:
        assert w in r.stderr, (w, r.stderr)
    assert not out.exists()


def _single_z_machine(tmp_path):
    m = tmp_path / "z.toml"
    m.write_text("[machine]\nmethod = \"zoh\"\n[residual]\n"
                 "compliance_um_per_N = [[0.0, 0.0], [0.0, 0.0]]\n"
                 "[[mode]]\nbody = \"wheel\"\nfrequency_hz = 100.0\ndamping_ratio = 0.05\n"
                 "modal_stiffness_N_per_um = 30.0\ndirection_yz = [0.0, 1.0]\n")
    return m


def test_the_extra_mode_keeps_the_steady_force():
    """One Z mode of 30 N/um (100 Hz, zeta 0.05): the steady force with the extra mode
    (173.57 Hz, zeta 0.019, 88.34 N/um) equals the one without, since the static
    compliance sets it; within what is left of the entry transient at the window's start,
    e^{-zeta w t} of the slowest open-loop mode (the cut only adds damping), times Fn."""
    import tempfile
    from pathlib import Path
    from grindtools import native
    with tempfile.TemporaryDirectory() as d:
        mf = _single_z_machine(Path(d))
        base = {"machine.file": str(mf), "workpiece.length_mm": 100.0,
                "workpiece.width_mm": B_MM, "filter.enabled": False}
        fn = {}
        for on in (False, True):
            res = run_sim(dict(base, **{"effects.mode.enabled": on, "effects.mode.f_Hz": 173.57,
                                         "effects.mode.zeta": 0.019,
                                         "effects.mode.k_N_per_um": 88.34}))
            y = res.records[:, native.REC_COLS.index("y_m")] * 1e3
            sel = (y > 50.0) & (y < 90.0)
            assert sel.sum() > 3000
            fn[on] = float(res.records[sel, native.REC_COLS.index("fn_raw_N")].mean())
            vw = res.si["table_speed_m_per_s"]
    slow = min(0.05 * 2 * math.pi * 100.0, 0.019 * 2 * math.pi * 173.57)
    settle = math.exp(-slow * (0.050 - 0.004) / vw)   # from 4 mm in to the window's start
    assert settle < 2e-5
    assert abs(fn[True] - fn[False]) <= settle * fn[False] + 1e-9 * fn[False], fn


def _grit_run(seed: int | None, sigma: float = 0.08, tau: float = 2e-4):
    over = {"workpiece.length_mm": 200.0, "workpiece.width_mm": B_MM,
            "force.contact_stiffness_N_per_um": "inf", "filter.enabled": False}
    if seed is not None:
        over.update({"effects.grit.enabled": True, "effects.grit.sigma": sigma,
                     "effects.grit.tau_s": tau, "effects.grit.seed": seed})
    return run_sim(over)


def test_grit_noise_has_the_ou_statistics_in_a_steady_cut():
    """Rigid machine and contact: the removal is the pose's, so Fn / Fn_nominal - 1 =
    sigma x_k, x the unit OU process sampled every dt.  Over the steady part (the wheel
    fully in), its mean and variance against 0 and sigma^2, its lag-one correlation
    against rho = e^{-dt/tau}, each within 5 standard errors of a stationary Gaussian
    AR(1) over N samples: the mean's sigma sqrt((1 + rho) / ((1 - rho) N)) (N (1 - rho) /
    (1 + rho) is the effective sample size), the variance's sigma^2 sqrt(2 (1 + rho^2) /
    ((1 - rho^2) N)), the lag-one's sqrt((1 - rho^2) / N)."""
    from grindtools import native
    sigma, tau = 0.08, 2e-4
    ref, got = _grit_run(None), _grit_run(1, sigma, tau)
    c = native.REC_COLS
    y = ref.records[:, c.index("y_m")] * 1e3
    steady = (y > 5.0) & (y < 195.0)
    e = got.records[steady, c.index("fn_raw_N")] / ref.records[steady, c.index("fn_raw_N")] - 1
    ft = got.records[steady, c.index("ft_raw_N")] / ref.records[steady, c.index("ft_raw_N")] - 1
    assert np.max(np.abs(ft - e)) < 1e-12                      # Ft scales as Fn
    n = e.size
    rho = math.exp(-got.si["dt_s"] / tau)
    assert n > 15000
    mean, var = float(e.mean()), float(e.var())
    r1 = float(np.mean((e[1:] - mean) * (e[:-1] - mean)) / var)
    assert abs(mean) <= 5 * sigma * math.sqrt((1 + rho) / ((1 - rho) * n))
    assert abs(var - sigma ** 2) <= 5 * sigma ** 2 * math.sqrt(2 * (1 + rho ** 2) / ((1 - rho ** 2) * n))
    assert abs(r1 - rho) <= 5 * math.sqrt((1 - rho ** 2) / n)


def test_grit_is_reproducible_by_seed_and_seeds_differ():
    from grindtools import native
    col = native.REC_COLS.index("fn_raw_N")
    a, b, c = (_grit_run(s).records[:, col] for s in (5, 5, 6))
    assert np.array_equal(a.view(np.uint64), b.view(np.uint64))
    live = a > 0
    assert np.mean(a[live] != c[live]) > 0.99
