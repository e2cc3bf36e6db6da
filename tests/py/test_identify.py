"""./grind identify (paper §3, eq. 16): round trip on the simulated Table 1 plan, honest
standard errors, the compliant-machine bias of the nominal infeed, and bad input.

Truth is Table 2 (K = 25.99 J/mm^3, n = 0.11569, mu = 1.8572) and eq. 13 as written in
conftest.py, never the code under test.  Campaigns are simulated once per module."""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import B_MM, D_MM, K_N_PER_MM2, MU, N_EXP, ROOT, TABLE1, eq13_fn, sub_env

K_TRUE = K_N_PER_MM2 / 1000.0      # J/mm^3
TRUTH = {"K_J_per_mm3": K_TRUE, "n": N_EXP, "mu": MU}


def identify(*args: str, capsys=None) -> tuple[int, str, str]:
    """Runs `grind identify ARGS` in this process; returns (exit status, stdout, stderr)."""
    from grindtools import cli
    rc = cli.main(["identify", *args])
    out = capsys.readouterr() if capsys else None
    return rc, (out.out if out else ""), (out.err if out else "")


def make(tmp_path_factory, name: str, **kw) -> Path:
    from grindtools import campaign
    d = tmp_path_factory.mktemp(name) / "campaign"
    campaign.make(d, progress=False, record_every=2, **kw)
    return d


@pytest.fixture(scope="module")
def rigid(tmp_path_factory):
    """Table 1 on a rigid machine, 2 % pass-to-pass force scatter and 2 % sample noise."""
    return make(tmp_path_factory, "rigid", noise=0.02, sample_noise=0.02, seed=11)


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    """Table 1 on a rigid machine without noise."""
    return make(tmp_path_factory, "clean", noise=0.0, sample_noise=0.0, seed=1)


@pytest.fixture(scope="module")
def compliant(tmp_path_factory):
    """Table 1 on the paper's 30 N/um machine, 2 % scatter, 1 % sample noise."""
    return make(tmp_path_factory, "compliant", noise=0.02, sample_noise=0.01, seed=5,
                machine_stiffness_N_per_um=30.0)


def result(out: Path) -> dict:
    return json.loads((out / "identify.json").read_text())


# ---- the campaign itself ---------------------------------------------------------------

def test_campaign_is_table1_with_gauge_and_truth(compliant):
    info = json.loads((compliant / "campaign.json").read_text())
    assert len(info["passes"]) == 48
    plan = {(p["infeed_mm"], p["table_speed_m_per_min"], p["wheel_speed_rpm"]) for p in info["passes"]}
    assert plan == {(a, float(v), float(r)) for a, v, r in TABLE1}
    assert info["truth"] == TRUTH
    with (compliant / "gauge.csv").open() as f:
        gauge = {r["pass"]: float(r["actual_infeed_um"]) for r in csv.DictReader(f)}
    assert set(gauge) == {p["pass"] for p in info["passes"]}
    for p in info["passes"]:
        assert (compliant / p["pass"] / "forces.csv").is_file()
        # The noise-free force obeys eq. 13 at the gauge's actual infeed, which a 30 N/um
        # machine makes much smaller than the nominal: a = a_nom - Fn / k.
        a_um = gauge[p["pass"]]
        fn13 = eq13_fn(a_um * 1e-3, p["table_speed_m_per_min"], p["wheel_speed_rpm"])
        assert p["clean_fn_mean_N"] == pytest.approx(fn13, rel=0.01)
        assert a_um == pytest.approx(p["infeed_mm"] * 1e3 - fn13 / 30.0, rel=0.01)
        assert a_um < 0.8 * p["infeed_mm"] * 1e3


# ---- round trip --------------------------------------------------------------------------

