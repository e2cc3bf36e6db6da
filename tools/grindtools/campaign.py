"""A synthetic identification campaign: the paper's Table 1 plan, simulated and logged.

The paper (§4) identifies K, n and mu from 48 single passes (4 infeeds x 4 table speeds x
3 wheel speeds), each on a freshly ground reference surface, with the actual infeed read
by a dial gauge.  ``make`` does the same on the simulator: one ``sim.run`` per pass on a
short workpiece exactly as wide as the wheel (rigid contact by default, a machine of a
chosen static stiffness if asked), then writes what a test rig would have logged:

  DIR/<pass>/forces.csv    the simulator's time series with force noise (see below)
  DIR/<pass>/summary.json  as ./grind sim writes it (the resolved config, per-pass data)
  DIR/gauge.csv            pass, actual_infeed_um: measured on the simulated surface
  DIR/campaign.json        the truth (Table 2), the plan, the noise and every draw
  DIR/machine.toml         the machine file, when the machine is compliant

Noise, multiplicative and Gaussian, on the process-frame forces (fn_N, ft_N and their raw
and low-pass columns; the machine-frame columns are left clean):
  noise         pass-to-pass scatter: each pass's Fn and Ft series are scaled by their own
                independent factors 1 + noise N(0, 1), what limits a real identification
                (wheel condition, coolant, material from pass to pass);
  sample_noise  white noise on every sample, 1 + sample_noise N(0, 1) (the dynamometer's).
The gauge reads the surface left under the wheel over the middle half of the workpiece
length, where a dial gauge would be put, plus gauge_noise_um N(0, 1).
"""

from __future__ import annotations

import itertools
import json
import math
import sys
from pathlib import Path

import numpy as np

from . import config as cfgmod

# Table 1 of the paper (the experimental plan).
INFEEDS_MM = (0.005, 0.01, 0.015, 0.02)
TABLE_SPEEDS_M_PER_MIN = (5.0, 10.0, 15.0, 20.0)
WHEEL_RPM = (1277.0, 1322.0, 1490.0)


def plan() -> list[tuple[float, float, float]]:
    """The 48 passes of Table 1: (infeed_mm, table_speed_m_per_min, wheel_rpm)."""
    return list(itertools.product(INFEEDS_MM, TABLE_SPEEDS_M_PER_MIN, WHEEL_RPM))


def pass_name(k: int, a_mm: float, vw: float, rpm: float) -> str:
    return f"p{k + 1:02d}_a{round(a_mm * 1000):d}um_v{vw:g}_n{rpm:g}"


def machine_file_text(stiffness_N_per_um: float) -> str:
    return ("# A machine with only a static (residual) compliance in Z, the infeed direction:\n"
            f"# {stiffness_N_per_um:g} N/um (the paper's machine: 30 N/um, §4).\n"
            "[machine]\n"
            f'description = "static stiffness {stiffness_N_per_um:g} N/um in Z, rigid in Y"\n'
            "[residual]\n"
            f"compliance_um_per_N = [[0.0, 0.0], [0.0, {1.0 / stiffness_N_per_um!r}]]\n")


