"""The run's pictures (tools/grindtools/plots.py), drawn by gnuplot: their colours against
matplotlib's colour maps and light source (the reference they replaced, still installed),
and the pictures read back pixel by pixel where the expected colour and place follow from
the data, the figure's layout and the colour map alone."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, sub_env
from grindtools import colormaps, plots

PIL = pytest.importorskip("PIL.Image")   # matplotlib's own dependency
SHORT = ["--set", "workpiece.length_mm=8", "--set", "workpiece.width_mm=57", "--quiet"]


def _rgb(hexes: list[str]) -> np.ndarray:
    return np.array([[int(h[i:i + 2], 16) for i in (0, 2, 4)] for h in hexes]) / 255.0


def test_the_colour_maps_are_matplotlibs():
    import matplotlib
    viridis = matplotlib.colormaps["viridis"](np.linspace(0, 1, 256))[:, :3]
    assert len(colormaps.VIRIDIS) == 256
    assert np.abs(_rgb(colormaps.VIRIDIS) - viridis).max() <= 0.5 / 255 + 1e-12
    copper = matplotlib.colormaps["copper"]
    x = np.concatenate([np.random.default_rng(1).random(20000), np.arange(257) / 256,
                        [0.0, 1.0, -0.5, 1.5, 0.809524]])
    assert np.abs(colormaps.lookup(colormaps.copper_lut(), x) - copper(x)[:, :3]).max() < 1e-12


@pytest.mark.parametrize("case", ["waves", "flat", "one level"])
def test_the_relief_is_shaded_as_matplotlibs_light_source(case):
    from matplotlib import colormaps as mcm
    from matplotlib.colors import LightSource
    rng = np.random.default_rng(7)
    y, x = np.mgrid[0:120, 0:300]
    if case == "waves":   # waviness, a step and noise, clipped at both ends by lo and hi
        e = 0.3 * np.sin(x / 9.0) + 0.2 * np.cos(y / 13.0) + 0.5 * (x > 150) \
            + 0.01 * rng.standard_normal(x.shape)
        lo, hi = np.percentile(e, [2, 98])
    elif case == "flat":  # no slope anywhere: the intensity is not normalised
        e = np.full(x.shape, 0.25)
        lo, hi = 0.0, 1.0
    else:                 # lo = hi: every height the colour map's first colour
        e = 0.1 * np.sin(x / 5.0)
        lo = hi = 0.0
    args = dict(vert_exag=37.0, dx=0.17, dy=1.0)
    want = LightSource(azdeg=315, altdeg=35).shade(
        np.clip(e, lo, hi), cmap=mcm["copper"], vmin=lo, vmax=hi, blend_mode="soft",
        **args)[..., :3]
    got = plots.shade(e, lo, hi, **args)
    assert got.shape == want.shape
    assert np.abs(got - want).max() < 1e-12


# the layout: axes rectangles in figure fractions (left, bottom, width, height), as
# plots.script sets them, and the figure sizes in pixels
SURFACE_AXES, SURFACE_PX = (0.075, 0.12, 0.80, 0.80), (1100, 462)
FORCES_TOP, FORCES_PX = (0.075, 0.52, 0.905, 0.42), (1100, 660)


def _pixel(img: np.ndarray, axes, size, fx: float, fy: float) -> np.ndarray:
    """The colour (0..1) at fraction (fx across, fy up) of the axes' rectangle."""
    left, bottom, w, h = axes
    col = round((left + fx * w) * size[0])
    row = round((1 - (bottom + fy * h)) * size[1])
    return img[row, col, :3]


def _draw(tmp_path: Path, name: str, prep: dict) -> np.ndarray:
    path = tmp_path / name
    plots.draw(path, prep)
    with PIL.open(path) as im:
        assert im.size == (SURFACE_PX if prep["kind"] in ("surface", "render") else
                           FORCES_PX if prep["kind"] == "forces" else im.size)
        return np.asarray(im.convert("RGB")) / 255.0


