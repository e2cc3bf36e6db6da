"""Pictures of an identification: measured vs modelled mean forces per pass (the paper's
Fig. 4) and every pass's normal force with the steady-state window that was averaged."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def forces_png(path: Path, res: dict) -> None:
    """Per pass: measured mean Fn and Ft (dots) and the fitted eq. 13 (crosses), the
    nominal-infeed fit too when there is one (triangles), outliers ringed; below, the
    relative residuals."""
    ps = res["passes"]
    k = np.arange(1, len(ps) + 1)
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(max(8, 0.22 * len(ps) + 3), 8.5), dpi=110,
                                     sharex=True, gridspec_kw={"height_ratios": [3, 3, 2]})
    nf = res.get("nominal_infeed_fit")
    for ax, key, name in ((a1, "fn", "Fn"), (a2, "ft", "Ft")):
        meas = np.array([p[f"{key}_mean_N"] for p in ps])
        model = np.array([p[f"{key}_model_N"] for p in ps])
        ax.plot(k, meas, "o", color="C0", ms=5, label=f"measured mean {name}")
        ax.plot(k, model, "x", color="C3", ms=7, mew=1.5,
                label=f"eq. 13, fitted ({res['infeed'].split(':')[0].lower()} infeed)")
        if nf:
            ax.plot(k, nf[f"{key}_model_N"], "^", mfc="none", color="0.45", ms=6,
                    label="eq. 13, fitted with the nominal infeed")
        out = np.array([p["outlier"] for p in ps], dtype=bool)
        if out.any():
            ax.plot(k[out], meas[out], "o", mfc="none", mec="red", ms=12, mew=1.5,
                    label="flagged outlier")
        ax.set_ylabel(f"{name} (N)")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
    c = int(round(100 * res["confidence"]))
    a1.set_title(f"K = {res['K_J_per_mm3']:.4g} +- {res['se_K_J_per_mm3']:.2g} J/mm^3, "
                 f"n = {res['n']:.4g} +- {res['se_n']:.2g}, mu = {res['mu']:.4g} +- "
                 f"{res['se_mu']:.2g} (se; {c} % CI in identify.json), {res['passes_used']} "
                 f"passes, {res['method']}", fontsize=9)
    a3.axhline(0, color="0.5", lw=0.8)
    a3.plot(k - 0.12, [100 * (math.exp(p["ln_fn"]) - 1) for p in ps], "s", color="C0", ms=4,
            label="Fn")
    a3.plot(k + 0.12, [100 * (math.exp(p["ln_ft"]) - 1) for p in ps], "D", color="C1", ms=4,
            label="Ft")
    a3.set_ylabel("measured / model - 1 (%)")
    a3.legend(loc="upper left", fontsize=8)
    a3.grid(alpha=0.3)
    a3.set_xticks(k)
    a3.set_xticklabels([p["pass"] for p in ps], rotation=90, fontsize=6)
    a3.set_xlabel("pass")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def windows_png(path: Path, usable, max_points: int = 400) -> None:
    """Small multiples: each pass's normal force (scaled to its plateau), its window
    shaded.  No tick labels: the figures are in identify.json; this shows the shapes."""
    n = len(usable)
    cols = min(8, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(1.8 * cols, 1.1 * rows + 0.5), dpi=90,
                             squeeze=False)
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.01, top=1 - 0.45 / (1.1 * rows + 0.5),
                        wspace=0.05, hspace=0.35)
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    for ax, u in zip(axes.ravel(), usable):
        lg, w = u.log, u.window
        step = max(1, len(lg.t_s) // max_points)
        ax.plot(lg.t_s[::step], lg.fn_N[::step] / w.plateau_N, color="C0", lw=0.6)
        ax.axvspan(w.t0_s, w.t1_s, color="C2", alpha=0.3, lw=0)
        ax.set_ylim(-0.1, 1.3)
        ax.set_title(lg.id, fontsize=6, pad=2)
    fig.suptitle("normal force per pass / its plateau; shaded: the steady-state window",
                 fontsize=9)
    fig.savefig(path)
    plt.close(fig)
