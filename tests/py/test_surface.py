"""Waviness by the ISO 16610-21 Gaussian profile filter, against its analytic transmission."""

from __future__ import annotations

import math

import numpy as np
import pytest

from grindtools.surface import waviness

ALPHA = math.sqrt(math.log(2) / math.pi)


def transmission_lowpass(lam: float, cutoff: float) -> float:
    """Amplitude transmission of the Gaussian mean line (ISO 16610-21, eq. for a0/a1)."""
    return math.exp(-math.pi * (ALPHA * cutoff / lam) ** 2)


@pytest.mark.parametrize("lam", [2.0, 3.78, 6.0])
def test_sine_waviness_amplitude_follows_filter_transmission(lam):
    dx, amp, lc, lf = 0.01, 1.5, 0.8, 25.0
    x = np.arange(0, 260, dx)
    z = amp * np.sin(2 * math.pi * x / lam)
    w = waviness(z, dx, lc, lf)
    t = transmission_lowpass(lam, lc) * (1 - transmission_lowpass(lam, lf))
    assert w.wt == pytest.approx(2 * amp * t, rel=0.01)
    assert w.wa == pytest.approx(2 / math.pi * amp * t, rel=0.01)


def test_cutoff_wavelength_passes_half():
    dx, lc = 0.005, 0.8
    x = np.arange(0, 200, dx)
    z = np.sin(2 * math.pi * x / lc)
    w = waviness(z, dx, lc, 100.0)
    assert w.wt / 2 == pytest.approx(0.5, rel=0.01)


def test_form_and_roughness_are_removed():
    dx = 0.01
    x = np.arange(0, 260, dx)
    z = 1e-3 * (x - 130) ** 2 + 0.2 * np.sin(2 * math.pi * x / 0.1)  # form + roughness
    w = waviness(z, dx, 0.8, 25.0)
    assert w.wt < 0.02 * (z.max() - z.min())


def test_bad_cutoffs():
    with pytest.raises(ValueError):
        waviness(np.zeros(1000), 0.01, 2.0, 1.0)
    with pytest.raises(ValueError):
        waviness(np.zeros(100), 0.01, 0.8, 25.0)


@pytest.mark.parametrize("n, spacing, cutoff", [(26000, 0.01, 25.0), (26000, 0.01, 0.8),
                                                (300, 0.01, 0.8), (400, 0.05, 25.0)])
def test_gaussian_mean_line_equals_scipys_gaussian_filter(n, spacing, cutoff):
    # The filter is numpy's (no scipy import on ./grind sim's path); scipy.ndimage's
    # gaussian_filter1d with the same standard deviation, 'nearest' ends and a truncation
    # at 4 standard deviations is the independent reference (also a kernel longer than
    # the profile: 400 samples, radius 940).
    from scipy.ndimage import gaussian_filter1d
    from grindtools import surface as S
    rng = np.random.default_rng(7)
    z = np.cumsum(rng.normal(size=n)) * 0.01 + np.sin(np.arange(n) * 0.01)
    sigma = S.ALPHA * cutoff / math.sqrt(2 * math.pi) / spacing
    want = gaussian_filter1d(z, sigma, mode="nearest", truncate=4.0)
    got = S.gaussian_mean_line(z, spacing, cutoff)
    assert got.shape == want.shape
    assert np.max(np.abs(got - want)) <= 1e-12 * np.max(np.abs(want))
