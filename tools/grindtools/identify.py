"""./grind identify: K, n and mu with their uncertainty from logged stable passes (paper §3).

Reads passes (simulator run folders, LCM logs of ./grind cosim (lcmlog.py), or CSV
measured elsewhere; formats in docs/identify.md), finds each pass's steady-state window from its force signal
(steady.py), pairs it with its actual infeed (a gauge file, or the nominal infeed less
Fn / k for a stated machine stiffness k), and solves eq. 16 in libgrind
(grind_identify, through the Eigen shim).  Writes, into --out:

  identified.toml   [force] K_J_per_mm3, n, mu: ./grind sim --config reads it as it is
  identify.json     the estimates, standard errors, intervals, every pass (window, means,
                    infeed, residuals, outlier flag), the passes left out and why
  identify.png      measured vs modelled mean Fn and Ft per pass (the paper's Fig. 4)
  windows.png       every pass's normal force with its steady-state window

Bad input is reported per file and per pass; the passes that are sound are still used,
and the report lists what was left out.  The exit status is non-zero only when fewer
usable passes remain than eq. 16 has unknowns (3), or the input cannot be read at all.
``--make-campaign DIR`` writes a synthetic campaign to try all this on (campaign.py).
"""

from __future__ import annotations

import argparse
import csv
import ctypes as C
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import config as cfgmod
from . import native, steady


class IdentifyError(cfgmod.ConfigError):
    """Nothing usable is left, or the command line asks for the impossible."""


# ---- the C core (grind/identify.h) ------------------------------------------------------

class IdPass(C.Structure):
    _fields_ = [(n, C.c_double) for n in ("fn_N", "ft_N", "table_speed_m_per_s",
                                          "wheel_speed_m_per_s", "infeed_m", "width_m")]


class IdOptions(C.Structure):
    _fields_ = [("method", C.c_int), ("confidence", C.c_double), ("tuning", C.c_double),
                ("outlier_z", C.c_double), ("max_iter", C.c_int), ("tol", C.c_double)]


class IdResidual(C.Structure):
    _fields_ = [(n, C.c_double) for n in ("ln_fn", "ln_ft", "fn_model_N", "ft_model_N",
                                          "z_fn", "z_ft", "w_fn", "w_ft")] + [("outlier", C.c_int)]


class IdResult(C.Structure):
    _fields_ = ([(n, C.c_double) for n in ("K_J_per_mm3", "eps", "n", "mu")]
                + [("theta", C.c_double * 3), ("cov", C.c_double * 9)]
                + [(n, C.c_double) for n in ("se_K_J_per_mm3", "se_eps", "se_n", "se_mu")]
                + [(n, C.c_double * 2) for n in ("ci_K_J_per_mm3", "ci_eps", "ci_n", "ci_mu")]
                + [(n, C.c_double) for n in ("sigma", "scale", "t_quantile")]
                + [(n, C.c_int) for n in ("dof", "npasses", "iterations", "converged",
                                          "noutliers")])


METHODS = {"ols": 0, "huber": 1, "tukey": 2}


def _bind() -> C.CDLL:
    L = native.lib()
    if not getattr(L, "_id_bound", False):
        P = C.POINTER
        L.grind_identify.restype = C.c_int
        L.grind_identify.argtypes = [P(IdPass), C.c_int, P(IdOptions), P(IdResult),
                                     P(IdResidual), C.c_char_p, C.c_size_t]
        L.grind_id_options_default.restype, L.grind_id_options_default.argtypes = None, [P(IdOptions)]
        L.grind_id_student_t_quantile.restype = C.c_double
        L.grind_id_student_t_quantile.argtypes = [C.c_double, C.c_double]
        for struct, fn in ((IdPass, "grind_id_sizeof_pass"), (IdOptions, "grind_id_sizeof_options"),
                           (IdResidual, "grind_id_sizeof_residual"),
                           (IdResult, "grind_id_sizeof_result")):
            f = getattr(L, fn)
            f.restype, f.argtypes = C.c_size_t, []
            if C.sizeof(struct) != f():
                raise native.GrindError(f"identify.py's {struct.__name__} mirror has "
                                        f"{C.sizeof(struct)} bytes, the library's {f()}: update it")
        L._id_bound = True
    return L


@dataclass
class Fit:
    """grind_identify's answer, in Python types."""
    K_J_per_mm3: float
    n: float
    eps: float
    mu: float
    se: dict[str, float]
    ci: dict[str, list[float]]
    confidence: float
    method: str
    sigma: float
    dof: int
    t_quantile: float
    iterations: int
    converged: bool
    covariance: list[list[float]]          # of (ln K_N_per_mm2, eps, ln mu)
    residuals: list[dict]                  # per pass, in the order given

    def summary(self) -> dict:
        return {"K_J_per_mm3": self.K_J_per_mm3, "n": self.n, "eps": self.eps, "mu": self.mu,
                "se": self.se, "ci": self.ci}


