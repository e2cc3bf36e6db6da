"""Programmes of strokes: cross-feed, infeed levels, alternating direction, spark-out."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import eq13_fn, run_sim


def test_cross_feed_levels_and_spark_out_cover_the_workpiece():
    length, width, a, levels = 20.0, 150.0, 0.01, 2
    res = run_sim({"workpiece.length_mm": length, "workpiece.width_mm": width,
                   "programme.infeed_mm": a, "programme.passes": levels,
                   "programme.spark_out_passes": 1, "programme.cross_feed_mm": 50.0,
                   "force.contact_stiffness_N_per_um": "inf"})
    kinds = [p.stroke.kind for p in res.passes]
    xs = [p.stroke.x_mm for p in res.passes]
    # X positions 0, 50, 93 (the last flush with the far edge) per level; then spark-out.
    assert xs == [0, 50, 93] * 3
    assert kinds == ["infeed"] * 6 + ["spark-out"] * 3
    dirs = [p.stroke.direction for p in res.passes]
    assert dirs == [1, -1] * 4 + [1]
    # Rigid machine: every level removes a full layer, spark-out removes nothing.
    assert res.removed_volume_m3 * 1e9 == pytest.approx(a * levels * width * length, rel=0.005)
    assert np.abs(res.heights_m * 1e3 + a * levels).max() < 1e-6
    from grindtools.native import REC_COLS
    from grindtools.sim import COLUMNS
    spark = res.records[res.records[:, COLUMNS.index("pass")] >= 6]
    assert np.all(spark[:, REC_COLS.index("fn_raw_N")] == 0)


def test_backward_stroke_gives_the_same_mean_force_and_mirrored_machine_force():
    base = {"workpiece.length_mm": 30.0, "workpiece.width_mm": 57.0, "programme.passes": 2,
            "programme.cross_feed_mm": 0.0, "force.contact_stiffness_N_per_um": "inf"}
    res = run_sim(base)
    fwd, back = res.passes
    assert (fwd.stroke.direction, back.stroke.direction) == (1, -1)
    expected = eq13_fn(0.01, 5, 1322)
    assert fwd.means["fn_N"] == pytest.approx(expected, rel=0.01)
    assert back.means["fn_N"] == pytest.approx(expected, rel=0.01)
    # Eq. 7: the contact arc lies ahead of the lowest point, so the normal forces' Y
    # components point against the travel; |Fy| exceeds Ft forwards (down-grinding with
    # spin +1 adds them) and falls short of it backwards, by about Fn sin(beta_mean).
    lc = (2 * 200.0 * 0.01) ** 0.5
    shift = expected * (2 / 3) * lc / 200.0
    assert -fwd.means["fy_N"] - fwd.means["ft_N"] == pytest.approx(shift, rel=0.1)
    assert fwd.means["ft_N"] - (-back.means["fy_N"]) == pytest.approx(shift, rel=0.1)
