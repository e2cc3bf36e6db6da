"""What ./grind gap writes: the corrected model (model.toml, a ./grind sim config, and its
machine file), gap.json, and the pictures."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from . import views as V


def write_json(path: Path, obj) -> None:
    def default(o):
        if isinstance(o, (np.floating, np.integer)):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
        raise TypeError(type(o))
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(obj, indent=1, default=default, allow_nan=True) + "\n")
    os.replace(tmp, path)


def write_model(out: Path, meta: dict, effects: dict, k_scale: float, dy_mm: float,
                return_s: float | None) -> Path:
    """model.toml: the dataset's nominal model with the named effect and K's scale, on the
    workflow's wheel-wide strip, as `./grind sim --config model.toml` reads it."""
    import tomli_w
    from . import model
    mt = None if model.machine_file_of(meta) else model.machine_toml(meta)
    mfile = ""
    if mt is not None:
        (out / "machine.toml").write_text(mt)
        mfile = str((out / "machine.toml").resolve())
    nm = dict(meta["nominal_model"])
    nm["K_J_per_mm3"] = float(nm["K_J_per_mm3"]) * k_scale
    layer = model.config_layer({**meta, "nominal_model": nm}, dy_mm=dy_mm, effects=effects,
                               machine_file=mfile, return_stroke_s=return_s)
    layer["output"]["progress"] = False
    head = ("# The corrected model of ./grind gap (docs/gap.md): the dataset's nominal model, "
            "K scaled by\n# %.6f, with the effect it names; a ./grind sim config "
            "(./grind sim --config model.toml).\n" % k_scale)
    path = out / "model.toml"
    tmp = out / "model.toml.tmp"
    tmp.write_text(head + tomli_w.dumps(layer))
    os.replace(tmp, path)
    return path


def rerun(model_path: Path):
    """The corrected model run from its file exactly as ./grind sim --config reads it;
    its passes as model.SimPass."""
    from .. import config as cfgmod
    from .. import sim
    from . import model
    cfg = cfgmod.load([str(model_path)])
    res = sim.run(cfg, progress=False)
    return model.passes_of(res, cfg)


def _save(fig, ax, path: Path, xlabel: str, ylabel: str, title: str) -> None:
    import matplotlib.pyplot as plt
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def pictures(out: Path, ds, views0, before, after, pb, winner) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    name = winner.label if winner else "none"
    sig = pb.sigma_mean
    # residual along y, before and after
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for vs, lab, col in ((before, "nominal", "C3"), (after, f"corrected ({name})", "C0")):
        for i, v in enumerate(vs):
            lp = V.lowpass(v.residual(), v.rate_hz)
            m = v.steady
            ax.plot(v.y_mm[m], lp[m], color=col, lw=1, alpha=0.5 + 0.5 * (i == 0),
                    label=lab if i == 0 else None)
    ax.axhspan(-sig, sig, color="0.85", label="noise (1 sd, 10 Hz)")
    _save(fig, ax, out / "residual_y.png", "table position y (mm)",
          "Fn residual, 10 Hz low-pass (N)",
          f"{ds.name}: measured - simulated along the table (every pass)")
    # across passes
    fig, ax = plt.subplots(figsize=(6, 4))
    for vs, lab, col in ((before, "nominal", "C3"), (after, f"corrected ({name})", "C0")):
        mv = V.mean_view(vs, sigma=sig)
        ps = np.unique(mv.pass_index)
        means = [mv.value[mv.pass_index == k].mean() for k in ps]
        err = [sig / math.sqrt((mv.pass_index == k).sum()) for k in ps]
        ax.errorbar(ps, means, yerr=err, marker="o", color=col, label=lab, capsize=3)
    ax.axhline(0, color="0.5", lw=0.8)
    _save(fig, ax, out / "residual_passes.png", "pass", "mean Fn residual (N)",
          f"{ds.name}: residual across passes")
    # in frequency: the residual's spectrum, and the log ratio measured/simulated with grit
    # noise (the spectrum view) where the library has grit
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(9, 7))
    for vs, lab, col in ((before, "nominal", "C3"), (after, f"corrected ({name})", "C0")):
        ps_all = []
        for v in vs:
            r = v.residual()[v.steady]
            if len(r) > 64:
                f, p, _ = V.psd(r, v.rate_hz, seg_s=0.25)
                ps_all.append(p)
        if ps_all:
            ax.semilogy(f, np.mean(ps_all, axis=0), color=col, lw=1, label=lab)
    ax.axvline(views0[0].wheel_hz, color="0.5", ls=":", label="wheel frequency")
    ax.set_xlim(0, min(800, views0[0].rate_hz / 2))
    ax.set_ylabel("Fn residual PSD (N²/Hz)")
    ax.set_title(f"{ds.name}: residual spectrum (top), log PSD ratio held out (bottom)")
    ax.legend(fontsize=8)
    if pb.has_grit():
        f = pb._band_freqs()
        effects = {winner.name: winner.effect_keys()} if winner is not None else {}
        for eff, lab, col in (({}, "nominal", "C3"), (effects, f"corrected ({name})", "C0")):
            z = pb.spectral_residual(eff, 1) * pb.spec_sd
            if len(z) == len(f):
                ax2.plot(f, z, color=col, lw=1, marker=".", label=lab)
        ax2.axhspan(-pb.spec_sd, pb.spec_sd, color="0.85", label="scatter (1 sd)")
    _save(fig, ax2, out / "residual_spectrum.png", "frequency (Hz)",
          "ln(measured / simulated PSD)", "")
    # overlay
    fig, ax = plt.subplots(figsize=(10, 4.5))
    for i, (v0, v1) in enumerate(zip(before, after)):
        ax.plot(v0.t_s, V.lowpass(v0.meas["fn"], v0.rate_hz), color="k", lw=1,
                label="measured" if i == 0 else None)
        ax.plot(v0.t_s, V.lowpass(v0.sim["fn"], v0.rate_hz), color="C3", lw=1, ls="--",
                label="nominal" if i == 0 else None)
        ax.plot(v1.t_s, V.lowpass(v1.sim["fn"], v1.rate_hz), color="C0", lw=1,
                label=f"corrected ({name})" if i == 0 else None)
    ax.set_xlabel("time (s, the dataset's clock)")
    ax.set_ylabel("Fn, 10 Hz low-pass (N)")
    ax.set_title(f"{ds.name}: measured, nominal and corrected normal force")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "overlay.png", dpi=110)
    plt.close(fig)