def fit(fn_N, ft_N, table_speed_m_per_s, wheel_speed_m_per_s, infeed_m, width_m,
        method: str = "ols", confidence: float = 0.95, outlier_z: float = 3.0,
        tuning: float = 0.0) -> Fit:
    """Eq. 16 over the passes (arrays, SI) in libgrind; GrindError with its message."""
    L = _bind()
    cols = [np.asarray(v, dtype=float).ravel() for v in
            (fn_N, ft_N, table_speed_m_per_s, wheel_speed_m_per_s, infeed_m, width_m)]
    m = max(len(c) for c in cols)
    cols = [np.broadcast_to(c, (m,)) for c in cols]
    arr = (IdPass * max(1, m))()
    for i in range(m):
        arr[i] = IdPass(*(float(c[i]) for c in cols))
    opt = IdOptions()
    L.grind_id_options_default(C.byref(opt))
    opt.method, opt.confidence, opt.outlier_z, opt.tuning = METHODS[method], confidence, outlier_z, tuning
    res = IdResult()
    resid = (IdResidual * max(1, m))()
    err = C.create_string_buffer(512)
    rc = L.grind_identify(arr, m, C.byref(opt), C.byref(res), resid, err, len(err))
    if rc != 0:
        raise native.GrindError(err.value.decode())
    rows = [{"ln_fn": r.ln_fn, "ln_ft": r.ln_ft, "fn_model_N": r.fn_model_N,
             "ft_model_N": r.ft_model_N, "z_fn": r.z_fn, "z_ft": r.z_ft, "w_fn": r.w_fn,
             "w_ft": r.w_ft, "outlier": bool(r.outlier)} for r in resid[:m]]
    return Fit(res.K_J_per_mm3, res.n, res.eps, res.mu,
               {"K_J_per_mm3": res.se_K_J_per_mm3, "n": res.se_n, "eps": res.se_eps,
                "mu": res.se_mu},
               {"K_J_per_mm3": list(res.ci_K_J_per_mm3), "n": list(res.ci_n),
                "eps": list(res.ci_eps), "mu": list(res.ci_mu)},
               confidence, method, res.sigma, res.dof, res.t_quantile, res.iterations,
               bool(res.converged), np.array(res.cov[:]).reshape(3, 3).tolist(), rows)


# ---- reading passes ------------------------------------------------------------------------

CSV_REQUIRED = ("t_s", "fn_N", "ft_N", "table_speed_m_per_min", "wheel_speed_rpm")
CSV_OPTIONAL = ("pass", "nominal_infeed_mm")
SIM_REQUIRED = ("t_s", "pass", "fn_N", "ft_N")


@dataclass
class PassLog:
    """One pass as read, before any judgement."""
    id: str
    source: str
    t_s: np.ndarray
    fn_N: np.ndarray
    ft_N: np.ndarray
    table_speed_m_per_min: np.ndarray
    wheel_speed_rpm: np.ndarray
    wheel_diameter_mm: float
    width_mm: float
    nominal_infeed_mm: float | None
    problem: str | None = None            # set: the pass is left out for this reason
    notes: list[str] = field(default_factory=list)


@dataclass
class Report:
    """What identification tells the user besides the numbers."""
    left_out: list[dict] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def leave_out(self, pid: str, source: str, reason: str) -> None:
        self.left_out.append({"pass": pid, "source": source, "reason": reason})

    def warn(self, msg: str) -> None:
        self.warnings.append(msg)


def shown(s: object, limit: int = 0) -> str:
    """s as it may go to a terminal: what is not printable (escape sequences, control
    characters, bytes that were not UTF-8) as \\x.. escapes, at most limit characters (0:
    all), so that a file's bytes cannot drive the user's terminal."""
    out = []
    for ch in str(s):
        if ch.isprintable() and ch != "\ufffd":
            out.append(ch)
        else:
            out.append("\\ufffd" if ch == "\ufffd" else f"\\x{ord(ch):02x}" if ord(ch) < 256
                       else f"\\u{ord(ch):04x}")
    t = "".join(out)
    return t if not limit or len(t) <= limit else t[:limit] + f"... ({len(t)} characters)"


def _read_table(path: Path, required: tuple[str, ...], optional: tuple[str, ...],
                text_cols: tuple[str, ...] = ("pass",)):
    """A CSV with a header: returns (columns dict of lists, problems list of
    (line, pass or None, message)), reading every line it can.  Raises IdentifyError
    (naming the file) when the file cannot be used at all."""
    try:
        raw = path.read_text(errors="replace")
    except OSError as e:
        raise IdentifyError(f"{path}: cannot read: {e.strerror}") from None
    lines = raw.splitlines()
    if not lines or not lines[0].strip():
        raise IdentifyError(f"{path}: empty file (no header line)")
    header = [h.strip() for h in lines[0].split(",")]
    missing = [c for c in required if c not in header]
    if missing:
        raise IdentifyError(f"{path}: missing column{'s' if len(missing) > 1 else ''} "
                            f"{', '.join(missing)}; the header has: {shown(', '.join(header), 200)}; "
                            f"required are: {', '.join(required)} (docs/identify.md)")
    want = [c for c in required + optional if c in header]
    idx = {c: header.index(c) for c in want}
    cols: dict[str, list] = {c: [] for c in want}
    line_of: list[int] = []
    problems: list[tuple[int, str | None, str]] = []
    ncol = len(header)
    for ln, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        parts = line.split(",")
        pid = parts[idx["pass"]].strip() if "pass" in idx and len(parts) > idx["pass"] else None
        if len(parts) != ncol:
            problems.append((ln, pid, f"line {ln} has {len(parts)} fields, the header "
                                      f"{ncol}" + (" (truncated last line?)"
                                                   if ln == len(lines) else "")))
            continue
        try:
            vals = {c: (parts[i].strip() if c in text_cols else float(parts[i]))
                    for c, i in idx.items()}
        except ValueError:
            bad = next(c for c, i in idx.items() if c not in text_cols
                       and not _is_float(parts[i]))
            problems.append((ln, pid, f"line {ln}: {bad} = {parts[idx[bad]].strip()!r} is not "
                                      "a number"))
            continue
        nonfinite = [c for c, v in vals.items() if isinstance(v, float) and not math.isfinite(v)]
        if nonfinite:
            problems.append((ln, pid, f"line {ln}: {', '.join(nonfinite)} not finite"))
            continue
        for c, v in vals.items():
            cols[c].append(v)
        line_of.append(ln)
    return cols, line_of, problems, len(lines)


