"""The closed loop with a compliant machine (paper §2.5, §4): the static fixed point,
unbalance waviness and force ripple, machine-file errors and run-time divergence.
Expected values come from eq. 13 and closed forms computed here."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from conftest import B_MM, eq13_fn, grind_cli, run_sim


def fixed_point(a_nom_mm: float, vw: float, rpm: float, k_N_per_um: float) -> tuple[float, float]:
    """Fn and a_act solving Fn = eq13(a_act), a_act = a_nom - Fn/k (bisection)."""
    lo, hi = 0.0, eq13_fn(a_nom_mm, vw, rpm)
    for _ in range(200):
        f = 0.5 * (lo + hi)
        a = a_nom_mm - f / k_N_per_um * 1e-3
        if a <= 0 or f > eq13_fn(a, vw, rpm):
            hi = f
        else:
            lo = f
    return lo, a_nom_mm - lo / k_N_per_um * 1e-3


def machine_file(tmp_path, text: str) -> str:
    p = tmp_path / "machine.toml"
    p.write_text(text)
    return str(p)


RESIDUAL_30 = "[residual]\ncompliance_um_per_N = [[0.0, 0.0], [0.0, %r]]\n" % (1 / 30)
MODAL_30 = """
[residual]
compliance_um_per_N = [[0.0, 0.0], [0.0, 0.0183333333333]]
[[mode]]
body = "wheel"
frequency_hz = 120.0
damping_ratio = 0.05
modal_stiffness_N_per_um = 100.0
direction_yz = [0.0, 1.0]
[[mode]]
body = "workpiece"
frequency_hz = 260.0
damping_ratio = 0.08
modal_stiffness_N_per_um = 200.0
direction_yz = [0.0, 1.0]
"""


@pytest.mark.parametrize("text", [RESIDUAL_30, MODAL_30], ids=["residual", "two-modes"])
def test_static_fixed_point_with_30_N_per_um(tmp_path, text):
    # 1/30 = 0.01833 + 1/100 + 1/200 um/N: both machines are 30 N/um static in Z.
    fn, a_act = fixed_point(0.01, 5, 1322, 30.0)
    assert fn == pytest.approx(103, abs=1) and a_act * 1e3 == pytest.approx(6.6, abs=0.1)
    res = run_sim({"machine.file": machine_file(tmp_path, text), "programme.infeed_mm": 0.01,
                   "force.contact_stiffness_N_per_um": "inf", "workpiece.length_mm": 60.0,
                   "workpiece.width_mm": B_MM})
    p = res.passes[0]
    assert p.means["fn_N"] == pytest.approx(fn, rel=0.01)
    assert p.means["actual_infeed_m"] * 1e3 == pytest.approx(a_act, rel=0.01)
    assert res.structure.static_compliance()[1, 1] == pytest.approx(1e-6 / 30, rel=1e-6)


def tone(x: np.ndarray, spacing: float, period: float) -> float:
    """Amplitude of the sinusoid of the given period in x (least squares, mean removed)."""
    t = np.arange(len(x)) * spacing
    A = np.column_stack([np.cos(2 * math.pi * t / period), np.sin(2 * math.pi * t / period),
                         np.ones_like(t)])
    c, *_ = np.linalg.lstsq(A, x, rcond=None)
    return float(math.hypot(c[0], c[1]))


def dominant_period(x: np.ndarray, spacing: float) -> float:
    n = len(x) * 16
    spec = np.abs(np.fft.rfft((x - x.mean()) * np.hanning(len(x)), n))
    f = np.fft.rfftfreq(n, spacing)
    i = int(np.argmax(spec[1:])) + 1
    return 1 / f[i]


@pytest.fixture(scope="module")
def unbalance_runs(tmp_path_factory):
    path = machine_file(tmp_path_factory.mktemp("m"), MODAL_30)
    runs = {}
    for e in (80, 160, 240):
        runs[e] = run_sim({"machine.file": path, "effects.unbalance.enabled": True,
                           "effects.unbalance.eccentricity_um": e,
                           "programme.infeed_mm": 0.02, "wheel.speed_rpm": 1340,
                           "force.contact_stiffness_N_per_um": "inf",
                           "workpiece.length_mm": 120.0, "workpiece.width_mm": B_MM})
    return runs


def test_unbalance_waviness_wavelength_is_vw_over_wheel_frequency(unbalance_runs):
    from grindtools import outputs
    res = unbalance_runs[80]
    w = outputs.waviness_of(res)
    expected_mm = (5000 / 60) / (1340 / 60)           # Vw / f_wheel = 3.73 mm
    assert dominant_period(w.profile, 0.01) == pytest.approx(expected_mm, rel=0.01)


def test_unbalance_ripple_and_waviness_grow_linearly(unbalance_runs):
    from grindtools import outputs
    from grindtools.sim import COLUMNS
    f_wheel = 1340 / 60
    lam = (5000 / 60) / f_wheel
    ripple, wav = {}, {}
    for e, res in unbalance_runs.items():
        p = res.passes[0]
        k0, k1 = p.window
        fn = res.records[k0:k1, COLUMNS.index("fn_raw_N")]
        ripple[e] = tone(fn, res.si["dt_s"], 1 / f_wheel)
        wav[e] = tone(outputs.waviness_of(res).profile, 0.01, lam)
    assert ripple[80] > 1.0 and wav[80] > 0.05  # a real effect, not noise
    for e in (160, 240):
        assert ripple[e] / ripple[80] == pytest.approx(e / 80, rel=0.05)
        assert wav[e] / wav[80] == pytest.approx(e / 80, rel=0.05)


def test_no_unbalance_no_waviness(tmp_path, unbalance_runs):
    from grindtools import outputs
    res = run_sim({"machine.file": machine_file(tmp_path, MODAL_30), "programme.infeed_mm": 0.02,
                   "wheel.speed_rpm": 1340, "force.contact_stiffness_N_per_um": "inf",
                   "workpiece.length_mm": 120.0, "workpiece.width_mm": B_MM})
    # Only the tails of the entry and exit transients remain: a tenth of the 80 um case.
    assert outputs.waviness_of(res).wa < 0.1 * outputs.waviness_of(unbalance_runs[80]).wa


BAD_MACHINES = [
    ("[[mode]]\nfrequency_hz = 50\ndamping_ratio = -0.01\nmodal_mass_kg = 10\n",
     "damping_ratio"),
    ("[[mode]]\nfrequency_hz = 50\ndamping_ratio = 0.01\nmodal_mass_kg = 0\n", "modal_mass_kg"),
    ("[state_space]\nA = [[-1.0, 0.0]]\nB = [[1.0, 0.0]]\nC = [[1.0], [0.0]]\n", "state_space.A"),
    ("[state_space]\nA = [[1.0, 0.0], [0.0, -1.0]]\nB = [[1.0, 0.0], [0.0, 1.0]]\n"
     "C = [[1.0, 0.0], [0.0, 1.0]]\n", "A"),
    ("[[mode]]\nfrequency_hz = 50\ndamping_ratio = 0.01\nmodal_mass_kg = 10\ncolour = 1\n",
     "colour"),
    ("[residual]\ncompliance_um_per_N = [[0.01, 0.0]]\n", "residual.compliance_um_per_N"),
]


@pytest.mark.parametrize("text,needle", BAD_MACHINES, ids=[b[1] for b in BAD_MACHINES])
def test_bad_machine_file_names_the_entry(tmp_path, text, needle):
    path = machine_file(tmp_path, text)
    r = grind_cli("sim", "--out", str(tmp_path / "o"), "--machine", path, "--quiet",
                  "--workpiece-length-mm", "20", "--workpiece-width-mm", "57")
    assert r.returncode != 0
    assert path in r.stderr and needle in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()


def test_unstable_coupling_stops_with_a_clear_message(tmp_path):
    # A displacement limit below the unbalance response: the run must stop, not write NaN.
    text = MODAL_30 + "[machine]\ndiverge_limit_mm = 0.0001\n"
    path = machine_file(tmp_path, text)
    out = tmp_path / "o"
    r = grind_cli("sim", "--out", str(out), "--machine", path, "--unbalance-um", "240",
                  "--quiet", "--workpiece-length-mm", "40", "--workpiece-width-mm", "57")
    assert r.returncode != 0
    assert "unstable" in r.stderr and "diverge_limit_mm" in r.stderr, r.stderr
    assert not out.exists()


def test_cli_summary_has_the_dynamic_keys(tmp_path):
    path = machine_file(tmp_path, MODAL_30)
    out = tmp_path / "o"
    r = grind_cli("sim", "--out", str(out), "--machine", path, "--unbalance-um", "80",
                  "--quiet", "--workpiece-length-mm", "60", "--workpiece-width-mm", "57",
                  "--contact-stiffness-N-per-um", "inf")
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    for key in ("waviness_wt_um", "waviness_wa_um", "actual_infeed_um"):
        assert isinstance(s[key], float), key
    assert s["machine"]["static_stiffness_z_N_per_um"] == pytest.approx(30, rel=1e-6)
    for f in ("waviness.csv", "waviness.png", "surface_render.png", "forces.png"):
        assert (out / f).stat().st_size > 0


@pytest.mark.parametrize("vw,e_um", [(5.0, 0.1), (20.0, 1.0)])
def test_runout_on_a_rigid_machine_leaves_its_own_amplitude(vw, e_um):
    """The wheel's lowest point traces the run-out e sin(theta); where the wave's curvature
    e (2 pi / lambda)^2 stays well below the wheel's 1/R the surface copies it, so the
    waviness profile is e times the Gaussian filter's transmission at lambda = Vw / f_wheel."""
    from grindtools import outputs
    rpm = 1322.0
    lam = vw * 1000 / 60 / (rpm / 60)
    assert e_um * 1e-3 * (2 * math.pi / lam) ** 2 < 0.1 / 200.0
    res = run_sim({"effects.runout.enabled": True, "effects.runout.amplitude_um": e_um,
                   "force.contact_stiffness_N_per_um": "inf",
                   "programme.table_speed_m_per_min": vw, "wheel.speed_rpm": rpm,
                   "workpiece.length_mm": 80.0, "workpiece.width_mm": B_MM})
    w = outputs.waviness_of(res)
    alpha = math.sqrt(math.log(2) / math.pi)
    t_low = math.exp(-math.pi * (alpha * 0.8 / lam) ** 2)
    t_high = 1 - math.exp(-math.pi * (alpha * 25.0 / lam) ** 2)
    assert tone(w.profile, 0.01, lam) == pytest.approx(e_um * t_low * t_high, rel=0.02)
