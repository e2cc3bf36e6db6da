"""Candidate effects: how each is parameterised, started from its signature, fitted with
the simulator in the loop and scored on held-out data.

Each candidate is one of the library's effects ([effects.NAME]) with the parameters the
workflow fits; every model, the nominal one included, also fits a scale on the force
model's K (the specific energy's constant, eq. 13): two implementations of the same
paper, or a K identified on other passes, differ by a few per mille in the mean force,
far above the noise of a pass mean, and without this nuisance every mismatch of level
would be taken for an effect.  The scale has a prior: K is known to K_PRIOR (a
relative standard uncertainty, what an identification on static passes gives), so that
it takes up a mismatch of level but not an effect that builds up over a campaign (wheel
wear, which lowers the force pass after pass much as a smaller K would).  Parameters are fitted in transformed coordinates (logs of
positive scales) by scipy's least_squares on the training blocks of the candidate's view,
each sample divided by the view's noise level; the start is the signature's own estimate
(the effect's response at a reference parameter, scaled by least squares onto the
residual, for each value of a coarse grid of its time constant or shape).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy import optimize

from . import views as V


@dataclass
class Fit:
    name: str
    view: str
    params: dict[str, float]                      # the effect's keys, their units
    stderr: dict[str, float]
    k_scale: float
    train_chi2: float
    heldout_chi2: float
    n_heldout: int
    n_params: int
    gap_after: float                              # held-out RMS in the view's unit
    evaluations: int
    fixed: dict = field(default_factory=dict)     # keys not fitted (profile, wheel mass)
    score: float = math.nan
    label: str = ""                               # "compliance (ends)": name and fixed keys
    views: list | None = None                     # its simulation's PassViews (mean, line)
    extra: dict = field(default_factory=dict)     # the nominal's held-out figures per view

    def effect_keys(self) -> dict:
        return {**self.fixed, **self.params}


@dataclass
class Spec:
    """One candidate: its effect, its view, its fitted keys with their transforms."""
    name: str
    view: str
    keys: list[str]
    to_x: list[Callable[[float], float]]
    from_x: list[Callable[[float], float]]
    fixed: dict = field(default_factory=dict)
    label: str = ""


LOG = (math.log, math.exp)
K_PRIOR = 0.005
NOISE_FLOOR = 1e-3    # relative: the views' noise is at least this share of the mean force
# the spectrum view's simulations: grit noise as a real process has it (the specific
# energy fluctuating as a unit Ornstein-Uhlenbeck process; its level is a nuisance fitted
# with the white floor, so GRIT_SIGMA only sets the simulation's), with fixed seeds so that
# the fit's objective is smooth in the parameters (common random numbers)
GRIT_SIGMA = 0.08
GRIT_TAU_S = 2e-4
GRIT_SEEDS = (11, 12)


def spec_list(meta: dict) -> list[Spec]:
    mass = meta.get("wheel", {}).get("mass_kg")
    fixed = {"wheel_mass_kg": float(mass)} if mass else {}   # else the library's default
    return [
        Spec("thermal", "mean", ["gain_um_per_kW", "tau_s"], [LOG[0]] * 2, [LOG[1]] * 2),
        Spec("wear", "mean", ["G_ratio"], [LOG[0]], [LOG[1]]),
        Spec("droop", "mean", ["rpm_per_Nm", "tau_s"], [LOG[0]] * 2, [LOG[1]] * 2),
        Spec("compliance", "mean", ["k_N_per_um"], [LOG[0]], [LOG[1]],
             fixed={"profile": "middle"}, label="compliance (middle)"),
        Spec("compliance", "mean", ["k_N_per_um"], [LOG[0]], [LOG[1]],
             fixed={"profile": "ends"}, label="compliance (ends)"),
        Spec("mode", "spectrum", ["f_Hz", "zeta", "k_N_per_um"], [LOG[0]] * 3, [LOG[1]] * 3),
        Spec("unbalance", "line", ["eccentricity_um", "phase_deg"],
             [LOG[0], lambda v: v], [LOG[1], lambda v: v], fixed=fixed),
    ]


def effect_params(spec: Spec, values: dict[str, float], meta: dict) -> dict:
    """The library's [effects.NAME] keys for a candidate's fitted values."""
    p = {**spec.fixed}
    if spec.name == "droop":      # tau = J d (d in rad/s per N m): J = tau / d
        d = values["rpm_per_Nm"]
        p["rpm_per_Nm"] = d
        p["inertia_kg_m2"] = values["tau_s"] / (d * 2 * math.pi / 60.0)
    elif spec.name == "unbalance":
        p["eccentricity_um"] = values["eccentricity_um"]
        p["phase_deg"] = (values["phase_deg"] + 180.0) % 360.0 - 180.0
    else:
        p.update(values)
    return p


# Reference parameters for the signature's estimate, and the grid of each candidate's
# time constant (s) or nothing.
REFERENCE = {
    "thermal": ({"gain_um_per_kW": 1.0}, "tau_s", (0.3, 1.0, 3.0, 10.0)),
    "wear": ({"G_ratio": 10.0}, None, (None,)),
    "droop": ({"rpm_per_Nm": 5.0}, "tau_s", (0.1, 0.3, 1.0, 3.0)),
    "compliance": ({"k_N_per_um": 200.0}, None, (None,)),
}
# how each reference parameter's amplitude scales: the effect ~ a * value (a > 0 scales
# the value), or ~ a / value
AMPLITUDE = {"gain_um_per_kW": 1, "G_ratio": -1, "rpm_per_Nm": 1, "k_N_per_um": -1}


SPEC_GAP_BINS = 8      # the spectrum's gap: the log ratio at 8 x 7.8 = 62.5 Hz resolution


def spectrum_gap(log_ratio: np.ndarray) -> float:
    """The RMS over the band of the log spectral ratio averaged over SPEC_GAP_BINS
    adjacent bins (a Welch-like resolution of 62.5 Hz: a mode's signature is broad, the
    estimate's own scatter falls by sqrt(SPEC_GAP_BINS))."""
    n = len(log_ratio) // SPEC_GAP_BINS * SPEC_GAP_BINS
    if n == 0:
        return 0.0
    m = log_ratio[:n].reshape(-1, SPEC_GAP_BINS).mean(axis=1)
    return float(np.sqrt(np.mean(m ** 2)))


class Problem:
    """A dataset, its cleaned passes and the simulator, for the fits."""

    def __init__(self, ds, cleaned, chain, *, dy_mm: float, return_s: float | None,
                 nblocks: int = 8, spec_dy_mm: float = 0.02):
        self.ds, self.cleaned, self.chain = ds, cleaned, chain
        self.spec_dy_mm = spec_dy_mm
        self._meas_psd: dict = {}
        # the fits' coarse grid keeps eq. 11's filter below its cell frequency
        vw = float(ds.meta["operating_point"]["table_speed_m_per_min"]) / 60.0
        self.keep_hz = min(200.0, vw / (dy_mm * 1e-3) / 10.0)
        self.spec_keep_hz = min(600.0, vw / (spec_dy_mm * 1e-3) / 10.0)
        self.meta = ds.meta
        self.dy_mm, self.return_s, self.nblocks = dy_mm, return_s, nblocks
        self.evaluations = 0
        self.cache: dict = {}
        self.masks = None
        nominal = self.views({}, 1.0)
        self.masks = [(v.steady, v.contact) for v in nominal]
        self.nominal = nominal
        mv = V.mean_view(nominal, nblocks=nblocks)
        # a floor under the measured noise: two discretisations of one model (a simulator
        # run's own grid against the fits' strip) agree to about NOISE_FLOOR of the force,
        # so a noise-free input must not make that difference a finding
        f_mean = float(np.mean([np.mean(np.abs(v.meas["fn"][v.steady])) for v in nominal
                                if v.steady.any()] or [0.0]))
        self.force_floor = NOISE_FLOOR * f_mean
        self.sigma_mean = max(mv.sigma, self.force_floor)
        # the line's noise from the whole steady part (a lock-in beside the wheel frequency;
        # the alternating blocks' own sidelobes would leak the line into its neighbours),
        # for half of it
        self.sigma_line = [max(V.line_noise(v, v.residual(), v.wheel_hz) * math.sqrt(2.0),
                               self.force_floor) for v in nominal]

    # ---- the simulator in the loop --------------------------------------------------
    def simulate(self, effects: dict, k_scale: float, dy_mm: float | None = None,
                 first_only: bool = False):
        from . import model
        dy_mm = self.dy_mm if dy_mm is None else dy_mm
        key = (repr(sorted((k, tuple(sorted(v.items()))) for k, v in effects.items())),
               round(k_scale, 12), dy_mm, first_only)
        if key in self.cache:
            return self.cache[key]
        meta = dict(self.meta)
        nm = dict(meta["nominal_model"])
        nm["K_J_per_mm3"] = float(nm["K_J_per_mm3"]) * k_scale
        meta["nominal_model"] = nm
        if first_only:
            meta["passes"] = {**meta.get("passes", {}), "n_passes": 1}
        self.evaluations += 1
        sp = model.simulate(meta, effects, dy_mm=dy_mm, return_stroke_s=self.return_s,
                            keep_hz=self.keep_hz if dy_mm == self.dy_mm else self.spec_keep_hz)
        if len(self.cache) > 64:
            self.cache.clear()
        self.cache[key] = sp
        return sp

    def views(self, effects: dict, k_scale: float, dy_mm: float | None = None,
              first_only: bool = False) -> list[V.PassView]:
        from . import compare
        return compare.views_of(self.ds, self.cleaned,
                                self.simulate(effects, k_scale, dy_mm, first_only),
                                self.chain, self.masks)

    # ---- the spectrum: the simulation with grit noise beside the measured spectrum -----
    def spectral_residual(self, effects: dict, parity: int, seeds=None) -> np.ndarray:
        """z of the log spectral ratio over the band, of the first pass (a structural
        mode is the same in every pass; the rest of a campaign would only cost time)."""
        seeds = GRIT_SEEDS if seeds is None else seeds
        key = parity
        if key not in self._meas_psd:
            self._meas_psd[key] = [V.fold_psd(v, v.meas["fn"], parity) for v in self.nominal[:1]]
        meas = self._meas_psd[key]
        pm, ps, bands, km, ks = [], [], [], 0, 0
        for seed in seeds:
            eff = dict(effects)
            eff["grit"] = {"sigma": GRIT_SIGMA, "tau_s": GRIT_TAU_S, "seed": seed}
            pv = self.views(eff, self.k_nominal, self.spec_dy_mm, first_only=True)[:1]
            for i, v in enumerate(pv):
                f, p, k = V.fold_psd(v, v.sim["fn"], None)
                if f is None or meas[i][0] is None:
                    continue
                if seed == seeds[0]:
                    pm.append(meas[i][1])
                    bands.append(V.spectrum_band(f, v.rate_hz, v.wheel_hz))
                    ps.append(p / len(seeds))
                    km += meas[i][2]
                else:
                    ps[i] = ps[i] + p / len(seeds)
                ks += k
        if not pm:
            return np.zeros(0)
        kmean, ksim = km // len(pm), ks // len(pm)
        self.spec_sd = math.sqrt(1.0 / max(kmean, 1) + 1.0 / max(ksim, 1))
        return V.spectral_z(pm, ps, kmean, ksim, bands)

    def entry_residual(self, effects: dict) -> np.ndarray:
        """The first pass's entry transient (from 10 ms before the first contact to 150 ms
        after it), band-passed to the spectrum's band: the entry's step excites the
        structure, and its ring-down carries a mode's frequency and damping; sampled at the
        band's Nyquist interval, divided by the band-passed residual's level over the
        steady part (grit and amplifier noise).  Simulated without grit (deterministic)."""
        from scipy import signal
        v0 = self.nominal[0]
        hi = min(V.SPEC_BAND_HZ[1], 0.8 * v0.rate_hz / 2)
        sos = signal.butter(4, [V.SPEC_BAND_HZ[0] / (v0.rate_hz / 2), hi / (v0.rate_hz / 2)],
                            btype="band", output="sos")
        v = self.views(effects, self.k_nominal, self.spec_dy_mm, first_only=True)[0]
        r = signal.sosfiltfilt(sos, v.residual())
        c = np.flatnonzero(v0.contact)
        t0 = v0.t_s[c[0]]
        win = (v0.t_s >= t0 - 0.01) & (v0.t_s < t0 + 0.15)
        step = max(1, int(v0.rate_hz / (2 * hi)))
        if not hasattr(self, "_entry_sigma"):
            rn = signal.sosfiltfilt(sos, self.nominal[0].residual())
            self._entry_sigma = float(np.std(rn[v0.steady])) or 1.0
        return r[win][::step] / self._entry_sigma

    def _fit_mode(self, spec: "Spec") -> "Fit":
        ev0 = self.evaluations
        base = self.spectral_residual({}, 0)
        # the signature: the mode's frequency from a coarse grid (the coupled system's peak
        # of the spectral ratio is not at the mode's own frequency), one seed
        best = None
        for f0 in np.geomspace(80.0, 500.0, 8):
            for k0 in (45.0, 90.0, 180.0):
                vals = {"f_Hz": float(f0), "zeta": 0.03, "k_N_per_um": k0}
                try:
                    r = np.concatenate([self.spectral_residual({"mode": vals}, 0, GRIT_SEEDS[:1]),
                                        self.entry_residual({"mode": vals})])
                except Exception:       # softer than the machine: refused by the library
                    continue
                c = float(r @ r)
                if best is None or c < best[0]:
                    best = (c, vals)
        vals0 = best[1] if best else {"f_Hz": f0, "zeta": 0.03, "k_N_per_um": 100.0}
        x0 = [math.log(vals0[k]) for k in spec.keys]

        def values(x):
            return {k: math.exp(x[i]) for i, k in enumerate(spec.keys)}

        n = len(base)

        n += len(self.entry_residual({}))

        def res(x):       # the training fold's spectrum and the entry transient
            try:
                e = {"mode": values(x)}
                return np.concatenate([self.spectral_residual(e, 0), self.entry_residual(e)])
            except Exception:
                return np.full(n, 30.0)

        sol = optimize.least_squares(res, x0, diff_step=1e-2, max_nfev=20, xtol=1e-3,
                                     ftol=1e-3)
        vals = values(sol.x)
        J = sol.jac
        s2 = max(1.0, float(np.sum(sol.fun ** 2)) / max(1, len(sol.fun) - 3))
        try:
            cov = np.linalg.inv(J.T @ J) * s2
            se = {k: vals[k] * math.sqrt(max(cov[i, i], 0)) for i, k in enumerate(spec.keys)}
        except np.linalg.LinAlgError:
            se = {k: math.inf for k in spec.keys}
        r_ho = self.spectral_residual({"mode": vals}, 1)
        f = Fit("mode", "spectrum", vals, se, self.k_nominal, float(np.sum(sol.fun ** 2)),
                float(np.sum(r_ho ** 2)), len(r_ho), 3,
                spectrum_gap(r_ho * self.spec_sd), self.evaluations - ev0)
        f.label = "mode"
        f.views = None
        return f

    def _band_freqs(self) -> np.ndarray:
        out = []
        for v in self.nominal:
            f, p, k = V.fold_psd(v, v.meas["fn"], 0)
            if f is not None:
                out.append(f[V.spectrum_band(f, v.rate_hz, v.wheel_hz)])
        return np.concatenate(out) if out else np.zeros(0)

    def line_mask(self, v: V.PassView, parity: int) -> np.ndarray:
        idx = np.flatnonzero(v.steady)
        m = np.zeros_like(v.steady)
        if len(idx) == 0:
            return m
        t0, t1 = v.t_s[idx[0]], v.t_s[idx[-1]]
        blk = np.minimum(self.nblocks - 1,
                         ((v.t_s - t0) / max(t1 - t0, 1e-9) * self.nblocks).astype(int))
        m[idx] = (blk[idx] % 2) == parity
        return m

    # ---- residual vectors of the views ----------------------------------------------
    def mean_residual(self, pv: list[V.PassView], parity: int) -> np.ndarray:
        mv = V.mean_view(pv, nblocks=self.nblocks, sigma=self.sigma_mean)
        sel = (mv.block % 2) == parity
        return mv.value[sel] / self.sigma_mean

    def line_residual(self, pv: list[V.PassView], parity: int) -> np.ndarray:
        out = []
        for v, s in zip(pv, self.sigma_line):
            a = V.lockin(v, v.residual(), v.wheel_hz, self.line_mask(v, parity))
            out += [a.real / s, a.imag / s]
        return np.asarray(out)

    def residual(self, view: str, pv, parity: int) -> np.ndarray:
        return self.mean_residual(pv, parity) if view == "mean" else self.line_residual(pv, parity)

    def gap(self, view: str, pv, parity: int, effects: dict | None = None) -> float:
        """The held-out gap in the view's unit: RMS of the 10 Hz residual (N), the RMS
        over passes of the line's amplitude (N), or the RMS of the log spectral ratio over
        the band (1; of the simulation with `effects` and grit)."""
        if view == "spectrum":
            z = self.spectral_residual(effects or {}, parity)
            return spectrum_gap(z * self.spec_sd)
        r = self.residual(view, pv, parity)
        if view == "mean":
            return float(np.sqrt(np.mean(r ** 2)) * self.sigma_mean)
        s = np.repeat(self.sigma_line, 2)
        amp2 = (r * s) ** 2
        return float(np.sqrt(np.sum(amp2) / len(self.sigma_line)))

    @staticmethod
    def has_grit() -> bool:
        from .. import native
        return any(e.name == "grit" for e in native.effects()) and any(
            e.name == "mode" for e in native.effects())

    # ---- the nominal model, K recalibrated -----------------------------------------
    def fit_nominal(self) -> Fit:
        def res(x):
            return np.append(self.mean_residual(self.views({}, math.exp(x[0])), 0),
                             x[0] / K_PRIOR)
        sol = optimize.least_squares(res, [0.0], diff_step=1e-3, x_scale=[0.01])
        ks = math.exp(sol.x[0])
        self.k_nominal = ks       # the spectrum's simulations below run at it
        pv = self.views({}, ks)
        out = {}
        for view in ("mean", "line"):
            r_ho = self.residual(view, pv, 1)
            out[view] = (float(np.sum(r_ho ** 2)), len(r_ho), self.gap(view, pv, 1))
        if self.has_grit():
            r_ho = self.spectral_residual({}, 1)
            out["spectrum"] = (float(np.sum(r_ho ** 2)), len(r_ho),
                               spectrum_gap(r_ho * self.spec_sd))
        self.nominal_calibrated = pv
        f = Fit("none", "mean", {}, {}, ks, float(np.sum(sol.fun ** 2)), out["mean"][0],
                out["mean"][1], 1, out["mean"][2], self.evaluations)
        f.extra = out
        return f

    # ---- a candidate --------------------------------------------------------------
    def fit(self, spec: Spec) -> Fit:
        if spec.view == "spectrum" and not self.has_grit():
            raise RuntimeError("this build of libgrind has no grit or mode effect")
        if spec.view == "spectrum":
            return self._fit_mode(spec)
        if spec.view == "line":
            return self._fit_line(spec)
        return self._fit_mean(spec)

    def _start_mean(self, spec: Spec) -> tuple[dict, float]:
        """The signature's estimate: for each grid value of the time constant, the
        effect's response at the reference amplitude scaled onto the training residual."""
        ref, grid_key, grid = REFERENCE[spec.name]
        base = self.mean_residual(self.views({}, self.k_nominal), 0)
        best = None
        for g in grid:
            vals = dict(ref)
            if grid_key:
                vals[grid_key] = g
            pv = self.views({spec.name: effect_params(spec, vals, self.meta)}, self.k_nominal)
            resp = base - self.mean_residual(pv, 0)   # the effect's response, noise units
            denom = float(resp @ resp)
            if denom <= 0:
                continue
            a = float(resp @ base) / denom
            chi = float(np.sum((base - a * resp) ** 2))
            if a > 0 and (best is None or chi < best[0]):
                best = (chi, a, vals)
        if best is None:
            return dict(ref, **({grid_key: grid[len(grid) // 2]} if grid_key else {})), 0.0
        chi, a, vals = best
        start = dict(vals)
        for k, v in ref.items():
            start[k] = v * a if AMPLITUDE[k] > 0 else v / a
        return start, a

    def _fit_mean(self, spec: Spec) -> Fit:
        ev0 = self.evaluations
        start, amp = self._start_mean(spec)
        x0 = [spec.to_x[i](start[k]) for i, k in enumerate(spec.keys)] + [math.log(self.k_nominal)]

        def values(x):
            return {k: spec.from_x[i](x[i]) for i, k in enumerate(spec.keys)}

        def res(x):
            try:
                pv = self.views({spec.name: effect_params(spec, values(x), self.meta)},
                                math.exp(x[-1]))
            except Exception:          # a parameter outside the library's range
                return np.full(self._ntrain + 1, 1e3)
            return np.append(self.mean_residual(pv, 0), x[-1] / K_PRIOR)

        self._ntrain = len(self.mean_residual(self.nominal, 0))
        sol = optimize.least_squares(res, x0, diff_step=1e-3, max_nfev=24, method="trf",
                                    xtol=1e-3, ftol=1e-4)
        return self._finish(spec, sol, values, ev0)

    def _fit_line(self, spec: Spec) -> Fit:
        ev0 = self.evaluations
        e0 = 50.0
        base = self.line_residual(self.views({}, self.k_nominal), 0)
        vals = {"eccentricity_um": e0, "phase_deg": 0.0}
        pv = self.views({spec.name: effect_params(spec, vals, self.meta)}, self.k_nominal)
        resp = base - self.line_residual(pv, 0)     # the line of e0 at phase 0 (noise units)
        # the line is linear in e exp(j phase): fit the complex factor c, e = e0 |c|
        rc = resp[0::2] + 1j * resp[1::2]
        bc = base[0::2] + 1j * base[1::2]
        c = complex(np.vdot(rc, bc) / max(np.vdot(rc, rc).real, 1e-300))
        e_start = max(e0 * abs(c), 1e-3)
        # our lock-in's phase convention: a factor c turns the line by -arg(c)
        ph_start = -math.degrees(math.atan2(c.imag, c.real))
        x0 = [math.log(e_start), ph_start, math.log(self.k_nominal)]

        def values(x):
            return {"eccentricity_um": math.exp(x[0]), "phase_deg": x[1]}

        def res(x):
            pv = self.views({spec.name: effect_params(spec, values(x), self.meta)},
                            math.exp(x[-1]))
            return np.concatenate([self.line_residual(pv, 0), self.mean_residual(pv, 0),
                                   [x[-1] / K_PRIOR]])

        self._ntrain = None
        sol = optimize.least_squares(res, x0, diff_step=1e-3, max_nfev=30, x_scale=[0.1, 5, 0.01])
        return self._finish(spec, sol, values, ev0)

    def _finish(self, spec: Spec, sol, values, ev0: int) -> Fit:
        x = sol.x
        vals = values(x)
        # standard errors: the Jacobian in x, scaled by the residual's own variance
        J = sol.jac
        dof = max(1, len(sol.fun) - len(x))
        s2 = max(1.0, float(np.sum(sol.fun ** 2)) / dof)
        try:
            cov = np.linalg.inv(J.T @ J) * s2
        except np.linalg.LinAlgError:
            cov = np.full((len(x), len(x)), np.inf)
        se = {}
        for i, k in enumerate(spec.keys):
            sx = math.sqrt(max(cov[i, i], 0.0)) if np.isfinite(cov[i, i]) else math.inf
            se[k] = vals[k] * sx if spec.from_x[i] is math.exp else sx
        params = effect_params(spec, vals, self.meta)
        pv = self.views({spec.name: params}, math.exp(x[-1]))
        r_ho = self.residual(spec.view, pv, 1)
        fitted = {k: v for k, v in params.items() if k not in spec.fixed}
        stderr = dict(se)
        if spec.name == "droop":
            d, tau = vals["rpm_per_Nm"], vals["tau_s"]
            stderr["inertia_kg_m2"] = params["inertia_kg_m2"] * math.hypot(
                se["tau_s"] / tau, se["rpm_per_Nm"] / d)
        f = Fit(spec.name, spec.view, fitted, stderr, math.exp(x[-1]),
                float(np.sum(sol.fun ** 2)), float(np.sum(r_ho ** 2)), len(r_ho),
                len(spec.keys), self.gap(spec.view, pv, 1), self.evaluations - ev0,
                fixed=dict(spec.fixed))
        f.views = pv
        f.label = spec.label or spec.name
        return f
