"""`./grind sim --table1-campaign` runs the paper's Table 1 plan for identification; the
campaign it writes identifies back to Table 2 through `./grind identify` (the end-to-end
path a user takes, both through the command line)."""

from __future__ import annotations

import json

import pytest

from conftest import grind_cli

TABLE2 = {"K_J_per_mm3": 25.99, "n": 0.11569, "mu": 1.8572}


def test_sim_campaign_identifies_back_to_table2(tmp_path):
    camp = tmp_path / "camp"
    r = grind_cli("sim", "--table1-campaign", "--out", str(camp), "--quiet",
                  "--campaign-noise", "0.02", "--campaign-machine-stiffness-N-per-um", "30",
                  "--campaign-seed", "3")
    assert r.returncode == 0, r.stderr
    runs = [d for d in camp.iterdir() if d.is_dir()]
    assert len(runs) == 48 and (camp / "gauge.csv").is_file()
    r = grind_cli("identify", str(camp), "--gauge", str(camp / "gauge.csv"),
                  "--out", str(tmp_path / "fit"), "--quiet")
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "fit" / "identify.json").read_text())
    # One fixed draw: within 3 standard errors (the 95 % coverage of the errors themselves
    # is tested over many draws in test_identify.py).
    for key, truth in TABLE2.items():
        se = res["se_" + key]
        assert abs(res[key] - truth) <= 3 * se, (key, res[key], se)
