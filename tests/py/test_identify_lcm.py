"""./grind identify on LCM logs of ./grind cosim (tools/grindtools/lcmlog.py): a few Table 1
cases run as short co-simulations (workpiece 30 mm x 57 mm, rigid contact, rigid machine,
noise-free) identify to Table 2; damaged logs (cut short, garbage bytes, a channel missing,
no steady state, no dt) are reported naming the file and the pass, the good passes used.

Like test_cosim.py, the runs need root (a private network namespace per run) and the
daemons built (GRIND_BUILD, else build/, else build-lcm/)."""

from __future__ import annotations

import json
import shutil
import struct
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from grindtools import cli

from conftest import COSIM_BUILD, cosim_env, cosim_marks

ROOT = Path(__file__).resolve().parents[2]


BUILD = COSIM_BUILD
pytestmark = cosim_marks(300)

# Table 1 cases (infeed mm, table speed m/min, wheel rpm): 4 distinct chip thicknesses;
# "c" grinds two infeed levels, so its log holds two passes (ids c/0, c/1).
CASES = {"a": (0.005, 5.0, 1322.0, 1), "b": (0.010, 10.0, 1277.0, 1),
         "c": (0.015, 20.0, 1490.0, 2), "d": (0.020, 15.0, 1322.0, 1)}
K, N, MU = 25.99, 0.11569, 1.8572

SCRIPT = textwrap.dedent("""
    import json, math, sys
    from pathlib import Path
    from grindtools import config, cosim
    args = json.loads(sys.argv[1])
    for name, (a, vw, rpm, passes) in args["cases"].items():
        over = {"workpiece.length_mm": 30.0, "workpiece.width_mm": 57.0,
                "force.contact_stiffness_N_per_um": math.inf, "programme.infeed_mm": a,
                "programme.table_speed_m_per_min": vw, "wheel.speed_rpm": rpm,
                "programme.passes": passes}
        cfg = config.load([], [("test", k, v) for k, v in over.items()])
        cosim.run(cfg, Path(args["root"]) / name, Path(args["build"]), timeout_s=60)
""")

KEEP = ("cosim.lcmlog", "run.conf")


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("lcmruns")
    arg = json.dumps({"cases": CASES, "root": str(root / "work"), "build": str(BUILD)})
    r = subprocess.run([sys.executable, "-c", SCRIPT, arg], capture_output=True, text=True,
                       env=cosim_env(), timeout=200, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-3000:]
    out = root / "runs"
    for name in CASES:            # what ./grind cosim --out keeps of the LCM side
        (out / name).mkdir(parents=True)
        for f in KEEP:
            shutil.copy2(root / "work" / name / f, out / name / f)
    return out


def identify(capsys, *args: str) -> tuple[int, str, str]:
    capsys.readouterr()
    rc = cli.main(["identify", *args])
    o = capsys.readouterr()
    return rc, o.out, o.err


def fit(capsys, out: Path, *inputs) -> tuple[int, dict | None, str]:
    rc, _, err = identify(capsys, *map(str, inputs), "--machine-stiffness-N-per-um", "inf",
                          "--out", str(out), "--no-windows-plot")
    res = json.loads((out / "identify.json").read_text()) if rc == 0 else None
    return rc, res, err


def copy_run(runs: Path, name: str, dest: Path, conf: bool = True) -> Path:
    dest.mkdir(parents=True)
    shutil.copy2(runs / name / "cosim.lcmlog", dest / "cosim.lcmlog")
    if conf:
        shutil.copy2(runs / name / "run.conf", dest / "run.conf")
    return dest / "cosim.lcmlog"


def events(path: Path) -> list[tuple[int, int, str, bytes]]:
    from grindtools import lcmlog
    return [(num, 0, ch, data) for num, ch, data, _ in lcmlog.read_events(path).events]


def lcmlog_events(path: Path):
    from grindtools import lcmlog
    return lcmlog.read_events(path).events


def write_log(path: Path, evs) -> None:
    with open(path, "wb") as f:
        for i, (_num, ut, ch, data) in enumerate(evs):
            c = ch.encode()
            f.write(struct.pack(">IqqII", 0xEDA1DA01, i, ut, len(c), len(data)) + c + data)


