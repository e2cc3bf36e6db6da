"""Pictures of a run: the ground surface and the force time series, drawn by gnuplot.

Each picture is made in two parts: prepare_* reduces the run's data (numpy, in the caller's
process) to what the picture can show -- the surface to at most PICTURE_ROWS x
PICTURE_COLS cells, the force series to a min/max envelope per pixel column -- and
script() writes that as a gnuplot script with its data, which gnuplot (pngcairo) draws.
The files (surface.gsf, surface.x3p, forces.csv) keep the full resolution.  Painter
starts one gnuplot a picture and lets the caller go on while they draw; draw() waits.

Why gnuplot and not matplotlib (which the analysis tools' pictures use): a ./grind sim is
what a user waits for after every change, and matplotlib's import alone (0.3-0.4 s of
CPU) cost more than the simulation of the reference pass; gnuplot starts in 10 ms and
draws each of these pictures in 0.05-0.15 s (bench/README.md, bench_sim.py).
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np

PICTURE_COLS = 1600   # Y samples a surface picture keeps: more than the axes' pixels
PICTURE_ROWS = 400    # X samples it keeps: more than the axes' 370 pixels
ENVELOPE_COLS = 2000  # time bins of the force picture (min and max each): ~2 per pixel
DPI = 110


def _factor(n: int, most: int) -> int:
    return max(1, -(-n // most))


def reduced(a: np.ndarray, cols: int = PICTURE_COLS, rows: int = PICTURE_ROWS) -> np.ndarray:
    """a (X by Y) reduced to at most rows x cols by means of blocks of consecutive cells
    (the picture is about 1,100 x 370 pixels; the files keep the full resolution); the
    last nx mod kx rows and ny mod ky columns (under one block) are left out."""
    kx, ky = _factor(a.shape[0], rows), _factor(a.shape[1], cols)
    if kx == 1 and ky == 1:
        return a
    m, n = a.shape[0] // kx, a.shape[1] // ky
    return a[:m * kx, :n * ky].reshape(m, kx, n, ky).mean(axis=(1, 3))


def _shown(n: int, most: int) -> int:
    """How many of n rows or columns reduced() keeps, at most most."""
    k = _factor(n, most)
    return (n // k) * k


def envelope(t: np.ndarray, v: np.ndarray, bins: int = ENVELOPE_COLS) -> tuple[np.ndarray, np.ndarray]:
    """The series (t, v) as a line through each bin's minimum and maximum, in time order
    within the bin: drawn as a line it covers the pixels the full series would (a bin is
    at most half a pixel wide), with 2 points a bin instead of all of them."""
    n = len(v)
    if n <= 2 * bins:
        return t, v
    k = -(-n // bins)
    m = n // k
    vv, tt = v[:m * k].reshape(m, k), t[:m * k].reshape(m, k)
    lo, hi = vv.argmin(axis=1), vv.argmax(axis=1)
    first, last = np.minimum(lo, hi), np.maximum(lo, hi)
    rows = np.arange(m)
    idx = np.stack([first, last], axis=1)
    tt2 = tt[rows[:, None], idx].ravel()
    vv2 = vv[rows[:, None], idx].ravel()
    if m * k < n:  # the tail, as it is
        tt2, vv2 = np.concatenate([tt2, t[m * k:]]), np.concatenate([vv2, v[m * k:]])
    return tt2, vv2


# ---- prepare: numpy, small results ------------------------------------------------------

def prepare_surface(heights_m: np.ndarray, dx_m: float, dy_m: float, title: str,
                    zr_m: np.ndarray | None = None) -> dict:
    """Height map in um relative to the original top face: Y (feed) across, X (traverse) up.
    zr_m: reduced(heights_m), when the caller has it (prepare_render uses it too)."""
    nx, ny = heights_m.shape
    zr_m = reduced(heights_m) if zr_m is None else zr_m
    return {"kind": "surface", "z_um": zr_m * 1e6,
            "lo": float(heights_m.min() * 1e6), "hi": float(heights_m.max() * 1e6),
            "extent": (0, _shown(ny, PICTURE_COLS) * dy_m * 1e3,
                       0, _shown(nx, PICTURE_ROWS) * dx_m * 1e3), "title": title}


def prepare_render(heights_m: np.ndarray, dx_m: float, dy_m: float, title: str,
                   zr_m: np.ndarray | None = None) -> dict:
    """A shaded relief of the surface's deviation from its mean plane, as the eye sees
    waviness under raking light on the real part (the paper's Fig. 6).  zr_m:
    reduced(heights_m), when the caller has it."""
    nx, ny = heights_m.shape
    width_m = nx * dx_m
    if nx < 2:   # a strip one column wide (./grind gap's): shade it as two equal columns
        heights_m = np.repeat(heights_m, 2, axis=0)
        dx_m = width_m / 2
        nx = 2
        zr_m = None
    # remove the best plane so that the relief shows waviness, not the infeed: the least
    # squares plane over the full regular grid in closed form (x and y are uncorrelated
    # there, so each slope is its own covariance ratio), then the picture's reduced grid;
    # in metres over the full grid (one pass each), um from there
    x = (np.arange(nx) - (nx - 1) / 2) * dx_m
    y = (np.arange(ny) - (ny - 1) / 2) * dy_m
    zm = float(heights_m.mean()) * 1e6
    bx = float(heights_m.mean(axis=1) @ x) * 1e6 / (x @ x) if nx > 1 else 0.0
    by = float(heights_m.mean(axis=0) @ y) * 1e6 / (y @ y) if ny > 1 else 0.0
    # the full grid's extremes of the deviation, one row of the plane at a time (in
    # metres: small temporaries that stay in the cache)
    plane_x = (zm + bx * x) * 1e-6
    by_y = by * 1e-6 * y
    dmin, dmax = np.inf, -np.inf
    for i in range(nx):
        r = heights_m[i] - by_y
        dmin, dmax = min(dmin, float(r.min()) - plane_x[i]), max(dmax, float(r.max()) - plane_x[i])
    dmin, dmax = dmin * 1e6, dmax * 1e6
    zr = (reduced(heights_m) if zr_m is None else zr_m) * 1e6
    yr = reduced(y[None, :])[0]
    xr = reduced(x[:, None])[:, 0]
    dev = zr - (zm + bx * xr[:, None] + by * yr[None, :])
    dyr = dy_m * _shown(ny, PICTURE_COLS) / zr.shape[1]
    dxr = dx_m * _shown(nx, PICTURE_ROWS) / zr.shape[0]
    lo, hi = np.percentile(dev, [2, 98])  # edges (entry, exit dig-in) must not set the scale
    return {"kind": "render", "dev": dev, "lo": float(lo), "hi": float(hi),
            "vert_exag": 2e3 * dyr / 1e-5, "dxp": dyr * 1e6, "dyp": dxr * 1e6,
            "extent": (0, _shown(ny, PICTURE_COLS) * dy_m * 1e3,
                       0, _shown(nx, PICTURE_ROWS) * dx_m * 1e3),
            "title": title + f"  (deviation from plane: {dmin:.2f} .. {dmax:.2f} um)"}


def prepare_forces(records: np.ndarray, title: str, lowpass_hz: float) -> dict:
    """Normal and tangential force (process frame): raw and the paper's low-pass view
    (§4.2); the MRR below.  Each series as its envelope (envelope())."""
    from .sim import COLUMNS
    col = COLUMNS.index
    t = records[:, col("t_s")]
    lines = {}
    for name in ("fn_raw_N", "ft_raw_N", "fn_lowpass_N", "ft_lowpass_N"):
        lines[name] = envelope(t, records[:, col(name)])
    lines["mrr"] = envelope(t, records[:, col("mrr_m3_per_s")] * 1e9)
    return {"kind": "forces", "lines": lines, "title": title, "lowpass_hz": lowpass_hz}


def prepare_waviness(w, x_mm: float, title: str) -> dict:
    return {"kind": "waviness", "position": w.position, "profile": w.profile,
            "title": f"{title} at X = {x_mm:.1f} mm: Wt = {w.wt:.3f} um, Wa = {w.wa:.3f} um"}


# ---- draw: gnuplot -------------------------------------------------------------------------
#
# Each picture is a gnuplot script and its data (raw binary arrays) in a folder of its own;
# gnuplot (pngcairo) draws it in about 0.05-0.15 s of CPU, where matplotlib took 0.3 s to
# import and 0.1-0.2 s a picture (bench/README.md, bench_sim.py).  The layout is that of the
# matplotlib pictures these replaced: the same figure sizes at DPI, the same axes
# rectangles, labels, titles, colour maps (colormaps.py) and ranges (matplotlib's 5 %
# margins on the line plots, the data's extent on the images).

FONT = "DejaVu Sans"
FONT_PT = 10          # gnuplot's points on a pngcairo canvas: about matplotlib's 10 at DPI
GRAY_RAW_FN, GRAY_RAW_FT = "#b3b3b3", "#d1d1d1"            # matplotlib's "0.7", "0.82"
C0, C1, C2, C3 = "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728"  # its first four cycle colours
LW = 1.5              # gnuplot line width per matplotlib point at DPI


def _q(text: str) -> str:
    """text as a gnuplot string: single quotes take everything literally but themselves."""
    return "'" + str(text).replace("'", "''") + "'"


def _g(v) -> str:
    return repr(float(v))


def _head(path: Path, size: tuple[float, float]) -> list[str]:
    w, h = round(size[0] * DPI), round(size[1] * DPI)
    return [f"set terminal pngcairo size {w},{h} noenhanced font {_q(f'{FONT},{FONT_PT}')}",
            f"set output {_q(path)}",
            "set border 15 lw 0.8", "set tics out nomirror scale 0.7", "set format '%g'",
            "set xlabel offset 0,0.3", "set ylabel offset 0.5,0"]


def _axes(left: float, bottom: float, width: float, height: float) -> list[str]:
    """The axes' rectangle in figure fractions, as matplotlib's add_axes takes it."""
    return [f"set lmargin at screen {left}", f"set rmargin at screen {left + width}",
            f"set bmargin at screen {bottom}", f"set tmargin at screen {bottom + height}"]


def _title(text: str) -> str:
    return f"set title {_q(text)} font ',{FONT_PT * 1.2:g}' offset 0,-0.5"


def _range(axis: str, *series: np.ndarray, margin: float = 0.05) -> str:
    """matplotlib's autoscaled view of the series' finite values: 5 % of their span beyond
    each end (a value that is not finite is a gap in the line, as there)."""
    finite = [v[np.isfinite(v)] for v in map(np.asarray, series)]
    finite = [v for v in finite if v.size]
    if not finite:
        return f"set {axis}range [-1:1]"
    lo, hi = min(float(v.min()) for v in finite), max(float(v.max()) for v in finite)
    d = (hi - lo) or abs(lo) or 1.0
    return f"set {axis}range [{_g(lo - margin * d)}:{_g(hi + margin * d)}]"


def _line(folder: Path, name: str, x: np.ndarray, y: np.ndarray) -> str:
    f = folder / f"{name}.bin"
    np.column_stack([x, y]).astype("<f8").tofile(f)
    return f"{_q(f)} binary format='%float64%float64' using 1:2"


def _lines(colour: str, points: float, title: str | None = None) -> str:
    """A line of matplotlib's width points in colour, with title in the key (or none)."""
    return (f" with lines lc rgb '{colour}' lw {points * LW:g} "
            + (f"title {_q(title)}" if title else "notitle"))


def _image(folder: Path, name: str, a: np.ndarray, extent, fmt: str) -> str:
    """a (rows up the picture, columns across) as a gnuplot binary array spanning extent
    (x0, x1, y0, y1), each element a cell centred in its share of it."""
    f = folder / f"{name}.bin"
    np.ascontiguousarray(a).tofile(f)
    rows, cols = a.shape[:2]
    x0, x1, y0, y1 = extent
    dx, dy = (x1 - x0) / cols, (y1 - y0) / rows
    return (f"{_q(f)} binary array=({cols},{rows}) format={_q(fmt)} dx={_g(dx)} dy={_g(dy)} "
            f"origin=({_g(x0 + dx / 2)},{_g(y0 + dy / 2)})")


def _viridis() -> str:
    from .colormaps import VIRIDIS
    return "set palette defined (" + ", ".join(
        f"{i} '#{h}'" for i, h in enumerate(VIRIDIS)) + ")"


def shade(elevation: np.ndarray, lo: float, hi: float, vert_exag: float, dx: float,
          dy: float, azdeg: float = 315.0, altdeg: float = 35.0) -> np.ndarray:
    """The relief's colours (rows, cols, RGB in [0, 1]): elevation clipped to [lo, hi] and
    coloured by copper, lit from azimuth azdeg and altitude altdeg and blended in soft
    light -- what matplotlib's LightSource(azdeg, altdeg).shade(elevation, copper, vmin=lo,
    vmax=hi, vert_exag, dx, dy, blend_mode="soft") gives (tests/py/test_pictures.py holds
    them equal): dx and dy are the spacings of the columns and of the rows."""
    from .colormaps import copper_lut, lookup
    e = np.clip(elevation, lo, hi)
    rgb = lookup(copper_lut(), (e - lo) / (hi - lo) if hi > lo else np.zeros_like(e))
    # the surface's normals from its slopes (rows counted downwards, as in an image)
    e_dy, e_dx = np.gradient(vert_exag * e, -dy, dx)
    n = np.sqrt(e_dx * e_dx + e_dy * e_dy + 1.0)
    az, alt = np.radians(90.0 - azdeg), np.radians(altdeg)
    light = (np.cos(az) * np.cos(alt), np.sin(az) * np.cos(alt), np.sin(alt))
    intensity = (-e_dx * light[0] - e_dy * light[1] + light[2]) / n
    imin, imax = intensity.min(), intensity.max()
    if imax - imin > 1e-6:
        intensity = (intensity - imin) / (imax - imin)
    intensity = np.clip(intensity, 0.0, 1.0)[..., None]
    return 2 * intensity * rgb + (1 - 2 * intensity) * rgb ** 2     # soft light


def script(path: Path, p: dict, folder: Path) -> str:
    """The gnuplot script that draws the prepared picture p into path (PNG), its data
    written into folder."""
    kind = p["kind"]
    if kind == "surface":
        x0, x1, y0, y1 = p["extent"]
        lo, hi = p["lo"], p["hi"]
        if not hi > lo:   # one height (nothing ground): matplotlib's nonsingular() range
            lo, hi = (lo - 1e-3 * abs(lo), hi + 1e-3 * abs(hi)) if lo else (-1e-3, 1e-3)
        s = _head(path, (10, 4.2)) + _axes(0.075, 0.12, 0.80, 0.80) + [
            _viridis(), f"set cbrange [{_g(lo)}:{_g(hi)}]",
            f"set xrange [{_g(x0)}:{_g(x1)}]", f"set yrange [{_g(y0)}:{_g(y1)}]",
            "set colorbox user origin screen 0.89,0.12 size screen 0.02,0.80",
            "set cbtics out nomirror scale 0.7",
            "set xlabel 'Y, table feed (mm)'", "set ylabel 'X, traverse (mm)'",
            "set cblabel 'height (um)'", _title(p["title"]),
            "plot " + _image(folder, "z", np.asarray(p["z_um"], dtype="<f4"), p["extent"],
                             "%float32") + " with image notitle"]
    elif kind == "render":
        x0, x1, y0, y1 = p["extent"]
        # shaded as the picture of matplotlib was: with X along the rows of the shaded
        # array (dev transposed), the columns' spacing dxp and the rows' dyp
        rgb = shade(p["dev"].T, p["lo"], p["hi"], p["vert_exag"], p["dxp"], p["dyp"])
        rgb8 = (np.transpose(rgb, (1, 0, 2)) * 255).astype(np.uint8)  # as imshow rounds
        s = _head(path, (10, 4.2)) + _axes(0.075, 0.12, 0.905, 0.80) + [
            f"set xrange [{_g(x0)}:{_g(x1)}]", f"set yrange [{_g(y0)}:{_g(y1)}]",
            "set xlabel 'Y, table feed (mm)'", "set ylabel 'X, traverse (mm)'",
            _title(p["title"]),
            "plot " + _image(folder, "rgb", rgb8, p["extent"], "%uchar%uchar%uchar")
            + " using 1:2:3 with rgbimage notitle"]
    elif kind == "forces":
        L, hz = p["lines"], p["lowpass_hz"]
        names = ("fn_raw_N", "ft_raw_N", "fn_lowpass_N", "ft_lowpass_N")
        s = _head(path, (10, 6)) + ["set multiplot"] + _axes(0.075, 0.52, 0.905, 0.42) + [
            _range("x", *(L[n][0] for n in L)), _range("y", *(L[n][1] for n in names)),
            "set format x ''", "set ylabel 'force (N)'", _title(p["title"]),
            f"set key top right reverse Left vertical maxrows 2 font ',{FONT_PT * 0.8:g}' "
            "samplen 2 width -4 box lc rgb '#d9d9d9' opaque",
            "plot " + ", ".join([
                _line(folder, "fn_raw", *L["fn_raw_N"]) + _lines(GRAY_RAW_FN, 0.5, "Fn raw"),
                _line(folder, "ft_raw", *L["ft_raw_N"]) + _lines(GRAY_RAW_FT, 0.5, "Ft raw"),
                _line(folder, "fn_lp", *L["fn_lowpass_N"])
                + _lines(C0, 1.1, f"Fn {hz:g} Hz low-pass"),
                _line(folder, "ft_lp", *L["ft_lowpass_N"])
                + _lines(C1, 1.1, f"Ft {hz:g} Hz low-pass")])]
        s += _axes(0.075, 0.08, 0.905, 0.38) + [
            "unset title", "unset key", "set format x '%g'",
            _range("y", L["mrr"][1]),
            "set ylabel 'MRR (mm^3/s)'", "set xlabel 'time (s)'",
            "plot " + _line(folder, "mrr", *L["mrr"]) + _lines(C2, 1.0),
            "unset multiplot"]
    elif kind == "waviness":
        x, y = np.asarray(p["position"]), np.asarray(p["profile"])
        s = _head(path, (10, 3.2)) + _axes(0.075, 0.16, 0.905, 0.74) + [
            _range("x", x), _range("y", y),
            "set xlabel 'Y, table feed (mm)'", "set ylabel 'waviness (um)'", _title(p["title"]),
            "set style line 100 lc rgb '#dadada' lw 1 dt 1", "set grid back ls 100",
            "plot " + _line(folder, "w", x, y) + _lines(C3, 0.9)]
    else:
        raise ValueError(f"unknown picture {kind!r}")
    return "\n".join(s) + "\n"


def gnuplot() -> str:
    """The gnuplot program, or a ConfigError-style RuntimeError saying how to get it."""
    import shutil
    exe = shutil.which("gnuplot")
    if exe is None:
        raise RuntimeError("gnuplot is not installed (no 'gnuplot' on PATH): the run's "
                           "pictures are drawn with it; tools/setup.sh installs it "
                           "(Debian package gnuplot-nox), or --no-pictures skips them")
    return exe


def draw(path: Path, p: dict) -> None:
    """Draws a prepared picture p into path (PNG), and returns when it is there."""
    with Painter() as painter:
        painter.submit(path, p)
        painter.finish()


class Painter:
    """Draws pictures with gnuplot, one process a picture: submit() writes the picture's
    script and data into a private temporary folder and starts gnuplot on it, and returns
    at once (the caller writes its files meanwhile, and the pictures are drawn side by
    side on the other CPUs); finish() waits for every one and raises OSError with the
    message of the first that failed (gnuplot's own, which names the file), close() kills
    those still running (an interrupt, an error before finish) and returns only when they
    are gone, so that the caller may remove the folder they were writing into.  Either
    removes the temporary folder."""

    def __init__(self):
        self._procs: list[tuple[Path, subprocess.Popen, Path]] = []
        self._tmp: Path | None = None
        self._exe: str | None = None
        self._made = 0

    def submit(self, path: Path, prepared: dict) -> None:
        import tempfile
        self._exe = self._exe or gnuplot()
        if self._tmp is None:
            self._tmp = Path(tempfile.mkdtemp(prefix="grind-pictures-"))
        folder = self._tmp / str(self._made)
        self._made += 1
        folder.mkdir()
        gp = folder / "picture.gp"
        gp.write_text(script(Path(path), prepared, folder))
        # not children.popen: its preexec_fn (PR_SET_PDEATHSIG) makes subprocess fork the
        # whole interpreter while the writers' threads run, where a plain Popen uses
        # vfork; a gnuplot whose parent is killed ends by itself with its one picture
        with open(folder / "stderr.txt", "wb") as err:
            proc = subprocess.Popen([self._exe, str(gp)], stdin=subprocess.DEVNULL,
                                    stdout=subprocess.DEVNULL, stderr=err, close_fds=True)
        self._procs.append((Path(path), proc, folder))

    def finish(self) -> None:
        """Waits for the pictures submitted so far."""
        errors = []
        try:
            for path, proc, folder in self._procs:
                if proc.wait() != 0:
                    errors.append(self._why(folder, path, proc.returncode))
            self._procs = []
        finally:
            self.close()
        if errors:
            raise OSError(errors[0])

    @staticmethod
    def _why(folder: Path, path: Path, code: int) -> str:
        try:
            said = (folder / "stderr.txt").read_text(errors="replace")
        except OSError:
            said = ""
        # gnuplot names the script's line, then says what is wrong: the last lines
        lines = [ln.strip() for ln in said.splitlines() if ln.strip() and ln.strip() != "^"]
        detail = "; ".join(lines[-2:]) if lines else f"gnuplot exited with {code}"
        return f"{path}: the picture was not drawn: {detail}"[:2000]

    def close(self) -> None:
        for _, proc, _ in self._procs:
            if proc.poll() is None:
                proc.kill()
            proc.wait()
        self._procs = []
        if self._tmp is not None:
            import shutil
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
