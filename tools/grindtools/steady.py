"""The steady-state window of a pass, found from its force signal alone.

Identification (paper §3) averages each pass's forces where the cut is stable: the whole
contact arc on the workpiece, entry and exit transients over.  Measured data carry no
record of where that is, so it is found from the normal force itself:

1. engaged part: the longest run of the (lightly smoothed) force above ``threshold`` x the
   plateau, the plateau being the median of the samples above half the peak; a run that
   touches either end of the record means the entry or exit is not in the data;
2. steady part: from the first to the last stretch (of one smoothing length) where the
   smoothed force (moving mean over a fiftieth of the engaged part) lies within ``band``
   of the plateau (the median over the middle half of the engaged part); the band is
   widened when the signal is noisier (five times the smoothed white noise, four times
   the detrended spread of the smoothed force in the middle half); it must cover at least
   ``min_fraction`` of the engaged part;
3. margins: ``trim`` of the steady part is cut off at each end (slow tails of the
   transients that the band does not see);
4. flatness: a straight line fitted over the window may change by at most ``max_drift``
   (relative) from one end to the other.

A pass that fails any step raises NoSteadyState with the reason, in words a user can act
on.  The same function serves simulator runs and imported measurements.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


class NoSteadyState(ValueError):
    """The pass has no part that can be taken as steady; the message says why."""


@dataclass(frozen=True)
class Settings:
    threshold: float = 0.5       # engaged: force above this fraction of the plateau
    band: float = 0.01           # steady: within this relative band of the plateau
    trim: float = 0.1            # cut this fraction of the steady part off each end
    max_drift: float = 0.05      # relative change of a line fit over the window, at most
    min_fraction: float = 0.3    # the steady part must cover this much of the engaged part
    min_samples: int = 50        # the window must hold at least this many samples


@dataclass(frozen=True)
class Window:
    i0: int                      # samples [i0, i1) of the pass's record
    i1: int
    t0_s: float
    t1_s: float
    engaged: tuple[int, int]     # the engaged part [e0, e1)
    plateau_N: float             # median of the smoothed force in the middle of the pass
    band: float                  # the relative band actually used
    drift: float                 # relative change of the line fit over the window

    def as_dict(self) -> dict:
        d = asdict(self)
        d["engaged"] = list(self.engaged)
        d["samples"] = self.i1 - self.i0
        return d


def _moving_mean(f: np.ndarray, w: int) -> np.ndarray:
    """Centred moving mean over w samples (w odd), the ends averaged over what exists."""
    w = max(1, w | 1)
    c = np.concatenate([[0.0], np.cumsum(f)])
    n, h = len(f), w // 2
    lo = np.clip(np.arange(n) - h, 0, n)
    hi = np.clip(np.arange(n) + h + 1, 0, n)
    return (c[hi] - c[lo]) / (hi - lo)


def _longest_run(mask: np.ndarray) -> tuple[int, int]:
    """[start, end) of the longest run of True in mask ((0, 0) if none)."""
    if not mask.any():
        return 0, 0
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    k = int(np.argmax(ends - starts))
    return int(starts[k]), int(ends[k])


def find_window(t_s: np.ndarray, fn_N: np.ndarray, s: Settings = Settings()) -> Window:
    """The steady-state window of one pass (see the module comment)."""
    f = np.asarray(fn_N, dtype=float)
    n = len(f)
    if n < s.min_samples:
        raise NoSteadyState(f"only {n} samples: at least {s.min_samples} are needed")
    s0 = _moving_mean(f, max(3, n // 500))
    peak = float(s0.max())
    if not peak > 0:
        raise NoSteadyState(f"the normal force is never positive (largest {peak:.4g} N): "
                            "no cut, or a sign convention other than compression > 0")
    plateau0 = float(np.median(s0[s0 > 0.5 * peak]))
    e0, e1 = _longest_run(s0 > s.threshold * plateau0)
    if e0 == 0 or e1 == n:
        where = "start" if e0 == 0 else "end"
        raise NoSteadyState(f"the force is above {s.threshold:g} x its plateau "
                            f"({plateau0:.4g} N) at the {where} of the record: the "
                            f"{'entry' if e0 == 0 else 'exit'} is not in the data (truncated?)")
    L = e1 - e0
    if L < s.min_samples:
        raise NoSteadyState(f"the engaged part has {L} samples: at least {s.min_samples} "
                            "are needed")
    w = max(5, L // 50)
    sm = _moving_mean(f[e0:e1], w)
    mid0, mid1 = L // 4, L - L // 4
    plateau = float(np.median(sm[mid0:mid1]))
    if not plateau > 0:
        raise NoSteadyState(f"the plateau of the normal force is {plateau:.4g} N: not positive")
    # The band: at least s.band; wider when the signal is noisier, judged two ways: white
    # noise from the raw signal's first differences (insensitive to slow trends), reduced
    # by the moving mean; and what is left of the smoothed force in the middle half once a
    # straight line is taken out (vibration at the wheel's or the table's frequencies).
    noise = 1.4826 * float(np.median(np.abs(np.diff(f[e0 + mid0:e0 + mid1])))) / np.sqrt(2.0)
    xm = np.arange(mid0, mid1, dtype=float)
    trend = np.polyval(np.polyfit(xm, sm[mid0:mid1], 1), xm)
    wobble = 1.4826 * float(np.median(np.abs(sm[mid0:mid1] - trend)))
    band = max(s.band, 5.0 * noise / np.sqrt(w) / plateau, 4.0 * wobble / plateau)
    inside = np.abs(sm - plateau) <= band * plateau
    # The steady part runs from the first stretch of w samples in the band to the last one
    # (a single excursion inside does not cut it; the flatness test below judges it).
    d = np.diff(np.concatenate([[0], inside.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    long = (ends - starts) >= w
    c = L // 2
    if not long.any() or starts[long][0] >= c or ends[long][-1] <= c:
        raise NoSteadyState(f"the force does not settle near its plateau ({plateau:.4g} N "
                            f"+- {100 * band:.2g} %) on both sides of the middle of the pass: "
                            "no steady part")
    b0, b1 = int(starts[long][0]), int(ends[long][-1])
    # The smoothing smears the transients over w / 2 samples: keep clear of them.
    b0, b1 = max(b0, w // 2), min(b1, L - w // 2)
    if b1 - b0 < s.min_fraction * L:
        raise NoSteadyState(f"only {100 * (b1 - b0) / L:.0f} % of the engaged part stays within "
                            f"+- {100 * band:.2g} % of the plateau ({plateau:.4g} N); at least "
                            f"{100 * s.min_fraction:.0f} % is needed (curved or drifting force?)")
    cut = int(s.trim * (b1 - b0))
    i0, i1 = e0 + b0 + cut, e0 + b1 - cut
    if i1 - i0 < s.min_samples:
        raise NoSteadyState(f"the steady window has {i1 - i0} samples: at least "
                            f"{s.min_samples} are needed")
    t = np.asarray(t_s, dtype=float)[i0:i1]
    seg = f[i0:i1]
    slope, icpt = np.polyfit(t - t[0], seg, 1)
    mean = float(seg.mean())
    drift = float(slope * (t[-1] - t[0]) / mean)
    if abs(drift) > s.max_drift:
        raise NoSteadyState(f"the force drifts by {100 * drift:+.1f} % over the steady window "
                            f"(limit {100 * s.max_drift:.0f} %): not a stable pass")
    return Window(i0, i1, float(t[0]), float(t[-1]), (e0, e1), plateau, float(band), drift)


def idle_baseline(f: np.ndarray, engaged: tuple[int, int], min_samples: int = 20) -> float | None:
    """The sensor's zero: the median of the samples outside the engaged part, kept a
    fiftieth of the engaged length (at least 5 samples) away from it, so that the median
    sees the idle level and not the tails of entry and exit.  None when fewer than
    min_samples such samples exist."""
    f = np.asarray(f, dtype=float)
    e0, e1 = engaged
    guard = max(5, (e1 - e0) // 50)
    idle = np.concatenate([f[:max(0, e0 - guard)], f[min(len(f), e1 + guard):]])
    if len(idle) < min_samples:
        return None
    return float(np.median(idle))
