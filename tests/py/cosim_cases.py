"""The co-simulation tests' shared cases: the two-mode test machine and the run that takes
every path (test_cosim.py, test_cosim_can.py)."""

MACHINE = """
[machine]
method = "zoh"
[residual]
compliance_um_per_N = [[0.010, 0.0], [0.0, 0.0083333333]]
[[mode]]
body = "wheel"
frequency_hz = 85.0
damping_ratio = 0.04
modal_stiffness_N_per_um = 62.514
direction_yz = [0.25, 0.97]
[[mode]]
body = "workpiece"
frequency_hz = 160.0
damping_ratio = 0.06
modal_stiffness_N_per_um = 96.002
direction_yz = [-0.2, 0.98]
"""

# Two strokes (two infeed levels, alternating direction: rebase, both directions), a
# compliant two-mode machine, every effect (servo feed drives, unbalance, run-out, and
# thermal growth, wheel wear and spindle droop, which follow the step's load that the
# dynamics daemon gets from the process daemon's answer, droop changing the wheel speed
# the process sees; the fixture compliance along the table; grit noise, whose factor on the
# specific energy travels in axis_state_t) and an initial waviness: every path.  The modal
# machine's tests add the extra structural mode (MODE), which the sparse one refuses.
OVERRIDES = {"effects.servo.enabled": True, "workpiece.length_mm": 16.0,
             "workpiece.width_mm": 57.0, "programme.passes": 2, "programme.infeed_mm": 0.01,
             "effects.unbalance.enabled": True, "effects.unbalance.eccentricity_um": 80.0,
             "effects.runout.enabled": True, "effects.runout.amplitude_um": 2.0,
             "effects.thermal.enabled": True, "effects.thermal.gain_um_per_kW": 1.0,
             "effects.thermal.tau_s": 0.05,
             "effects.wear.enabled": True, "effects.wear.G_ratio": 5.0,
             "effects.droop.enabled": True, "effects.droop.rpm_per_Nm": 3.0,
             "effects.compliance.enabled": True, "effects.compliance.k_N_per_um": 40.0,
             "effects.grit.enabled": True, "effects.grit.sigma": 0.1, "effects.grit.seed": 4.0,
             "workpiece.initial_waviness_um": 1.0,
             "workpiece.initial_waviness_wavelength_mm": 4.0}
MODE = {"effects.mode.enabled": True, "effects.mode.f_Hz": 173.57, "effects.mode.zeta": 0.019,
        "effects.mode.k_N_per_um": 88.34}