def test_round_trip_recovers_table2_within_two_standard_errors(rigid, tmp_path, capsys):
    out = tmp_path / "fit"
    rc, stdout, err = identify(str(rigid), "--gauge", str(rigid / "gauge.csv"), "--out", str(out),
                               capsys=capsys)
    assert rc == 0, err
    r = result(out)
    assert r["passes_used"] == 48 and r["left_out"] == [] and r["dof"] == 93
    for k, truth in TRUTH.items():
        assert abs(r[k] - truth) < 2 * r[f"se_{k}"], (k, r[k], r[f"se_{k}"])
        lo, hi = r[f"ci_{k}"]
        assert lo < r[k] < hi
    # 2 % scatter on 96 rows: the log residual deviation is about 0.02.
    assert 0.015 < r["sigma_ln_force"] < 0.026
    assert r["eps"] == pytest.approx(1 - r["n"], abs=1e-15)
    # Every pass reports a window inside its engaged part, away from entry and exit.
    for p in r["passes"]:
        w = p["window"]
        e0, e1 = w["engaged"]
        assert e0 < w["i0"] < w["i1"] < e1 and w["samples"] > 1000
        assert p["actual_infeed_mm"] == pytest.approx(
            float(p["pass"].split("_a")[1].split("um")[0]) * 1e-3, rel=1e-4)
    for name in ("identified.toml", "identify.json", "identify.png", "windows.png"):
        assert (out / name).stat().st_size > 0
    assert "K_J_per_mm3" in stdout and "left out" not in err


def test_identified_toml_is_read_by_the_simulator_unchanged(rigid, tmp_path, capsys):
    out = tmp_path / "fit"
    assert identify(str(rigid), "--gauge", str(rigid / "gauge.csv"), "--out", str(out),
                    "--no-windows-plot", capsys=capsys)[0] == 0
    from grindtools import config
    cfg = config.load([str(out / "identified.toml")])
    r = result(out)
    for k in ("K_J_per_mm3", "n", "mu"):
        assert cfg["force"][k] == r[k]
    # The simulator with the identified parameters predicts eq. 13 with them.
    from conftest import run_sim, static_overrides
    res = run_sim(static_overrides(0.01, 5, 1322), files=[str(out / "identified.toml")])
    vw, vs = 5000 / 60, math.pi * D_MM * 1322 / 60
    fn = r["K_J_per_mm3"] * 1000 * B_MM * (vw * 0.01 / vs) ** (1 - r["n"])
    assert res.passes[0].means["fn_N"] == pytest.approx(fn, rel=0.01)


def test_standard_errors_are_honest_over_repeated_noisy_draws(clean):
    """Simulate once without noise, then draw 2 % log-normal scatter on each pass's mean Fn
    and Ft many times: the 95 % intervals must hold Table 2 in about 95 % of the draws."""
    from grindtools import identify as idm
    rep = idm.Report()
    logs = [lg for d in sorted(clean.iterdir()) if d.is_dir() for lg in idm.read_sim_folder(d, rep)]
    usable = idm.judge(logs, idm.steady.Settings(), rep)
    assert len(usable) == 48 and not rep.left_out
    with (clean / "gauge.csv").open() as f:
        gauge = {r["pass"]: float(r["actual_infeed_um"]) * 1e-6 for r in csv.DictReader(f)}
    fn = np.array([u.fn_mean_N for u in usable])
    ft = np.array([u.ft_mean_N for u in usable])
    vw = np.array([u.table_speed_m_per_min / 60 for u in usable])
    vs = np.array([math.pi * D_MM * 1e-3 * u.wheel_speed_rpm / 60 for u in usable])
    a = np.array([gauge[u.log.id] for u in usable])
    # The noise-free means are eq. 13 (to 0.01 %), so the truth is Table 2.
    assert fn == pytest.approx([eq13_fn(x * 1e3, v * 60, s * 60 / (math.pi * D_MM * 1e-3))
                                for x, v, s in zip(a, vw, vs)], rel=1e-4)
    rng = np.random.default_rng(2024)
    draws = 400
    hits = {k: 0 for k in TRUTH}
    for _ in range(draws):
        f = idm.fit(fn * np.exp(0.02 * rng.standard_normal(48)),
                    ft * np.exp(0.02 * rng.standard_normal(48)), vw, vs, a, B_MM * 1e-3)
        for k, truth in TRUTH.items():
            lo, hi = f.ci[k]
            hits[k] += lo <= truth <= hi
    tol = 3.5 * math.sqrt(0.95 * 0.05 / draws)       # binomial, 3.5 sigma: +- 0.038
    for k, h in hits.items():
        assert abs(h / draws - 0.95) < tol, (k, h / draws)


