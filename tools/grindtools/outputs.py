"""Writing a run's results: forces.csv, summary.json, the surface (.gsf, .x3p) and pictures.

Everything is written into a staging folder beside the destination and moved into place
only when complete, so a failed run never leaves a half-written result over an earlier one.
Shop units appear here, at the edge, and in every column or key name.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import tempfile
from pathlib import Path
from typing import Callable

import numpy as np

from . import native
from .config import ConfigError

CSV_COLUMNS = [
    # (name in forces.csv, column of sim.COLUMNS, scale from SI, printf format)
    ("t_s", "t_s", 1.0, "%.9g"),
    ("pass", "pass", 1.0, "%d"),
    ("wheel_y_mm", "y_m", 1e3, "%.9g"),
    ("wheel_z_mm", "z_m", 1e3, "%.9g"),
    ("fn_N", "fn_N", 1.0, "%.9g"),
    ("ft_N", "ft_N", 1.0, "%.9g"),
    ("fx_N", "fx_N", 1.0, "%.9g"),
    ("fy_N", "fy_N", 1.0, "%.9g"),
    ("fz_N", "fz_N", 1.0, "%.9g"),
    ("torque_Nm", "torque_Nm", 1.0, "%.9g"),
    ("mrr_mm3_per_s", "mrr_m3_per_s", 1e9, "%.9g"),
    ("engaged_cells", "engaged_cells", 1.0, "%d"),
    ("contact_deflection_um", "contact_deflection_m", 1e6, "%.9g"),
    ("fn_raw_N", "fn_raw_N", 1.0, "%.9g"),
    ("ft_raw_N", "ft_raw_N", 1.0, "%.9g"),
    ("fn_lowpass_N", "fn_lowpass_N", 1.0, "%.9g"),
    ("ft_lowpass_N", "ft_lowpass_N", 1.0, "%.9g"),
    ("machine_dy_um", "disp_y_m", 1e6, "%.9g"),
    ("machine_dz_um", "disp_z_m", 1e6, "%.9g"),
]


MARKER = ".libgrind-result"   # in every result folder: what a later run may replace


class OutputError(ConfigError):
    """--out cannot take the results; the message names the folder and the cause."""


def _is_result(d: Path) -> bool:
    return (d / MARKER).exists() or (d / "summary.json").exists()


def check_out(dest: str | Path, adding: bool = False) -> Path:
    """The result folder, checked before anything runs: named, not the root, the home,
    the current or the project's folder, not a folder that holds anything but an earlier
    result (it will be replaced whole; adding: files are added to it, so anything may be
    there), and writable.  Raises OutputError naming the folder and what is allowed."""
    if str(dest).strip() == "":
        raise OutputError("--out '': empty; name a folder for the results (it is created, or "
                          "an earlier result there is replaced whole)")
    d = Path(dest)
    r = d.resolve()
    unsafe = {Path("/").resolve(), Path.home().resolve(), Path.cwd().resolve(),
              Path(__file__).resolve().parents[2]}
    if r in unsafe:
        raise OutputError(f"--out {dest}: {r} is the root, the home, the current or the "
                          "project's folder; a run replaces its --out whole, so name a folder "
                          "of its own")
    if d.exists() and not d.is_dir():
        raise OutputError(f"--out {dest}: exists and is not a folder")
    if not adding and d.is_dir() and any(d.iterdir()) and not _is_result(d):
        raise OutputError(f"--out {dest}: holds files that are not a libgrind result (no "
                          f"{MARKER} or summary.json); a run replaces its --out whole, so "
                          "name a new or an earlier result's folder")
    parent = r.parent
    while not parent.exists():
        parent = parent.parent
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"--out {dest}: cannot write in {parent} (permission denied or a "
                          "read-only file system)")
    return d


def staged(dest: Path, write: Callable[[Path], None], owns: tuple[str, ...] | None = None) -> None:
    """Runs write(tmpdir) in a staging folder beside dest; when it is complete, dest (an
    earlier result, if any) is replaced by it whole, so that no file of an earlier run
    survives beside the new one and a failed run leaves the earlier result untouched.
    owns: the tool adds files to a folder that holds other things (identify beside the run
    it read, a dataset's labels): only those names are replaced, and those of them this run
    did not make are removed.  A write that fails (a full disk, a read-only folder) raises
    OutputError naming the path and the cause."""
    dest = check_out(dest, adding=owns is not None)
    try:
        dest.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.partial-", dir=dest.parent))
    except OSError as e:
        raise OutputError(f"--out {dest}: cannot create it: {e.strerror} ({e.filename or dest.parent})") from None
    try:
        write(tmp)
        if owns is not None:
            dest.mkdir(parents=True, exist_ok=True)
            made = {f.name for f in tmp.iterdir()}
            for name in owns:
                if name not in made and (dest / name).is_file():
                    (dest / name).unlink()
            for f in sorted(tmp.iterdir()):
                os.replace(f, dest / f.name)
            return
        (tmp / MARKER).write_text("a libgrind result: a later run with this --out replaces "
                                  "this folder whole\n")
        # the swap is not interrupted half way (SIGINT/SIGTERM/SIGHUP wait for its end)
        sigs = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}
        was = signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
        old = None
        try:
            if dest.exists():
                old = Path(tempfile.mkdtemp(prefix=f".{dest.name}.old-", dir=dest.parent))
                os.replace(dest, old / "result")
            os.replace(tmp, dest)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, was)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except OSError as e:
        where = e.filename or dest
        raise OutputError(f"cannot write the results to {dest}: {e.strerror} ({where}); an "
                          "earlier result there is untouched") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def write_forces_csv(path: Path, records: np.ndarray) -> None:
    from .sim import COLUMNS
    idx = [COLUMNS.index(src) for _, src, _, _ in CSV_COLUMNS]
    scale = np.array([sc for _, _, sc, _ in CSV_COLUMNS])
    table = records[:, idx]          # a copy (fancy index), scaled in place: one table
    table *= scale
    # formatted by the library (grind_table_write_csv): what np.savetxt with these formats
    # writes, byte for byte (tests/py/test_outputs.py), outside the interpreter (a thread
    # writes it beside the other files)
    assert {fm for *_, fm in CSV_COLUMNS} <= {"%.9g", "%d"}
    native.write_csv(path, ",".join(n for n, _, _, _ in CSV_COLUMNS) + "\n", table,
                     [fm == "%d" for *_, fm in CSV_COLUMNS], 9)


def write_gsf(path: Path, heights_m: np.ndarray, dx_m: float, dy_m: float, title: str) -> None:
    """Gwyddion Simple Field (gwyddion.net/documentation/user-guide-en/gsf.html): a text
    header, NUL padding to a multiple of 4 bytes, then little-endian float32 rows.  Image
    x is the feed direction Y (the long side), image y the traverse X."""
    nx, ny = heights_m.shape
    header = (f"Gwyddion Simple Field 1.0\nXRes = {ny}\nYRes = {nx}\n"
              f"XReal = {ny * dy_m:.12g}\nYReal = {nx * dx_m:.12g}\n"
              f"XYUnits = m\nZUnits = m\nTitle = {title}\n").encode()
    pad = 4 - (len(header) % 4)
    with path.open("wb") as f:
        f.write(header + b"\0" * pad)
        f.write(np.ascontiguousarray(heights_m, dtype="<f4"))   # its buffer: no copy


def read_gsf(path: Path) -> tuple[dict[str, str], np.ndarray]:
    raw = Path(path).read_bytes()
    end = raw.index(b"\0")
    meta = {}
    for line in raw[:end].decode().splitlines()[1:]:
        k, _, v = line.partition("=")
        meta[k.strip()] = v.strip()
    start = end + (4 - end % 4)
    xres, yres = int(meta["XRes"]), int(meta["YRes"])
    data = np.frombuffer(raw[start:start + 4 * xres * yres], dtype="<f4").reshape(yres, xres)
    return meta, data


# surface.x3p: ISO 25178-72 (XML main.xml, binary heights, MD5 checksums in a zip), written
# by x3pio (a maintained, numpy-only reader and writer of the standard), and the ISO 25178-2
# height parameters of the ground region.  Why not surfalize, the surface-metrology package
# a user opens the file with: importing it costs about 1.8 s here (its package imports
# scipy.signal, scipy.interpolate and pandas), more than a whole ./grind sim of the
# reference pass may take; x3pio costs 0.06 s.  tests/py/test_x3p.py opens the file with
# surfalize and holds these parameters equal to what surfalize computes from it.

def preload_x3p() -> None:
    """Imports x3pio in a thread of its own (60 ms), for a caller that will write a
    surface.x3p once its simulation, which lets go of the interpreter, is done.  A failed
    import is left to write_x3p to say."""
    import importlib
    import threading

    def load():
        try:
            importlib.import_module("x3pio")
        except Exception:
            pass
    threading.Thread(target=load, name="import x3pio", daemon=True).start()


def write_x3p(path: Path, heights_m: np.ndarray, dx_m: float, dy_m: float, title: str) -> None:
    """The z-buffer as ISO 25178-72 (.x3p, revision 2017/Amd 1), written by x3pio: x along
    the feed Y (the long side, the fastest index), y along the traverse X, as in
    surface.gsf; heights in metres relative to the original top face, as 32-bit floats,
    the values of surface.gsf (doubles would take twice the time and space for digits the
    model does not have)."""
    import x3pio
    meta = x3pio.Metadata(
        creator="libgrind",
        instrument=x3pio.Instrument("libgrind", "surface-grinding simulator (z-buffer)",
                                    "not available", "not available"),
        probing_system=x3pio.ProbingSystem(x3pio.ProbingType.SOFTWARE, "libgrind z-buffer"),
        comment=title)
    x3pio.write(Path(path), heights_m, x_scale=dy_m, y_scale=dx_m,
                z_type=x3pio.DataType.FLOAT32, metadata=meta)


def ground_columns(result) -> np.ndarray:
    """Which z-buffer columns (X) the wheel passed over in some stroke, as a boolean array
    [nx]: the columns the library engages, lround(x / dx) and the next wheel_cols =
    round(b / dx) (engage.c, model.c).  A stroke crosses the whole length, so the ground
    region is these columns over every row along Y."""
    nx = result.heights_m.shape[0]
    dx = result.si["dx_m"]
    cols = min(nx, max(1, int(math.floor(result.si["wheel_width_m"] / dx + 0.5))))
    under = np.zeros(nx, dtype=bool)
    for p in result.passes:
        ix0 = int(math.floor(p.stroke.x_mm * 1e-3 / dx + 0.5))
        under[max(ix0, 0):max(0, min(ix0 + cols, nx))] = True
    return under


def level_rows(z: np.ndarray, rows: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """z [rows of X, columns of Y] minus its least-squares plane a + b x + c y fitted over
    the given rows (all columns): what surfalize's Surface.level() does (a first-order
    polynomial by least squares over the valid points), in closed form.  The points are a
    product set (rows x columns), so with centred coordinates the normal equations are
    diagonal: three passes over the data, where level() takes 0.26 s on the reference
    pass's ground region."""
    x = np.arange(z.shape[0]) * dx
    x = x - x[rows].mean()
    y = (np.arange(z.shape[1]) - 0.5 * (z.shape[1] - 1)) * dy
    zr = z if rows.size == z.shape[0] else z[rows]
    xr = x[rows]
    row = zr.mean(axis=1)            # over Y, per X
    col = zr.mean(axis=0)            # over X, per Y
    a = float(row.mean())
    # sums by numpy, not dot products by BLAS: its threads (one in a Dask worker) would
    # change the order of the additions, and the last digits with it
    b = float(np.sum(row * xr) / np.sum(xr * xr)) if np.any(xr) else 0.0
    c = float(np.sum(col * y) / np.sum(y * y)) if np.any(y) else 0.0
    return (z - (a + b * x)[:, None]) - (c * y)[None, :]