def make(out: Path, noise: float = 0.02, sample_noise: float = 0.0,
         machine_stiffness_N_per_um: float = math.inf, seed: int = 1,
         workpiece_length_mm: float = 40.0, contact_stiffness_N_per_um: float = math.inf,
         gauge_noise_um: float = 0.0, record_every: int = 1, config_files: list[str] = (),
         progress: bool = True) -> dict:
    """Runs the Table 1 plan and writes the campaign folder (see the module comment);
    returns what campaign.json holds."""
    from . import outputs, sim

    for name, v in (("noise", noise), ("sample_noise", sample_noise),
                    ("gauge_noise_um", gauge_noise_um)):
        if not (math.isfinite(v) and v >= 0):
            raise cfgmod.ConfigError(f"--{name.replace('_', '-')} = {v!r}: must be >= 0")
    if not machine_stiffness_N_per_um > 0:
        raise cfgmod.ConfigError(f"--machine-stiffness-N-per-um = {machine_stiffness_N_per_um!r}:"
                                 " must be > 0 (inf: a rigid machine)")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    machine_path = ""
    if math.isfinite(machine_stiffness_N_per_um):
        mp = out / "machine.toml"
        mp.write_text(machine_file_text(machine_stiffness_N_per_um))
        machine_path = str(mp.resolve())
    rng = np.random.default_rng(seed)
    base = {"workpiece.length_mm": workpiece_length_mm,
            "force.contact_stiffness_N_per_um": contact_stiffness_N_per_um,
            "machine.file": machine_path, "output.progress": False,
            "output.record_every": record_every, "programme.passes": 1,
            "programme.spark_out_passes": 0, "programme.cross_feed_mm": 0.0,
            "programme.x_start_mm": 0.0}
    # The workpiece exactly as wide as the wheel: the whole width b is ground.
    wheel_width = cfgmod.load(list(config_files))["wheel"]["width_mm"]
    base["workpiece.width_mm"] = wheel_width
    passes = []
    gauge_lines = ["pass,actual_infeed_um"]
    todo = plan()
    bar = None
    if progress and sys.stderr.isatty():
        from tqdm import tqdm
        bar = tqdm(total=len(todo), unit="pass", desc="campaign", file=sys.stderr)
    try:
        for k, (a, vw, rpm) in enumerate(todo):
            o = dict(base, **{"programme.infeed_mm": a, "programme.table_speed_m_per_min": vw,
                              "wheel.speed_rpm": rpm})
            cfg = cfgmod.load(list(config_files), [("campaign", key, v) for key, v in o.items()])
            res = sim.run(cfg, progress=False)
            name = pass_name(k, a, vw, rpm)
            # Gauge: the surface under the wheel over the middle half of the length.
            h = res.heights_m
            ny = h.shape[1]
            cols = res.si["wheel_width_m"] / res.si["dx_m"]
            actual_um = -float(h[:int(round(cols)), ny // 4: ny - ny // 4].mean()) * 1e6
            gauge_um = actual_um + gauge_noise_um * float(rng.standard_normal())
            gauge_lines.append(f"{name},{gauge_um!r}")
            f_fn = 1.0 + noise * float(rng.standard_normal())
            f_ft = 1.0 + noise * float(rng.standard_normal())
            rec = res.records.copy()
            cols_of = sim.COLUMNS.index
            clean = {c: float(res.passes[0].means.get(c, float("nan"))) for c in ("fn_N", "ft_N")}
            for c in ("fn_N", "fn_raw_N", "fn_lowpass_N"):
                rec[:, cols_of(c)] *= f_fn
            for c in ("ft_N", "ft_raw_N", "ft_lowpass_N"):
                rec[:, cols_of(c)] *= f_ft
            if sample_noise > 0:
                for c in ("fn_N", "ft_N", "fn_raw_N", "ft_raw_N"):
                    rec[:, cols_of(c)] *= 1.0 + sample_noise * rng.standard_normal(len(rec))
            summ = outputs.summary(res)
            for p in summ["passes"]:
                if p["fn_mean_N"] is not None:
                    p["fn_mean_N"] *= f_fn
                    p["ft_mean_N"] *= f_ft
            for key, fac in (("fn_mean_N", f_fn), ("ft_mean_N", f_ft)):
                if summ[key] is not None:
                    summ[key] *= fac
            summ["campaign"] = {"noise_factor_fn": f_fn, "noise_factor_ft": f_ft,
                                "sample_noise": sample_noise, "actual_infeed_um": actual_um}
            d = out / name
            d.mkdir(exist_ok=True)
            outputs.write_forces_csv(d / "forces.csv", rec)
            outputs.write_json(d / "summary.json", summ)
            passes.append({"pass": name, "infeed_mm": a, "table_speed_m_per_min": vw,
                           "wheel_speed_rpm": rpm, "actual_infeed_um": actual_um,
                           "gauge_um": gauge_um, "noise_factor_fn": f_fn,
                           "noise_factor_ft": f_ft, "clean_fn_mean_N": clean["fn_N"],
                           "clean_ft_mean_N": clean["ft_N"]})
            if bar:
                bar.update(1)
    finally:
        if bar:
            bar.close()
    (out / "gauge.csv").write_text("\n".join(gauge_lines) + "\n")
    f = cfgmod.load(list(config_files))["force"]
    info = {
        "what": "synthetic identification campaign: the paper's Table 1 plan on the simulator",
        "truth": {"K_J_per_mm3": f["K_J_per_mm3"], "n": f["n"], "mu": f["mu"]},
        "noise": noise, "sample_noise": sample_noise, "gauge_noise_um": gauge_noise_um,
        "seed": seed, "machine_stiffness_N_per_um": machine_stiffness_N_per_um,
        "machine_file": machine_path or None,
        "contact_stiffness_N_per_um": contact_stiffness_N_per_um,
        "workpiece_length_mm": workpiece_length_mm, "workpiece_width_mm": wheel_width,
        "passes": passes,
    }
    outputs.write_json(out / "campaign.json", info)
    return info
