"""./grind gap: one dataset's analysis from end to end, and several on Dask.

analyse(path, out):
  1. read and check the dataset (dataset.read), clean it (chain.clean: offsets, drift,
     spikes);
  2. simulate its passes on the nominal model of its metadata (model.simulate; the return
     strokes last what the dataset's clock says), through the same measurement chain;
  3. localise the gap in every view against the noise measured from the data (findings);
  4. fit every candidate effect with the simulator in the loop on the training blocks,
     score it on the held-out blocks (candidates.Problem);
  5. name the winner, or none; write model.toml (the corrected model, a ./grind sim
     config), rerun it at the fine grid, and report the held-out gap before and after
     (gap.json) with pictures (report.py).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

from . import candidates as CA
from . import views as V

FIT_DY_MM = 0.04        # the fits' grid along the table (the mean-force views are mesh-independent)
FINAL_DY_MM = 0.01      # the corrected model's rerun
# The decision: a candidate is named only if it lowers the held-out chi-square (noise
# units) of the nominal model, its K recalibrated, by at least MIN_DCHI2 plus a penalty of
# PENALTY per parameter it adds, and removes at least MIN_FRACTION of the held-out excess
# over the noise.
MIN_DCHI2 = 16.0
PENALTY = 2.0
MIN_FRACTION = 0.5


def _findings(pb: CA.Problem, views0: list[V.PassView]) -> list[dict]:
    """The gap localised, nominal model as given (K unchanged), each view against noise."""
    out = []
    meta = pb.meta
    L = float(meta["workpiece"]["length_y_mm"])
    mv = V.mean_view(views0, sigma=pb.sigma_mean)
    sig = pb.sigma_mean
    if len(mv.value):
        s = (mv.y_mm - L / 2) / (L / 2)
        # along the table: level, trend and curvature of the 10 Hz residual
        X = np.column_stack([np.ones_like(s), s, s ** 2 - 1.0 / 3.0])
        c, *_ = np.linalg.lstsq(X, mv.value, rcond=None)
        cov = np.linalg.inv(X.T @ X) * sig ** 2
        se = np.sqrt(np.diag(cov))
        for name, i, unit in (("level", 0, "N"), ("trend along y (per half length)", 1, "N"),
                              ("curvature along y (s^2 - 1/3)", 2, "N")):
            z = c[i] / se[i]
            out.append({"view": "mean force along y", "what": name, "value_N": float(c[i]),
                        "stderr_N": float(se[i]), "z": float(z), "significant": bool(abs(z) > 3),
                        "words": f"{name}: {c[i]:+.3g} N ({z:+.1f} x its noise)"})
        # across passes
        ps = np.unique(mv.pass_index)
        if len(ps) > 1:
            means = np.array([mv.value[mv.pass_index == k].mean() for k in ps])
            ses = np.array([sig / math.sqrt((mv.pass_index == k).sum()) for k in ps])
            slope, icpt = np.polyfit(ps, means, 1)
            se_s = sig / math.sqrt(np.sum((mv.pass_index - mv.pass_index.mean()) ** 2))
            z = slope / se_s
            out.append({"view": "per-pass means", "what": "trend over passes",
                        "pass_means_N": means.tolist(), "stderr_N": ses.tolist(),
                        "slope_N_per_pass": float(slope), "z": float(z),
                        "significant": bool(abs(z) > 3),
                        "words": "pass means " + ", ".join(f"{m:+.2f}" for m in means)
                                 + f" N: {slope:+.3g} N per pass ({z:+.1f} x noise)"})
        # the rise after entry: first fifth of each pass's steady part against the rest
        early = np.zeros(len(mv.value), bool)
        for k in ps:
            m = mv.pass_index == k
            t = mv.t_rel_s[m]
            early[np.flatnonzero(m)] = t <= t.min() + 0.2 * (t.max() - t.min())
        if early.any() and (~early).any():
            d = mv.value[~early].mean() - mv.value[early].mean()
            se_d = sig * math.sqrt(1 / early.sum() + 1 / (~early).sum())
            z = d / se_d
            out.append({"view": "rise within a pass", "what": "later minus first fifth",
                        "value_N": float(d), "z": float(z), "significant": bool(abs(z) > 3),
                        "words": f"the residual rises by {d:+.3g} N after the first fifth of "
                                 f"the pass ({z:+.1f} x noise)"})
    # the wheel's line
    amps = [abs(V.lockin(v, v.residual(), v.wheel_hz)) for v in views0]
    noise = [V.line_noise(v, v.residual(), v.wheel_hz) for v in views0]
    a, n = float(np.sqrt(np.mean(np.square(amps)))), float(np.sqrt(np.mean(np.square(noise))))
    out.append({"view": "spectrum", "what": f"line at the wheel frequency {views0[0].wheel_hz:.2f} Hz",
                "amplitude_N": a, "noise_N": n, "z": a / n if n > 0 else math.inf,
                "significant": bool(a > 4 * n),
                "words": f"line at {views0[0].wheel_hz:.2f} Hz: {a:.3g} N against {n:.3g} N of noise"})
    return out


def decide(base: CA.Fit, fits: list[CA.Fit]) -> tuple[CA.Fit | None, list[dict]]:
    """Scores every candidate against the recalibrated nominal model in its own view;
    returns the winner (None: none) and the scored table."""
    table = []
    best = None
    for f in fits:
        if f.view not in base.extra:
            continue
        b_chi, b_n, _ = base.extra[f.view]
        d = b_chi - f.heldout_chi2
        excess = max(b_chi - b_n, 1e-9)
        f.score = f.heldout_chi2 - b_chi + PENALTY * f.n_params   # < 0: better than none
        ok = d >= MIN_DCHI2 + PENALTY * f.n_params and d >= MIN_FRACTION * excess
        table.append({"name": f.name, "label": f.label, "view": f.view, "delta_chi2": d,
                      "score": f.score, "significant": bool(ok)})
        if ok and (best is None or f.score < best.score):
            best = f
    return best, table


def analyse(path: str | Path, out: str | Path, *, chain=None, dataset=None,
            fit_dy_mm: float = FIT_DY_MM, final_dy_mm: float = FINAL_DY_MM,
            config_files=(), machine_file: str | None = None, log=None) -> dict:
    from . import compare, report
    if chain is None:
        from . import chain
    if dataset is None:
        from . import dataset
    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    t_start = time.monotonic()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ds = dataset.read(path)
    if config_files or machine_file:     # the user's nominal model over the metadata's
        from . import model as _model
        ds.meta = _model.with_overrides(ds.meta, config_files, machine_file)
    cleaned = chain.clean(ds)
    log(f"gap: {ds.name}: {len(ds.passes)} pass(es) at {ds.rate_hz:g} Hz, read and cleaned")
    from . import model
    first = model.simulate(ds.meta, {}, dy_mm=fit_dy_mm)
    gaps = compare.contact_gaps(ds, first)
    return_s = float(np.mean(gaps)) if gaps else None
    pb = CA.Problem(ds, cleaned, chain, dy_mm=fit_dy_mm, return_s=return_s)
    views0 = pb.views({}, 1.0)
    findings = _findings(pb, views0)
    # the nominal model as given, on the held-out blocks
    gap_before = {v: pb.gap(v, views0, 1) for v in ("mean", "line")}
    base = pb.fit_nominal()
    if pb.has_grit():               # the spectrum's shape, the nominal model's (training fold)
        lr = pb.spectral_residual({}, 0) * pb.spec_sd
        f = pb._band_freqs()
        g, n = CA.spectrum_gap(lr), pb.spec_sd / math.sqrt(CA.SPEC_GAP_BINS)
        nb = len(lr) // CA.SPEC_GAP_BINS * CA.SPEC_GAP_BINS
        if nb:
            m = lr[:nb].reshape(-1, CA.SPEC_GAP_BINS).mean(axis=1)
            fc = f[:nb].reshape(-1, CA.SPEC_GAP_BINS).mean(axis=1)
            i = int(np.argmax(np.abs(m)))
            findings.append({
                "view": "spectrum", "what": "log PSD ratio measured/simulated (with grit)",
                "rms_log_ratio": g, "noise": n, "z": g / n, "significant": bool(g > 2 * n),
                "largest_at_Hz": float(fc[i]), "largest_log_ratio": float(m[i]),
                "words": f"the spectrum's shape departs by {g:.2f} (RMS of the log ratio at "
                         f"62.5 Hz resolution) against {n:.2f} of scatter, most at "
                         f"{fc[i]:.0f} Hz ({m[i]:+.2f})"})
    fits = []
    for spec in CA.spec_list(ds.meta):
        t0 = time.monotonic()
        try:
            f = pb.fit(spec)
        except Exception as e:           # a candidate that cannot be fitted is reported
            log(f"gap: {ds.name}: candidate {spec.label or spec.name} failed: {e}")
            continue
        fits.append(f)
        log(f"gap: {ds.name}: {f.label}: held-out chi2 {f.heldout_chi2:.1f} "
            f"(none: {base.extra[f.view][0]:.1f}), {f.evaluations} simulations, "
            f"{time.monotonic() - t0:.1f} s")
    winner, table = decide(base, fits)
    verdict = winner.name if winner else "none"
    view = winner.view if winner else "mean"
    # the corrected model, written and rerun from its file at the fine grid
    effects = {winner.name: winner.effect_keys()} if winner else {}
    k_scale = winner.k_scale if winner else 1.0
    model_path = report.write_model(out, ds.meta, effects, k_scale, final_dy_mm,
                                    return_s)
    final = report.rerun(model_path)
    masks = pb.masks
    views_after = compare.views_of(ds, cleaned, final, chain, masks)
    nominal_fine = model.simulate(ds.meta, {}, dy_mm=final_dy_mm, return_stroke_s=return_s)
    views_before = compare.views_of(ds, cleaned, nominal_fine, chain, masks)
    if view == "spectrum":      # of the simulation with grit noise, at the fits' K
        g_before = pb.gap(view, None, 1, {})
        g_after = pb.gap(view, None, 1, effects)
        noise_floor = pb.spec_sd / math.sqrt(CA.SPEC_GAP_BINS)  # the estimate's own scatter
    else:
        g_before = pb.gap(view, views_before, 1)
        g_after = pb.gap(view, views_after, 1)
        noise_floor = pb.sigma_mean if view == "mean" else float(
            np.sqrt(np.mean(np.square(pb.sigma_line))))
    result = {
        "dataset": str(path), "name": ds.name, "kind": ds.kind, "verdict": verdict,
        "winner_label": winner.label if winner else None,
        "view": {"mean": "10 Hz mean force (Fn), held-out blocks",
                 "line": "line at the wheel frequency (Fn, Ft), held-out blocks",
                 "spectrum": "log PSD ratio measured/simulated (Fn) over "
                             f"{V.SPEC_BAND_HZ[0]:g}-{V.SPEC_BAND_HZ[1]:g} Hz, held-out segments"}[view],
        "gap_before": g_before, "gap_after": g_after, "noise_floor": noise_floor,
        "gap_unit": "1 (log ratio)" if view == "spectrum" else "N",
        "k_scale": k_scale,
        "nominal_k_recalibrated": base.k_scale,
        "return_stroke_s": return_s,
        "candidates": [{
            "name": f.name, "label": f.label, "view": f.view,
            "params": f.params, "fixed": f.fixed, "stderr": f.stderr, "k_scale": f.k_scale,
            "heldout_chi2": f.heldout_chi2, "n_heldout": f.n_heldout,
            "gap_after": f.gap_after, "score": f.score, "simulations": f.evaluations,
            "significant": next(t["significant"] for t in table if t["label"] == f.label),
        } for f in fits],
        "none": {"heldout_chi2": {k: v[0] for k, v in base.extra.items()},
                 "n_heldout": {k: v[1] for k, v in base.extra.items()},
                 "gap": {k: v[2] for k, v in base.extra.items()}},
        "gap_before_nominal_as_given": gap_before,
        "findings": findings,
        "decision": {"min_delta_chi2": MIN_DCHI2, "penalty_per_param": PENALTY,
                     "min_fraction_of_excess": MIN_FRACTION},
        "model": str(model_path),
        "simulations": pb.evaluations,
        "wall_s": None,
    }
    report.pictures(out, ds, views0, views_before, views_after, pb, winner)
    result["wall_s"] = round(time.monotonic() - t_start, 2)
    report.write_json(out / "gap.json", result)
    unit = "" if view == "spectrum" else " N"
    log(f"gap: {ds.name}: verdict {verdict}; held-out gap {g_before:.3g} -> {g_after:.3g}{unit} "
        f"(noise {noise_floor:.3g}{unit}); {result['wall_s']:.1f} s")
    return result