def _is_float(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _split_passes(path: Path, cols: dict, line_of: list[int], problems, nlines: int,
                  name: str, rep: Report) -> dict[str, dict]:
    """Rows grouped by pass (the pass column, or the whole file); rows of a pass that has
    a bad line are dropped with it, a bad last line (a truncated write) alone."""
    keys = cols["pass"] if "pass" in cols else ["" for _ in line_of]
    order: list[str] = []
    groups: dict[str, list[int]] = {}
    for i, k in enumerate(keys):
        if k not in groups:
            groups[k] = []
            order.append(k)
        groups[k].append(i)
    spoiled: dict[str, str] = {}
    for ln, pid, msg in problems:
        last = ln == nlines
        if pid is not None and pid in groups and not last:
            spoiled.setdefault(pid, f"{path}: {msg}")
        elif last:
            rep.warn(f"{path}: {msg}: dropped; the rows before it are used")
        else:
            # the pass of the line is unknown: spoil the passes of its neighbours
            before = [i for i, l in enumerate(line_of) if l < ln]
            after = [i for i, l in enumerate(line_of) if l > ln]
            for j in ([before[-1]] if before else []) + ([after[0]] if after else []):
                spoiled.setdefault(keys[j], f"{path}: {msg} (pass unknown: the passes around "
                                            "it are left out)")
    single = len(order) == 1
    out = {}
    for k in order:
        pid = name if single else f"{name}/{k}"
        out[pid] = {"key": k, "rows": np.array(groups[k]), "problem": spoiled.get(k)}
    return out


def read_csv_import(path: Path, wheel_diameter_mm: float, width_mm: float,
                    rep: Report) -> list[PassLog]:
    """Measured data (docs/identify.md): one file per pass, or a pass column."""
    cols, line_of, problems, nlines = _read_table(path, CSV_REQUIRED, CSV_OPTIONAL)
    if not line_of:
        raise IdentifyError(f"{path}: no readable data rows"
                            + (f" ({problems[0][2]})" if problems else ""))
    arr = {c: np.asarray(v, dtype=float) for c, v in cols.items() if c != "pass"}
    logs = []
    for pid, g in _split_passes(path, cols, line_of, problems, nlines, path.stem, rep).items():
        r = g["rows"]
        nom = None
        if "nominal_infeed_mm" in arr:
            vals = np.unique(arr["nominal_infeed_mm"][r])
            nom = float(vals[0])
            if len(vals) > 1:
                g["problem"] = g["problem"] or (f"{path}: nominal_infeed_mm changes within the "
                                                f"pass ({vals.min():g} .. {vals.max():g} mm)")
        logs.append(PassLog(pid, str(path), arr["t_s"][r], arr["fn_N"][r], arr["ft_N"][r],
                            arr["table_speed_m_per_min"][r], arr["wheel_speed_rpm"][r],
                            wheel_diameter_mm, width_mm, nom, g["problem"]))
    return logs


def read_sim_folder(d: Path, rep: Report) -> list[PassLog]:
    """A ./grind sim run folder: forces.csv for the signals, summary.json for the set-up
    (speeds, wheel, nominal infeed, stroke kinds); never its steady-state windows."""
    sp = d / "summary.json"
    try:
        summ = json.loads(sp.read_text())
        cfg = summ["config"]
        w, p = cfg["wheel"], cfg["programme"]
        diameter, width = float(w["diameter_mm"]), float(w["width_mm"])
        rpm, vw, infeed = float(w["speed_rpm"]), float(p["table_speed_m_per_min"]), float(p["infeed_mm"])
        width = min(width, float(cfg["workpiece"]["width_mm"]))
    except FileNotFoundError:
        raise IdentifyError(f"{sp}: missing: the run's speeds and wheel are unknown") from None
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise IdentifyError(f"{sp}: not a ./grind sim summary ({type(e).__name__}: {e})") from None
    kinds = {int(q["pass"]): q.get("kind", "infeed") for q in summ.get("passes", [])
             if isinstance(q, dict) and "pass" in q}
    fp = d / "forces.csv"
    cols, line_of, problems, nlines = _read_table(fp, SIM_REQUIRED, ())
    if not line_of:
        raise IdentifyError(f"{fp}: no readable data rows"
                            + (f" ({problems[0][2]})" if problems else ""))
    arr = {c: np.asarray(v, dtype=float) for c, v in cols.items() if c != "pass"}
    logs = []
    for pid, g in _split_passes(fp, cols, line_of, problems, nlines, d.name, rep).items():
        r = g["rows"]
        try:
            stroke = int(float(g["key"]))
        except ValueError:
            stroke = -1
        kind = kinds.get(stroke, "infeed")
        problem = g["problem"]
        if kind != "infeed":
            problem = problem or f"{d}: stroke {stroke} is a {kind} stroke (no infeed)"
        ones = np.ones(len(r))
        logs.append(PassLog(pid, str(d), arr["t_s"][r], arr["fn_N"][r], arr["ft_N"][r],
                            vw * ones, rpm * ones, diameter, width,
                            infeed if kind == "infeed" else 0.0, problem))
    return logs


LCM_LOG = "cosim.lcmlog"


def read_lcm_input(path: Path, dt_s: float | None, wheel_diameter_mm: float, width_mm: float,
                   rep: Report) -> list[PassLog]:
    """An LCM log of ./grind cosim (lcmlog.py; docs/identify.md): the same per-pass series
    as the CSV import.  Wheel diameter and ground width from run.conf beside the log, else
    --wheel-diameter-mm / --width-mm (the defaults)."""
    from . import lcmlog
    try:
        log = lcmlog.read(path, dt_s)
    except lcmlog.LogError as e:
        raise IdentifyError(str(e)) from None
    for w in log.warnings:
        rep.warn(w)
    conf = log.run_conf
    if "wheel_diameter_m" in conf:
        wheel_diameter_mm = conf["wheel_diameter_m"] * 1e3
    if "wheel_width_m" in conf:
        width_mm = min(conf["wheel_width_m"], conf.get("workpiece_width_m", math.inf)) * 1e3
    if not conf:
        rep.warn(f"{path}: no run.conf beside it: wheel diameter {wheel_diameter_mm:g} mm and "
                 f"ground width {width_mm:g} mm from --wheel-diameter-mm / --width-mm or the "
                 "defaults")
    name = path.parent.name if path.name == LCM_LOG else path.stem
    single = len(log.strokes) == 1
    logs = []
    for s in log.strokes:
        pid = name if single else f"{name}/{s.index}"
        problem = s.problem
        if problem is None and math.isfinite(s.nominal_infeed_mm) and s.nominal_infeed_mm <= 0:
            problem = f"{path}: stroke {s.index} is a spark-out stroke (no infeed)"
        lg = PassLog(pid, str(path), s.t_s, s.fn_N, s.ft_N, s.table_speed_m_per_min,
                     s.wheel_speed_rpm, wheel_diameter_mm, width_mm,
                     s.nominal_infeed_mm if math.isfinite(s.nominal_infeed_mm) else None,
                     problem)
        lg.notes.append(f"LCM log, stroke {s.index}; dt = {log.dt_s!r} s from {log.dt_source}; "
                        "Fn, Ft = process_force_t.raw[OUT_FN], raw[OUT_FT]")
        logs.append(lg)
    return logs


def _lcm_file(p: Path) -> bool:
    from . import lcmlog
    return p.suffix == ".lcmlog" or lcmlog.looks_like_log(p)


def expand_inputs(inputs: list[str]) -> list[tuple[str, Path]]:
    """(kind, path) for every input: 'lcm' for an LCM log (a .lcmlog file, or a cosim run
    folder with cosim.lcmlog, which is read in preference to its forces.csv), 'sim' for a
    run folder, 'csv' for a file; a folder with neither stands for its subfolders that
    have one."""
    out: list[tuple[str, Path]] = []
    for s in inputs:
        p = Path(s)
        if p.is_file():
            out.append(("lcm" if _lcm_file(p) else "csv", p))
        elif p.is_dir() and (p / LCM_LOG).is_file():
            out.append(("lcm", p / LCM_LOG))
        elif p.is_dir() and (p / "forces.csv").is_file():
            out.append(("sim", p))
        elif p.is_dir():
            before = len(out)
            for q in sorted(q for q in p.iterdir() if q.is_dir()):
                if (q / LCM_LOG).is_file():
                    out.append(("lcm", q / LCM_LOG))
                elif (q / "forces.csv").is_file():
                    out.append(("sim", q))
            if len(out) == before:
                raise IdentifyError(f"{p}: a folder with no forces.csv or {LCM_LOG} and no run "
                                    f"folders (subfolders with forces.csv or {LCM_LOG}) in it")
        else:
            raise IdentifyError(f"{p}: no such file or folder")
    return out


# ---- gauge -----------------------------------------------------------------------------

def read_gauge(path: Path, rep: Report) -> dict[str, float]:
    """pass -> actual infeed (mm) from a gauge file (pass, actual_infeed_um)."""
    cols, line_of, problems, _ = _read_table(path, ("pass", "actual_infeed_um"), ())
    for ln, pid, msg in problems:
        rep.warn(f"{path}: {msg}" + (f": no reading for pass {pid}" if pid else "") + " (ignored)")
    out: dict[str, float] = {}
    seen: dict[str, int] = {}
    for pid, v, ln in zip(cols["pass"], cols["actual_infeed_um"], line_of):
        if pid in seen:
            rep.warn(f"{path}: line {ln}: pass {pid} has a second reading (line {seen[pid]} "
                     "kept)")
            continue
        seen[pid] = ln
        out[pid] = v * 1e-3
    return out


# ---- the pipeline ------------------------------------------------------------------------

@dataclass
class Usable:
    log: PassLog
    window: steady.Window
    fn_mean_N: float
    ft_mean_N: float
    table_speed_m_per_min: float
    wheel_speed_rpm: float
    baseline_N: tuple[float, float] = (0.0, 0.0)   # idle level subtracted from Fn, Ft
    infeed_mm: float | None = None        # the actual infeed used
    infeed_source: str = ""


def judge(logs: list[PassLog], settings: steady.Settings, rep: Report,
          zero_on_idle: bool = True) -> list[Usable]:
    """Steady-state windows and means; a pass that fails is left out with its reason.
    zero_on_idle: subtract each channel's idle level (steady.idle_baseline) first."""
    ok = []
    for lg in logs:
        if lg.problem:
            rep.leave_out(lg.id, lg.source, lg.problem)
            continue
        if len(lg.t_s) > 1 and not np.all(np.diff(lg.t_s) > 0):
            k = int(np.flatnonzero(np.diff(lg.t_s) <= 0)[0])
            rep.leave_out(lg.id, lg.source, f"t_s does not increase (sample {k + 1}: "
                                            f"{lg.t_s[k]:g} -> {lg.t_s[k + 1]:g} s)")
            continue
        try:
            w = steady.find_window(lg.t_s, lg.fn_N, settings)
            base = (0.0, 0.0)
            if zero_on_idle:
                # Zero both channels on the idle samples around the pass (a dynamometer
                # drifts), then find the window again on the zeroed force.
                bn = steady.idle_baseline(lg.fn_N, w.engaged)
                bt = steady.idle_baseline(lg.ft_N, w.engaged)
                if bn is None or bt is None:
                    lg.notes.append("too few idle samples around the pass to zero the forces on")
                elif bn != 0.0 or bt != 0.0:
                    base = (bn, bt)
                    lg.fn_N, lg.ft_N = lg.fn_N - bn, lg.ft_N - bt
                    w = steady.find_window(lg.t_s, lg.fn_N, settings)
        except steady.NoSteadyState as e:
            rep.leave_out(lg.id, lg.source, f"no steady state: {e}")
            continue
        if w.band > 0.1:
            rep.warn(f"pass {lg.id} ({lg.source}): the force varies by +- {100 * w.band:.0f} % "
                     "around its plateau: not a 'static' pass (§3: negligible vibration); "
                     "its mean is used")
        sl = slice(w.i0, w.i1)
        u = Usable(lg, w, float(lg.fn_N[sl].mean()), float(lg.ft_N[sl].mean()),
                   float(lg.table_speed_m_per_min[sl].mean()), float(lg.wheel_speed_rpm[sl].mean()),
                   baseline_N=base)
        bad = [f"{k} = {v:.4g}" for k, v in (("mean Fn", u.fn_mean_N), ("mean Ft", u.ft_mean_N),
                                             ("table speed", u.table_speed_m_per_min),
                                             ("wheel speed", u.wheel_speed_rpm))
               if not v > 0]
        if bad:
            rep.leave_out(lg.id, lg.source, "non-positive over the steady window: "
                          + ", ".join(bad) + " (eq. 16 takes logarithms; the import wants "
                          "compression and the cutting direction positive)")
            continue
        ok.append(u)
    return ok


def pair_infeed(passes: list[Usable], gauge: dict[str, float] | None, gauge_path: str | None,
                stiffness_N_per_um: float | None, rep: Report,
                all_ids: set[str] = frozenset()) -> tuple[list[Usable], str]:
    """Sets each pass's actual infeed; returns the passes that have one and how it was got.
    all_ids: every pass read, usable or not (a reading for none of them is reported)."""
    out = []
    if gauge is not None:
        ids = set(all_ids) | {u.log.id for u in passes}
        stray = [pid for pid in gauge if pid not in ids]
        if stray:
            shown = ", ".join(stray[:5]) + (f", ... ({len(stray) - 5} more)" if len(stray) > 5 else "")
            rep.warn(f"{gauge_path}: {len(stray)} reading{'s' if len(stray) > 1 else ''} for "
                     f"passes that were not read (ignored): {shown}")
        for u in passes:
            if u.log.id not in gauge:
                rep.leave_out(u.log.id, u.log.source, f"no reading for it in the gauge file "
                                                      f"{gauge_path}")
                continue
            a = gauge[u.log.id]
            if not a > 0:
                rep.leave_out(u.log.id, u.log.source, f"{gauge_path}: actual_infeed_um = "
                                                      f"{a * 1e3:g}: must be positive")
                continue
            u.infeed_mm, u.infeed_source = a, "gauge"
            out.append(u)
        return out, f"measured: gauge file {gauge_path}"
    assert stiffness_N_per_um is not None
    k = stiffness_N_per_um
    for u in passes:
        if u.log.nominal_infeed_mm is None:
            rep.leave_out(u.log.id, u.log.source, "no nominal infeed (column nominal_infeed_mm) "
                                                  "and no gauge reading: its actual infeed is unknown")
            continue
        a = u.log.nominal_infeed_mm - (u.fn_mean_N / k * 1e-3 if math.isfinite(k) else 0.0)
        if not a > 0:
            rep.leave_out(u.log.id, u.log.source,
                          f"estimated actual infeed {a * 1e3:.3g} um = nominal "
                          f"{u.log.nominal_infeed_mm * 1e3:g} um - Fn / k ({u.fn_mean_N:.4g} N / "
                          f"{k:g} N/um): not positive")
            continue
        u.infeed_mm = a
        u.infeed_source = "nominal" if not math.isfinite(k) else "nominal - Fn/k"
        out.append(u)
    if math.isfinite(k):
        how = (f"ESTIMATED: nominal infeed - Fn / k with a stated machine stiffness k = {k:g} "
               "N/um (no gauge file)")
    else:
        how = ("ASSUMED: the nominal infeed, the machine taken as rigid (no gauge file, "
               "--machine-stiffness-N-per-um inf)")
    return out, how


def _fit_passes(passes: list[Usable], infeed_mm: list[float], args) -> Fit:
    return fit([u.fn_mean_N for u in passes], [u.ft_mean_N for u in passes],
               [u.table_speed_m_per_min / 60.0 for u in passes],
               [math.pi * u.log.wheel_diameter_mm * 1e-3 * u.wheel_speed_rpm / 60.0 for u in passes],
               [a * 1e-3 for a in infeed_mm], [u.log.width_mm * 1e-3 for u in passes],
               method=args.robust, confidence=args.confidence, outlier_z=args.outlier_z)


def run(args) -> dict:
    """The whole identification; returns what identify.json holds (and writes it all)."""
    rep = Report()
    defaults = cfgmod.load([])
    diameter = args.wheel_diameter_mm or defaults["wheel"]["diameter_mm"]
    width = args.width_mm or defaults["wheel"]["width_mm"]
    if args.gauge is None and args.machine_stiffness_N_per_um is None:
        raise IdentifyError("the actual infeed is unknown: give a gauge file (--gauge FILE: "
                            "pass, actual_infeed_um) or a machine stiffness to estimate it "
                            "(--machine-stiffness-N-per-um K; inf takes the nominal infeed "
                            "as actual, which the paper warns against, §3)")
    if args.machine_stiffness_N_per_um is not None and not args.machine_stiffness_N_per_um > 0:
        raise IdentifyError(f"--machine-stiffness-N-per-um {args.machine_stiffness_N_per_um:g}: "
                            "must be > 0 (inf: rigid)")
    logs: list[PassLog] = []
    unreadable = 0
    for kind, path in expand_inputs(args.inputs):
        try:
            if kind == "lcm":
                logs += read_lcm_input(path, getattr(args, "dt_s", None), diameter, width, rep)
            else:
                logs += (read_sim_folder(path, rep) if kind == "sim"
                         else read_csv_import(path, diameter, width, rep))
        except IdentifyError as e:
            pid = (path.parent.name if kind == "lcm" and path.name == LCM_LOG
                   else path.stem if kind in ("csv", "lcm") else path.name)
            rep.leave_out(pid, str(path), str(e))
            unreadable += 1
    ids: dict[str, str] = {}
    for lg in logs:
        if lg.id in ids:
            raise IdentifyError(f"pass id {lg.id} comes from both {ids[lg.id]} and {lg.source}: "
                                "rename one (ids are folder names or file stems, /pass when a "
                                "file holds several)")
        ids[lg.id] = lg.source
    settings = steady.Settings(threshold=args.threshold, band=args.band, trim=args.trim,
                               max_drift=args.max_drift, min_samples=args.min_samples)
    usable = judge(logs, settings, rep, zero_on_idle=args.baseline == "idle")
    gauge = read_gauge(Path(args.gauge), rep) if args.gauge else None
    usable, infeed_how = pair_infeed(usable, gauge, args.gauge, args.machine_stiffness_N_per_um,
                                     rep, {lg.id for lg in logs})
    if gauge is None:
        rep.warn(f"actual infeed {infeed_how}; the paper (§3) needs it measured: K and n are "
                 "only as good as this")
    if len(usable) < 3:
        raise IdentifyError(f"{len(usable)} usable pass{'es' if len(usable) != 1 else ''} of "
                            f"{len(logs) + unreadable} read: eq. 16 has 3 unknowns (ln K, eps, ln mu) and "
                            "needs at least 3", rep)
    try:
        main = _fit_passes(usable, [u.infeed_mm for u in usable], args)
    except native.GrindError as e:
        raise IdentifyError(f"eq. 16: {e}", rep) from None
    comparison = None
    if all(u.log.nominal_infeed_mm for u in usable) and any(u.infeed_source != "nominal"
                                                             for u in usable):
        try:
            nom = _fit_passes(usable, [u.log.nominal_infeed_mm for u in usable], args)
            comparison = {
                "what": "the same passes fitted with the NOMINAL infeed as if it were actual "
                        "(the paper's §3 warning): the shift from the fit above in units of "
                        "its standard error",
                **nom.summary(),
                "shift_in_se": {k: (getattr(nom, k) - getattr(main, k)) / main.se[k]
                                for k in ("K_J_per_mm3", "n", "mu")},
                "fn_model_N": [r["fn_model_N"] for r in nom.residuals],
                "ft_model_N": [r["ft_model_N"] for r in nom.residuals],
            }
        except native.GrindError as e:
            rep.warn(f"the nominal-infeed comparison fit failed: {e}")
    result = _result(main, usable, infeed_how, comparison, rep, args)
    _write(Path(args.out), result, usable, main, comparison, args)
    return result


def _result(f: Fit, usable: list[Usable], infeed_how: str, comparison, rep: Report, args) -> dict:
    passes = []
    for u, r in zip(usable, f.residuals):
        passes.append({
            "pass": u.log.id, "source": u.log.source, "window": u.window.as_dict(),
            "fn_mean_N": u.fn_mean_N, "ft_mean_N": u.ft_mean_N,
            "fn_baseline_N": u.baseline_N[0], "ft_baseline_N": u.baseline_N[1],
            "notes": u.log.notes,
            "table_speed_m_per_min": u.table_speed_m_per_min, "wheel_speed_rpm": u.wheel_speed_rpm,
            "wheel_diameter_mm": u.log.wheel_diameter_mm, "width_mm": u.log.width_mm,
            "nominal_infeed_mm": u.log.nominal_infeed_mm, "actual_infeed_mm": u.infeed_mm,
            "infeed_source": u.infeed_source,
            "chip_thickness_mm": (u.table_speed_m_per_min * 1000 / 60) * u.infeed_mm
                                 / (math.pi * u.log.wheel_diameter_mm * u.wheel_speed_rpm / 60),
            **r})
    return {
        "what": "eq. 16 (paper §3): Fn = K b (Vw a / Vs)^eps, Ft = Fn / mu, lengths in mm; "
                "K in J/mm^3 (Fn[N] = 1000 K b[mm] h[mm]^eps)",
        "K_J_per_mm3": f.K_J_per_mm3, "n": f.n, "mu": f.mu, "eps": f.eps,
        "se_K_J_per_mm3": f.se["K_J_per_mm3"], "se_n": f.se["n"], "se_mu": f.se["mu"],
        "se_eps": f.se["eps"],
        "ci_K_J_per_mm3": f.ci["K_J_per_mm3"], "ci_n": f.ci["n"], "ci_mu": f.ci["mu"],
        "ci_eps": f.ci["eps"], "confidence": f.confidence,
        "method": f.method, "sigma_ln_force": f.sigma, "dof": f.dof, "t_quantile": f.t_quantile,
        "iterations": f.iterations, "converged": f.converged,
        "covariance_lnK_eps_lnmu": f.covariance,
        "infeed": infeed_how,
        "passes_used": len(usable),
        "outliers": [p["pass"] for p in passes if p["outlier"]],
        "left_out": rep.left_out,
        "warnings": rep.warnings,
        "nominal_infeed_fit": comparison,
        "baseline": args.baseline,
        "window_settings": {"threshold": args.threshold, "band": args.band, "trim": args.trim,
                            "max_drift": args.max_drift, "min_samples": args.min_samples},
        "passes": passes,
    }


def identified_toml(res: dict) -> str:
    c = int(round(100 * res["confidence"]))
    def line(key: str) -> str:
        lo, hi = res[f"ci_{key}"]
        return (f"{key} = {res[key]!r}  # se {res[f'se_{key}']:.3g}, {c} % CI "
                f"[{lo:.6g}, {hi:.6g}]\n")
    return ("# Identified by ./grind identify (paper §3, eq. 16) from "
            f"{res['passes_used']} passes ({res['method']}); details in identify.json.\n"
            f"# Actual infeed: {res['infeed']}.\n"
            "# Use: ./grind sim --config identified.toml ...\n"
            "[force]\n" + line("K_J_per_mm3") + line("n") + line("mu"))


def _write(out: Path, res: dict, usable: list[Usable], f: Fit, comparison, args) -> None:
    from . import outputs
    toml = identified_toml(res)
    # The file must be one that ./grind sim reads unchanged: check it with the same schema.
    try:
        import tomllib
        cfgmod.merge(cfgmod.load([]), tomllib.loads(toml), "identified.toml")
        ok = True
    except cfgmod.ConfigError as e:
        ok = False
        res["warnings"].append(f"identified.toml not written: the simulator would refuse it ({e})")

    def write(tmp: Path) -> None:
        if ok:
            (tmp / "identified.toml").write_text(toml)
        outputs.write_json(tmp / "identify.json", res)
        from . import idplots
        idplots.forces_png(tmp / "identify.png", res)
        if not args.no_windows_plot:
            idplots.windows_png(tmp / "windows.png", usable)
    outputs.staged(out, write, owns=("identified.toml", "identify.json", "identify.png",
                                     "windows.png"))


# ---- command line --------------------------------------------------------------------------

def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "identify", help="identify K, n and mu from logged stable passes (paper §3)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Identify the force model (eq. 13: Fn = K b (Vw a / Vs)^(1-n), Ft = Fn / mu) from\n"
            "stable single passes by the paper's log-linear least squares (eq. 16).\n\n"
            "INPUTS are simulator run folders (./grind sim --out DIR: forces.csv and\n"
            "summary.json), folders of run folders, or CSV files measured elsewhere with the\n"
            "columns t_s, fn_N, ft_N, table_speed_m_per_min, wheel_speed_rpm and optionally\n"
            "pass and nominal_infeed_mm (docs/identify.md), or LCM logs of ./grind cosim (a\n"
            "FILE.lcmlog, or a cosim folder with cosim.lcmlog, read in preference to its\n"
            "forces.csv; dt from the run.conf beside the log, else --dt-s).  Each pass's\n"
            "steady-state window is found from its normal force; its actual infeed comes from --gauge FILE (columns\n"
            "pass, actual_infeed_um) or is estimated as nominal - Fn / k with\n"
            "--machine-stiffness-N-per-um k.  Writes into --out: identified.toml ([force]\n"
            "K_J_per_mm3, n, mu, for ./grind sim --config), identify.json (estimates, standard\n"
            "errors, confidence intervals, residuals, outliers, windows, passes left out and\n"
            "why), identify.png (measured vs modelled mean forces per pass) and windows.png.\n\n"
            "Synthetic campaign: --make-campaign DIR runs the paper's Table 1 plan (48 passes)\n"
            "on the simulator and writes DIR/<pass>/ run folders with force noise, DIR/gauge.csv\n"
            "(actual infeeds measured on the simulated surface) and DIR/campaign.json (truth);\n"
            "then: ./grind identify DIR --gauge DIR/gauge.csv --out DIR/fit\n\n"
            "Exit status: 0 when identified (passes left out are listed), 1 when fewer than 3\n"
            "usable passes remain or the inputs cannot be read, 2 for a bad command line."),
    )
    p.add_argument("inputs", nargs="*", metavar="INPUT",
                   help="run folder, folder of run folders, CSV file or LCM log (repeatable)")
    p.add_argument("--out", metavar="DIR",
                   help="output folder (default: the input, when it is a single folder)")
    p.add_argument("--gauge", metavar="FILE", help="actual infeeds: CSV with pass, actual_infeed_um")
    p.add_argument("--machine-stiffness-N-per-um", type=float, metavar="K",
                   help="without --gauge: estimate a = nominal - Fn / K (the total static "
                        "stiffness of machine and wheel; inf: take the nominal infeed as actual). "
                        "With --make-campaign: the simulated machine's stiffness (default inf)")
    p.add_argument("--robust", choices=("ols", "huber", "tukey"), default="ols",
                   help="ols: plain least squares as the paper (default); huber / tukey: IRLS "
                        "that down-weights outlying passes")
    p.add_argument("--confidence", type=float, default=0.95, help="interval level (default 0.95)")
    p.add_argument("--outlier-z", type=float, default=3.0,
                   help="flag a pass whose standardised Fn or Ft residual exceeds this (default 3)")
    p.add_argument("--wheel-diameter-mm", type=float, metavar="D",
                   help="for CSV imports (default: params/default.toml, 400)")
    p.add_argument("--width-mm", type=float, metavar="B",
                   help="ground width b for CSV imports (default: the wheel's, 57)")
    p.add_argument("--dt-s", type=float, metavar="DT",
                   help="LCM logs: the step length (time = step * DT); default: cfg.dt_s of "
                        "the run.conf beside the log (a log with neither is refused)")
    g = p.add_argument_group("steady-state window (docs/identify.md)")
    d = steady.Settings()
    g.add_argument("--baseline", choices=("idle", "none"), default="idle",
                   help="idle: subtract each force channel's level while the wheel is off the "
                        "work (the median around the pass; default); none: use the forces as "
                        "logged")
    g.add_argument("--threshold", type=float, default=d.threshold,
                   help=f"engaged above this fraction of the plateau (default {d.threshold})")
    g.add_argument("--band", type=float, default=d.band,
                   help=f"steady within this relative band of the plateau (default {d.band})")
    g.add_argument("--trim", type=float, default=d.trim,
                   help=f"fraction of the steady part cut off each end (default {d.trim})")
    g.add_argument("--max-drift", type=float, default=d.max_drift,
                   help=f"largest relative drift over the window (default {d.max_drift})")
    g.add_argument("--min-samples", type=int, default=d.min_samples,
                   help=f"fewest samples in a window (default {d.min_samples})")
    c = p.add_argument_group("synthetic campaign (--make-campaign)")
    c.add_argument("--make-campaign", metavar="DIR",
                   help="simulate the Table 1 plan into DIR instead of identifying")
    c.add_argument("--noise", type=float, default=0.02,
                   help="pass-to-pass relative scatter of Fn and Ft, independent (default 0.02)")
    c.add_argument("--sample-noise", type=float, default=0.0,
                   help="relative white noise on every force sample (default 0)")
    c.add_argument("--gauge-noise-um", type=float, default=0.0,
                   help="gauge reading error, standard deviation in um (default 0)")
    c.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    c.add_argument("--workpiece-length-mm", type=float, default=40.0,
                   help="length of each pass's workpiece (default 40)")
    c.add_argument("--contact-stiffness-N-per-um", type=float, default=math.inf,
                   help="wheel contact stiffness (default inf: rigid contact)")
    c.add_argument("--config", action="append", default=[], metavar="FILE",
                   help="TOML over the defaults for the campaign's runs (e.g. other K, n, mu)")
    p.add_argument("--no-windows-plot", action="store_true", help="skip windows.png")
    p.add_argument("--quiet", action="store_true", help="only warnings and errors")
    p.set_defaults(func=cmd_identify)


