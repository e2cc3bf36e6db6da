"""The motion a CNC commanded, run offline: `./grind sim --motion FILE`.

grind-dynamicsd --cnc (daemons/grind-dynamicsd/cnc.c) steps each interpolation period
linearly from the drives' demand at the period before to the demand this SYNC applied,
and writes those demands (--cnc-log, one CSV line a period, doubles exactly).  This module
turns that file back into the commanded pose of every step, with the same arithmetic in
the same order (p = from + (to - from) * f, f = j / n for the period's j-th of n steps, a
stopped spindle sent as 1e-3 rad/s), and runs it through the library's closed loop as a
table of poses (grind/source.h): no daemon, no CAN, the same doubles.  docs/canopen.md,
"The drives in grind-dynamicsd".
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .config import ConfigError

MIN_OMEGA = 1e-3          # cnc.c's MIN_OMEGA: what a stopped spindle is sent as
FIELDS = ("period", "first_step", "steps", "x_m", "y_m", "z_m", "omega_rad_per_s",
          "master_lost")


class MotionError(ConfigError):
    """A motion file that cannot be read; the message names the file, the line and why."""


def read(path: Path) -> np.ndarray:
    """The rows of a --cnc-log file (FIELDS), the power-up row (period -1) first; checked:
    periods consecutive from -1, each period's first step the previous one's end."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="ascii").splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise MotionError(f"{path}: cannot read it as a --cnc-log file: {e}") from None
    rows, want_first = [], 0
    for no, ln in enumerate(lines, 1):
        if not ln.strip() or ln.startswith("#") or ln.startswith("period,"):
            continue
        parts = ln.split(",")
        try:
            if len(parts) != len(FIELDS):
                raise ValueError(f"{len(parts)} fields, expected {len(FIELDS)}")
            v = [float(p) for p in parts]
        except ValueError as e:
            raise MotionError(f"{path}:{no}: not a motion line ({e}): {ln[:80]!r}") from None
        if not all(np.isfinite(v)):
            raise MotionError(f"{path}:{no}: a value is not finite: {ln[:80]!r}")
        period, first, steps = int(v[0]), int(v[1]), int(v[2])
        expect = len(rows) - 1
        if period != expect or (period >= 0 and (first != want_first or steps < 1)):
            raise MotionError(f"{path}:{no}: period {period} first step {first} steps {steps}: "
                              f"expected period {expect} starting at step {want_first}, >= 1 step")
        want_first = first + steps if period >= 0 else 0
        rows.append(v)
    if not rows:
        raise MotionError(f"{path}: no motion lines (a --cnc-log file of grind-dynamicsd)")
    return np.array(rows, dtype=np.float64)


def poses(rows: np.ndarray) -> np.ndarray:
    """The commanded pose (x, y, z, omega) of every step, as cnc.c computes it."""
    out = []
    for p in range(1, len(rows)):
        frm, to, n = rows[p - 1, 3:7], rows[p, 3:7], int(rows[p, 2])
        f = np.arange(1, n + 1, dtype=np.float64) / float(n)
        seg = frm[None, :] + (to - frm)[None, :] * f[:, None]
        seg[:, 3] = np.where(seg[:, 3] > MIN_OMEGA, seg[:, 3], MIN_OMEGA)
        out.append(seg)
    return np.vstack(out) if out else np.zeros((0, 4))


def table_conf(conf_text: str, p: np.ndarray) -> str:
    """The run configuration conf_text with its programme replaced by the poses p, one
    segment at datum 0 (as the CNC source's)."""
    keep = [ln for ln in conf_text.splitlines() if not ln.startswith("pass =")]
    lines = [f"pose = {x.hex()} {y.hex()} {z.hex()} {w.hex()}" for x, y, z, w in p.tolist()]
    return "\n".join(keep + ["source.datum_z_m = 0x0p+0"] + lines) + "\n"


