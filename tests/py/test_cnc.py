"""The CNC emulator's programme side, without a bus (docs/cnc.md): the G-code subset and
its refusals, the limits file, and the sampled jerk-limited plan.

Expected values are worked out here from the programme text, the limits and the period
(targets, depths, X steps, dwell counts), never taken from the code under test.  The
plan's v/a/j bounds are checked with finite differences of the sampled positions: the
n-th difference over T^n is a weighted mean of the n-th derivative (B-spline kernels,
positive, of unit weight), so it is bounded by the derivative's limit with no sampling
tolerance; what is left is floating-point rounding."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

pytest.importorskip("ruckig")
pytest.importorskip("gcodeparser")

from conftest import ROOT, grind_cli  # noqa: E402
from grindtools.cnc import CncError, ProgrammeError, gcode, limits, plan  # noqa: E402

LIM = limits.load()
SURFACE = ROOT / "tests" / "cnc" / "surface.nc"
# The defaults of docs/cnc.md, in mm: v (mm/s), a (mm/s^2), j (mm/s^3)
V = {"x": 200.0, "y": 500.0, "z": 20.0}
A = {"x": 1000.0, "y": 2000.0, "z": 200.0}
J = {"x": 20000.0, "y": 50000.0, "z": 5000.0}


def make(text: str, start=(0.0, 0.0, 0.0), period_s=0.002, lim=LIM) -> plan.Plan:
    return plan.make(gcode.parse(text, "t.nc"), start, lim, period_s, "t.nc")


def refused(text: str) -> str:
    with pytest.raises(ProgrammeError) as e:
        make(text)
    return str(e.value)


# -- the subset ---------------------------------------------------------------------------
def test_parse_the_subset():
    text = """%