def cmd_identify(args: argparse.Namespace) -> int:
    if args.make_campaign:
        return _cmd_campaign(args)
    if not args.inputs:
        print("grind identify: error: no INPUT given (run folders or CSV files; --help)",
              file=sys.stderr)
        return 2
    if args.out is None:
        if len(args.inputs) == 1 and Path(args.inputs[0]).is_dir():
            args.out = args.inputs[0]
        else:
            print("grind identify: error: --out DIR is needed with several inputs or a CSV input",
                  file=sys.stderr)
            return 2
    if not 0 < args.confidence < 1:
        print(f"grind identify: error: --confidence {args.confidence:g}: must be in (0, 1)",
              file=sys.stderr)
        return 2
    try:
        res = run(args)
    except IdentifyError as e:
        rep = e.args[1] if len(e.args) > 1 else None
        if rep:
            _print_problems(rep)
        print(f"grind identify: error: {shown(e.args[0])}; nothing written", file=sys.stderr)
        return 1
    _print_problems_dict(res)
    if not args.quiet:
        _print_result(res, args.out)
    return 0


def _print_problems(rep: Report) -> None:
    _print_problems_dict({"warnings": rep.warnings, "left_out": rep.left_out})


def _print_problems_dict(res: dict) -> None:
    for w in res["warnings"]:
        print(f"grind identify: warning: {shown(w)}", file=sys.stderr)
    for lo in res["left_out"]:
        print(f"grind identify: left out: pass {shown(lo['pass'], 60)} ({shown(lo['source'])}): "
              f"{shown(lo['reason'])}",
              file=sys.stderr)