def height_parameters(dev: np.ndarray) -> dict[str, float | None]:
    """ISO 25178-2's height parameters of the S-F surface dev (any unit, every value
    valid), taken about its mean as surfalize's Surface.height_parameters does: Sa the mean
    absolute height, Sq the root mean square, Sp the highest peak, Sv the deepest valley
    (positive), Sz = Sp + Sv, Ssk = mean(z^3) / Sq^3, Sku = mean(z^4) / Sq^4 (None when
    Sq = 0)."""
    z = dev - dev.mean()
    z2 = z * z
    sq = math.sqrt(float(z2.mean()))
    sp, sv = float(z.max()), float(-z.min())
    ssk = float((z2 * z).mean()) / sq ** 3 if sq > 0 else None
    sku = float((z2 * z2).mean()) / sq ** 4 if sq > 0 else None
    return {"Sa": float(np.abs(z).mean()), "Sq": sq, "Sp": sp, "Sv": sv, "Sz": sp + sv,
            "Ssk": ssk, "Sku": sku}


def areal_parameters(result) -> dict:
    """The ISO 25178-2 height parameters (Sa, Sq, Sp, Sv, Sz, Ssk, Sku) of the ground
    region (ground_columns over the whole length) as the S-F surface: no S-filter (the
    cell is the lateral resolution), the F-operator the least-squares mean plane of the
    region (level_rows, surfalize's level()), no L-filter.  Lengths in um; columns between
    strokes that the wheel never reached are left out."""
    h = result.heights_m
    dx, dy = result.si["dx_m"], result.si["dy_m"]
    under = ground_columns(result)
    idx = np.flatnonzero(under)
    if idx.size == 0:
        return {"surface_sa_um": None, "surface_sq_um": None, "surface_sz_um": None,
                "surface_areal": None}
    lo, hi = int(idx[0]), int(idx[-1]) + 1
    keep = np.flatnonzero(under[lo:hi])
    dev = level_rows(h[lo:hi] * 1e6, keep, dx * 1e6, dy * 1e6)
    gaps = keep.size < hi - lo
    v = height_parameters(dev[keep] if gaps else dev)
    return {
        "surface_sa_um": v["Sa"], "surface_sq_um": v["Sq"], "surface_sz_um": v["Sz"],
        "surface_areal": {
            "Sa_um": v["Sa"], "Sq_um": v["Sq"], "Sp_um": v["Sp"], "Sv_um": v["Sv"],
            "Sz_um": v["Sz"], "Ssk": v["Ssk"], "Sku": v["Sku"],
            "region_x_mm": [round(lo * dx * 1e3, 9), round(hi * dx * 1e3, 9)],
            "region_y_mm": [0.0, round(h.shape[1] * dy * 1e3, 9)],
            "region_cells": int(keep.size) * h.shape[1],
            "region": "the ground region: the z-buffer columns the wheel passed over in some "
                      "stroke (X), the whole length (Y)" +
                      ("; columns between strokes the wheel did not reach left out"
                       if gaps else ""),
            "method": "ISO 25178-2 height parameters of the S-F surface: no S-filter, the "
                      "region's least-squares mean plane removed (as surfalize's "
                      "Surface.level()), no L-filter; about the mean as surfalize's "
                      "height_parameters(); heights in um",
        },
    }


