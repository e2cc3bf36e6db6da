"""Regenerative waviness between overlapping passes, either side of the stability limit
derived in docs/machine.md (section "Regeneration between passes").

Linearised about a steady multi-pass cut of actual depth a (a = infeed once the machine's
static deflection has settled), the force follows the old surface w_old at the front of the
contact arc and the wheel's vertical motion z: F - F0 = k' [w_old - z - tau_c dz/dt], with
the cutting stiffness k' = dFn/da = eps Fn / a (eq. 13) and the contact time
tau_c = l_c / Vw (the arc sweeps l_c b dz of extra material when the wheel moves by dz:
process damping).  The new surface is the wheel's lowest point, z = H(w) (F - F0), so a
waviness component at the frequency w = 2 pi Vw / lambda grows from pass to pass by
  G(w) = H k' / (1 + H k' (1 + j w tau_c)),
and the passes regenerate (waviness grows) iff max |G| > 1.  Both cases below use a single
workpiece mode of 30 N/um at 10 Hz; only the damping ratio differs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import N_EXP, eq13_fn, run_sim

F_N_HZ, K_N_PER_UM, A_MM, VW, RPM = 10.0, 30.0, 0.01, 20.0, 1322.0


def growth(zeta: float) -> tuple[float, float]:
    """max |G| and the wavelength (mm) where it is reached."""
    eps = 1 - N_EXP
    fn = eq13_fn(A_MM, VW, RPM)
    kp = eps * fn / (A_MM * 1000)                      # N/um
    tau = math.sqrt(2 * 200.0 * A_MM) / (VW * 1000 / 60)  # s
    f = np.linspace(0.2 * F_N_HZ, 4 * F_N_HZ, 20000)
    r = f / F_N_HZ
    H = 1 / (K_N_PER_UM * (1 - r**2 + 2j * zeta * r))  # um/N
    G = np.abs(H * kp / (1 + H * kp * (1 + 2j * math.pi * f * tau)))
    i = int(np.argmax(G))
    return float(G[i]), VW * 1000 / 60 / f[i]


def tone(x: np.ndarray, dx: float, lam: float) -> float:
    t = np.arange(len(x)) * dx
    A = np.column_stack([np.cos(2 * math.pi * t / lam), np.sin(2 * math.pi * t / lam), np.ones_like(t)])
    c, *_ = np.linalg.lstsq(A, x, rcond=None)
    return float(math.hypot(c[0], c[1]))


@pytest.mark.parametrize("zeta,side", [(0.02, "grows"), (0.5, "decays")])
def test_waviness_regenerates_only_beyond_the_limit(tmp_path, zeta, side):
    g, lam = growth(zeta)
    assert (g > 1.3) if side == "grows" else (g < 0.8)   # clearly either side of |G| = 1
    m = tmp_path / "m.toml"
    m.write_text(f'[[mode]]\nbody = "workpiece"\nfrequency_hz = {F_N_HZ}\n'
                 f"damping_ratio = {zeta}\nmodal_stiffness_N_per_um = {K_N_PER_UM}\n"
                 "direction_yz = [0.0, 1.0]\n")
    res = run_sim({"machine.file": str(m), "programme.infeed_mm": A_MM,
                   "programme.table_speed_m_per_min": VW, "wheel.speed_rpm": RPM,
                   "force.contact_stiffness_N_per_um": "inf", "workpiece.length_mm": 260.0,
                   "workpiece.width_mm": 57.0, "programme.passes": 6,
                   "workpiece.initial_waviness_um": 0.3,
                   "workpiece.initial_waviness_wavelength_mm": lam})
    # Amplitude at lambda over the middle of the workpiece after each pass.  The growth per
    # pass is the geometric mean over passes 3 to 6: by then the static deflection has
    # settled (actual infeed about a), and averaging over three passes evens out the
    # waviness that each pass's entry transient adds near lambda.
    amp = [tone(p.profile_m[6000:20000] * 1e6, 0.01, lam) for p in res.passes]
    measured = (amp[5] / amp[2]) ** (1 / 3)
    assert measured == pytest.approx(g, rel=0.15), (amp, g)
    assert (measured > 1) if side == "grows" else (measured < 1)
