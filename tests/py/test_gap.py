"""./grind gap on data of our own making: hidden effects at operating points and parameter
draws other than the shared datasets', made with this project's simulator, grit noise and
the measurement chain (./grind gap-make), and nothing hidden.  The expected verdicts and
parameters are the ones the data were made with; the bars are the issue's: the effect
named, the held-out gap at least halved, the parameters within 30 % or two standard errors.
Everything runs through the command line, several datasets at once on a local Dask
cluster."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

# name: (effect, parameters, operating point and passes)
CASES = {
    "t1": ("thermal", {"gain_um_per_kW": 1.0, "tau_s": 2.5},
           dict(infeed_mm=0.015, table_speed_m_per_min=8, wheel_rpm=1400, passes=3,
                return_stroke_s=1.5)),
    "w1": ("wear", {"G_ratio": 5.0},
           dict(infeed_mm=0.008, table_speed_m_per_min=12, wheel_rpm=1322, passes=3,
                return_stroke_s=2.0)),
    "d1": ("droop", {"rpm_per_Nm": 6.0, "inertia_kg_m2": 0.5},
           dict(infeed_mm=0.012, table_speed_m_per_min=6, wheel_rpm=1300, passes=3,
                return_stroke_s=2.0)),
    "c1": ("compliance", {"k_N_per_um": 150.0, "profile": "middle"},
           dict(infeed_mm=0.01, table_speed_m_per_min=8, wheel_rpm=1350, passes=1)),
    "u1": ("unbalance", {"eccentricity_um": 60.0, "phase_deg": 40.0, "wheel_mass_kg": 12.0},
           dict(infeed_mm=0.01, table_speed_m_per_min=10, wheel_rpm=1450, passes=1)),
    "m1": ("mode", {"f_Hz": 230.0, "zeta": 0.015, "k_N_per_um": 38.0},
           dict(infeed_mm=0.012, table_speed_m_per_min=12, wheel_rpm=1322, passes=1)),
    "n1": ("none", {}, dict(infeed_mm=0.008, table_speed_m_per_min=7, wheel_rpm=1300,
                            passes=2, return_stroke_s=1.0)),
    "n2": ("none", {}, dict(infeed_mm=0.015, table_speed_m_per_min=12, wheel_rpm=1490,
                            passes=1)),
}
# parameters a fit must find: (key in gap.json's candidate, key of the case)
CHECKED = {"thermal": ("gain_um_per_kW", "tau_s"), "wear": ("G_ratio",),
           "droop": ("rpm_per_Nm", "inertia_kg_m2"), "compliance": ("k_N_per_um",),
           "unbalance": ("eccentricity_um",),
           # the mode's damping is not identified from one pass (docs/gap.md, Limits)
           "mode": ("f_Hz", "k_N_per_um")}


@pytest.fixture(scope="module")
def analysed(tmp_path_factory):
    from grindtools.gap import make
    data = tmp_path_factory.mktemp("gapdata")
    for i, (name, (effect, params, op)) in enumerate(CASES.items()):
        make.make(data / name, effect, params, seed=200 + i, labels=data / "labels.json", **op)
    out = tmp_path_factory.mktemp("gap")
    env = dict(os.environ, PYTHONPATH=str(ROOT / "tools"))
    r = subprocess.run([sys.executable, "-m", "grindtools", "gap",
                        *[str(data / n) for n in CASES], "--out", str(out), "--workers", "2"],
                       capture_output=True, text=True, env=env, timeout=1800)
    assert r.returncode == 0, r.stderr[-3000:]
    return {n: json.loads((out / n / "gap.json").read_text()) for n in CASES}, out


@pytest.mark.parametrize("name", list(CASES))
def test_gap_names_what_was_hidden(analysed, name):
    results, _ = analysed
    g = results[name]
    effect, params, _ = CASES[name]
    assert g["verdict"] == effect, json.dumps({k: g[k] for k in ("verdict", "candidates")})[:3000]
    if effect == "none":
        return
    assert g["gap_after"] <= 0.5 * g["gap_before"], (g["gap_before"], g["gap_after"])
    cand = next(c for c in g["candidates"] if c["name"] == effect and
                c["label"] == g["winner_label"])
    for key in CHECKED[effect]:
        got, se, want = cand["params"][key], cand["stderr"].get(key, math.inf), params[key]
        assert abs(got - want) <= max(0.3 * want, 2 * se), (key, got, se, want)
    if effect == "compliance":
        assert cand["fixed"]["profile"] == params["profile"]


def test_gap_writes_a_model_sim_reads_and_every_picture(analysed):
    results, out = analysed
    for name in ("c1", "n2"):
        d = out / name
        for f in ("gap.json", "model.toml", "residual_y.png", "residual_passes.png",
                  "residual_spectrum.png", "overlay.png"):
            assert (d / f).stat().st_size > 0, d / f
        r = subprocess.run([str(ROOT / "grind"), "sim", "--config", str(d / "model.toml"),
                            "--out", str(d / "rerun")],
                           capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr[-2000:]
    table = (out / "gaps.csv").read_text().splitlines()
    assert len(table) == 1 + len(CASES)


def test_gap_bad_input_names_the_file(tmp_path):
    from grindtools.gap import make
    make.make(tmp_path / "ok", "none", {}, seed=7, infeed_mm=0.01, table_speed_m_per_min=10,
              wheel_rpm=1322, passes=1)
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "meta.json").write_text((tmp_path / "ok" / "meta.json").read_text())
    lines = (tmp_path / "ok" / "measured.csv").read_text().splitlines()
    (bad / "measured.csv").write_text("\n".join([lines[0].replace("fn_N", "fz_N")] + lines[1:]))
    env = dict(os.environ, PYTHONPATH=str(ROOT / "tools"))
    r = subprocess.run([sys.executable, "-m", "grindtools", "gap", str(bad), "--out",
                        str(tmp_path / "out")], capture_output=True, text=True, env=env,
                       timeout=300)
    assert r.returncode == 2
    assert "measured.csv" in r.stderr and "fn_N" in r.stderr, r.stderr
    assert not (tmp_path / "out" / "gap.json").exists()


def test_gap_config_and_machine_replace_the_nominal_model(tmp_path):
    """--machine replaces the metadata's modes (the corrected model.toml runs on it) and a
    --config section outside the nominal model is refused naming the file and section."""
    import tomllib
    from grindtools.gap import make
    make.make(tmp_path / "d", "none", {}, seed=9, infeed_mm=0.01, table_speed_m_per_min=15,
              wheel_rpm=1322, passes=1)
    env = dict(os.environ, PYTHONPATH=str(ROOT / "tools"))
    bad = tmp_path / "bad.toml"
    bad.write_text("[grid]\ndy_mm = 0.02\n")
    r = subprocess.run([sys.executable, "-m", "grindtools", "gap", str(tmp_path / "d"),
                        "--out", str(tmp_path / "o1"), "--config", str(bad)],
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 2 and "bad.toml" in r.stderr and "[grid]" in r.stderr, r.stderr
    mfile = ROOT / "examples" / "machine_paper.toml"
    r = subprocess.run([sys.executable, "-m", "grindtools", "gap", str(tmp_path / "d"),
                        "--out", str(tmp_path / "o2"), "--machine", str(mfile)],
                       capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    cfg = tomllib.loads((tmp_path / "o2" / "model.toml").read_text())
    assert Path(cfg["machine"]["file"]) == mfile.resolve()
    assert not (tmp_path / "o2" / "machine.toml").exists()


def test_gap_on_a_simulator_run_finds_its_unbalance(tmp_path):
    """A ./grind sim run folder as the measured input: the nominal model is the run's
    without its effects, so the run's 60 um wheel unbalance is what the workflow must find
    (no noise in a simulated record: the views' noise floor, a 0.1 % share of the force,
    keeps the two discretisations' own difference from being a finding)."""
    run = tmp_path / "run"
    r = subprocess.run([str(ROOT / "grind"), "sim", "--out", str(run), "--infeed-mm", "0.01",
                        "--table-speed-m-per-min", "10", "--machine",
                        str(ROOT / "examples" / "machine_paper.toml"), "--unbalance-um", "60"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    env = dict(os.environ, PYTHONPATH=str(ROOT / "tools"))
    r = subprocess.run([sys.executable, "-m", "grindtools", "gap", str(run), "--out",
                        str(tmp_path / "gap")], capture_output=True, text=True, env=env,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    g = json.loads((tmp_path / "gap" / "gap.json").read_text())
    assert g["verdict"] == "unbalance", g["candidates"]
    cand = next(c for c in g["candidates"] if c["name"] == "unbalance")
    assert cand["params"]["eccentricity_um"] == pytest.approx(60.0, rel=0.05)
    assert g["gap_after"] <= 0.5 * g["gap_before"]
