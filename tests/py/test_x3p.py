"""surface.x3p (ISO 25178-72) in every ./grind sim run folder, and the ISO 25178-2 height
parameters of the ground region in summary.json: the file read back (by surfalize, as a
metrology user opens it, and its main.xml and data by hand) against surface.gsf and the
z-buffer; the parameters against an independent numpy computation over the same region
(lstsq plane on the float64 z-buffer) and against surfalize's own level() and
height_parameters() of that region of the file."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

from conftest import grind_cli, run_sim, sub_env

surfalize = pytest.importorskip("surfalize")

# A 40 mm wide, 30 mm long workpiece with a 2 um waviness along Y, a 20 mm wheel 10 mm in
# from the edge: columns 10..29 ground (10 um deep), the rest untouched and wavy.
ONE_STROKE = {"workpiece.length_mm": 30.0, "workpiece.width_mm": 40.0, "wheel.width_mm": 20.0,
              "programme.x_start_mm": 10.0, "workpiece.initial_waviness_um": 2.0,
              "workpiece.initial_waviness_wavelength_mm": 10.0}
# Three strokes 20 mm wide on a 60 mm workpiece at x = 0, 30 and 40 mm (the last flush with
# the far edge): columns 0..19 and 30..59 ground, 20..29 not reached.
THREE_STROKES = {"workpiece.length_mm": 30.0, "workpiece.width_mm": 60.0, "wheel.width_mm": 20.0,
                 "programme.cross_feed_mm": 30.0, "workpiece.initial_waviness_um": 2.0,
                 "workpiece.initial_waviness_wavelength_mm": 10.0}
GROUND_COLUMNS = {"one": list(range(10, 30)), "three": list(range(0, 20)) + list(range(30, 60))}
CASES = {"one": ONE_STROKE, "three": THREE_STROKES}


def _load(path):
    import warnings
    with warnings.catch_warnings():      # its note on non-square cells (dy << dx)
        warnings.filterwarnings("ignore", message="The surface has different pixel size")
        return surfalize.Surface.load(path)


def _sim_folder(tmp_path, over: dict) -> "Path":
    out = tmp_path / "run"
    args = [a for k, v in over.items() for a in ("--set", f"{k}={v}")]
    r = grind_cli("sim", "--out", str(out), "--quiet", *args)
    assert r.returncode == 0, r.stderr
    return out


def _read_gsf_by_hand(path) -> tuple[dict, np.ndarray]:
    raw = path.read_bytes()
    end = raw.index(b"\0")
    meta = dict(line.split(" = ", 1) for line in raw[:end].decode().splitlines()[1:])
    start = end + (4 - end % 4)
    nx_img, ny_img = int(meta["XRes"]), int(meta["YRes"])
    z = np.frombuffer(raw, "<f4", nx_img * ny_img, start).reshape(ny_img, nx_img)
    return meta, z


def test_x3p_holds_the_surface_heights_and_spacing(tmp_path):
    out = _sim_folder(tmp_path, ONE_STROKE)
    zbuf = run_sim(ONE_STROKE).heights_m               # [X, Y], metres, float64
    nx, ny = 40, 3000                                   # 40 mm / 1 mm, 30 mm / 0.01 mm
    assert zbuf.shape == (nx, ny)

    # The file itself, read by hand: a zip with main.xml, the data and the checksum.
    with zipfile.ZipFile(out / "surface.x3p") as z:
        names = set(z.namelist())
        assert {"main.xml", "md5checksum.hex", "bindata/data.bin"} <= names
        xml = z.read("main.xml")
        root = ET.fromstring(xml)
        data = np.frombuffer(z.read("bindata/data.bin"), "<f4")
        import hashlib
        assert z.read("md5checksum.hex").split()[0].decode().lower() == hashlib.md5(xml).hexdigest()
    r1 = root.find("Record1")
    assert r1.find("FeatureType").text == "SUR"
    ax = r1.find("Axes")
    assert float(ax.find("CX/Increment").text) == pytest.approx(1e-5, rel=1e-12)   # dy, m
    assert float(ax.find("CY/Increment").text) == pytest.approx(1e-3, rel=1e-12)   # dx, m
    assert ax.find("CZ/DataType").text == "F"
    md = root.find("Record3/MatrixDimension")
    assert (int(md.find("SizeX").text), int(md.find("SizeY").text)) == (ny, nx)
    # x fastest: rows of the file are the X columns of the z-buffer, in metres
    np.testing.assert_allclose(data.reshape(nx, ny), zbuf, rtol=1.5e-7, atol=1e-18)

    # As a metrology user opens it: surfalize, um.
    s = _load(out / "surface.x3p")
    assert s.data.shape == (nx, ny)
    assert s.step_x == pytest.approx(10.0, rel=1e-12)     # um along the feed Y
    assert s.step_y == pytest.approx(1000.0, rel=1e-12)   # um along the traverse X
    np.testing.assert_allclose(s.data * 1e-6, zbuf, rtol=1.5e-7, atol=1e-18)
    # the same values as surface.gsf (float32 both; at most one float32 step apart)
    meta, g = _read_gsf_by_hand(out / "surface.gsf")
    assert (int(meta["XRes"]), int(meta["YRes"])) == (ny, nx)
    np.testing.assert_allclose(s.data * 1e-6, g, rtol=1.2e-7, atol=0)
    # orientation, from the physics: the untouched margin is the initial waviness along Y
    y = (np.arange(ny) + 0.5) * 1e-5
    np.testing.assert_allclose(s.data[0] * 1e-6, 2e-6 * np.sin(2 * math.pi * y / 1e-2),
                               atol=1e-11)
    assert np.all(s.data[10:30] < -7.0)                 # the ground columns, ~10 um deep


def _independent_parameters(z_m: np.ndarray, cols: list[int], dx: float, dy: float) -> dict:
    """ISO 25178-2 Sa, Sq, Sz (um) of z over the given columns and every row, on the
    residual of the least-squares plane a + b x + c y (physical coordinates, cell centres)
    fitted over those cells by numpy's lstsq."""
    x = (np.array(cols) + 0.5) * dx
    y = (np.arange(z_m.shape[1]) + 0.5) * dy
    X, Y = np.meshgrid(x, y, indexing="ij")
    zz = z_m[cols] * 1e6
    A = np.column_stack([np.ones(zz.size), X.ravel(), Y.ravel()])
    coef, *_ = np.linalg.lstsq(A, zz.ravel(), rcond=None)
    r = zz.ravel() - A @ coef
    r = r - r.mean()
    return {"Sa": float(np.mean(np.abs(r))), "Sq": float(np.sqrt(np.mean(r ** 2))),
            "Sz": float(r.max() - r.min())}