(a programme using every command of the subset)
N10 G21 G90
G0 X10. Y-20 Z.5        ; rapid
M3 S1322
G1 Z0 F60
G91
G1 X1.5 Y-2             (F is modal: 60)
G90 G4 P0.25
G178 U-20 V280 Z-0.03 I0.01 L3 Q5 X20 P1 F5000 D1 R0.5
M5
M2
G0 X999                 ; after the end: not read
"""
    c = gcode.parse(text, "t.nc")
    assert [x.code for x in c] == ["G0", "M3", "G1", "G1", "G4", "G178", "M5", "M30"]
    assert [x.line for x in c] == [4, 5, 6, 8, 9, 10, 11, 12]
    assert c[0].words == {"X": 10.0, "Y": -20.0, "Z": 0.5} and c[0].absolute
    assert c[1].words == {"S": 1322.0} and c[1].rpm == 1322.0
    assert c[2].feed_mm_per_min == 60.0
    assert c[3].words == {"X": 1.5, "Y": -2.0} and not c[3].absolute
    assert c[3].feed_mm_per_min == 60.0 and c[3].rpm == 1322.0
    assert c[4].words == {"P": 0.25} and c[4].absolute          # G90 before G4
    assert c[5].words == {"U": -20.0, "V": 280.0, "Z": -0.03, "I": 0.01, "L": 3.0, "Q": 5.0,
                          "X": 20.0, "P": 1.0, "F": 5000.0, "D": 1.0, "R": 0.5}
    assert c[5].feed_mm_per_min == 5000.0


@pytest.mark.parametrize("text, line, word, why", [
    ("M4 S100\nM30\n", 1, "M4", "one way"),
    ("G0 X1\nG2 X5 Y5\nM30\n", 2, "G2", "arcs"),
    ("G20\nM30\n", 1, "G20", "mm"),
    ("S1322 M3\nM30\n", 1, "S1322", "before the line's G or M"),
    ("F300\nM30\n", 1, "F300", "before the line's G or M"),
    ("X10\nM30\n", 1, "X10", "before the line's G or M"),
    ("G1 X1 E3 F100\nM30\n", 1, "E3", "not a word of G1"),
    ("G0 X1\n", 1, "", "no M30 or M2"),
    ("T1\nM30\n", 1, "T1", "tool"),
    ("G0 X1 G1 Y2 F9\nM30\n", 1, "G1", "one action per line"),
    ("G1 X5 F10 #1\nM30\n", 1, "#1", "not a G-code word"),
    ("G1 X1.2.3 F1\nM30\n", 1, ".3", "not a G-code word"),
    ("G0 X1\nG1 Y2\nM30\n", 2, "G1", "no feed"),
    ("G1 X1 X2 F3\nM30\n", 1, "X2", "twice"),
    ("G1.5 X1\nM30\n", 1, "G1.5", "whole numbers"),
    ("G17\nM30\n", 1, "G17", "not in the subset"),
    ("G90 X1\nM30\n", 1, "X1", "no modal motion"),
    ("G0 X1 (open\nM30\n", 1, "(", "not closed"),
    ("/G0 X1\nM30\n", 1, "/", "block delete"),
    ("G4\nM30\n", 1, "G4", "dwell"),
    ("G1 X1 F0\nM30\n", 1, "F0", "> 0"),
    ("M3\nM30\n", 1, "M3", "spindle speed"),
    ("G178 U0 V10 Z-1 F100\nM30\n", 1, "G178", "I or the number of passes L"),
    ("G178 V10 Z-1 I0.1 F100\nM30\n", 1, "G178", "U is required"),
    ("G178 U0 V10 Z-1 I0.1 Q2 F100\nM30\n", 1, "G178", "needs X"),
    ("G178 U0 V10 Z-1 I0.1 D1 F100\nM30\n", 1, "G178", "clearance R"),
    ("G178 U0 V10 Z-1 L2.5 F100\nM30\n", 1, "L2.5", "whole number"),
    ("G178 U0 V10 Z-1 I0.1 D2 F100\nM30\n", 1, "D2", "one-way"),
    ("G178 U0 V10 Z-1 I0.1\nM30\n", 1, "G178", "table feed"),
])
def test_refusals_name_file_line_and_word(text, line, word, why):
    msg = refused(text)
    assert msg.startswith(f"t.nc:{line}: {word}" if word else f"t.nc:{line}:"), msg
    assert why in msg, msg


def test_limits_refusals_before_motion():
    # a target beyond the software limits (X max 220 mm), resolved in G91
    msg = refused("G0 X200\nG91 G0 X25\nM30\n")
    assert msg.startswith("t.nc:2: X25") and "X = 225.0000 mm" in msg and "220" in msg
    msg = refused("G178 U-20 V500 Z-0.03 I0.01 F5000\nM30\n")     # Y max 400
    assert msg.startswith("t.nc:1: G178") and "Y = 500.0000" in msg
    msg = refused("M3 S3500\nM30\n")
    assert msg.startswith("t.nc:1: S3500") and "3000 rpm" in msg
    msg = refused("G178 U0 V10 Z-0.02 L3 I0.01 F100\nM30\n")      # 3 x 0.01 != 0.02
    assert msg.startswith("t.nc:1: L3") and "0.03" in msg
    msg = refused("G178 U0 V10 Z0.5 I0.01 F100\nM30\n")           # above the start Z 0
    assert msg.startswith("t.nc:1: Z0.5") and "below" in msg


def test_limits_file(tmp_path):
    f = tmp_path / "lim.toml"
    f.write_text("[y]\nv_m_per_s = 0.25\nmax_mm = 300.0\n[spindle]\nmax_rpm = 2000\n")
    lim = limits.load(f)
    assert lim.axis("y").v == 250.0 and lim.axis("y").max_mm == 300.0
    assert lim.axis("y").a == 2000.0 and lim.spindle.max_rpm == 2000.0   # defaults kept
    for body, key in (("[y]\nv_m_per_s = -1\n", "v_m_per_s = -1"),
                      ("[y]\nspeed = 1\n", "unknown key 'speed'"),
                      ("[w]\nv_m_per_s = 1\n", "unknown section [w]"),
                      ("[x]\nmin_mm = 5\nmax_mm = 5\n", "min_mm = 5 must be below"),
                      ("[drives]\nmaster_id = 200\n", "master_id = 200")):
        f.write_text(body)
        with pytest.raises(CncError) as e:
            limits.load(f)
        assert str(f) in str(e.value) and key in str(e.value), str(e.value)


def test_cli_refuses_before_the_bus(tmp_path):
    bad = tmp_path / "bad.nc"
    bad.write_text("G90\nG0 X1\nM4 S1000\nM30\n")
    out = tmp_path / "out"
    # the bus address is not even tried: the programme is read first
    r = grind_cli("cnc", str(bad), "--bus", "socketcand:127.0.0.1:1/none", "--out", str(out))
    assert r.returncode == 2, r.stderr
    assert f"{bad}:3: M4" in r.stderr and "one way" in r.stderr
    assert not out.exists()


def test_cli_dry_run(tmp_path):
    out = tmp_path / "dry"
    r = grind_cli("cnc", str(SURFACE), "--dry-run", "--start", "0,0,1", "--out", str(out))
    assert r.returncode == 0, r.stderr
    j = json.loads((out / "cnc.json").read_text())
    head = (out / "trajectory.csv").read_text().splitlines()
    assert head[0].startswith("k,t_s,x_mm,y_mm,z_mm,spindle_rpm,x_inc,y_inc,z_inc,spindle_inc_s")
    assert len(head) - 1 == j["cycles"]
    assert head[1].split(",")[:10] == ["0", "0.000000", "0.0000000", "0.0000000", "1.0000000",
                                       "0.0000", "0", "0", "10000", "0"]


# -- the plan -------------------------------------------------------------------------------
def fd(p: np.ndarray, n: int, T: float) -> np.ndarray:
    return np.abs(np.diff(p, n=n, axis=0)) / T ** n


def check_limits(pl: plan.Plan, T: float, lim=LIM) -> None:
    rnd = 1e-12                                   # mm: the samples' rounding, generously
    for i, a in enumerate("xyz"):
        p = pl.pos_mm[:, i]
        ax = lim.axis(a)
        for n, bound in ((1, ax.v), (2, ax.a), (3, ax.j)):
            worst = fd(p, n, T).max()
            assert worst <= bound * (1 + 1e-9) + 2 ** n * rnd / T ** n, (a, n, worst, bound)
    sp = lim.spindle
    assert pl.rpm.max() <= sp.max_rpm
    assert fd(pl.rpm, 1, T).max() <= sp.a * (1 + 1e-9) + 1e-9
    assert fd(pl.rpm, 2, T).max() <= sp.j * (1 + 1e-9) + 1e-6


MOVES = """G90
G0 X10 Y20 Z5
M3 S1322
G1 X30.5 Y-7.25 Z1 F1200
G4 P0.5
G91 G1 Z-0.5 F60
G90 G0 X0 Y0 Z0
M5
M30
"""
TARGETS = [(10, 20, 5), (30.5, -7.25, 1), (30.5, -7.25, 0.5), (0, 0, 0)]


@pytest.mark.parametrize("T", [0.002, 0.001])
def test_plan_within_limits_and_exactly_at_each_end_point(T):
    pl = make(MOVES, period_s=T)
    check_limits(pl, T)
    # every block's end point is a sample, exactly, in order; the last sample the last
    k = 0
    for tgt in TARGETS:
        hits = np.nonzero(np.all(pl.pos_mm[k:] == np.array(tgt, float), axis=1))[0]
        assert len(hits), f"{tgt} is never commanded exactly"
        k += hits[0]
    assert tuple(pl.pos_mm[-1]) == TARGETS[-1]
    # the spindle: exactly 1322 rpm once at speed, exactly 0 at the end
    assert pl.rpm.max() == 1322.0 and pl.rpm[-1] == 0.0
    # G1 at F1200: the path speed never above 20 mm/s, and reaching it (34.3 mm long)
    g1 = pl.line == 4
    speed = np.linalg.norm(np.diff(pl.pos_mm, axis=0), axis=1) / T
    on = g1[1:]
    assert speed[on].max() <= 20.0 * (1 + 1e-9)
    assert speed[on].max() >= 0.99 * 20.0
    # G4 P0.5: the position held for ceil(0.5 / T) periods after the G1's last sample
    rest = np.all(pl.pos_mm == np.array(TARGETS[1], float), axis=1)
    run = max(len(r) for r in "".join("1" if x else "0" for x in rest).split("0"))
    assert run == math.ceil(0.5 / T) + 1
    # t = k T
    assert np.array_equal(pl.t_s, np.arange(pl.cycles) * T)


def test_g1_stays_on_the_line():
    p0, p1 = np.array([0.0, 0.0, 0.0]), np.array([100.0, 50.0, -2.0])
    pl = make("G1 X100 Y50 Z-2 F6000\nM30\n")
    d = pl.pos_mm - p0
    u = (p1 - p0) / np.linalg.norm(p1 - p0)
    along = d @ u
    off = np.linalg.norm(d - along[:, None] * u[None, :], axis=1)
    # on the segment: the path parameter maps onto the line, so only rounding is left
    # (a few ulp of 100 mm); independent per-axis profiles would be off by millimetres
    assert off.max() <= 1e-9
    assert along.min() >= -1e-9 and along.max() <= np.linalg.norm(p1 - p0) + 1e-9
    assert np.all(np.diff(along) >= -1e-12)          # never backwards
    check_limits(pl, 0.002)


def strokes_of(pl: plan.Plan, u_y: float, v_y: float) -> list[tuple[int, float, float]]:
    """The table's moves between the stroke ends, read from the trajectory: each maximal
    run of samples strictly between U and V, as (direction, X, Z) with X and Z constant
    over the run (asserted)."""
    y = pl.pos_mm[:, 1]
    lo, hi = min(u_y, v_y), max(u_y, v_y)
    inside = (y > lo) & (y < hi)
    out, k = [], 0
    while k < len(y):
        if not inside[k]:
            k += 1
            continue
        e = k
        while e + 1 < len(y) and inside[e + 1]:
            e += 1
        seg = pl.pos_mm[k:e + 1]
        assert np.ptp(seg[:, 0]) == 0 and np.ptp(seg[:, 2]) == 0, "X or Z moved during a stroke"
        out.append((int(np.sign(y[e + 1] - y[k - 1])), float(seg[0, 0]), float(seg[0, 2])))
        k = e + 1
    return out


def test_surface_cycle_passes():
    """tests/cnc/surface.nc: a = 10 um per pass, 3 passes + 1 spark-out, reciprocating,
    plunge (X 0), 5 m/min, then the wheel lifted by R1."""
    pl = plan.make(gcode.read(SURFACE), (0.0, -20.0, 1.0), LIM, 0.002, "surface.nc")
    check_limits(pl, 0.002)
    got = strokes_of(pl, -20.0, 280.0)
    want = [(+1, 0.0, -0.01), (-1, 0.0, -0.02), (+1, 0.0, -0.03), (-1, 0.0, -0.03)]
    assert [(d, x) for d, x, _ in got] == [(d, x) for d, x, _ in want]
    assert np.allclose([z for *_, z in got], [z for *_, z in want], rtol=0, atol=1e-12)
    assert got[-1][2] == -0.03                        # the final depth exactly
    # in increments: 0.1 um each, so exactly -100, -200, -300, -300
    zi = [int(plan.mm_to_inc(z)) for *_, z in got]
    assert zi == [-100, -200, -300, -300]
    # the strokes at 5000 mm/min = 83.33 mm/s, reached (300 mm strokes)
    vy = np.abs(np.diff(pl.pos_mm[:, 1])) / 0.002
    assert vy.max() <= 5000 / 60 * (1 + 1e-9) and vy.max() >= 0.99 * 5000 / 60
    # the wheel at 1322 rpm during every stroke; lifted 1 mm after the last
    y = pl.pos_mm[:, 1]
    assert np.all(pl.rpm[(y > -20) & (y < 280)] == 1322.0)
    assert np.any(np.all(pl.pos_mm == np.array([0.0, -20.0, -0.03 + 1.0]), axis=1))


def test_cycle_cross_feed_one_way_spark_out():
    """G178 ... L2 Q20 X50 P1 D1 R0.5 from X0 Z0: levels -0.01, -0.02 (L2 over 0.02 mm),
    each at X 0, 20, 40, 50 (steps of 20, the last flush with X50), one spark-out level at
    -0.02; one-way: every stroke +Y, each return -Y with the wheel 0.5 mm up."""
    pl = make("G178 U0 V100 Z-0.02 L2 Q20 X50 P1 F3000 D1 R0.5\nM30\n")
    check_limits(pl, 0.002)
    got = strokes_of(pl, 0.0, 100.0)
    xs = [0.0, 20.0, 40.0, 50.0]
    want = []
    for z in (-0.01, -0.02, -0.02):
        for x in xs:
            want += [(+1, x, z), (-1, x, z + 0.5)]
    assert len(got) == len(want) == 24
    for g, w in zip(got, want):
        assert g[:2] == w[:2] and abs(g[2] - w[2]) < 1e-12, (g, w)


def test_cycle_infeed_not_dividing_the_depth():
    """I0.008 over 0.03 mm: ceil(3.75) = 4 levels, -0.008, -0.016, -0.024, then -0.03."""
    pl = make("G178 U0 V50 Z-0.03 I0.008 F3000\nM30\n")
    got = strokes_of(pl, 0.0, 50.0)
    assert [d for d, *_ in got] == [1, -1, 1, -1]
    assert np.allclose([z for *_, z in got], [-0.008, -0.016, -0.024, -0.03], rtol=0, atol=1e-12)


def test_increments_round_half_away_from_zero():
    assert list(plan.round_half_away(np.array([0.5, -0.5, 1.5, -2.5, 2.4999, -0.49]))) == \
        [1, -1, 2, -3, 2, 0]
    assert list(plan.mm_to_inc([0.03, -0.01, 260.0])) == [300, -100, 2_600_000]
    assert int(plan.rpm_to_inc_s(3000.0)) == 3_276_800          # docs/canopen.md
    assert int(plan.rpm_to_inc_s(1322.0)) == round(1322 * 65536 / 60)


def test_crossfeed_example():
    """tests/cnc/crossfeed.nc: X 0, 40, 80, 120, 153 (steps of 40, the last flush with
    153) in each of the passes at -0.005, -0.01 and the spark-out at -0.01, every stroke
    +Y at 10 m/min, each return -Y 0.5 mm up."""
    pl = plan.make(gcode.read(ROOT / "tests" / "cnc" / "crossfeed.nc"), (0.0, -20.0, 1.0),
                   LIM, 0.002, "crossfeed.nc")
    check_limits(pl, 0.002)
    got = strokes_of(pl, -20.0, 280.0)
    want = []
    for z in (-0.005, -0.01, -0.01):
        for x in (0.0, 40.0, 80.0, 120.0, 153.0):
            want += [(+1, x, z), (-1, x, z + 0.5)]
    assert len(got) == len(want) == 30
    for g, w in zip(got, want):
        assert g[:2] == w[:2] and abs(g[2] - w[2]) < 1e-12, (g, w)
    vy = np.diff(pl.pos_mm[:, 1]) / 0.002
    assert vy.max() <= 10000 / 60 * (1 + 1e-9) and vy.max() >= 0.99 * 10000 / 60
