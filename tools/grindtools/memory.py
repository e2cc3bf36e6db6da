"""The memory a ./grind sim run needs, estimated before anything is allocated, and the
refusal of a run that this machine cannot hold (issue: "the memory estimate covers every
buffer of the run").

The estimate is the sum of the run's buffers, each counted at its largest (an upper
bound of the peak: not all of them are alive at once), from the code that holds them:

- the z-buffer in the library, float32: 4 B a cell (grind_model_make refuses more than
  grid.max_grid_bytes on its own, libgrind/src/model.c);
- the surfaces in Python, float64: the initial heights (a waviness), the stroke's surface
  before and after (sim.run, stroke_surface; the last stroke's after is the result's):
  3 x 8 B a cell, plus the
  two largest transients of writing the outputs (the heights in um and their deviation
  from the plane: outputs.areal_parameters, level_rows): 2 x 8 B a cell;
- the records: one stroke's rows from the library (native.REC_COLS float64, the longest
  stroke or return), the column_stack temporaries beside them (3 float64 columns), the
  recorder's rows (sim.COLUMNS float64, every output.record_every-th step) and the
  forces.csv table (outputs.CSV_COLUMNS float64);
- the interpreter with numpy and the library loaded: BASE_BYTES, measured (a run on a
  57 x 30 mm workpiece peaks at about 0.14 GB here);
- the pictures' processes, apart ("pictures"): four gnuplots at once (plots.Painter),
  GNUPLOT_BYTES each, and GNUPLOT_POINT_BYTES for each point of the two surface
  pictures' grids, at most plots.PICTURE_ROWS x PICTURE_COLS whatever the z-buffer.

tests/py/test_outputs.py runs a cell-heavy and a step-heavy case and holds the measured
peak (VmHWM, the process's own high-water mark) within 1.2 x the estimate without the
pictures, and that within 2 x the peak; tests/py/test_pictures.py holds a gnuplot's
peak on the largest surface picture within 1.2 x its part.
"""

from __future__ import annotations

import os

from . import native
from .config import ConfigError

BASE_BYTES = 150e6
CELL_BYTES = 4 + 3 * 8 + 2 * 8
GNUPLOT_BYTES = 25e6      # a gnuplot drawing a picture, fonts and all (21 MB measured)
GNUPLOT_POINT_BYTES = 100  # each point of an image it holds (76 B a height, 94 B an RGB: measured)


def picture_bytes(nx: int, ny: int) -> float:
    """The four pictures' gnuplots of a nx x ny z-buffer, at once."""
    from .plots import PICTURE_COLS, PICTURE_ROWS
    points = min(nx, PICTURE_ROWS) * min(ny, PICTURE_COLS)
    return 4 * GNUPLOT_BYTES + 2 * points * GNUPLOT_POINT_BYTES


def estimate(nx: int, ny: int, steps: int, longest: int, record_every: int) -> dict:
    """The parts (bytes) and their sum for a grid of nx x ny cells and a run of steps steps
    (the longest stroke or return: longest steps), recording every record_every-th."""
    from .outputs import CSV_COLUMNS
    from .sim import COLUMNS
    cells = float(nx) * float(ny)
    rows = -(-steps // max(1, record_every))
    parts = {
        "base": BASE_BYTES,
        "z_buffer": 4 * cells,
        "surfaces": (CELL_BYTES - 4) * cells,
        "stroke_rows": (len(native.REC_COLS) + 3) * 8.0 * longest,
        "records": len(COLUMNS) * 8.0 * rows,
        "forces_csv": len(CSV_COLUMNS) * 8.0 * rows,
        "pictures": picture_bytes(nx, ny),
    }
    parts["total"] = sum(parts.values())
    return parts


def available_bytes() -> float | None:
    """MemAvailable of /proc/meminfo, or a cgroup's memory.max if lower; None if unknown."""
    avail = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail = float(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        with open("/sys/fs/cgroup/memory.max") as f:
            v = f.read().strip()
        if v != "max":
            avail = min(avail, float(v)) if avail else float(v)
    except (OSError, ValueError):
        pass
    return avail


def check(parts: dict, nx: int, ny: int, steps: int, avail: float | None = None) -> None:
    """ConfigError naming the figures and the keys to change when the estimate exceeds
    what the machine has available (GRIND_MEMORY_BYTES overrides the machine's figure)."""
    env = os.environ.get("GRIND_MEMORY_BYTES")
    if avail is None:
        avail = float(env) if env else available_bytes()
    if avail is None or parts["total"] <= avail:
        return
    gib = 1 / 1073741824
    raise ConfigError(
        f"the run needs about {parts['total'] * gib:.1f} GiB (grid {nx} x {ny} cells: "
        f"{(parts['z_buffer'] + parts['surfaces']) * gib:.1f} GiB; {steps} steps: "
        f"{(parts['stroke_rows'] + parts['records'] + parts['forces_csv']) * gib:.1f} GiB "
        f"of records), more than the {avail * gib:.1f} GiB this machine has available; "
        "allowed: coarser grid.dx_mm / grid.dy_mm, a larger grid.dt_s (or 0: dy / table "
        "speed), a larger output.record_every, a shorter workpiece or programme")
