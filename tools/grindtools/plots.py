"""Pictures of a run: the ground surface and the force time series (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from . import native  # noqa: E402

PICTURE_COLS = 1600   # Y samples a surface picture keeps: more than the axes' pixels


def reduced(a: np.ndarray, cols: int = PICTURE_COLS) -> np.ndarray:
    """a (X by Y) with Y reduced to at most cols columns by means of k consecutive ones
    (the picture is about 1,100 pixels wide; the files keep the full resolution); the
    last ny mod k columns (under k dy) are left out of the picture."""
    ny = a.shape[1]
    k = -(-ny // cols)
    if k <= 1:
        return a
    n = ny // k
    return a[:, :n * k].reshape(a.shape[0], n, k).mean(axis=2)


def _shown_ny(ny: int, cols: int = PICTURE_COLS) -> int:
    """How many of ny columns reduced() keeps."""
    k = -(-ny // cols)
    return ny if k <= 1 else (ny // k) * k


def surface_png(path: Path, heights_m: np.ndarray, dx_m: float, dy_m: float, title: str) -> None:
    """Height map in um relative to the original top face: Y (feed) across, X (traverse) up."""
    nx, ny = heights_m.shape
    z_um = reduced(heights_m) * 1e6
    lo, hi = heights_m.min() * 1e6, heights_m.max() * 1e6   # the full surface's scale
    fig, ax = plt.subplots(figsize=(10, 4.2), dpi=110)
    im = ax.imshow(z_um, origin="lower", aspect="auto", cmap="viridis", interpolation="antialiased",
                   extent=(0, _shown_ny(ny) * dy_m * 1e3, 0, nx * dx_m * 1e3), vmin=lo, vmax=hi)
    ax.set_xlabel("Y, table feed (mm)")
    ax.set_ylabel("X, traverse (mm)")
    ax.set_title(title)
    fig.colorbar(im, ax=ax, label="height (um)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def forces_png(path: Path, records: np.ndarray, title: str, lowpass_hz: float,
               max_points: int = 200_000) -> None:
    """Normal and tangential force (process frame): raw, the eq. 11 output filter and the
    paper's low-pass view (§4.2); the MRR below."""
    from .sim import COLUMNS
    step = max(1, len(records) // max_points)
    r = records[::step]
    col = COLUMNS.index
    t = r[:, col("t_s")]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6), dpi=110, sharex=True)
    a1.plot(t, r[:, col("fn_raw_N")], color="0.7", lw=0.5, label="Fn raw")
    a1.plot(t, r[:, col("ft_raw_N")], color="0.82", lw=0.5, label="Ft raw")
    a1.plot(t, r[:, col("fn_lowpass_N")], color="C0", lw=1.1, label=f"Fn {lowpass_hz:g} Hz low-pass")
    a1.plot(t, r[:, col("ft_lowpass_N")], color="C1", lw=1.1, label=f"Ft {lowpass_hz:g} Hz low-pass")
    a1.set_ylabel("force (N)")
    a1.legend(loc="upper right", fontsize=8, ncol=2)
    a1.set_title(title)
    a2.plot(t, r[:, col("mrr_m3_per_s")] * 1e9, color="C2", lw=1.0)
    a2.set_ylabel("MRR (mm^3/s)")
    a2.set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def surface_render_png(path: Path, heights_m: np.ndarray, dx_m: float, dy_m: float,
                       title: str) -> None:
    """A shaded relief of the surface's deviation from its mean plane, as the eye sees
    waviness under raking light on the real part (the paper's Fig. 6)."""
    from matplotlib.colors import LightSource
    nx, ny = heights_m.shape
    width_m = nx * dx_m
    if nx < 2:   # a strip one column wide (./grind gap's): shade it as two equal columns
        heights_m = np.repeat(heights_m, 2, axis=0)
        dx_m = width_m / 2
        nx = 2
    # remove the best plane so that the relief shows waviness, not the infeed: the least
    # squares plane over the full regular grid in closed form (x and y are uncorrelated
    # there, so each slope is its own covariance ratio), then the picture's reduced grid
    x = (np.arange(nx) - (nx - 1) / 2) * dx_m
    y = (np.arange(ny) - (ny - 1) / 2) * dy_m
    z = heights_m * 1e6
    zm = z.mean()
    bx = (z.mean(axis=1) @ x) / (x @ x) if nx > 1 else 0.0
    by = (z.mean(axis=0) @ y) / (y @ y) if ny > 1 else 0.0
    dmin = (z - (zm + bx * x[:, None] + by * y[None, :])).min()
    dmax = (z - (zm + bx * x[:, None] + by * y[None, :])).max()
    zr = reduced(z)
    yr = reduced(y[None, :])[0]
    dev = zr - (zm + bx * x[:, None] + by * yr[None, :])
    dyr = dy_m * _shown_ny(ny) / zr.shape[1]
    ls = LightSource(azdeg=315, altdeg=35)
    lo, hi = np.percentile(dev, [2, 98])  # edges (entry, exit dig-in) must not set the scale
    shaded = ls.shade(np.clip(dev, lo, hi).T, cmap=plt.get_cmap("copper"), vmin=lo, vmax=hi,
                      vert_exag=2e3 * dyr / 1e-5, blend_mode="soft", dx=dyr * 1e6,
                      dy=dx_m * 1e6)
    fig, ax = plt.subplots(figsize=(10, 4.2), dpi=110)
    ax.imshow(np.transpose(shaded, (1, 0, 2)), origin="lower", aspect="auto",
              extent=(0, _shown_ny(ny) * dy_m * 1e3, 0, width_m * 1e3))
    ax.set_xlabel("Y, table feed (mm)")
    ax.set_ylabel("X, traverse (mm)")
    ax.set_title(title + f"  (deviation from plane: {dmin:.2f} .. {dmax:.2f} um)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def waviness_png(path: Path, w, x_mm: float, title: str) -> None:
    fig, ax = plt.subplots(figsize=(10, 3.2), dpi=110)
    ax.plot(w.position, w.profile, color="C3", lw=0.9)
    ax.set_xlabel("Y, table feed (mm)")
    ax.set_ylabel("waviness (um)")
    ax.set_title(f"{title} at X = {x_mm:.1f} mm: Wt = {w.wt:.3f} um, Wa = {w.wa:.3f} um")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