def test_fit_recovers_table2(runs, tmp_path, capsys):
    rc, res, err = fit(capsys, tmp_path / "fit", *(runs / n for n in CASES))
    assert rc == 0, err
    ids = sorted(p["pass"] for p in res["passes"])
    assert ids == ["a", "b", "c/0", "c/1", "d"] and not res["left_out"], (ids, res["left_out"])
    h = {round(p["chip_thickness_mm"], 9) for p in res["passes"]}
    assert len(h) == 4
    assert res["K_J_per_mm3"] == pytest.approx(K, rel=2e-3)
    assert res["n"] == pytest.approx(N, abs=5e-4)
    assert res["mu"] == pytest.approx(MU, rel=5e-4)
    p = next(p for p in res["passes"] if p["pass"] == "b")
    assert p["table_speed_m_per_min"] == pytest.approx(10.0, rel=1e-6)
    assert p["wheel_speed_rpm"] == pytest.approx(1277.0, rel=1e-9)
    assert p["nominal_infeed_mm"] == pytest.approx(0.010, rel=1e-9)
    assert p["width_mm"] == pytest.approx(57.0) and p["wheel_diameter_mm"] == pytest.approx(400.0)
    # The second level of c (reverse stroke) has the same infeed and speed.
    c1 = next(p for p in res["passes"] if p["pass"] == "c/1")
    assert c1["nominal_infeed_mm"] == pytest.approx(0.015, rel=1e-9)
    assert c1["table_speed_m_per_min"] == pytest.approx(20.0, rel=1e-6)
    # A folder of cosim folders, and the log files themselves, read the same.
    rc2, res2, err2 = fit(capsys, tmp_path / "fit2", runs)
    assert rc2 == 0, err2
    assert res2["K_J_per_mm3"] == res["K_J_per_mm3"] and res2["n"] == res["n"]
    rc3, res3, _ = fit(capsys, tmp_path / "fit3", *(runs / n / "cosim.lcmlog" for n in CASES))
    assert rc3 == 0 and sorted(p["pass"] for p in res3["passes"]) == ids


def test_dt_from_option_or_refused(runs, tmp_path, capsys):
    log = copy_run(runs, "a", tmp_path / "a", conf=False)
    others = [runs / n for n in ("b", "c", "d")]
    rc, res, err = fit(capsys, tmp_path / "fit", log, *others)
    assert rc == 0, err
    assert "the step length dt is unknown" in err and str(log) in err and "--dt-s" in err
    assert [lo["pass"] for lo in res["left_out"]] == ["a"]
    dt = float.fromhex(next(line.split("=")[1].strip() for line in
                            (runs / "a" / "run.conf").read_text().splitlines()
                            if line.startswith("cfg.dt_s")))
    rc, _, err = identify(capsys, str(log), "--dt-s", repr(dt), "--machine-stiffness-N-per-um",
                          "inf", "--width-mm", "57", "--out", str(tmp_path / "f2"),
                          "--no-windows-plot", "--quiet")
    assert rc == 1 and "1 usable pass" in err      # alone: read, but one pass is too few
    rc, res, err = fit(capsys, tmp_path / "f3", log, *others, "--dt-s", repr(dt))
    assert rc == 0 and not res["left_out"], err
    assert "no run.conf beside it" in err
    assert res["K_J_per_mm3"] == pytest.approx(K, rel=2e-3)


