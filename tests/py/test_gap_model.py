"""The gap workflow's simulator (grindtools.gap.model) against references it does not
compute: the nominal forces of the shared datasets' independent implementation of the
paper (their labels), eq. 13 on a rigid machine, and the frame a dynamometer measures."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from conftest import eq13_fn

def _shared() -> Path:
    import os
    root = Path(__file__).resolve().parents[2]
    for c in ([Path(os.environ["GAPDATA_DIR"])] if os.environ.get("GAPDATA_DIR") else []) + [
            root.parent / "shared" / "gapdata", Path("/work/shared/gapdata")]:
        if (c / "labels.json").is_file():
            return c
    return root.parent / "shared" / "gapdata"


SHARED = _shared()


def _meta(name: str) -> dict:
    return json.loads((SHARED / name / "meta.json").read_text())


@pytest.mark.skipif(not SHARED.is_dir(), reason=f"{SHARED} (the shared datasets) is not here")
@pytest.mark.parametrize("name", ["ds01", "ds04", "ds07"])
def test_nominal_model_matches_the_independent_implementation(name):
    """Single-pass datasets: the steady mean of our nominal simulation of the dataset's
    metadata against the nominal means the datasets' own generator states (another
    implementation of the paper, machine of 30 N/um, contact 200 N/um): within 0.5 %."""
    from grindtools.gap import model
    lab = json.loads((SHARED / "labels.json").read_text())["datasets"][name]
    sp = model.simulate(_meta(name), dy_mm=0.01)[0]
    k0, k1 = sp.extra["window"]
    assert sp.fn_N[k0:k1].mean() == pytest.approx(lab["nominal_mean_fn_N"], rel=5e-3)
    assert sp.ft_N[k0:k1].mean() == pytest.approx(lab["nominal_mean_ft_N"], rel=5e-3)
    assert sp.extra["actual_infeed_m"] * 1e6 == pytest.approx(lab["nominal_a_act_um"], rel=5e-3)


def test_rigid_strip_gives_eq13_and_the_dynamometer_frame():
    """A rigid machine and contact: the process-frame steady force is eq. 13 (0.3 %); the
    dataset frame is the machine frame (eq. 7's rotation of each element's forces by its
    angle b on the arc, 0 < b < phi): Fz = sum(fn cos b - ft sin b) lies between
    Fn (cos phi - sin phi / mu) and Fn, and the tangential sum(ft cos b + fn sin b) above
    Ft by less than Fn sin phi."""
    from grindtools.gap import chain, make, model
    meta = make.build_meta("rigid", 0.005, 10.0, 1490.0, 1, None, chain.MeasureSpec())
    meta["nominal_model"]["machine_modes"] = {}
    meta["nominal_model"]["contact_stiffness_N_per_um"] = math.inf
    sp = model.simulate(meta, dy_mm=0.01)[0]
    k0, k1 = sp.extra["window"]
    op = meta["operating_point"]
    fn_p = sp.fn_process_N[k0:k1].mean()
    assert fn_p == pytest.approx(eq13_fn(op["infeed_mm"], op["table_speed_m_per_min"],
                                         op["wheel_rpm"]), rel=3e-3)
    phi = math.acos(1 - op["infeed_mm"] / 200.0)          # the arc's end angle, rad
    ratio_n = sp.fn_N[k0:k1].mean() / fn_p
    mu = meta["nominal_model"]["mu_Fn_over_Ft"]
    assert math.cos(phi) - math.sin(phi) / mu < ratio_n < 1.0
    ft_p = sp.ft_process_N[k0:k1].mean()
    # the tangential: Ft cos b + Fn sin b over the arc: larger than Ft, by less than Fn sin phi
    assert 0 < sp.ft_N[k0:k1].mean() - ft_p < fn_p * math.sin(phi)
