"""The views a grinding engineer compares measurement and simulation in, and their noise.

Everything here works on a pass's cleaned measured force and the simulated force put
through the same measurement chain at the same samples (``align``), as the residual
r = measured - simulated, in the dataset's frame (Fn on the workpiece, N):

  mean   the steady mean force along the table: r low-passed at 10 Hz (4th-order
         Butterworth, forwards and backwards), sampled every 50 ms (about one
         independent value each) over the part of the pass where the whole contact arc
         is on the workpiece and the filter has forgotten the entry;
  passes the per-pass means of that residual across a campaign;
  rise   the same residual over the first part of the pass after entry;
  line   the complex amplitude of r at the wheel's rotation frequency (a lock-in over
         the steady part: least squares on cos, sin), with the noise level of the
         neighbouring frequencies;
  spectrum the measured/simulated power spectral density ratio (Welch), as a log, over
         a band above the mean-force effects.

The noise level of every view is measured from the data itself: the residual's spectral
density in a band between the mean-force effects (below 5 Hz) and the machine's modes,
with the wheel's lines taken out, taken as flat down to 0 Hz (grit noise is a white
process at these frequencies, and so is the amplifier's).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import signal

LP_HZ = 10.0          # the mean-force view's cut-off
LP_ORDER = 4
VIEW_DT_S = 0.05      # the mean-force view's sample spacing
NOISE_BAND_HZ = (6.0, 45.0)


@dataclass
class PassView:
    """One pass, measured and simulated at the same samples."""
    index: int
    t_s: np.ndarray
    y_mm: np.ndarray
    meas: dict[str, np.ndarray]          # "fn", "ft": cleaned measured force
    sim: dict[str, np.ndarray]           # the same, simulated through the chain
    steady: np.ndarray                   # bool: the whole arc on the workpiece, filter settled
    contact: np.ndarray                  # bool: the wheel touches (simulated force > 0)
    rate_hz: float
    wheel_hz: float
    extra: dict = field(default_factory=dict)

    def residual(self, ch: str = "fn") -> np.ndarray:
        return self.meas[ch] - self.sim[ch]


def lowpass(x: np.ndarray, rate_hz: float, fc: float = LP_HZ, order: int = LP_ORDER) -> np.ndarray:
    sos = signal.butter(order, fc / (rate_hz / 2), output="sos")
    return signal.sosfiltfilt(sos, x)


def lp_enbw_hz(rate_hz: float, fc: float = LP_HZ, order: int = LP_ORDER) -> float:
    """Equivalent noise bandwidth of the forward-backward filter (|H|^4), one-sided."""
    f = np.linspace(0, rate_hz / 2, 200001)
    g = 1.0 / (1.0 + (f / fc) ** (2 * order))
    return float(np.trapezoid(g ** 2, f))


def steady_mask(y_mm: np.ndarray, t_s: np.ndarray, contact: np.ndarray, length_mm: float,
                arc_mm: float, settle_s: float = 0.1) -> np.ndarray:
    """Samples where the whole contact arc is on the workpiece (the lowest point beyond
    the entry edge by the arc, the arc's front short of the exit edge) and at least
    settle_s from the first and last contact (the view filter's memory)."""
    m = (y_mm >= arc_mm) & (y_mm <= length_mm - arc_mm) & contact
    if m.any():
        t0, t1 = t_s[contact][0], t_s[contact][-1]
        m &= (t_s >= t0 + settle_s) & (t_s <= t1 - settle_s)
    return m


def noise_density(views: list[PassView], ch: str = "fn") -> float:
    """The residual's one-sided spectral density (N^2/Hz) in NOISE_BAND_HZ, the median
    over the band of a Welch estimate over every pass's steady part, the bins within 1.5 Hz
    of a wheel harmonic left out."""
    dens = []
    for v in views:
        r = v.residual(ch)[v.steady]
        if len(r) < 64:
            continue
        nper = min(len(r), int(v.rate_hz / 2))      # 2 Hz bins
        f, p = signal.welch(signal.detrend(r), fs=v.rate_hz, nperseg=nper)
        band = (f >= NOISE_BAND_HZ[0]) & (f <= NOISE_BAND_HZ[1])
        for h in range(1, 8):
            band &= np.abs(f - h * v.wheel_hz) > 1.5
        if band.any():
            dens.append(np.median(p[band]) / math.log(2))  # a periodogram bin's median: ln 2 x mean
    if not dens:
        return float("nan")
    return float(np.median(dens))


@dataclass
class MeanView:
    """The mean-force view of a set of passes: samples every VIEW_DT_S of the 10 Hz
    residual over the steady parts, with their pass, y, block (for held-out scoring)."""
    pass_index: np.ndarray
    y_mm: np.ndarray
    t_rel_s: np.ndarray                  # time since the pass's first contact
    block: np.ndarray
    value: np.ndarray                    # the 10 Hz residual, N
    sigma: float                         # its noise level, N


def mean_view(views: list[PassView], ch: str = "fn", nblocks: int = 8,
              sim_override: dict[int, np.ndarray] | None = None, sigma: float | None = None) -> MeanView:
    cols = {k: [] for k in ("p", "y", "t", "b", "v")}
    for v in views:
        sim = v.sim[ch] if sim_override is None else sim_override[v.index]
        lp = lowpass(v.meas[ch] - sim, v.rate_hz)
        idx = np.flatnonzero(v.steady)
        if len(idx) == 0:
            continue
        step = max(1, int(round(VIEW_DT_S * v.rate_hz)))
        pick = idx[::step]
        t_first = v.t_s[v.contact][0]
        span = v.t_s[idx[-1]] - v.t_s[idx[0]]
        blk = np.minimum(nblocks - 1, ((v.t_s[pick] - v.t_s[idx[0]]) / max(span, 1e-9)
                                       * nblocks).astype(int))
        cols["p"].append(np.full(len(pick), v.index))
        cols["y"].append(v.y_mm[pick])
        cols["t"].append(v.t_s[pick] - t_first)
        cols["b"].append(blk)
        cols["v"].append(lp[pick])
    if sigma is None:
        rate = views[0].rate_hz
        sigma = math.sqrt(noise_density(views, ch) * lp_enbw_hz(rate))
    cat = {k: (np.concatenate(x) if x else np.zeros(0)) for k, x in cols.items()}
    return MeanView(cat["p"].astype(int), cat["y"], cat["t"], cat["b"].astype(int), cat["v"],
                    sigma)


def lockin(v: PassView, r: np.ndarray, f_hz: float, mask: np.ndarray | None = None) -> complex:
    """The complex amplitude A of r ~ Re(A e^{j 2 pi f t}) over mask (least squares)."""
    m = v.steady if mask is None else mask
    t = v.t_s[m]
    X = np.column_stack([np.cos(2 * np.pi * f_hz * t), np.sin(2 * np.pi * f_hz * t),
                         np.ones_like(t), t - t.mean()])
    c, *_ = np.linalg.lstsq(X, r[m], rcond=None)
    return complex(c[0], -c[1])


def line_noise(v: PassView, r: np.ndarray, f_hz: float, mask: np.ndarray | None = None,
               offsets=(-7, -6, -5, -4, 4, 5, 6, 7)) -> float:
    """The RMS amplitude a lock-in finds at frequencies beside f (f + k/T, the resolution
    T of the steady part): the noise level of the line view, N."""
    m = v.steady if mask is None else mask
    T = v.t_s[m][-1] - v.t_s[m][0] if m.sum() > 1 else 1.0
    amps = [abs(lockin(v, r, f_hz + k / T, m)) for k in offsets if f_hz + k / T > 1.0]
    return float(np.sqrt(np.mean(np.square(amps)))) if amps else float("nan")


def psd(x: np.ndarray, rate_hz: float, seg_s: float = 0.128) -> tuple[np.ndarray, np.ndarray, int]:
    nper = max(16, int(round(seg_s * rate_hz)))
    nper = min(nper, len(x))
    f, p = signal.welch(signal.detrend(x), fs=rate_hz, nperseg=nper, noverlap=nper // 2)
    nseg = max(1, (len(x) - nper) // (nper // 2) + 1)
    return f, p, nseg


SPEC_SEG_S = 0.128     # the spectrum view's segment (7.8 Hz resolution)
SPEC_BAND_HZ = (40.0, 700.0)


def fold_psd(v: PassView, x: np.ndarray, parity: int | None, seg_s: float = SPEC_SEG_S):
    """Hann periodograms of x over non-overlapping segments of the steady part (linear
    trend removed from each), averaged over the segments of one fold (segment j is in
    fold j % 2; parity None: all); returns f, the mean periodogram, the segment count."""
    idx = np.flatnonzero(v.steady)
    n = int(round(seg_s * v.rate_hz))
    if len(idx) < n:
        return None, None, 0
    nseg = len(idx) // n
    ps = []
    for j in range(nseg):
        if parity is not None and j % 2 != parity:
            continue
        seg = x[idx[j * n:(j + 1) * n]]
        f, p = signal.periodogram(signal.detrend(seg), fs=v.rate_hz, window="hann")
        ps.append(p)
    if not ps:
        return None, None, 0
    return f, np.mean(ps, axis=0), len(ps)


def spectrum_band(f: np.ndarray, rate_hz: float, wheel_hz: float) -> np.ndarray:
    hi = min(SPEC_BAND_HZ[1], 0.8 * rate_hz / 2)
    band = (f >= SPEC_BAND_HZ[0]) & (f <= hi)
    res = 1.0 / SPEC_SEG_S
    for h in range(1, 4):           # the wheel's line and its first harmonics (unbalance)
        band &= np.abs(f - h * wheel_hz) > 1.01 * res
    return band


def spectral_z(meas: list, model: list, k_meas: int, k_model: int, band) -> np.ndarray:
    """z of the log ratio of two spectra (each the mean of k periodograms: ln has variance
    about 1/k), over the band, after the model's scale g^2 and white floor N0 are fitted
    (least squares on the log ratio)."""
    from scipy.optimize import least_squares
    pm, ps = np.concatenate([m[b] for m, b in zip(meas, band)]), np.concatenate(
        [s[b] for s, b in zip(model, band)])
    if len(pm) == 0:
        return np.zeros(0)
    lpm = np.log(np.maximum(pm, 1e-300))
    ps = np.maximum(ps, 1e-300)

    def res(x):     # in the log domain, where the scatter is the same at every level
        return lpm - np.log(math.exp(x[0]) * ps + math.exp(x[1]))

    g0 = float(np.median(pm / ps))
    sol = least_squares(res, [math.log(g0), math.log(max(1e-6 * g0 * float(np.median(ps)),
                                                          1e-300))])
    pmod = math.exp(sol.x[0]) * ps + math.exp(sol.x[1])
    sd = math.sqrt(1.0 / max(k_meas, 1) + 1.0 / max(k_model, 1))
    return np.log(pm / np.maximum(pmod, 1e-300)) / sd
