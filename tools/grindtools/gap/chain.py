"""The measurement chain of a force record, both ways (docs/gapdata.md, "Sampling chain").

The chain the datasets went through (docs/gapdata.md):

    force at the dynamometer
      + amplifier offset and linear drift (reset at the start of each pass record)
      + white ADC noise                                   sampled at the DAQ rate, 10 kHz
      -> linear-phase FIR anti-alias filter, zero delay (centred), DC gain 1
      -> decimation by D (every D-th sample)                 the record rate, 10 kHz / D
      + short EMI spikes (a few record samples, both channels at once)

clean(ds)                   undoes what can be undone: per pass the spikes (detected and
                            replaced), the offset and drift (fitted on the air before and
                            after the contact), and reports them and the noise level.
record(t, f, sampling, to)  puts a simulated force through the deterministic part (the
                            DAQ sampling, the FIR, the decimation), at the record's times,
                            so that simulation and measurement can be compared like for like.
measure(t, f, spec, rng)    the whole forward chain with its random parts, for making
                            datasets (make.py).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .dataset import Dataset, masks, robust_sd, span

# ---- the anti-alias filter ------------------------------------------------------------------

WINDOWS = {"hamming": "hamming", "hann": "hann", "hanning": "hann", "blackman": "blackman",
           "bartlett": "bartlett", "rectangular": "boxcar", "boxcar": "boxcar",
           "blackman-harris": "blackmanharris", "blackmanharris": "blackmanharris",
           "nuttall": "nuttall", "flat-top": "flattop", "flattop": "flattop"}


@dataclass(frozen=True)
class Fir:
    """A linear-phase FIR designed as scipy.signal.firwin(taps, cutoff_hz, window=window,
    fs=daq_rate_hz) (a windowed sinc, cut-off at half amplitude, DC gain 1), applied
    centred: zero delay."""
    taps: int
    window: str            # scipy's name
    cutoff_hz: float
    daq_rate_hz: float

    def coefficients(self) -> np.ndarray:
        from scipy import signal   # here: scipy costs a second to import
        return signal.firwin(self.taps, self.cutoff_hz, window=self.window, fs=self.daq_rate_hz)

    def amplitude(self, f_hz) -> np.ndarray:
        """The real (zero-phase) amplitude response A(f) = sum_k h_k cos(2 pi f (k - M)/fs),
        M = (taps - 1)/2: a sinusoid of frequency f comes out as A(f) times itself."""
        h = self.coefficients()
        f = np.atleast_1d(np.asarray(f_hz, float))
        from scipy import signal
        _, H = signal.freqz(h, worN=f, fs=self.daq_rate_hz)
        M = (self.taps - 1) / 2
        return np.real(H * np.exp(2j * np.pi * f * M / self.daq_rate_hz))

    def noise_gain(self) -> float:
        """The factor on white noise's standard deviation: sqrt(sum h^2)."""
        return float(np.sqrt(np.sum(self.coefficients() ** 2)))

    def text(self) -> str:
        name = {v: k for k, v in WINDOWS.items() if k not in ("hanning", "boxcar",
                                                              "blackmanharris", "flattop")}
        return (f"linear-phase FIR ({self.taps} taps, {name.get(self.window, self.window).title()}, "
                f"cut-off {self.cutoff_hz:g} Hz), zero delay")