# ---- the compliant machine (the paper's §3 warning) ------------------------------------------

def test_compliant_machine_biases_the_nominal_fit_not_the_gauge_fit(compliant, tmp_path, capsys):
    g, nom = tmp_path / "gauge", tmp_path / "nominal"
    rc, stdout, err = identify(str(compliant), "--gauge", str(compliant / "gauge.csv"),
                               "--out", str(g), "--no-windows-plot", capsys=capsys)
    assert rc == 0, err
    rg = result(g)
    for k, truth in TRUTH.items():
        assert abs(rg[k] - truth) < 2 * rg[f"se_{k}"], (k, rg[k], rg[f"se_{k}"])
    # The report shows the nominal-infeed fit beside it, far off in units of its se.
    nf = rg["nominal_infeed_fit"]
    assert nf is not None and "NOMINAL" in stdout
    assert abs(nf["shift_in_se"]["K_J_per_mm3"]) > 10 and abs(nf["shift_in_se"]["n"]) > 10

    rc, stdout, err = identify(str(compliant), "--machine-stiffness-N-per-um", "inf",
                               "--out", str(nom), "--no-windows-plot", capsys=capsys)
    assert rc == 0, err
    assert "ASSUMED" in err and "rigid" in err          # said loudly
    rn = result(nom)
    assert abs(rn["K_J_per_mm3"] - K_TRUE) > 10 * rn["se_K_J_per_mm3"]
    assert abs(rn["n"] - N_EXP) > 5 * rn["se_n"]
    assert rn["n"] > 2 * N_EXP                         # the infeed error shows up as n


def test_stated_stiffness_estimates_the_actual_infeed_and_says_so(compliant, tmp_path, capsys):
    out = tmp_path / "k30"
    rc, _, err = identify(str(compliant), "--machine-stiffness-N-per-um", "30", "--out", str(out),
                          "--no-windows-plot", capsys=capsys)
    assert rc == 0, err
    assert "ESTIMATED" in err and "30 N/um" in err
    r = result(out)
    assert "ESTIMATED" in r["infeed"]
    assert all(p["infeed_source"] == "nominal - Fn/k" for p in r["passes"])
    for k, truth in TRUTH.items():
        assert abs(r[k] - truth) < 3 * r[f"se_{k}"], k
    text = (out / "identified.toml").read_text()
    assert "ESTIMATED" in text


# ---- the CSV import --------------------------------------------------------------------------

def _to_import_csv(src_dirs: list[Path], path: Path, nominal: bool = True,
                   offset_N: tuple[float, float] = (0.0, 0.0)) -> None:
    """The documented import format, from simulator runs: one file, a pass column; an
    offset on both force channels (a dynamometer that was not zeroed) if asked."""
    cols = ["t_s", "pass", "fn_N", "ft_N", "table_speed_m_per_min", "wheel_speed_rpm"]
    if nominal:
        cols.append("nominal_infeed_mm")
    with path.open("w") as f:
        f.write(",".join(cols) + "\n")
        for d in src_dirs:
            s = json.loads((d / "summary.json").read_text())["config"]
            data = np.genfromtxt(d / "forces.csv", delimiter=",", names=True)
            for row in data:
                vals = [f"{row['t_s']:.9g}", d.name, f"{row['fn_N'] + offset_N[0]:.9g}",
                        f"{row['ft_N'] + offset_N[1]:.9g}",
                        f"{s['programme']['table_speed_m_per_min']:g}",
                        f"{s['wheel']['speed_rpm']:g}"]
                if nominal:
                    vals.append(f"{s['programme']['infeed_mm']:g}")
                f.write(",".join(vals) + "\n")


