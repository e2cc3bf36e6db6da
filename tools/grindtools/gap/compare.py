"""Like with like: a dataset's passes beside the same passes simulated.

``views_of(ds, sim_passes)`` puts each simulated pass through the dataset's measurement
chain at the measured samples and returns the views' input (views.PassView): the
measured force with the amplifier's offset and drift and the spikes removed, and the
simulated one, both in the dataset's frame.  The simulation runs on its own clock; a
measured sample is matched to the simulation by the table position y (the wheel's
motion along the pass is the programme's, so y names the same instant of both), which
also makes the return-stroke time between passes the dataset's own (``contact_gaps``).
"""

from __future__ import annotations

import math

import numpy as np

from . import views as V


def _cutting(sp) -> slice:
    """The cutting stroke of a simulated pass's record (a return stroke, if the record
    holds one, comes after the largest y)."""
    k = int(np.argmax(sp.y_mm)) + 1
    return slice(0, k)


def sim_at(sp, y_mm: np.ndarray, sampling: dict, chain) -> dict[str, np.ndarray]:
    """The simulated pass's forces at the measured positions y_mm, through the chain."""
    c = _cutting(sp)
    ys, ts = sp.y_mm[c], sp.t_s[c]
    t_out = np.interp(y_mm, ys, ts, left=np.nan, right=np.nan)
    # outside the simulated stroke the wheel is in the air: extend the clock linearly
    vy = (ys[-1] - ys[0]) / (ts[-1] - ts[0])
    lo, hi = y_mm < ys[0], y_mm > ys[-1]
    t_out[lo] = ts[0] + (y_mm[lo] - ys[0]) / vy
    t_out[hi] = ts[-1] + (y_mm[hi] - ys[-1]) / vy
    out = {}
    for ch, f in (("fn", sp.fn_N[c]), ("ft", sp.ft_N[c])):
        out[ch] = chain.record(ts, f, sampling, t_out)
    return out


def views_of(ds, cleaned, sim_passes, chain, masks=None) -> list[V.PassView]:
    """PassViews of a dataset (cleaned: chain.clean's passes) and its simulated passes;
    masks ([(steady, contact)] per pass) fixes which samples the views take (the nominal
    simulation's, so that every candidate is scored on the same samples)."""
    meta = ds.meta
    sampling = meta.get("sampling", {})
    L = float(meta["workpiece"]["length_y_mm"])
    R = float(meta["wheel"]["diameter_mm"]) / 2
    a = float(meta["operating_point"]["infeed_mm"])
    arc = math.sqrt(2 * R * a) + 0.5
    wheel_hz = float(meta["operating_point"]["wheel_rpm"]) / 60.0
    out = []
    for i, (pr, cp, sp) in enumerate(zip(ds.passes, cleaned, sim_passes)):
        s = sim_at(sp, pr.y_mm, sampling, chain)
        if masks is not None:
            steady, contact = masks[i]
        else:
            contact = s["fn"] > 1e-3 * max(1.0, float(np.max(s["fn"])))
            steady = V.steady_mask(pr.y_mm, pr.t_s, contact, L, arc)
        out.append(V.PassView(pr.index, pr.t_s, pr.y_mm, {"fn": cp.fn_N, "ft": cp.ft_N}, s,
                              steady, contact, ds.rate_hz, wheel_hz))
    return out


def contact_gaps(ds, sim_passes) -> list[float]:
    """The time between leaving the workpiece's end of the simulated stroke in one pass and
    arriving at the start of the next, on the dataset's clock (matched by y): what the
    simulation's return stroke must last."""
    gaps = []
    for k in range(1, len(ds.passes)):
        prev, nxt = ds.passes[k - 1], ds.passes[k]
        sp_prev, sp_next = sim_passes[k - 1], sim_passes[k]
        c = _cutting(sp_prev)
        y_end = float(sp_prev.y_mm[c][-1])
        y_start = float(sp_next.y_mm[0])
        vy_p = np.polyfit(prev.t_s, prev.y_mm, 1)
        vy_n = np.polyfit(nxt.t_s, nxt.y_mm, 1)
        t_end = (y_end - vy_p[1]) / vy_p[0]
        t_start = (y_start - vy_n[1]) / vy_n[0]
        gaps.append(float(t_start - t_end))
    return gaps