def parse_anti_alias(text: str, daq_rate_hz: float) -> Fir | None:
    """The filter a meta's sampling.anti_alias text states, e.g. "linear-phase FIR (41 taps,
    Hamming, cut-off 2500 Hz), zero delay"; None for "none".  ValueError saying what is
    missing when the taps, the window, the cut-off or the zero delay cannot be read, or the
    filter cannot be the one stated (an even number of taps has no zero delay; the cut-off
    must be below the DAQ's Nyquist frequency)."""
    t = str(text).strip().lower()
    if t in ("none", "no", "off", "no filter"):
        return None
    if "fir" not in t:
        raise ValueError(f"{text!r}: not a FIR filter (the chain knows \"linear-phase FIR (N "
                         "taps, WINDOW, cut-off F Hz), zero delay\", or \"none\")")
    m = re.search(r"(\d+)\s*-?\s*taps?\b", t)
    if not m:
        raise ValueError(f"{text!r}: no number of taps (\"41 taps\")")
    taps = int(m.group(1))
    m = re.search(r"cut-?\s*off(?:\s+frequency)?\s*(?:at|=|:)?\s*([0-9]+(?:\.[0-9]*)?(?:e[-+]?[0-9]+)?)"
                  r"\s*(k?hz)", t)
    if not m:
        raise ValueError(f"{text!r}: no cut-off frequency (\"cut-off 2500 Hz\")")
    cutoff = float(m.group(1)) * (1000.0 if m.group(2) == "khz" else 1.0)
    names = sorted(WINDOWS, key=len, reverse=True)
    m = re.search(r"\b(" + "|".join(re.escape(n) for n in names) + r")\b", t)
    if not m:
        raise ValueError(f"{text!r}: no window named (one of: " + ", ".join(sorted(set(WINDOWS)))
                         + ")")
    window = WINDOWS[m.group(1)]
    if not re.search(r"zero[- ](delay|phase)", t):
        raise ValueError(f"{text!r}: the delay is not stated as zero (\"zero delay\"): only a "
                         "centred FIR is known")
    if taps < 1 or taps % 2 == 0:
        raise ValueError(f"{text!r}: {taps} taps: a zero-delay FIR needs an odd number of taps")
    if not 0 < cutoff < daq_rate_hz / 2:
        raise ValueError(f"{text!r}: cut-off {cutoff:g} Hz must lie between 0 and the DAQ's "
                         f"Nyquist frequency {daq_rate_hz / 2:g} Hz")
    return Fir(taps, window, cutoff, float(daq_rate_hz))


def _sampling(sampling_meta: dict) -> dict:
    s = sampling_meta.get("sampling", sampling_meta)
    for k in ("rate_Hz", "daq_rate_Hz", "decimation", "anti_alias"):
        if k not in s:
            raise ValueError(f"sampling meta has no {k} (keys: {', '.join(s)})")
    return s


def _centred_fir(x: np.ndarray, h: np.ndarray) -> np.ndarray:
    """x (n, k) through the symmetric FIR h, centred (zero delay); x is already padded by
    M = (len(h) - 1)/2 samples at each end, so the result has n - 2M rows."""
    from scipy import signal
    return signal.fftconvolve(x, h[:, None], mode="valid", axes=0)


# ---- record: a simulated force through the deterministic chain -----------------------------