def test_csv_import_gives_the_same_fit_as_the_run_folders(clean, tmp_path, capsys):
    dirs = sorted(d for d in clean.iterdir() if d.is_dir())[::4]      # 12 passes
    imp = tmp_path / "measured.csv"
    _to_import_csv(dirs, imp, offset_N=(12.5, -3.0))   # zeroed on the idle samples
    # A gauge for an import names the import's pass ids: <file stem>/<pass column>.
    with (clean / "gauge.csv").open() as f:
        gauge = {r["pass"]: r["actual_infeed_um"] for r in csv.DictReader(f)}
    g = tmp_path / "gauge.csv"
    g.write_text("pass,actual_infeed_um\n"
                 + "".join(f"measured/{d.name},{gauge[d.name]}\n" for d in dirs))
    rc, _, err = identify(str(imp), "--gauge", str(g), "--out", str(tmp_path / "a"),
                          "--no-windows-plot", capsys=capsys)
    assert rc == 0, err
    rc, _, err = identify(*map(str, dirs), "--gauge", str(clean / "gauge.csv"), "--out",
                          str(tmp_path / "b"), "--no-windows-plot", capsys=capsys)
    assert rc == 0, err
    ra, rb = result(tmp_path / "a"), result(tmp_path / "b")
    assert [p["pass"] for p in ra["passes"]] == [f"measured/{d.name}" for d in dirs]
    assert [p["pass"] for p in rb["passes"]] == [d.name for d in dirs]
    for k, truth in TRUTH.items():
        assert ra[k] == pytest.approx(truth, rel=1e-4) and ra[k] == pytest.approx(rb[k], rel=1e-6)
    assert all(p["fn_baseline_N"] == pytest.approx(12.5) and p["ft_baseline_N"] == pytest.approx(-3.0)
               for p in ra["passes"])
    # Without zeroing the offset goes into the means.
    rc, _, err = identify(str(imp), "--gauge", str(g), "--out", str(tmp_path / "c"),
                          "--baseline", "none", "--no-windows-plot", capsys=capsys)
    assert rc == 0, err
    assert abs(result(tmp_path / "c")["mu"] / MU - 1) > 0.01


# ---- bad input ---------------------------------------------------------------------------------

