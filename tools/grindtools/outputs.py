"""Writing a run's results: forces.csv, summary.json, the surface (.gsf + .npy) and pictures.

Everything is written into a staging folder beside the destination and moved into place
only when complete, so a failed run never leaves a half-written result over an earlier one.
Shop units appear here, at the edge, and in every column or key name.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import tempfile
from pathlib import Path
from typing import Callable

import numpy as np

from . import native

CSV_COLUMNS = [
    # (name in forces.csv, record column, scale from SI)
    ("t_s", "t_s", 1.0),
    ("wheel_y_mm", "y_m", 1e3),
    ("wheel_z_mm", "z_m", 1e3),
    ("fn_N", "fn_N", 1.0),
    ("ft_N", "ft_N", 1.0),
    ("fx_N", "fx_N", 1.0),
    ("fy_N", "fy_N", 1.0),
    ("fz_N", "fz_N", 1.0),
    ("torque_Nm", "torque_Nm", 1.0),
    ("mrr_mm3_per_s", "mrr_m3_per_s", 1e9),
    ("engaged_cells", "engaged_cells", 1.0),
    ("contact_deflection_um", "contact_deflection_m", 1e6),
    ("fn_raw_N", "fn_raw_N", 1.0),
    ("ft_raw_N", "ft_raw_N", 1.0),
]


def staged(dest: Path, write: Callable[[Path], None]) -> None:
    """Runs write(tmpdir), then moves every file it made into dest (created if needed)."""
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.partial-", dir=dest.parent))
    try:
        write(tmp)
        dest.mkdir(parents=True, exist_ok=True)
        for f in sorted(tmp.iterdir()):
            os.replace(f, dest / f.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def write_forces_csv(path: Path, records: np.ndarray) -> None:
    idx = [native.REC_COLS.index(src) for _, src, _ in CSV_COLUMNS]
    scale = np.array([s for _, _, s in CSV_COLUMNS])
    table = records[:, idx] * scale
    pass_col = records[:, -1].astype(np.int64)
    header = ",".join(["t_s", "pass"] + [n for n, _, _ in CSV_COLUMNS[1:]])
    with path.open("w") as f:
        f.write(header + "\n")
        out = np.column_stack([table[:, :1], pass_col, table[:, 1:]])
        fmt = ["%.9g", "%d"] + ["%.9g"] * (len(CSV_COLUMNS) - 1)
        np.savetxt(f, out, fmt=fmt, delimiter=",")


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
        f.write(np.ascontiguousarray(heights_m, dtype="<f4").tobytes())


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


def summary(result) -> dict:
    cut = [p for p in result.passes if p.stroke.kind == "infeed" and p.means]
    def pooled(name: str) -> float | None:
        w = [(p.window[1] - p.window[0]) for p in cut]
        if not cut or sum(w) == 0:
            return None
        return float(sum(p.means[name] * wi for p, wi in zip(cut, w)) / sum(w))
    def maybe(v: float | None, scale: float = 1.0) -> float | None:
        return None if v is None else v * scale
    return {
        "fn_mean_N": pooled("fn_N"),
        "ft_mean_N": pooled("ft_N"),
        "fy_mean_N": pooled("fy_N"),
        "fz_mean_N": pooled("fz_N"),
        "torque_mean_Nm": pooled("torque_Nm"),
        "mrr_mean_mm3_per_s": maybe(pooled("mrr_m3_per_s"), 1e9),
        "contact_deflection_mean_um": maybe(pooled("contact_deflection_m"), 1e6),
        "removed_volume_mm3": result.removed_volume_m3 * 1e9,
        "steady_state": "means over the steady-state windows of the infeed strokes: the "
                        "whole contact arc on the workpiece, filter settled",
        "simulated_time_s": float(sum(p.steps for p in result.passes) * result.si["dt_s"]),
        "steps": int(sum(p.steps for p in result.passes)),
        "dt_s": result.si["dt_s"],
        "filter_tau_s": result.tau_s,
        "eq11_ratio": result.eq11_ratio if np.isfinite(result.eq11_ratio) else None,
        "warnings": {"contact_not_converged": result.warnings[0],
                     "non_finite_pose": result.warnings[1]},
        "passes": [{
            "pass": p.stroke.index, "kind": p.stroke.kind, "x_mm": p.stroke.x_mm,
            "depth_mm": p.stroke.depth_mm, "direction": p.stroke.direction,
            "t_start_s": p.t0_s, "steps": p.steps,
            "steady_steps": [p.window[0], p.window[1]],
            "fn_mean_N": p.means.get("fn_N"), "ft_mean_N": p.means.get("ft_N"),
        } for p in result.passes],
        "config": result.cfg,
    }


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