def profile_column(result) -> int:
    """The z-buffer column of the waviness profile: the centre of the first stroke's wheel."""
    first = result.passes[0].stroke
    x = first.x_mm * 1e-3 + 0.5 * result.si["wheel_width_m"]
    return min(result.heights_m.shape[0] - 1, int(x / result.si["dx_m"]))


def waviness_of(result):
    """The waviness (surface.waviness) of the profile along Y at profile_column, um
    (computed once a result)."""
    if hasattr(result, "_waviness"):
        return result._waviness
    from .surface import waviness
    s = result.cfg["surface"]
    z_um = result.heights_m[profile_column(result)] * 1e6
    try:
        w = waviness(z_um, result.si["dy_m"] * 1e3, s["lambda_c_mm"], s["lambda_f_mm"])
    except ValueError:
        w = None  # a workpiece shorter than the long cut-off has no waviness figure
    result._waviness = w
    return w


def summary(result) -> dict:
    cut = [p for p in result.passes if p.stroke.kind == "infeed" and p.means]
    def pooled(name: str) -> float | None:
        w = [(p.window[1] - p.window[0]) for p in cut]
        if not cut or sum(w) == 0:
            return None
        return float(sum(p.means[name] * wi for p, wi in zip(cut, w)) / sum(w))
    def maybe(v: float | None, scale: float = 1.0) -> float | None:
        return None if v is None else v * scale
    w = waviness_of(result)
    machine = None
    if getattr(result, "structure", None) is not None:
        st = result.structure
        G = st.static_compliance()
        machine = {"file": st.mf.path, "states": st.info.nstates,
                   "method": st.method_name(),
                   "static_stiffness_z_N_per_um": (1e-6 / G[1, 1]) if G[1, 1] > 0 else None,
                   "static_compliance_um_per_N": (G * 1e6).tolist()}
    return {
        "fn_mean_N": pooled("fn_N"),
        "ft_mean_N": pooled("ft_N"),
        "fy_mean_N": pooled("fy_N"),
        "fz_mean_N": pooled("fz_N"),
        "torque_mean_Nm": pooled("torque_Nm"),
        "mrr_mean_mm3_per_s": maybe(pooled("mrr_m3_per_s"), 1e9),
        "contact_deflection_mean_um": maybe(pooled("contact_deflection_m"), 1e6),
        "removed_volume_mm3": result.removed_volume_m3 * 1e9,
        "actual_infeed_um": maybe(pooled("actual_infeed_m"), 1e6),
        "machine_dz_mean_um": maybe(pooled("disp_z_m"), 1e6),
        "waviness_wt_um": None if w is None else w.wt,
        "waviness_wa_um": None if w is None else w.wa,
        "waviness": {"profile_x_mm": (profile_column(result) + 0.5) * result.si["dx_m"] * 1e3,
                     "lambda_c_mm": result.cfg["surface"]["lambda_c_mm"],
                     "lambda_f_mm": result.cfg["surface"]["lambda_f_mm"],
                     "filter": "ISO 16610-21 Gaussian; Wt peak-to-valley, Wa mean deviation"},
        "machine": machine,
        "steady_state": "means over the steady-state windows of the infeed strokes: the "
                        "whole contact arc on the workpiece, filter settled",
        "simulated_time_s": float(sum(p.steps + p.return_steps for p in result.passes)
                                  * result.si["dt_s"]),
        "steps": int(sum(p.steps + p.return_steps for p in result.passes)),
        "return_stroke_s": result.cfg["programme"]["return_stroke_s"],
        "return_time_s": result.return_time_s,
        "return_steps": int(max((p.return_steps for p in result.passes), default=0)),
        "return": "between strokes (none after the last): the wheel lifted "
                  f"{result.cfg['programme']['return_clearance_mm']:g} mm above the top face "
                  "(and the initial waviness), the table back to the next stroke's start, "
                  "ceil(return_stroke_s / dt) steps; in forces.csv with the stroke's pass "
                  "index after its steps, forces 0" if result.return_time_s else None,
        "dt_s": result.si["dt_s"],
        "memory_estimate_bytes": (getattr(result, "memory_estimate", None) or {}).get("total"),
        "memory_estimate_pictures_bytes":   # of that, the pictures' processes (memory.py)
            (getattr(result, "memory_estimate", None) or {}).get("pictures"),
        "filter_tau_s": result.tau_s,
        "eq11_ratio": result.eq11_ratio if np.isfinite(result.eq11_ratio) else None,
        "warnings": {"contact_not_converged": result.warnings[0],
                     "non_finite_pose": result.warnings[1]},
        "passes": [{
            "pass": p.stroke.index, "kind": p.stroke.kind, "x_mm": p.stroke.x_mm,
            "depth_mm": p.stroke.depth_mm, "direction": p.stroke.direction,
            "t_start_s": p.t0_s, "steps": p.steps,
            "return_t_start_s": p.return_t0_s, "return_steps": p.return_steps,
            "steady_steps": [p.window[0], p.window[1]],
            "fn_mean_N": p.means.get("fn_N"), "ft_mean_N": p.means.get("ft_N"),
            "actual_infeed_um": maybe(p.means.get("actual_infeed_m"), 1e6),
        } for p in result.passes],
        "config": result.cfg,
    }


def write_waviness_csv(path: Path, w) -> None:
    native.write_csv(path, "y_mm,waviness_um\n", np.column_stack([w.position, w.profile]))


def write_json(path: Path, obj: dict) -> None:
    def clean(v):
        if isinstance(v, float) and not np.isfinite(v):
            return str(v)
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list):
            return [clean(x) for x in v]
        return v
    path.write_text(json.dumps(clean(obj), indent=2) + "\n")
