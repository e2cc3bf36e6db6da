"""Surface metrology of the z-buffer: the waviness profile and its parameters.

The waviness profile along the feed direction is obtained with the Gaussian profile
filter of ISO 16610-21 (weighting function s(x) = exp(-pi (x / (alpha lc))^2) / (alpha lc),
alpha = sqrt(ln 2 / pi), 50 % transmission at the cut-off): the short-wave cut-off lambda_c
removes roughness (the z-buffer has none, but measured profiles do), and the mean line of
the long-wave cut-off lambda_f removes form.  Wt is the peak-to-valley height of the
waviness profile over the evaluation length and Wa its arithmetic mean deviation
(ISO 21920-2 / ISO 4287 definitions applied to the W profile).  Half a long cut-off is
dropped at each end, where the filter has no data on one side.  The filter itself is
scipy's Gaussian (a Gaussian of standard deviation alpha lc / sqrt(2 pi) is the weighting
function above).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

ALPHA = math.sqrt(math.log(2) / math.pi)


def gaussian_mean_line(z: np.ndarray, spacing: float, cutoff: float) -> np.ndarray:
    """ISO 16610-21 Gaussian filter (the mean line for cut-off `cutoff`), same length."""
    sigma = ALPHA * cutoff / math.sqrt(2 * math.pi) / spacing
    return gaussian_filter1d(np.asarray(z, dtype=float), sigma, mode="nearest", truncate=4.0)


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
