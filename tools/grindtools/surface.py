"""Surface metrology of the z-buffer: the waviness profile and its parameters.

The waviness profile along the feed direction is obtained with the Gaussian profile
filter of ISO 16610-21 (weighting function s(x) = exp(-pi (x / (alpha lc))^2) / (alpha lc),
alpha = sqrt(ln 2 / pi), 50 % transmission at the cut-off): the short-wave cut-off lambda_c
removes roughness (the z-buffer has none, but measured profiles do), and the mean line of
the long-wave cut-off lambda_f removes form.  Wt is the peak-to-valley height of the
waviness profile over the evaluation length and Wa its arithmetic mean deviation
(ISO 21920-2 / ISO 4287 definitions applied to the W profile).  Half a long cut-off is
dropped at each end, where the filter has no data on one side.  The filter is a Gaussian
of standard deviation alpha lc / sqrt(2 pi) (the weighting function above), sampled and
normalised as scipy.ndimage.gaussian_filter1d does (truncated at 4 standard deviations,
the ends extended with the edge values), in numpy: scipy's import alone costs more than
the filtering (tests/py/test_surface.py holds the two equal).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

ALPHA = math.sqrt(math.log(2) / math.pi)
TRUNCATE = 4.0   # standard deviations of the sampled kernel


def gaussian_kernel(sigma: float) -> np.ndarray:
    """The sampled Gaussian of standard deviation sigma (samples), radius
    int(TRUNCATE sigma + 0.5), normalised to a sum of 1."""
    radius = int(TRUNCATE * sigma + 0.5)
    x = np.arange(-radius, radius + 1, dtype=float)
    k = np.exp(-0.5 / (sigma * sigma) * x * x)
    return k / k.sum()


def gaussian_mean_line(z: np.ndarray, spacing: float, cutoff: float) -> np.ndarray:
    """ISO 16610-21 Gaussian filter (the mean line for cut-off `cutoff`), same length; the
    profile extended at each end with its end value."""
    z = np.asarray(z, dtype=float)
    sigma = ALPHA * cutoff / math.sqrt(2 * math.pi) / spacing
    k = gaussian_kernel(sigma)
    r = len(k) // 2
    padded = np.concatenate([np.full(r, z[0]), z, np.full(r, z[-1])])
    if len(k) > 64 and len(padded) > 4096:   # a long kernel: by FFT (same sums, rounded apart)
        n = len(padded) + len(k) - 1
        m = 1 << (n - 1).bit_length()
        full = np.fft.irfft(np.fft.rfft(padded, m) * np.fft.rfft(k, m), m)[:n]
        return full[len(k) - 1:len(k) - 1 + len(z)]
    return np.convolve(padded, k, mode="valid")


@dataclass
class Waviness:
    position: np.ndarray    # along the profile, same unit as spacing
    profile: np.ndarray     # the waviness profile, same unit as z
    wt: float
    wa: float


def waviness(z: np.ndarray, spacing: float, lambda_c: float, lambda_f: float) -> Waviness:
    """Waviness profile of z (sampled every `spacing`) between lambda_c and lambda_f."""
    if not (0 < lambda_c < lambda_f):
        raise ValueError(f"need 0 < lambda_c < lambda_f, got {lambda_c}, {lambda_f}")
    z = np.asarray(z, dtype=float)
    low = gaussian_mean_line(z, spacing, lambda_c)          # roughness removed
    form = gaussian_mean_line(z, spacing, lambda_f)          # form (long waves)
    w = low - form
    cut = int(math.ceil(0.5 * lambda_f / spacing))
    if len(w) <= 2 * cut + 2:
        raise ValueError(f"profile of {len(w) * spacing:g} is too short for lambda_f = {lambda_f:g}")
    x = np.arange(len(w)) * spacing
    w, x = w[cut:-cut], x[cut:-cut]
    w = w - w.mean()
    return Waviness(x, w, float(w.max() - w.min()), float(np.mean(np.abs(w))))
