"""The simulator's command line: outputs and their units, and bad input (a clear message
naming the key, the value and what is allowed; a non-zero exit; nothing overwritten)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from conftest import MU, ROOT, eq13_fn, grind_cli

SHORT = ["--workpiece-length-mm", "20", "--workpiece-width-mm", "57",
         "--contact-stiffness-N-per-um", "inf"]


@pytest.fixture(scope="module")
def one_pass(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "run"
    r = grind_cli("sim", "--out", str(out), "--infeed-mm", "0.02", "--table-speed-m-per-min", "10",
                  "--wheel-rpm", "1490", "--dx-mm", "1", "--dy-mm", "0.01", "--quiet", *SHORT)
    assert r.returncode == 0, r.stderr
    return out


def test_writes_every_output(one_pass):
    for name in ("forces.csv", "summary.json", "surface.gsf", "surface.png", "forces.png"):
        assert (one_pass / name).stat().st_size > 0, name
    assert not list(one_pass.parent.glob(".run.partial-*")), "staging folder left behind"


def test_summary_keys_and_values(one_pass):
    s = json.loads((one_pass / "summary.json").read_text())
    for key in ("fn_mean_N", "ft_mean_N", "torque_mean_Nm", "mrr_mean_mm3_per_s", "removed_volume_mm3"):
        assert isinstance(s[key], float), key
    fn = eq13_fn(0.02, 10, 1490)
    assert s["fn_mean_N"] == pytest.approx(fn, rel=0.01)
    assert s["ft_mean_N"] == pytest.approx(fn / MU, rel=0.01)
    assert s["removed_volume_mm3"] == pytest.approx(0.02 * 57 * 20, rel=0.005)
    assert s["config"]["programme"]["infeed_mm"] == 0.02


def test_forces_csv_has_units_in_names_and_consistent_rows(one_pass):
    with (one_pass / "forces.csv").open() as f:
        rows = list(csv.DictReader(f))
    cols = rows[0].keys()
    for c in ("t_s", "pass", "fn_N", "ft_N", "fy_N", "fz_N", "torque_Nm", "mrr_mm3_per_s",
              "engaged_cells"):
        assert c in cols
    t = np.array([float(r["t_s"]) for r in rows])
    assert np.all(np.diff(t) > 0)
    mrr = np.array([float(r["mrr_mm3_per_s"]) for r in rows])
    # Integral of the MRR column is the removed volume.
    assert mrr.sum() * (t[1] - t[0]) == pytest.approx(0.02 * 57 * 20, rel=0.01)


def test_surface_file_is_gwyddion_simple_field_at_the_commanded_depth(one_pass):
    from grindtools.outputs import read_gsf
    meta, z = read_gsf(one_pass / "surface.gsf")
    assert int(meta["XRes"]) == 2000 and int(meta["YRes"]) == 57
    assert float(meta["XReal"]) == pytest.approx(0.020)
    assert meta["ZUnits"] == "m"
    assert np.abs(z + 20e-6).max() < 1e-9


BAD = [
    (["--infeed-mm", "-0.01"], "programme.infeed_mm", "-0.01"),
    (["--wheel-rpm", "0"], "wheel.speed_rpm", "0"),
    (["--table-speed-m-per-min", "fast"], "programme.table_speed_m_per_min", "fast"),
    (["--dx-mm", "0.00001", "--dy-mm", "0.00001"], "grid.dx_mm", "GiB"),
    (["--set", "wheel.width_mm=300"], "wheel.width_mm", "300"),
    (["--set", "wheel.colour=red"], "wheel.colour", "keys of [wheel]"),
    (["--set", "force.n=1"], "force.n", "< 1"),
    (["--set", "filter.keep_hz=5000"], "eq. 11", "filter.keep_hz"),
    (["--passes", "2.5"], "programme.passes", "integer"),
]


@pytest.mark.parametrize("flags,key,detail", BAD, ids=[b[1] for b in BAD])
def test_bad_flag_is_refused_and_earlier_result_survives(tmp_path, flags, key, detail):
    out = tmp_path / "earlier"
    out.mkdir()
    (out / "summary.json").write_text('{"earlier": true}')
    r = grind_cli("sim", "--out", str(out), "--quiet", *SHORT, *flags)
    assert r.returncode != 0
    assert key in r.stderr and detail in r.stderr, r.stderr
    assert r.stderr.count("\n") <= 2, "one clear message, not a traceback"
    assert (out / "summary.json").read_text() == '{"earlier": true}'
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]


def test_bad_config_file_names_file_and_key(tmp_path):
    cfg = tmp_path / "my.toml"
    cfg.write_text("[programme]\ninfeed_mm = \"deep\"\n")
    r = grind_cli("sim", "--out", str(tmp_path / "o"), "--config", str(cfg))
    assert r.returncode != 0
    assert str(cfg) in r.stderr and "programme.infeed_mm" in r.stderr and "'deep'" in r.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("text,needle", [
    ("[programme\n", "not valid TOML"),
    ("[spindle]\nrpm = 3\n", "unknown section [spindle]"),
    ("[programme]\npasses = 0\n", "programme.passes"),
    ("[workpiece]\nwidth_mm = 40\n", "wheel.width_mm"),
])
def test_config_file_errors(tmp_path, text, needle):
    cfg = tmp_path / "c.toml"
    cfg.write_text(text)
    r = grind_cli("sim", "--out", str(tmp_path / "o"), "--config", str(cfg))
    assert r.returncode != 0 and needle in r.stderr, r.stderr


def test_missing_config_file(tmp_path):
    r = grind_cli("sim", "--out", str(tmp_path / "o"), "--config", str(tmp_path / "nope.toml"))
    assert r.returncode != 0 and "nope.toml" in r.stderr and "no such config file" in r.stderr


def test_unknown_flag_and_missing_out():
    r = grind_cli("sim", "--colour", "red", "--out", "x")
    assert r.returncode != 0 and "--colour" in r.stderr
    r = grind_cli("sim")
    assert r.returncode != 0 and "--out" in r.stderr


def test_help_texts():
    r = grind_cli("sim", "--help")
    assert r.returncode == 0 and "--infeed-mm" in r.stdout and "summary.json" in r.stdout
    import subprocess
    top = subprocess.run([str(ROOT / "grind"), "--help"], capture_output=True, text=True)
    assert top.returncode == 0 and "demo" in top.stdout and "test" in top.stdout


def test_shipped_defaults_are_the_papers():
    import tomllib
    d = tomllib.loads((ROOT / "params" / "default.toml").read_text())
    assert d["force"]["K_J_per_mm3"] == 25.99 and d["force"]["n"] == 0.11569
    assert d["force"]["mu"] == 1.8572
    assert (d["wheel"]["diameter_mm"], d["wheel"]["width_mm"]) == (400, 57)
    assert (d["workpiece"]["length_mm"], d["workpiece"]["width_mm"], d["workpiece"]["height_mm"]) == (260, 210, 40)