def run_offline(conf_text: str, p: np.ndarray, name: str = "the CNC's motion",
                heights: np.ndarray | None = None):
    """Runs the poses p through the closed loop of conf_text in process; returns (records
    with native.REC_COLS, final heights, removed volume in m^3)."""
    from . import native
    rc = native.RunConf.from_text(table_conf(conf_text, p), name)
    proc = native.Process.from_runconf(rc)
    loop = native.ClosedLoop(proc, rc)
    src = rc.source(proc.model)
    if heights is not None:
        native.set_heights(proc, heights)
    rec = np.empty((len(p), len(native.REC_COLS)))
    chunk = 50_000
    for k in range(0, len(p), chunk):
        k1 = min(len(p), k + chunk)
        rec[k:k1] = loop.run_source(src, k, k1)
    return rec, proc.heights(), proc.removed_volume_m3()


def summary(records: np.ndarray, removed_m3: float, dt_s: float) -> dict:
    """The run's figures: steps, time, removed volume, and the forces while in contact
    (engaged cells > 0; a CNC's programme has no strokes known in advance, so no
    per-stroke steady windows)."""
    from . import native
    col = native.REC_COLS.index
    eng = records[:, col("engaged_cells")] > 0
    s = {"steps": int(len(records)), "simulated_time_s": float(len(records) * dt_s),
         "removed_volume_mm3": removed_m3 * 1e9, "steps_in_contact": int(eng.sum())}
    for name, key in (("fn_raw_N", "fn"), ("ft_raw_N", "ft"), ("fz_N", "fz")):
        v = records[eng, col(name)]
        s[f"{key}_contact_mean_N"] = float(v.mean()) if len(v) else None
        s[f"{key}_max_N"] = float(records[:, col(name)].max(initial=0.0))
    return s


def write_outputs(tmp: Path, cfg, si: dict, tau: float, records: np.ndarray,
                  heights: np.ndarray, summ: dict, label: str, pictures: bool = True) -> None:
    """forces.csv (sim's columns; the whole motion is "pass" 0), summary.json, surface.gsf
    and the pictures (surface, shaded relief, forces) of a motion's run."""
    from . import outputs, plots, sim
    rec = sim.Recorder(cfg, si, tau)
    n = len(records)
    full = np.column_stack([records, np.zeros(n), *rec._views(records), np.zeros(n)])
    full = full[::cfg["output"]["record_every"]]
    dx, dy = si["dx_m"], si["dy_m"]
    outputs.write_forces_csv(tmp / "forces.csv", full)
    outputs.write_json(tmp / "summary.json", summ)
    outputs.write_gsf(tmp / "surface.gsf", heights, dx, dy, f"libgrind surface{label}")
    if not pictures:
        return
    with plots.Painter() as painter:   # the three side by side
        painter.submit(tmp / "surface.png", plots.prepare_surface(
            heights, dx, dy, "ground surface (height relative to the original top face)" + label))
        painter.submit(tmp / "surface_render.png", plots.prepare_render(
            heights, dx, dy, "ground surface, shaded relief" + label))
        painter.submit(tmp / "forces.png", plots.prepare_forces(
            full, "process-frame forces (normal Fn, tangential Ft)" + label,
            cfg["view"]["lowpass_hz"]))
        painter.finish()


def cmd_sim_motion(args, cfg) -> int:
    """./grind sim --motion FILE: the configuration's machine and workpiece, the motion of
    a --cnc-log file instead of the programme."""
    import time
    from . import outputs, plan
    rows = read(Path(args.motion))
    p = poses(rows)
    text, info, heights0 = plan.make(cfg)
    t0 = time.perf_counter()
    try:
        rec, h, vol = run_offline(text, p, f"--motion {args.motion}", heights=heights0)
    except Exception as e:   # the library's refusal (a pose out of range ...): name the file
        raise MotionError(f"--motion {args.motion}: {e}") from None
    summ = summary(rec, vol, info["si"]["dt_s"])
    summ["wall_time_s"] = time.perf_counter() - t0
    summ["motion"] = {"file": str(args.motion), "periods": int(len(rows) - 1)}
    outputs.staged(Path(args.out), lambda tmp: write_outputs(
        tmp, cfg, info["si"], info["tau"], rec, h, summ, ", a CNC's motion"))
    if not args.quiet:
        print(f"sim --motion: {summ['steps']} steps ({summ['simulated_time_s']:.3f} s) in "
              f"{summ['wall_time_s']:.2f} s; removed {summ['removed_volume_mm3']:.3f} mm^3 "
              f"-> {args.out}/")
    return 0