def record(t_sim, f_sim, sampling_meta: dict, t_out) -> np.ndarray:
    """The simulated force f_sim (at the simulator's times t_sim; one channel, or (n, k)
    channels) as the DAQ chain of sampling_meta (a meta's "sampling" section, or the whole
    meta) records it, at the record's sample times t_out: the force sampled at the DAQ
    rate (daq_rate_Hz; linear interpolation between the simulator's steps, the first and
    last value held beyond them), the stated anti-alias FIR, zero delay, and the
    decimation.  Each output sample is a DAQ sample (decimation keeps every D-th), so the
    filter is evaluated at t_out directly: y(t) = sum_j h_j x(t + (j - M)/fs_daq), the
    same as filtering the whole DAQ stream and keeping the samples at t_out."""
    s = _sampling(sampling_meta)
    fs = float(s["daq_rate_Hz"])
    fir = parse_anti_alias(s["anti_alias"], fs)
    t_sim = np.asarray(t_sim, float)
    f = np.asarray(f_sim, float)
    one = f.ndim == 1
    f2 = f.reshape(len(t_sim), -1)
    if len(t_sim) < 2 or np.any(np.diff(t_sim) <= 0):
        raise ValueError("record: t_sim must rise strictly, with at least two samples")
    t_out = np.asarray(t_out, float)
    h = np.ones(1) if fir is None else fir.coefficients()
    M = (len(h) - 1) // 2
    offs = (np.arange(len(h)) - M) / fs
    out = np.empty((len(t_out), f2.shape[1]))
    chunk = max(1, 2_000_000 // len(h))
    for a in range(0, len(t_out), chunk):
        td = t_out[a:a + chunk, None] + offs[None, :]
        for c in range(f2.shape[1]):
            x = np.interp(td.ravel(), t_sim, f2[:, c]).reshape(td.shape)
            out[a:a + chunk, c] = x @ h          # h is symmetric: the orientation is moot
    return out[:, 0] if one else out


# ---- measure: the forward chain with its random parts ---------------------------------------

@dataclass
class MeasureSpec:
    """The chain of a made dataset.  Per-channel values are sequences (fn, ft, ...); a
    scalar applies to every channel."""
    rate_hz: float = 5000.0                     # the record's rate, after decimation
    daq_rate_hz: float = 10000.0
    fir_taps: int | None = None                 # default 20 x decimation + 1 (41, 81, 101)
    fir_window: str = "hamming"
    fir_cutoff_hz: float | None = None          # default rate_hz / 2
    noise_sd_N: float | Sequence[float] = 0.0   # white noise AS RECORDED (after FIR and
                                                # decimation); the ADC adds noise_sd / |h|_2
    drift_rate_N_per_s: float | Sequence[float] = 0.0   # the same in every pass record
    offset_N: Sequence[Sequence[float]] | None = None   # [pass][channel]; None: drawn
    offset_sd_N: float | Sequence[float] = 0.0  # the drawn offsets' standard deviation
    spikes: int = 0                             # EMI spikes over all pass records
    spike_samples: tuple[int, int] = (1, 3)     # record samples per spike, uniform
    spike_size_sigma: tuple[float, float] = (12.0, 40.0)  # |size| / noise_sd of channel 0
    spike_ratio: float | Sequence[float] = (1.0, 0.6)     # size per channel / channel 0's

    @property
    def decimation(self) -> int:
        d = self.daq_rate_hz / self.rate_hz
        if abs(d - round(d)) > 1e-9 or round(d) < 1:
            raise ValueError(f"rate_hz = {self.rate_hz:g} is not the DAQ rate "
                             f"{self.daq_rate_hz:g} Hz over a whole decimation")
        return int(round(d))

    def fir(self) -> Fir:
        taps = self.fir_taps if self.fir_taps is not None else 20 * self.decimation + 1
        cut = self.fir_cutoff_hz if self.fir_cutoff_hz is not None else self.rate_hz / 2
        fir = Fir(int(taps), WINDOWS.get(self.fir_window.lower(), self.fir_window), float(cut),
                  float(self.daq_rate_hz))
        # the text must say what the filter is: parsing it back gives the same filter
        if parse_anti_alias(fir.text(), self.daq_rate_hz) != fir:
            raise ValueError(f"the anti-alias filter {fir} does not survive its own text "
                             f"{fir.text()!r}")
        return fir

    def sampling_meta(self, air_s: float = 0.25) -> dict:
        """The meta's "sampling" section for this chain (the shared datasets' keys)."""
        return {"rate_Hz": float(self.rate_hz), "daq_rate_Hz": float(self.daq_rate_hz),
                "decimation": self.decimation, "anti_alias": self.fir().text(),
                "sensor": "Kistler 9255B piezo dynamometer under the workpiece",
                "charge_amplifier": "reset (operate) at the start of each pass record",
                "air_before_after_pass_s": air_s}


def _per_channel(v, k: int, name: str) -> np.ndarray:
    a = np.atleast_1d(np.asarray(v, float))
    if a.size == 1:
        return np.full(k, float(a[0]))
    if a.size < k:
        raise ValueError(f"{name}: {a.size} values for {k} channels")
    return a[:k].copy()


def _runs(pass_of: np.ndarray | None, n: int) -> list[tuple[int, int]]:
    """[a, b) index ranges of the pass records: one per block of equal pass_of values (one
    record when pass_of is None)."""
    if pass_of is None:
        return [(0, n)]
    p = np.asarray(pass_of)
    if len(p) != n:
        raise ValueError(f"measure: pass_of has {len(p)} values for {n} samples")
    edges = np.concatenate([[0], np.flatnonzero(p[1:] != p[:-1]) + 1, [n]])
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]


