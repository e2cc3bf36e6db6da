"""Pictures of a run: the ground surface and the force time series (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from . import native  # noqa: E402


def surface_png(path: Path, heights_m: np.ndarray, dx_m: float, dy_m: float, title: str) -> None:
    """Height map in um relative to the original top face: Y (feed) across, X (traverse) up."""
    nx, ny = heights_m.shape
    z_um = heights_m * 1e6
    fig, ax = plt.subplots(figsize=(10, 4.2), dpi=110)
    im = ax.imshow(z_um, origin="lower", aspect="auto", cmap="viridis", interpolation="antialiased",
                   extent=(0, ny * dy_m * 1e3, 0, nx * dx_m * 1e3))
    ax.set_xlabel("Y, table feed (mm)")
    ax.set_ylabel("X, traverse (mm)")
    ax.set_title(title)
    fig.colorbar(im, ax=ax, label="height (um)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def forces_png(path: Path, records: np.ndarray, title: str, max_points: int = 200_000) -> None:
    """Normal and tangential force (process frame), filtered and raw, against time."""
    step = max(1, len(records) // max_points)
    r = records[::step]
    col = native.REC_COLS.index
    t = r[:, col("t_s")]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6), dpi=110, sharex=True)
    a1.plot(t, r[:, col("fn_raw_N")], color="0.75", lw=0.6, label="Fn raw")
    a1.plot(t, r[:, col("fn_N")], color="C0", lw=1.0, label="Fn (output filter, eq. 11)")
    a1.plot(t, r[:, col("ft_raw_N")], color="0.85", lw=0.6, label="Ft raw")
    a1.plot(t, r[:, col("ft_N")], color="C1", lw=1.0, label="Ft (output filter)")
    a1.set_ylabel("force (N)")
    a1.legend(loc="upper right", fontsize=8)
    a1.set_title(title)
    a2.plot(t, r[:, col("mrr_m3_per_s")] * 1e9, color="C2", lw=1.0)
    a2.set_ylabel("MRR (mm^3/s)")
    a2.set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