@pytest.mark.parametrize("nx, ny", [(40, 3000), (1000, 500)])   # Y reduced; X reduced
def test_a_surface_picture_puts_each_height_at_its_place_in_its_colour(tmp_path, nx, ny):
    # X up, Y across: the block's lower left quarter (low X, low Y) ground 10 um deep, a
    # band 5 um deep in the upper right, the rest untouched; the colour bar spans the
    # deepest to the highest, so 0 is viridis' last colour, -10 its first, -5 its middle
    dx, dy = 1e-3, 1e-5
    h = np.zeros((nx, ny))
    h[: nx // 2, : ny // 2] = -10e-6
    h[3 * nx // 4:, 3 * ny // 4:] = -5e-6
    img = _draw(tmp_path, "surface.png", plots.prepare_surface(h, dx, dy, "test"))
    vir = _rgb(colormaps.VIRIDIS)
    mid = (vir[127] + vir[128]) / 2
    for (fx, fy), want in {(0.25, 0.25): vir[0], (0.75, 0.25): vir[-1], (0.25, 0.75): vir[-1],
                           (0.875, 0.875): mid, (0.6, 0.6): vir[-1]}.items():
        got = _pixel(img, SURFACE_AXES, SURFACE_PX, fx, fy)
        assert np.abs(got - want).max() <= 3 / 255, (fx, fy, got * 255, want * 255)


def test_a_force_picture_draws_each_series_at_its_value_in_its_colour(tmp_path):
    # constant Fn 100 N and Ft 50 N (raw and low-pass alike, but for values that are not
    # finite): the axes span matplotlib's autoscaled view, 5 % of the finite data's span
    # beyond each end, so 100 N sits at (100 - 47.5) / 55 of the top axes' height and
    # 50 N at 2.5 / 55
    from grindtools.sim import COLUMNS
    n = 5000
    rec = np.zeros((n, len(COLUMNS)))
    rec[:, COLUMNS.index("t_s")] = np.linspace(0, 2.0, n)
    for name, v in (("fn_raw_N", 100), ("fn_lowpass_N", 100), ("ft_raw_N", 50),
                    ("ft_lowpass_N", 50), ("mrr_m3_per_s", 1e-9)):
        rec[:, COLUMNS.index(name)] = v
    rec[100:400, COLUMNS.index("fn_raw_N")] = np.nan   # a gap in a line, not in its scale
    rec[500, COLUMNS.index("ft_raw_N")] = np.inf
    img = _draw(tmp_path, "forces.png", plots.prepare_forces(rec, "test", 40.0))
    left, bottom, w, h = FORCES_TOP
    col = round((left + 0.5 * w) * FORCES_PX[0])
    for value, colour in ((100, plots.C0), (50, plots.C1)):
        want = _rgb([colour[1:]])[0]
        row = round((1 - (bottom + (value - 47.5) / 55 * h)) * FORCES_PX[1])
        near = img[row - 2:row + 3, col]
        assert np.abs(near - want).max(axis=1).min() <= 8 / 255, (value, near * 255)
        for off in (-12, 12):   # and nowhere else in that column nearby
            assert np.abs(img[row + off, col] - want).max() > 0.2, (value, off)


def test_a_picture_gnuplot_cannot_write_is_an_error_naming_it(tmp_path):
    prep = plots.prepare_surface(np.zeros((4, 50)), 1e-3, 1e-5, "test")
    with plots.Painter() as p:
        p.submit(tmp_path / "ok.png", prep)
        p.submit(tmp_path / "missing" / "x.png", prep)
        with pytest.raises(OSError) as e:
            p.finish()
    assert "missing/x.png" in str(e.value) and "cannot open file" in str(e.value), e.value
    assert (tmp_path / "ok.png").stat().st_size > 0


def test_close_stops_the_pictures_still_drawing_and_leaves_no_data_behind(tmp_path):
    # an interrupt: close() kills the gnuplots still running and returns once they are
    # gone (the caller removes their output folder next), with the data folder removed
    prep = plots.prepare_surface(np.zeros((400, 20000)), 1e-3, 1e-5, "big")
    p = plots.Painter()
    for i in range(3):
        p.submit(tmp_path / f"x{i}.png", prep)
    procs, data = [q for _, q, _ in p._procs], p._tmp
    assert data.is_dir() and any(q.poll() is None for q in procs)
    p.close()
    assert all(q.returncode is not None for q in procs)
    assert not data.exists()


def test_sim_without_gnuplot_says_how_to_get_it_before_it_runs(tmp_path):
    # gnuplot off PATH: one line naming the package and --no-pictures, exit 2, before the
    # simulation (nothing written); --no-pictures runs
    env = sub_env(PATH=str(tmp_path))   # no gnuplot here
    out = tmp_path / "r"
    r = subprocess.run([sys.executable, "-m", "grindtools", "sim", "--out", str(out),
                        *SHORT],
                       capture_output=True, text=True, env=env, cwd=ROOT)
    assert r.returncode == 2, r.stderr
    assert "gnuplot" in r.stderr and "gnuplot-nox" in r.stderr and "--no-pictures" in r.stderr
    assert "Traceback" not in r.stderr and not out.exists()
    r = subprocess.run([sys.executable, "-m", "grindtools", "sim", "--out", str(out),
                        *SHORT,
                        "--no-pictures"], capture_output=True, text=True, env=env, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert not {q.name for q in out.iterdir() if q.suffix == ".png"}
    assert os.path.exists(out / "surface.x3p")


def test_an_untouched_surface_is_drawn_too(tmp_path):
    # one height everywhere (no pass reached the block): a colour bar about that height,
    # every cell the same colour
    for z in (0.0, -3e-6):
        img = _draw(tmp_path, "flat.png", plots.prepare_surface(np.full((10, 300), z), 1e-3,
                                                                  1e-5, "flat"))
        a = _pixel(img, SURFACE_AXES, SURFACE_PX, 0.2, 0.2)
        b = _pixel(img, SURFACE_AXES, SURFACE_PX, 0.8, 0.8)
        assert np.abs(a - b).max() <= 2 / 255


# A gnuplot run from a small process (this one forks and execs it and reports its
# children's peak: ru_maxrss is carried across fork and exec, so it must not be pytest)
PEAK = """
import resource, subprocess, sys
subprocess.run(["gnuplot", sys.argv[1]], check=True)
print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024)
"""


def test_a_gnuplot_stays_within_its_part_of_the_memory_estimate(tmp_path):
    # the largest surface picture (the z-buffer reduced to PICTURE_ROWS x PICTURE_COLS),
    # the relief the heavier of the two: its gnuplot's peak within 1.2 x of its part of
    # memory.py's estimate (a gnuplot and the grid's points), and the part within 2 x
    from grindtools import memory
    nx, ny = 2 * plots.PICTURE_ROWS, 2 * plots.PICTURE_COLS
    rng = np.random.default_rng(3)
    h = -1e-5 * rng.random((nx, ny))
    for kind, prep in (("surface", plots.prepare_surface(h, 1e-4, 1e-5, "big")),
                       ("render", plots.prepare_render(h, 1e-4, 1e-5, "big"))):
        folder = tmp_path / kind
        folder.mkdir()
        (folder / "p.gp").write_text(plots.script(folder / "p.png", prep, folder))
        r = subprocess.run([sys.executable, "-c", PEAK, str(folder / "p.gp")],
                           capture_output=True, text=True, env=sub_env())
        assert r.returncode == 0, r.stderr
        peak = int(r.stdout.strip())
        part = memory.GNUPLOT_BYTES + plots.PICTURE_ROWS * plots.PICTURE_COLS * \
            memory.GNUPLOT_POINT_BYTES
        assert peak <= 1.2 * part and part <= 2 * peak, (kind, peak, part)
    assert memory.picture_bytes(nx, ny) == \
        4 * memory.GNUPLOT_BYTES + 2 * (part - memory.GNUPLOT_BYTES)