def measure(t_sim, f_sim, spec: MeasureSpec, rng: np.random.Generator,
            truth: dict | None = None, pass_of=None) -> tuple[np.ndarray, np.ndarray]:
    """The forward chain for making datasets: the input is one pass record, or one per
    block of equal values of pass_of (an array beside t_sim); the amplifier is reset at
    each record's start, t0.  On the DAQ grid t0 + j/daq_rate
    (to the run's end): the force (linear interpolation of f_sim), + the pass's offset +
    rate x (t - t0), + white ADC noise of sd noise_sd_N / |h|_2; then the FIR (zero
    delay; the stream continues beyond the run for the filter's half length, the force
    held, so that no edge is filtered against zeros), every D-th sample kept, and
    spec.spikes EMI spikes added (both channels at once, spike_ratio of channel 0's size,
    1-3 samples, at random record samples).  Returns (t, f), f shaped as f_sim.  truth, if
    given, receives what was drawn: offset_N [pass][channel], rate_N_per_s [channel],
    adc_noise_sd_N, noise_sd_N, the resets' times and every spike (t_s, samples, size_N
    per channel)."""
    t_sim = np.asarray(t_sim, float)
    f = np.asarray(f_sim, float)
    one = f.ndim == 1
    f2 = f.reshape(len(t_sim), -1)
    k = f2.shape[1]
    D, fs = spec.decimation, float(spec.daq_rate_hz)
    fir = spec.fir()
    h = fir.coefficients()
    M = (len(h) - 1) // 2
    sd = _per_channel(spec.noise_sd_N, k, "noise_sd_N")
    adc_sd = sd / fir.noise_gain()
    rate = _per_channel(spec.drift_rate_N_per_s, k, "drift_rate_N_per_s")
    runs = _runs(pass_of, len(t_sim))
    if np.any(np.diff(t_sim) <= 0):
        raise ValueError("measure: t_sim must rise strictly")
    if spec.offset_N is not None:
        offs = np.asarray(spec.offset_N, float).reshape(len(runs), -1)
        offs = np.column_stack([_per_channel(o, k, "offset_N") for o in offs]).T
    else:
        offs = rng.normal(0.0, 1.0, (len(runs), k)) * _per_channel(spec.offset_sd_N, k,
                                                                  "offset_sd_N")
    t_parts, f_parts = [], []
    for r, (a, b) in enumerate(runs):
        ts, fr = t_sim[a:b], f2[a:b]
        t0 = ts[0]
        n = int(math.floor((ts[-1] - t0) * fs + 1e-9)) + 1
        j = np.arange(-M, n + M)
        td = t0 + j / fs
        x = np.column_stack([np.interp(td, ts, fr[:, c]) for c in range(k)])
        x += offs[r] + rate * (td - t0)[:, None]
        x += rng.standard_normal(x.shape) * adc_sd
        y = _centred_fir(x, h)                     # rows j = 0 .. n-1
        keep = np.arange(0, n, D)
        t_parts.append(t0 + keep / fs)
        f_parts.append(y[keep])
    t_out = np.concatenate(t_parts)
    f_out = np.concatenate(f_parts)
    spikes = []
    if spec.spikes > 0:
        ratio = _per_channel(spec.spike_ratio, k, "spike_ratio")
        lo, hi = spec.spike_samples
        for _ in range(int(spec.spikes)):
            w = int(rng.integers(lo, hi + 1))
            i = int(rng.integers(0, max(1, len(t_out) - w)))
            size0 = rng.uniform(*spec.spike_size_sigma) * (sd[0] if sd[0] > 0 else 1.0)
            size0 *= rng.choice([-1.0, 1.0])
            sizes = size0 * ratio
            f_out[i:i + w] += sizes
            spikes.append({"t_s": float(t_out[i]), "samples": w,
                           "size_N": [float(v) for v in sizes]})
    if truth is not None:
        truth.update({"offset_N": offs.tolist(), "rate_N_per_s": rate.tolist(),
                      "adc_noise_sd_N": adc_sd.tolist(), "noise_sd_N": sd.tolist(),
                      "resets_s": [float(t_sim[a]) for a, _ in runs], "spikes": spikes,
                      "anti_alias": fir.text(), "decimation": D})
    return t_out, (f_out[:, 0] if one else f_out)