@pytest.fixture()
def damaged(clean, tmp_path):
    """Ten run folders, six of them damaged in the ways the issue lists, and a gauge file
    that misses one good pass and names one that does not exist."""
    names = sorted(d.name for d in clean.iterdir() if d.is_dir())[::5][:10]
    root = tmp_path / "runs"
    for n in names:
        shutil.copytree(clean / n, root / n)
    d = [root / n for n in names]

    def rewrite(folder: Path, fn) -> None:
        lines = (folder / "forces.csv").read_text().splitlines(keepends=True)
        (folder / "forces.csv").write_text("".join(fn(lines)))

    header = (d[0] / "forces.csv").read_text().splitlines()[0].split(",")
    ifn, ift = header.index("fn_N"), header.index("ft_N")

    def set_col(line: str, i: int, value) -> str:
        parts = line.rstrip("\n").split(",")
        parts[i] = value(parts[i])
        return ",".join(parts) + "\n"

    # 0: a corrupt line in the middle
    rewrite(d[0], lambda ls: ls[:1000] + [set_col(ls[1000], ifn, lambda v: "abc")] + ls[1001:])
    # 1: truncated in the middle of the last line (a write cut short): still usable
    rewrite(d[1], lambda ls: ls[:-1] + [ls[-1][: len(ls[-1]) // 2]])
    # 2: truncated in the middle of the pass
    rewrite(d[2], lambda ls: ls[: len(ls) // 2])
    # 3: a missing column
    rewrite(d[3], lambda ls: [ls[0].replace("ft_N", "ft_x")] + ls[1:])
    # 4: non-positive (tangential force logged with the opposite sign)
    rewrite(d[4], lambda ls: ls[:1] + [set_col(l, ift, lambda v: repr(-float(v))) for l in ls[1:]])
    # 5: no steady state (a force that ramps through the pass)
    def ramp(ls):
        n = len(ls) - 1
        return ls[:1] + [set_col(l, ifn, lambda v, k=k: repr(float(v) * (0.5 + k / n)))
                         for k, l in enumerate(ls[1:])]
    rewrite(d[5], ramp)
    with (clean / "gauge.csv").open() as f:
        gauge = {r["pass"]: r["actual_infeed_um"] for r in csv.DictReader(f)}
    g = tmp_path / "gauge.csv"
    keep = [n for n in names if n != names[9]]           # 9: no reading
    g.write_text("pass,actual_infeed_um\n" + "".join(f"{n},{gauge[n]}\n" for n in keep)
                 + "p99_nosuch,5.0\n")
    return root, names, g


def test_bad_input_is_named_and_good_passes_still_used(damaged, tmp_path, capsys):
    root, names, g = damaged
    out = tmp_path / "fit"
    rc, stdout, err = identify(str(root), "--gauge", str(g), "--out", str(out),
                               "--no-windows-plot", capsys=capsys)
    assert rc == 0, err
    r = result(out)
    used = [p["pass"] for p in r["passes"]]
    assert used == [names[1], names[6], names[7], names[8]]
    why = {lo["pass"]: lo["reason"] for lo in r["left_out"]}
    assert set(why) == {names[0], names[2], names[3], names[4], names[5], names[9]}
    assert "line 1001" in why[names[0]] and "'abc' is not a number" in why[names[0]]
    assert "forces.csv" in why[names[0]]
    assert "exit is not in the data" in why[names[2]]
    assert "missing column ft_N" in why[names[3]] and "forces.csv" in why[names[3]]
    assert "non-positive" in why[names[4]] and "mean Ft" in why[names[4]]
    assert "no steady state" in why[names[5]]
    assert "no reading" in why[names[9]] and str(g) in why[names[9]]
    assert any("truncated last line" in w for w in r["warnings"])
    assert any("p99_nosuch" in w and "not read (ignored)" in w for w in r["warnings"])
    # Each is also said on stderr, with the pass.
    for n in why:
        assert f"pass {n}" in err
    # The fit of the good passes is still eq. 13 (noise-free data).
    for k, truth in TRUTH.items():
        assert r[k] == pytest.approx(truth, rel=1e-3)


def test_fewer_usable_passes_than_unknowns_fails_and_writes_nothing(damaged, tmp_path, capsys):
    root, names, _ = damaged
    g = tmp_path / "two.csv"
    g.write_text(f"pass,actual_infeed_um\n{names[6]},10\n{names[7]},10\n")
    out = tmp_path / "fit"
    rc, _, err = identify(str(root), "--gauge", str(g), "--out", str(out), capsys=capsys)
    assert rc == 1
    assert "2 usable passes" in err and "at least 3" in err and "nothing written" in err
    assert f"pass {names[8]}" in err and "no reading" in err
    assert not out.exists()


def test_one_chip_thickness_only_is_refused(clean, tmp_path, capsys):
    d = sorted(x for x in clean.iterdir() if x.is_dir())[0]
    dirs = []
    for k in range(3):
        dirs.append(tmp_path / f"same{k}")
        shutil.copytree(d, dirs[-1])
    rc, _, err = identify(*map(str, dirs), "--machine-stiffness-N-per-um", "inf", "--out",
                          str(tmp_path / "o"), capsys=capsys)
    assert rc == 1 and "same chip thickness" in err


@pytest.mark.parametrize("case", ["no_infeed_source", "missing_input", "import_missing_column",
                                  "empty_file"])
def test_unusable_inputs_give_one_clear_message(clean, tmp_path, capsys, case):
    d = sorted(x for x in clean.iterdir() if x.is_dir())[0]
    out = tmp_path / "o"
    if case == "no_infeed_source":
        rc, _, err = identify(str(clean), "--out", str(out), capsys=capsys)
        assert rc == 1 and "--gauge" in err and "--machine-stiffness-N-per-um" in err
    elif case == "missing_input":
        rc, _, err = identify(str(tmp_path / "nope"), "--machine-stiffness-N-per-um", "30",
                              "--out", str(out), capsys=capsys)
        assert rc == 1 and "nope: no such file or folder" in err
    elif case == "import_missing_column":
        p = tmp_path / "m.csv"
        _to_import_csv([d], p)
        text = p.read_text().replace("wheel_speed_rpm", "rpm", 1)
        p.write_text(text)
        rc, _, err = identify(str(p), "--machine-stiffness-N-per-um", "30", "--out", str(out),
                              capsys=capsys)
        assert rc == 1 and "m.csv: missing column wheel_speed_rpm" in err
        assert "0 usable passes" in err
    else:
        p = tmp_path / "e.csv"
        p.write_text("")
        rc, _, err = identify(str(p), "--machine-stiffness-N-per-um", "30", "--out", str(out),
                              capsys=capsys)
        assert rc == 1 and "e.csv: empty file" in err
    assert not out.exists()


def test_import_without_nominal_infeed_needs_a_gauge(clean, tmp_path, capsys):
    dirs = sorted(d for d in clean.iterdir() if d.is_dir())[:4]
    p = tmp_path / "m.csv"
    _to_import_csv(dirs, p, nominal=False)
    rc, _, err = identify(str(p), "--machine-stiffness-N-per-um", "30", "--out",
                          str(tmp_path / "o"), capsys=capsys)
    assert rc == 1 and "no nominal infeed" in err and f"pass m/{dirs[0].name}" in err
    with (clean / "gauge.csv").open() as f:
        gauge = {r["pass"]: r["actual_infeed_um"] for r in csv.DictReader(f)}
    g = tmp_path / "g.csv"
    g.write_text("pass,actual_infeed_um\n" + "".join(f"m/{d.name},{gauge[d.name]}\n" for d in dirs))
    rc, _, err = identify(str(p), "--gauge", str(g), "--out", str(tmp_path / "o"),
                          "--no-windows-plot", capsys=capsys)
    assert rc == 0, err
    assert result(tmp_path / "o")["n"] == pytest.approx(N_EXP, rel=1e-3)


def test_robust_fit_flags_and_discounts_a_bad_pass(clean, tmp_path, capsys):
    """One pass logged 40 % high (a miscalibrated channel): Tukey gives Table 2 back and
    flags it; the plain fit flags it too but is pulled."""
    root = tmp_path / "runs"
    names = sorted(d.name for d in clean.iterdir() if d.is_dir())
    for n in names:
        shutil.copytree(clean / n, root / n)
    bad = root / names[20] / "forces.csv"
    lines = bad.read_text().splitlines(keepends=True)
    header = lines[0].split(",")
    i = header.index("fn_N")
    def scale(l):
        p = l.rstrip("\n").split(",")
        p[i] = repr(float(p[i]) * 1.4)
        return ",".join(p) + "\n"
    bad.write_text(lines[0] + "".join(scale(l) for l in lines[1:]))
    g = str(clean / "gauge.csv")
    for method in ("ols", "tukey"):
        out = tmp_path / method
        rc, _, err = identify(str(root), "--gauge", g, "--robust", method, "--out", str(out),
                              "--no-windows-plot", capsys=capsys)
        assert rc == 0, err
        r = result(out)
        assert r["outliers"] == [names[20]]
        if method == "tukey":
            for k, truth in TRUTH.items():
                assert r[k] == pytest.approx(truth, rel=1e-3)
        else:
            assert abs(r["K_J_per_mm3"] / K_TRUE - 1) > 0.005


def test_exit_status_through_the_command_line(tmp_path):
    """python -m grindtools identify (what ./grind identify runs): exit 1, one message."""
    env = sub_env()
    if "GRIND_LIB" in os.environ:
        env["GRIND_LIB"] = os.environ["GRIND_LIB"]
    r = subprocess.run([sys.executable, "-m", "grindtools", "identify", str(tmp_path / "none"),
                        "--gauge", str(tmp_path / "g.csv"), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, env=env, cwd=ROOT)
    assert r.returncode == 1 and "no such file or folder" in r.stderr
    assert "Traceback" not in r.stderr
    r = subprocess.run([sys.executable, "-m", "grindtools", "identify", "--help"],
                       capture_output=True, text=True, env=env, cwd=ROOT)
    assert r.returncode == 0 and "--make-campaign" in r.stdout and "eq. 16" in r.stdout