def test_truncated_log(runs, tmp_path, capsys):
    log = copy_run(runs, "a", tmp_path / "a")
    data = log.read_bytes()
    mid = next(off for _, _, _, off in lcmlog_events(log) if off > len(data) // 2)
    log.write_bytes(data[:mid + 40])           # inside an event's payload
    rc, res, err = fit(capsys, tmp_path / "fit", log, *(runs / n for n in ("b", "c", "d")))
    assert rc == 0, err
    assert f"{log}: the last event" in err and "cut short" in err
    lo = {x["pass"]: x for x in res["left_out"]}
    assert set(lo) == {"a"} and lo["a"]["source"] == str(log)
    assert "left out: pass a" in err
    assert len(res["passes"]) == 4


def test_garbage_bytes(runs, tmp_path, capsys):
    log = copy_run(runs, "d", tmp_path / "d")
    data = bytearray(log.read_bytes())
    # from an event's first byte: every event the garbage touches loses its header (the
    # log has no checksum: garbage inside a payload whose header survived would pass as
    # values, and whether it did depended on where the middle fell)
    mid = next(off for _, _, _, off in lcmlog_events(log) if off > len(data) // 2)
    data[mid:mid + 3000] = np.random.default_rng(3).integers(0, 256, 3000, dtype=np.uint8).tobytes()
    log.write_bytes(bytes(data))
    # and garbage inserted into the log of b between two whole events: nothing lost
    logb = copy_run(runs, "b", tmp_path / "b")
    raw = logb.read_bytes()
    cut = next(off for _, _, _, off in lcmlog_events(logb) if off > len(raw) // 3)
    logb.write_bytes(raw[:cut] + b"\x00garbage\xff" * 10 + raw[cut:])
    rc, res, err = fit(capsys, tmp_path / "fit", log, logb, runs / "a", runs / "c")
    assert rc == 0, err
    lo = {x["pass"]: x["reason"] for x in res["left_out"]}
    assert set(lo) == {"d"}, lo
    assert str(log) in lo["d"] and "not an LCM event" in lo["d"] and "events lost" in lo["d"]
    assert f"{logb}: 90 bytes at byte {cut}" in err and "no event lost" in err
    assert sorted(p["pass"] for p in res["passes"]) == ["a", "b", "c/0", "c/1"]
    # A file of nothing but garbage with the .lcmlog name.
    junk = tmp_path / "junk" / "x.lcmlog"
    junk.parent.mkdir()
    shutil.copy2(runs / "a" / "run.conf", junk.parent / "run.conf")
    junk.write_bytes(b"\x01\x02not a log" * 50)
    rc, res, err = fit(capsys, tmp_path / "fit2", junk, *(runs / n for n in CASES))
    assert rc == 0
    assert f"{junk}: no LCM events in it" in err
    assert [x["pass"] for x in res["left_out"]] == ["x"]


def test_missing_channel(runs, tmp_path, capsys):
    src = runs / "b" / "cosim.lcmlog"
    d = tmp_path / "b"
    d.mkdir()
    shutil.copy2(runs / "b" / "run.conf", d / "run.conf")
    log = d / "cosim.lcmlog"
    write_log(log, [e for e in events(src) if e[2] != "GRIND_PROCESS_FORCE"])
    rc, res, err = fit(capsys, tmp_path / "fit", log, runs / "a", runs / "c", runs / "d")
    assert rc == 0, err
    lo = {x["pass"]: x["reason"] for x in res["left_out"]}
    assert set(lo) == {"b"}
    assert f"{log}: no GRIND_PROCESS_FORCE events" in lo["b"] and "GRIND_AXIS_STATE (" in lo["b"]
    # One pass of a two-pass log without its forces: that pass alone is left out.
    sys.path.insert(0, str(BUILD / "lcmtypes" / "python"))
    from grindmsg import process_force_t
    d2 = tmp_path / "c"
    d2.mkdir()
    shutil.copy2(runs / "c" / "run.conf", d2 / "run.conf")
    keep = [e for e in events(runs / "c" / "cosim.lcmlog")
            if e[2] != "GRIND_PROCESS_FORCE" or process_force_t.decode(e[3]).segment_start == 0]
    write_log(d2 / "cosim.lcmlog", keep)
    rc, res, err = fit(capsys, tmp_path / "fit2", d2, runs / "a", runs / "b", runs / "d")
    assert rc == 0, err
    lo = {x["pass"]: x["reason"] for x in res["left_out"]}
    assert set(lo) == {"c/1"} and "pass 1: no GRIND_PROCESS_FORCE events for it" in lo["c/1"]
    assert str(d2 / "cosim.lcmlog") in lo["c/1"]


def test_pass_without_steady_state(runs, tmp_path, capsys):
    sys.path.insert(0, str(BUILD / "lcmtypes" / "python"))
    from grindmsg import process_force_t
    d = tmp_path / "c"
    d.mkdir()
    shutil.copy2(runs / "c" / "run.conf", d / "run.conf")
    evs = []
    for num, ut, ch, data in events(runs / "c" / "cosim.lcmlog"):
        if ch == "GRIND_PROCESS_FORCE":
            m = process_force_t.decode(data)
            if m.segment_start == 0:   # the first stroke: a force that keeps rising, no plateau
                g = 1.0 + 2e-3 * (m.step % 100000)
                m.raw = [v * g for v in m.raw]
                data = m.encode()
        evs.append((num, ut, ch, data))
    write_log(d / "cosim.lcmlog", evs)
    rc, res, err = fit(capsys, tmp_path / "fit", d, runs / "a", runs / "b", runs / "d")
    assert rc == 0, err
    lo = {x["pass"]: x for x in res["left_out"]}
    assert set(lo) == {"c/0"}, lo
    assert lo["c/0"]["reason"].startswith("no steady state") and lo["c/0"]["source"] == str(d / "cosim.lcmlog")
    assert "left out: pass c/0" in err
    assert sorted(p["pass"] for p in res["passes"]) == ["a", "b", "c/1", "d"]


def test_bad_run_conf(runs, tmp_path, capsys):
    # run.conf is read by libgrind's parser, the daemons' (grind/runconf.h): a line the
    # daemons would refuse leaves that log out, naming the run.conf and the line.
    log = copy_run(runs, "a", tmp_path / "a")
    conf = log.parent / "run.conf"
    lines = conf.read_text().splitlines()
    lines.insert(3, "cfg.dt_s 0x1p-13")                 # line 4: no '='
    conf.write_text("\n".join(lines) + "\n")
    rc, res, err = fit(capsys, tmp_path / "fit", log, *(runs / n for n in ("b", "c", "d")))
    assert rc == 0, err
    lo = {x["pass"]: x["reason"] for x in res["left_out"]}
    assert set(lo) == {"a"} and f"{conf}:4: 'cfg.dt_s 0x1p-13'" in lo["a"], lo
    assert len(res["passes"]) == 4


def test_log_with_returns_between_strokes(tmp_path):
    # Two +Y passes of 10 um with a 0.3 s return between them (10,000 steps, more than a
    # stroke's 3,400): the return is the tail of stroke 0's segment.  Its lifted steps
    # are not the stroke's: each pass's nominal infeed is 10 um (not the clearance's),
    # and its steady window, found in the force, lies within the cut at the table speed.
    from grindtools import lcmlog, steady
    over = {"workpiece.length_mm": 30.0, "workpiece.width_mm": 57.0,
            "force.contact_stiffness_N_per_um": "inf", "programme.infeed_mm": 0.01,
            "programme.table_speed_m_per_min": 20.0, "programme.passes": 2,
            "programme.alternate": False, "programme.return_stroke_s": 0.3}
    script = textwrap.dedent("""
        import json, sys
        from pathlib import Path
        from grindtools import config, cosim
        a = json.loads(sys.argv[1])
        cfg = config.load([], [("test", k, v) for k, v in a["over"].items()])
        cosim.run(cfg, Path(a["work"]), Path(a["build"]), timeout_s=60)
    """)
    arg = json.dumps({"over": over, "work": str(tmp_path / "w"), "build": str(BUILD)})
    r = subprocess.run([sys.executable, "-c", script, arg], capture_output=True, text=True,
                       env=cosim_env(), timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-3000:]
    log = lcmlog.read(tmp_path / "w" / "cosim.lcmlog", None)
    assert len(log.strokes) == 2
    for s in log.strokes:
        assert s.problem is None, s.problem
        assert s.nominal_infeed_mm == pytest.approx(0.010, rel=1e-9)
        w = steady.find_window(s.t_s, s.fn_N)
        assert np.median(s.table_speed_m_per_min[w.i0:w.i1]) == pytest.approx(20.0, rel=1e-6)
    assert len(log.strokes[0].t_s) > 2.5 * len(log.strokes[1].t_s)   # stroke 0 and its return


def test_a_flipped_segment_start_is_no_phantom_pass(runs, tmp_path, capsys):
    # bit flips that keep segment_start valid (0 <= it <= step) but name no real segment:
    # one axis state claims segment 255, one force segment 768 (a bit-flipped log gave
    # such phantom passes); the fit is the undisturbed log's, and the drop is named
    sys.path.insert(0, str(BUILD / "lcmtypes" / "python"))
    from grindmsg import axis_state_t, process_force_t
    evs = events(runs / "b" / "cosim.lcmlog")
    ia = next(i for i, e in enumerate(evs) if e[2] == "GRIND_AXIS_STATE"
              and axis_state_t.decode(e[3]).step > 1000)
    a = axis_state_t.decode(evs[ia][3])
    a.segment_start = 255
    iforce = next(i for i, e in enumerate(evs) if e[2] == "GRIND_PROCESS_FORCE"
                  and process_force_t.decode(e[3]).step > 1000)
    f = process_force_t.decode(evs[iforce][3])
    f.segment_start = 768
    evs[ia] = evs[ia][:3] + (a.encode(),)
    evs[iforce] = evs[iforce][:3] + (f.encode(),)
    d = tmp_path / "b"
    d.mkdir()
    shutil.copy2(runs / "b" / "run.conf", d / "run.conf")
    write_log(d / "cosim.lcmlog", evs)
    rc, res, err = fit(capsys, tmp_path / "fit", d, runs / "a", runs / "c", runs / "d")
    rc0, res0, _ = fit(capsys, tmp_path / "fit0", runs / "b", runs / "a", runs / "c", runs / "d")
    assert rc == rc0 == 0, err
    assert "2 events name a segment no other event confirms" in err
    assert res["passes_used"] == res0["passes_used"] and not res["left_out"]
    assert sorted(p["pass"] for p in res["passes"]) == sorted(p["pass"] for p in res0["passes"])


def test_a_file_cannot_drive_the_terminal(tmp_path, capsys):
    # a CSV whose header holds an escape sequence and a bell: shown escaped, never raw
    bad = tmp_path / "esc.csv"
    bad.write_bytes(b"a\x1b[31m,b\x07\xff\n1,2\n")
    rc, out, err = identify(capsys, str(bad), "--machine-stiffness-N-per-um", "inf",
                            "--out", str(tmp_path / "fit"))
    assert rc != 0
    assert "\x1b" not in err + out and "\x07" not in err + out
    assert "a\\x1b[31m" in err and "b\\x07\\ufffd" in err, err


def test_steps_not_contiguous_are_warned(runs, tmp_path, capsys):
    # ./grind cosim's log holds every step (docs/cosim.md, "The log"); one that does not
    # (another recorder, an edit, a cut) is read, with a warning naming how many steps lack
    # an axis state or a force and the first of them.  The undisturbed log: no warning.
    sys.path.insert(0, str(BUILD / "lcmtypes" / "python"))
    from grindmsg import axis_state_t, process_force_t
    rc, _res, err = fit(capsys, tmp_path / "fit0", runs / "b", runs / "a", runs / "c", runs / "d")
    assert rc == 0 and "not contiguous" not in err, err
    src = events(runs / "b" / "cosim.lcmlog")
    steps = [axis_state_t.decode(e[3]).step for e in src if e[2] == "GRIND_AXIS_STATE"]
    last = max(steps)
    gone_axis, gone_force = set(range(0, 10)), set(range(500, 520))
    keep = [e for e in src
            if not (e[2] == "GRIND_AXIS_STATE" and axis_state_t.decode(e[3]).step in gone_axis)
            and not (e[2] == "GRIND_PROCESS_FORCE"
                     and process_force_t.decode(e[3]).step in gone_force)]
    d = tmp_path / "b"
    d.mkdir()
    shutil.copy2(runs / "b" / "run.conf", d / "run.conf")
    write_log(d / "cosim.lcmlog", keep)
    rc, _res, err = fit(capsys, tmp_path / "fit1", d, runs / "a", runs / "c", runs / "d")
    assert rc == 0, err
    assert (f"the log's steps are not contiguous: 30 of steps 0..{last} lack an axis state or "
            f"a process force (the first: step 0; 10 without an axis state, 20 without a "
            f"force)") in err, err
    # the run's own count beside the log (summary.json "steps") shows a missing tail too
    (d / "summary.json").write_text(json.dumps({"steps": last + 1 + 250}))
    rc, _res, err = fit(capsys, tmp_path / "fit2", d, runs / "a", runs / "c", runs / "d")
    assert rc == 0, err
    assert (f"not contiguous: 280 of steps 0..{last + 250} lack an axis state or a process "
            f"force (the first: step 0; 260 without an axis state, 270 without a force)") in err, err