# ---- clean: offsets, drift, spikes and noise out of a record --------------------------------

@dataclass
class Spike:
    t_s: float             # the first sample's time
    samples: int           # how many record samples it spans
    size_N: float          # the largest deviation from the running median, signed


@dataclass
class ChannelReport:
    offset_N: float        # the amplifier offset at the pass's first sample (t0_s)
    offset_se_N: float     # its standard error
    rate_N_per_s: float    # the linear drift
    rate_se_N_per_s: float
    noise_sd_N: float      # white noise level: robust sd of the air residuals
    air_samples: int       # samples the fit used
    spikes: list[Spike] = field(default_factory=list)


@dataclass
class CleanPass:
    index: int
    t_s: np.ndarray
    y_mm: np.ndarray
    fn_N: np.ndarray       # spikes replaced, offset and drift removed
    ft_N: np.ndarray
    z_mm: float
    t0_s: float            # the drift's time origin: the first sample (the amplifier reset)
    air: np.ndarray        # bool: the wheel certainly clear of the workpiece
    contact: np.ndarray    # bool: the wheel over the workpiece at the nominal depth of cut
    contact_mm: tuple[float, float]
    fn: ChannelReport
    ft: ChannelReport

    def channel(self, name: str) -> ChannelReport:
        return {"fn": self.fn, "fn_N": self.fn, "ft": self.ft, "ft_N": self.ft}[name]


# Spike detection: a sample is a spike when its deviation from the running median over
# SPIKE_WINDOW samples exceeds SPIKE_K robust standard deviations, the scale being the
# running median of |deviation| over SCALE_WINDOW samples (x 1.4826): local, so the larger
# fluctuation under the wheel (grit) and the quieter air each have their own scale.  A
# flagged run grows into neighbours above SPIKE_K_EDGE, and runs longer than
# SPIKE_MAX_SAMPLES are not spikes (a real event: left alone).  Spikes are replaced by the
# straight line between the unflagged neighbours.  For Gaussian noise a false flag has a
# chance of 2e-9 per sample (6 sigma).
SPIKE_WINDOW = 11
SCALE_WINDOW = 201
SPIKE_K = 8.0
SPIKE_K_EDGE = 4.0
SPIKE_MAX_SAMPLES = 5


def despike(t: np.ndarray, x: np.ndarray, k: float = SPIKE_K, window: int = SPIKE_WINDOW,
            scale_window: int = SCALE_WINDOW, k_edge: float = SPIKE_K_EDGE,
            max_samples: int = SPIKE_MAX_SAMPLES) -> tuple[np.ndarray, list[Spike], np.ndarray]:
    """(x with its spikes replaced, the spikes, the mask of replaced samples)."""
    x = np.asarray(x, float)
    from scipy import ndimage
    med = ndimage.median_filter(x, size=window, mode="mirror")
    r = x - med
    scale = 1.4826 * ndimage.median_filter(np.abs(r), size=scale_window, mode="mirror")
    floor = 1e-12 * max(1.0, float(np.max(np.abs(x))) if len(x) else 1.0)
    scale = np.maximum(scale, floor)
    z = np.abs(r) / scale
    core = z > k
    mask = np.zeros(len(x), bool)
    spikes: list[Spike] = []
    if not core.any():
        return x.copy(), spikes, mask
    edge = z > k_edge
    # runs of the edge mask that contain a core sample
    lab, nlab = ndimage.label(edge)
    hit = np.unique(lab[core])
    for L in hit[hit > 0]:
        idx = np.flatnonzero(lab == L)
        if len(idx) > max_samples:
            continue
        mask[idx] = True
        p = idx[np.argmax(np.abs(r[idx]))]
        spikes.append(Spike(float(t[idx[0]]), int(len(idx)), float(r[p])))
    out = x.copy()
    if mask.any():
        good = ~mask
        out[mask] = np.interp(np.flatnonzero(mask), np.flatnonzero(good), x[good])
    spikes.sort(key=lambda s: s.t_s)
    return out, spikes, mask


