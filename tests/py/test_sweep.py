"""./grind sweep (tools/grindtools/sweep.py): the table of a grid equals independent
./grind sim runs and eq. 13, a point the library refuses is recorded while the others
finish, an interrupted sweep resumes without redoing a finished point, a changed SPEC or
a bad value is refused before anything runs, and an existing cluster (--scheduler) runs
the points."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import MU, ROOT, eq13_fn, grind_cli, sub_env

pytestmark = pytest.mark.timeout(600)

RIGID_SHORT = """
[set]
"force.contact_stiffness_N_per_um" = inf
"workpiece.length_mm" = 30.0
"workpiece.width_mm" = 57.0
"programme.infeed_mm" = 0.01
"""


def _spec(tmp_path: Path, text: str, name: str = "spec.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _table(out: Path) -> list[dict]:
    with open(out / "sweep.csv", newline="") as f:
        return list(csv.DictReader(f))


def _main(argv: list[str]) -> int:
    """cli.main in this process, its signal handlers put back afterwards."""
    from grindtools import cli
    saved = {g: signal.getsignal(g) for g in (signal.SIGTERM, signal.SIGHUP)}
    try:
        return cli.main(argv)
    finally:
        for g, h in saved.items():
            signal.signal(g, h)


def _descendants(pid: int) -> list[int]:
    """The processes under pid (from /proc), not counting zombies."""
    kids: dict[int, list[int]] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[1].split()
            if fields[0] != "Z":
                kids.setdefault(int(fields[1]), []).append(int(d.name))
    out, todo = [], [pid]
    while todo:
        for c in kids.get(todo.pop(), []):
            out.append(c)
            todo.append(c)
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _done_folders(out: Path) -> dict[str, tuple[int, int]]:
    """Complete point folders (visible, with summary.json): name -> (folder inode,
    summary.json's mtime in ns), which a rerun of the point would change."""
    pts = out / "points"
    if not pts.is_dir():
        return {}
    return {d.name: (d.stat().st_ino, (d / "summary.json").stat().st_mtime_ns)
            for d in pts.iterdir() if not d.name.startswith(".") and (d / "summary.json").is_file()}


def test_grid_table_equals_sim_runs_and_eq13(tmp_path):
    # a 2 x 2 grid crossed with two points: rigid passes (eq. 13) and the default contact
    # (a surface that is not flat: its areal parameters are more than rounding noise)
    spec = _spec(tmp_path, """
[set]
"workpiece.length_mm" = 30.0
"workpiece.width_mm" = 57.0
"programme.infeed_mm" = 0.01
[grid]
"wheel.speed_rpm" = [1277, 1490]
"programme.table_speed_m_per_min" = [5, 20]
[[point]]
name = "rigid"
"force.contact_stiffness_N_per_um" = inf
[[point]]
name = "soft"
"force.contact_stiffness_N_per_um" = 200.0
""")
    out = tmp_path / "sweep"
    r = grind_cli("sweep", str(spec), "--out", str(out), "--workers", "2")
    assert r.returncode == 0, r.stderr
    rows = _table(out)
    assert [(x["force.contact_stiffness_N_per_um"], float(x["wheel.speed_rpm"]),
             float(x["programme.table_speed_m_per_min"])) for x in rows] == \
        [(k, rpm, vw) for k in ("inf", "200.0") for rpm in (1277, 1490) for vw in (5, 20)]
    assert all(x["status"] == "done" and x["error"] == "" for x in rows)
    assert json.loads((out / "failed.json").read_text()) == []
    assert (out / "sweep.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for x in rows:
        k = x["force.contact_stiffness_N_per_um"]
        rpm, vw = float(x["wheel.speed_rpm"]), float(x["programme.table_speed_m_per_min"])
        if k == "inf":    # eq. 13 of the paper (a rigid pass): the table's mean forces
            assert float(x["fn_mean_N"]) == pytest.approx(eq13_fn(0.01, vw, rpm), rel=0.01)
            assert float(x["ft_mean_N"]) == pytest.approx(eq13_fn(0.01, vw, rpm) / MU, rel=0.01)
        else:
            assert float(x["fn_mean_N"]) < 0.97 * eq13_fn(0.01, vw, rpm)   # the contact yields
            assert float(x["surface_sa_um"]) > 1e-3
        # an independent ./grind sim of the same point: the same figures, the same files
        one = tmp_path / f"sim_{k}_{rpm:g}_{vw:g}"
        s = grind_cli("sim", "--out", str(one), "--quiet", "--contact-stiffness-N-per-um", k,
                      "--workpiece-length-mm", "30", "--workpiece-width-mm", "57",
                      "--infeed-mm", "0.01", "--wheel-rpm", str(rpm),
                      "--table-speed-m-per-min", str(vw))
        assert s.returncode == 0, s.stderr
        summ = json.loads((one / "summary.json").read_text())
        for f in ("fn_mean_N", "ft_mean_N", "torque_mean_Nm", "mrr_mean_mm3_per_s",
                  "removed_volume_mm3", "actual_infeed_um", "contact_deflection_mean_um",
                  "surface_sa_um", "surface_sq_um", "surface_sz_um", "steps"):
            assert float(x[f]) == summ[f], (x["point"], f, x[f], summ[f])
        point = out / "points" / x["point"]
        assert sorted(p.name for p in point.iterdir()) == sorted(p.name for p in one.iterdir())
        assert json.loads((point / "summary.json").read_text())["config"] == summ["config"]


def test_a_refused_point_is_recorded_and_the_others_finish(tmp_path):
    text = RIGID_SHORT + """
[[point]]
name = "slow"
"wheel.speed_rpm" = 1277
[[point]]
name = "odd_grid"     # 0.7 mm cells divide neither the workpiece nor the wheel: refused
"grid.dx_mm" = 0.7
[[point]]
name = "fast"
"wheel.speed_rpm" = 1490
"""
    spec = _spec(tmp_path, text)
    out = tmp_path / "sweep"
    r = grind_cli("sweep", str(spec), "--out", str(out), "--workers", "2")
    assert r.returncode == 1, r.stderr
    assert "odd_grid failed" in r.stderr and "Traceback" not in r.stderr, r.stderr
    rows = {x["point"].split("_", 1)[1]: x for x in _table(out)}
    assert rows["odd_grid"]["status"] == "failed"
    assert "grid.dx_mm = 0.7" in rows["odd_grid"]["error"] and "allowed" in rows["odd_grid"]["error"]
    assert rows["odd_grid"]["fn_mean_N"] == ""
    for name, rpm in (("slow", 1277), ("fast", 1490)):
        assert rows[name]["status"] == "done"
        assert float(rows[name]["fn_mean_N"]) == pytest.approx(eq13_fn(0.01, 5, rpm), rel=0.01)
    failed = json.loads((out / "failed.json").read_text())
    assert [f["point"] for f in failed] == [rows["odd_grid"]["point"]]
    assert "not a whole number of cells" in failed[0]["error"]

    # The same SPEC again: the finished points are kept, the failed one is tried again.
    before = _done_folders(out)
    assert len(before) == 2
    r = grind_cli("sweep", str(spec), "--out", str(out), "--workers", "1")
    assert r.returncode == 1 and "2 of 3 points done earlier" in r.stderr, r.stderr
    assert _done_folders(out) == before

    # Another SPEC for this folder: refused, saying what differs, nothing touched.
    csv_before = (out / "sweep.csv").read_bytes()
    changed = _spec(tmp_path, text.replace("1490", "1500"), "changed.toml")
    r = grind_cli("sweep", str(changed), "--out", str(out))
    assert r.returncode == 2, r.stderr
    assert "different specification" in r.stderr and "wheel.speed_rpm was 1490.0, is now 1500.0" \
        in r.stderr, r.stderr
    assert (out / "sweep.csv").read_bytes() == csv_before and _done_folders(out) == before


SLOW_GRID = """
[set]
"workpiece.length_mm" = 100.0
"workpiece.width_mm" = 57.0
[grid]
"wheel.speed_rpm" = [1277, 1322, 1490, 1600]
"programme.infeed_mm" = [0.005, 0.01]
"""


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGKILL"])
def test_an_interrupted_sweep_resumes_without_redoing_a_point(tmp_path, sig):
    spec = _spec(tmp_path, SLOW_GRID)
    out = tmp_path / "sweep"
    env = sub_env()
    p = subprocess.Popen([sys.executable, "-m", "grindtools", "sweep", str(spec), "--out",
                          str(out), "--workers", "2"], env=env, cwd=ROOT,
                         stderr=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    while not _done_folders(out):
        assert p.poll() is None, p.communicate()[1]
        assert time.monotonic() - t0 < 300, "no point finished in 300 s"
        time.sleep(0.1)
    children = _descendants(p.pid)       # the local cluster's worker processes
    p.send_signal(getattr(signal, sig))
    _, err = p.communicate(timeout=120)
    if sig == "SIGTERM":
        assert p.returncode == 130 and "interrupted" in err and "resume" in err, err
        assert "Traceback" not in err, err
    else:
        assert p.returncode == -signal.SIGKILL
    t0 = time.monotonic()                # a killed sweep's workers exit with it
    while [c for c in children if _alive(c)]:
        assert time.monotonic() - t0 < 60, "the workers outlive the sweep"
        time.sleep(0.1)
    before = _done_folders(out)
    assert 1 <= len(before) < 8, f"{len(before)} points done before the resume"

    r = grind_cli("sweep", str(spec), "--out", str(out), "--workers", "2")
    assert r.returncode == 0, r.stderr
    assert f"{len(before)} of 8 points done earlier" in r.stderr, r.stderr
    after = _done_folders(out)
    assert len(after) == 8
    assert {k: after[k] for k in before} == before        # not one of them redone
    assert not [d for d in (out / "points").iterdir() if d.name.startswith(".")]
    rows = _table(out)
    assert [x["status"] for x in rows] == ["done"] * 8


def test_an_existing_cluster_runs_the_points(tmp_path):
    from distributed import LocalCluster
    spec = _spec(tmp_path, RIGID_SHORT + """
[grid]
"wheel.speed_rpm" = [1277, 1490]
""")
    out = tmp_path / "sweep"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cluster:
        r = grind_cli("sweep", str(spec), "--out", str(out), "--scheduler",
                      cluster.scheduler_address)
        assert r.returncode == 0, r.stderr
        assert f"on {cluster.scheduler_address} (2 workers)" in r.stderr, r.stderr
        ran = {k: v.all_durations.get("compute", 0) for k, v in cluster.scheduler.task_prefixes.items()
               if k.startswith("sweep_point")}
        assert ran and all(v > 0 for v in ran.values()), cluster.scheduler.task_prefixes
    rows = _table(out)
    assert [x["status"] for x in rows] == ["done", "done"]
    for x in rows:
        rpm = float(x["wheel.speed_rpm"])
        assert float(x["fn_mean_N"]) == pytest.approx(eq13_fn(0.01, 5, rpm), rel=0.01)


def test_no_scheduler_there_is_a_clear_error(tmp_path):
    spec = _spec(tmp_path, RIGID_SHORT)
    r = grind_cli("sweep", str(spec), "--out", str(tmp_path / "s"), "--scheduler",
                  "tcp://127.0.0.1:9")
    assert r.returncode == 2 and "cannot reach a Dask scheduler" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


BAD = [
    # (SPEC text, what the message must name besides the file)
    ('[grid]\n"wheel.speed_rpm" = [1322, -5]\n', ["[grid]", "wheel.speed_rpm", "-5", "> 0"]),
    ('[set]\n"programme.passes" = 1.5\n', ["[set]", "programme.passes", "1.5", "an integer"]),
    ('[grid]\n"wheel.speed" = [1322]\n', ["wheel.speed", "speed_rpm"]),
    ('[grid]\nspeed_rpm = [1322]\n', ["speed_rpm", "SECTION.KEY", "wheel.speed_rpm"]),
    ('[grid]\n"wheel.speed_rpm" = 1322\n', ["wheel.speed_rpm", "1322", "non-empty list"]),
    ('[grid]\n"wheel.speed_rpm" = []\n', ["wheel.speed_rpm", "non-empty list"]),
    ('[grid]\n"wheel.speed_rpm" = [1322, 1322.0]\n', ["wheel.speed_rpm", "listed twice"]),
    ('[set]\n"wheel.speed_rpm" = 1\n[grid]\n"wheel.speed_rpm" = [2]\n', ["also in [set]"]),
    ('[grd]\n"wheel.speed_rpm" = [1322]\n', ["'grd'", "grid ("]),
    ('[[point]]\nname = "../x"\n', ["[[point]] #1", "name", "../x", "folder name"]),
    ('[[point]]\nname = "a"\n[[point]]\nname = "a"\n', ["'a'", "two points"]),
    ('[[point]]\n"machine.file" = "nothere.toml"\n', ["machine.file", "nothere.toml", "no such file"]),
    ('[[point]]\n"effects.unbalnce.enabled" = true\n', ["effects.unbalnce", "unbalance"]),
    ('[set]\n"effects.unbalance.eccentricity_um" = "a lot"\n', ["eccentricity_um", "a lot"]),
    ('config = "nothere.toml"\n', ["config", "nothere.toml", "no such file"]),
    ('plot = "force"\n', ["plot", "force", "fn_mean_N"]),
    ('[grid]\n"wheel.speed_rpm" = [1322\n', ["not valid TOML"]),
]


@pytest.mark.parametrize("text,says", BAD, ids=[b[1][0] + "-" + str(i) for i, b in enumerate(BAD)])
def test_a_bad_spec_is_refused_before_anything_runs(tmp_path, capsys, text, says):
    spec = _spec(tmp_path, text, "my_sweep.toml")
    out = tmp_path / "never"
    rc = _main(["sweep", str(spec), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert str(spec) in err, err
    for s in says:
        assert s in err, (s, err)
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert not out.exists()


def test_a_folder_of_other_files_is_refused_and_untouched(tmp_path, capsys):
    spec = _spec(tmp_path, RIGID_SHORT)
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep")
    assert _main(["sweep", str(spec), "--out", str(out)]) == 2
    assert "not a sweep's folder" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    assert _main(["sweep", str(spec), "--out", str(tmp_path / "n"), "--workers", "-1"]) == 2
    assert "--workers -1" in capsys.readouterr().err
