"""One description of a run: the validated configuration as the run configuration text
(docs/cosim.md, parsed by libgrind's grind/runconf.h), which ./grind sim hands to the
library in process and ./grind cosim writes for the daemons.

Everything a run needs is in the text: the model (cfg.*, doubles as hexadecimal floats so
that no value changes on the way), the programme (pass lines, and the return between
strokes: return.time_s, return.clear_z_m), the machine's structure, the effects
(config.effect_lines); the initial surface travels beside it as heights.
"""

from __future__ import annotations

import math

import numpy as np

from . import config as cfgmod
from . import native


def _h(v: float) -> str:
    return float(v).hex()


def make(cfg: cfgmod.Config, budget=None) -> tuple[str, dict, np.ndarray | None]:
    """The run configuration text of cfg, the run's SI values (with tau, ratio, the
    strokes and jobs: (stroke, Pass, steps, first Y); returns: the steps of the return
    after each stroke, 0 after the last or without one; return_time_s: the return's
    stepped time, ceil(return_stroke_s / dt) dt; total_steps) and the initial heights (or
    None).  The programme is made by the library from the text once here, so that a
    return it refuses is a ConfigError before anything runs.  budget(nx, ny, total_steps,
    longest) is called before the initial heights are made (memory.py: a run the machine
    cannot hold is refused there)."""
    from . import sim
    si = cfgmod.to_si(cfg)
    tau, ratio = 0.0, float("inf")
    if cfg["filter"]["enabled"]:
        tau, ratio = native.filter_tau_eq11(si["table_speed_m_per_s"], si["dy_m"],
                                            cfg["filter"]["keep_hz"], cfg["filter"]["min_ratio"])
    L = native.lib()
    c = native.Config()
    L.grind_config_default(native.C.byref(c))       # as native.Process builds it
    for name, _ in native.Config._fields_:
        if name in si:
            setattr(c, name, si[name])
    c.filter_tau_s = tau
    model = native.Model()
    err = native.C.create_string_buffer(512)
    if L.grind_model_make(native.C.byref(c), native.C.byref(model), err, len(err)) != 0:
        raise native.GrindError(err.value.decode())
    lines = ["# libgrind run configuration, written by grindtools.plan from the validated",
             "# TOML; doubles are hexadecimal floats (exact). See docs/cosim.md."]
    for name, ctype in native.Config._fields_:
        v = getattr(c, name)
        lines.append(f"cfg.{name} = {v if ctype is native.C.c_int else _h(v)}")
    strokes = sim.programme(cfg)
    jobs = []
    for s in strokes:
        p = native.Pass(x_m=s.x_mm * 1e-3, z_m=-s.depth_mm * 1e-3,
                        table_speed_m_per_s=si["table_speed_m_per_s"],
                        omega_rad_per_s=si["omega_rad_per_s"], direction=s.direction)
        n = int(L.grind_pass_steps(native.C.byref(model), native.C.byref(p)))
        y0 = float(L.grind_pass_y_start(native.C.byref(model), native.C.byref(p)))
        jobs.append((s, p, n, y0))
        lines.append(f"pass = {_h(p.x_m)} {_h(p.z_m)} {_h(p.table_speed_m_per_s)} "
                     f"{_h(p.omega_rad_per_s)} {p.direction}")
    prog = cfg["programme"]
    amp = cfg["workpiece"]["initial_waviness_um"] * 1e-6
    ret = native.Return(prog["return_stroke_s"], prog["return_clearance_mm"] * 1e-3 + max(amp, 0.0))
    nret = int(L.grind_return_steps(native.C.byref(model), native.C.byref(ret)))
    if nret:   # absent when 0: the text (and its hash) of a programme without returns
        lines += [f"return.time_s = {_h(ret.time_s)}", f"return.clear_z_m = {_h(ret.clear_z_m)}"]
    returns = [nret if i + 1 < len(jobs) else 0 for i in range(len(jobs))]
    path = cfg["machine"]["file"]
    if path:
        from . import machine
        mf = machine.load(path)
        lines += [f"machine.method = {machine.METHODS[mf.method]}",
                  f"machine.diverge_limit_m = {_h(mf.diverge_limit_m)}",
                  "machine.D = " + " ".join(_h(x) for x in np.asarray(mf.D, float).ravel())]
        if mf.A is None and mf.A_csr is None:
            lines.append("machine.kind = modal")
            for md in mf.modes:
                res = np.asarray(md.get("residue", np.zeros((2, 2))), float).ravel()
                kind = 1 if "residue" in md else 0
                d = md.get("dir", (0.0, 0.0))
                vals = [machine.BODIES[md["body"]], kind, md["f_hz"], md["zeta"],
                        md.get("mass_kg", 0.0), d[0], d[1], *res]
                lines.append("mode = " + " ".join(_h(x) for x in vals))
        elif mf.A is not None:
            n = mf.A.shape[0]
            lines += ["machine.kind = dense", f"dense.n = {n}",
                      "dense.A = " + " ".join(_h(x) for x in np.asarray(mf.A, float).ravel()),
                      "dense.B = " + " ".join(_h(x) for x in np.asarray(mf.B, float).ravel()),
                      "dense.C = " + " ".join(_h(x) for x in np.asarray(mf.Cm, float).ravel())]
        else:
            ip, ix, v = mf.A_csr
            n = len(ip) - 1
            lines += ["machine.kind = sparse", f"sparse.n = {n}", f"sparse.nnz = {len(v)}",
                      "sparse.rowptr = " + " ".join(str(int(x)) for x in ip),
                      "sparse.colind = " + " ".join(str(int(x)) for x in ix),
                      "sparse.values = " + " ".join(_h(x) for x in np.asarray(v, float)),
                      "sparse.B = " + " ".join(_h(x) for x in np.asarray(mf.B, float).ravel()),
                      "sparse.C = " + " ".join(_h(x) for x in np.asarray(mf.Cm, float).ravel())]
    else:
        lines.append("machine.kind = none")
    lines += [f"effect = {line}" for line in cfgmod.effect_lines(cfg)]  # the registry's order
    if budget is not None:
        budget(model.nx, model.ny, sum(n for _, _, n, _ in jobs) + sum(returns),
               max([n for _, _, n, _ in jobs] + returns))
    heights = None
    if amp != 0:
        lam = cfg["workpiece"]["initial_waviness_wavelength_mm"] * 1e-3
        y = (np.arange(model.ny) + 0.5) * si["dy_m"]
        profile = amp * np.sin(2 * math.pi * y / lam)
        heights = np.ascontiguousarray(np.broadcast_to(profile, (model.nx, model.ny)),
                                       dtype=np.float64)
    text = "\n".join(lines) + "\n"
    if nret:
        try:   # the library's rules for a return between these strokes (grind_return_check)
            native.RunConf.from_text(text, "the run configuration").source(model).close()
        except native.GrindError as e:
            raise cfgmod.ConfigError(
                f"programme.return_stroke_s = {prog['return_stroke_s']:g}, "
                f"programme.return_clearance_mm = {prog['return_clearance_mm']:g}: {e}") from None
    run = {"si": si, "tau": tau, "ratio": ratio, "jobs": jobs, "returns": returns,
           "return_time_s": nret * si["dt_s"],
           "total_steps": sum(n for _, _, n, _ in jobs) + sum(returns),
           "nx": model.nx, "ny": model.ny}
    return text, run, heights