def fit_drift(t: np.ndarray, x: np.ndarray, t0: float, segments: list[np.ndarray]
              ) -> tuple[float, float, float, float, float]:
    """Least squares x = offset + rate (t - t0) on the samples of segments (index arrays,
    the air before and after); returns (offset, rate, se_offset, se_rate, noise sd).  The
    standard errors are the least-squares ones, sigma^2 (X'X)^-1 with sigma^2 the residual
    variance, widened by (1 + rho)/(1 - rho) for the residuals' lag-one correlation rho
    within each segment (the anti-alias filter leaves the record's noise slightly
    coloured); the noise sd is the residuals' robust sd (1.4826 MAD)."""
    idx = np.concatenate(segments)
    tt = t[idx] - t0
    X = np.column_stack([np.ones(len(idx)), tt])
    beta, *_ = np.linalg.lstsq(X, x[idx], rcond=None)
    res = x[idx] - X @ beta
    n = len(idx)
    s2 = float(res @ res) / max(1, n - 2)
    num = den = 0.0
    pos = 0
    for seg in segments:
        r = res[pos:pos + len(seg)]
        pos += len(seg)
        if len(r) > 1:
            num += float(r[1:] @ r[:-1])
            den += float(r @ r)
    rho = min(0.9, max(0.0, num / den)) if den > 0 else 0.0
    cov = s2 * (1 + rho) / (1 - rho) * np.linalg.inv(X.T @ X)
    return (float(beta[0]), float(beta[1]), float(math.sqrt(cov[0, 0])),
            float(math.sqrt(cov[1, 1])), robust_sd(res))


def clean(ds: Dataset) -> list[CleanPass]:
    """Per pass: the air (before and after the contact) and contact samples from y and the
    wheel's geometry (dataset.span); for a measured record, on each channel, the spikes
    found and replaced (despike), then the amplifier's offset and linear drift fitted on
    the air samples (fit_drift, t0 = the pass's first sample) and removed from the whole
    pass, and the white noise level of the air residuals.  A simulated record (kinds
    lcmlog and simrun) went through no amplifier: offset, drift and their errors are 0, no
    spike is looked for, and the noise is the robust sd of whatever air it has (0 without
    air)."""
    out = []
    for rec in ds.passes:
        before, after, contact = masks(ds.meta, rec)
        air = before | after
        reps, series = {}, {}
        for ch, x in (("fn", rec.fn_N), ("ft", rec.ft_N)):
            if ds.kind == "measured":
                xc, spikes, _ = despike(rec.t_s, x)
                off, rate, se_o, se_r, noise = fit_drift(
                    rec.t_s, xc, float(rec.t_s[0]),
                    [np.flatnonzero(before), np.flatnonzero(after)])
                series[ch] = xc - (off + rate * (rec.t_s - rec.t_s[0]))
                reps[ch] = ChannelReport(off, se_o, rate, se_r, noise, int(air.sum()), spikes)
            else:
                noise = robust_sd(x[air]) if air.sum() >= 16 else 0.0
                series[ch] = x.copy()
                reps[ch] = ChannelReport(0.0, 0.0, 0.0, 0.0, noise, int(air.sum()), [])
        sp = span(ds.meta, rec.index)
        out.append(CleanPass(rec.index, rec.t_s, rec.y_mm, series["fn"], series["ft"],
                             rec.z_mm, float(rec.t_s[0]), air, contact, sp.contact_mm,
                             reps["fn"], reps["ft"]))
    return out