def _print_result(res: dict, out: str) -> None:
    print(f"{'pass':<24} {'window s':>17} {'Fn N':>9} {'Ft N':>9} {'a um':>8} "
          f"{'dFn %':>7} {'dFt %':>7}")
    for p in res["passes"]:
        w = p["window"]
        flag = "  OUTLIER" if p["outlier"] else ""
        print(f"{shown(p['pass'], 24):<24} {w['t0_s']:8.4f}-{w['t1_s']:<8.4f} {p['fn_mean_N']:9.2f} "
              f"{p['ft_mean_N']:9.2f} {p['actual_infeed_mm'] * 1e3:8.3f} "
              f"{100 * p['ln_fn']:7.2f} {100 * p['ln_ft']:7.2f}{flag}")
    c = int(round(100 * res["confidence"]))
    print(f"identified from {res['passes_used']} passes ({res['method']}; actual infeed "
          f"{res['infeed']}):")
    for k, unit in (("K_J_per_mm3", " J/mm^3"), ("n", ""), ("mu", ""), ("eps", "")):
        lo, hi = res[f"ci_{k}"]
        print(f"  {k:<12} = {res[k]:.6g}{unit}  (se {res[f'se_{k}']:.3g}; {c} % CI "
              f"{lo:.6g} .. {hi:.6g})")
    if res["outliers"]:
        print(f"  outliers (|z| > threshold): {shown(', '.join(res['outliers']), 400)}")
    if res["nominal_infeed_fit"]:
        nf = res["nominal_infeed_fit"]
        sh = nf["shift_in_se"]
        print("  with the NOMINAL infeed instead (paper §3's warning): "
              f"K = {nf['K_J_per_mm3']:.5g} ({sh['K_J_per_mm3']:+.1f} se), "
              f"n = {nf['n']:.5g} ({sh['n']:+.1f} se), mu = {nf['mu']:.5g} ({sh['mu']:+.1f} se)")
    if res["left_out"]:
        print(f"  left out: {len(res['left_out'])} (listed above, and in identify.json)")
    print(f"-> {out}/identified.toml, identify.json, identify.png")


def _cmd_campaign(args: argparse.Namespace) -> int:
    from . import campaign
    if args.inputs:
        print("grind identify: error: --make-campaign takes no INPUT", file=sys.stderr)
        return 2
    k = args.machine_stiffness_N_per_um if args.machine_stiffness_N_per_um is not None else math.inf
    info = campaign.make(Path(args.make_campaign), noise=args.noise,
                         sample_noise=args.sample_noise, machine_stiffness_N_per_um=k,
                         seed=args.seed, workpiece_length_mm=args.workpiece_length_mm,
                         contact_stiffness_N_per_um=args.contact_stiffness_N_per_um,
                         gauge_noise_um=args.gauge_noise_um, config_files=args.config,
                         progress=not args.quiet)
    if not args.quiet:
        print(f"campaign: {len(info['passes'])} passes (Table 1), noise {args.noise:g}, "
              f"sample noise {args.sample_noise:g}, machine {k:g} N/um -> {args.make_campaign}/")
        print(f"next: ./grind identify {args.make_campaign} --gauge "
              f"{args.make_campaign}/gauge.csv --out {args.make_campaign}/fit")
    return 0