@pytest.mark.parametrize("case", sorted(CASES))
def test_areal_parameters_are_those_of_the_ground_region(tmp_path, case):
    over = CASES[case]
    out = _sim_folder(tmp_path, over)
    summ = json.loads((out / "summary.json").read_text())
    zbuf = run_sim(over).heights_m
    cols = GROUND_COLUMNS[case]
    want = _independent_parameters(zbuf, cols, 1e-3, 1e-5)
    got = {k: summ[f"surface_{k.lower()}_um"] for k in ("Sa", "Sq", "Sz")}
    for k in want:
        assert got[k] == pytest.approx(want[k], rel=1e-9), (k, got, want)
        assert summ["surface_areal"][f"{k}_um"] == got[k]
    a = summ["surface_areal"]
    assert a["region_x_mm"] == [cols[0], cols[-1] + 1.0]
    assert a["region_y_mm"] == [0.0, 30.0]
    assert a["region_cells"] == len(cols) * 3000
    # the region matters: over the whole surface the untouched wavy margins dominate
    whole = _independent_parameters(zbuf, list(range(zbuf.shape[0])), 1e-3, 1e-5)
    assert whole["Sa"] > 10 * want["Sa"]
    # What a metrology user gets from surface.x3p in surfalize: the region (the columns
    # between strokes masked), levelled by its level(), its height parameters.  The file
    # holds float32 heights (about 1e-6 um apart from the z-buffer's), hence rel 1e-4.
    s = _load(out / "surface.x3p")
    lo, hi = cols[0], cols[-1] + 1
    mask = np.ones((hi - lo, s.data.shape[1]), dtype=bool)
    mask[np.array(cols) - lo] = False
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        region = surfalize.Surface(s.data[lo:hi], s.step_x, s.step_y,
                                   mask=mask if mask.any() else None)
        lev = region.level().height_parameters()
    names = {"Sa": "Sa_um", "Sq": "Sq_um", "Sz": "Sz_um", "Sp": "Sp_um", "Sv": "Sv_um",
             "Ssk": "Ssk", "Sku": "Sku"}
    for k, name in names.items():
        assert a[name] == pytest.approx(lev[k], rel=1e-4, abs=1e-6), (k, a, lev)


def test_areal_parameters_do_not_depend_on_blas_threads():
    # A Dask worker runs with one BLAS thread, ./grind sim with as many as there are cores:
    # a sweep's point and ./grind sim of it must give the same figures to the last digit.
    import subprocess
    import sys
    from conftest import ROOT
    code = """if True:
        import json, types
        import numpy as np
        from grindtools import outputs
        rng = np.random.default_rng(7)
        y = np.arange(26000) * 1e-5
        h = -9.3e-6 + 1e-8 * rng.standard_normal((80, 26000)) + 2e-9 * np.sin(y / 3e-3)
        st = lambda x: types.SimpleNamespace(stroke=types.SimpleNamespace(x_mm=x))
        res = types.SimpleNamespace(heights_m=h, passes=[st(0.0), st(23.0)],
                                    si={"dx_m": 1e-3, "dy_m": 1e-5, "wheel_width_m": 0.057})
        print(json.dumps(outputs.areal_parameters(res)["surface_areal"]))"""
    out = []
    for threads in ("1", "2"):
        env = sub_env(OPENBLAS_NUM_THREADS=threads, OMP_NUM_THREADS=threads,
                      MKL_NUM_THREADS=threads)
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           env=env, timeout=120)
        assert r.returncode == 0, r.stderr
        out.append(r.stdout)
    assert out[0] == out[1]
    assert json.loads(out[0])["region_x_mm"] == [0.0, 80.0]
