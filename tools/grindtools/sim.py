"""The offline simulator: a programme of table strokes, on a rigid machine or a machine
file's structure, with the configured effects, and the return between strokes.

Python lays out the programme (which strokes, at which X, depth and direction, and the
return time between them) and writes the results; every step runs inside libgrind: the
run configuration's setpoint source through the closed loop (grind_source_run), the
calls the two daemons split between them, so a lockstep co-simulation of the same run
configuration reproduces these records bit for bit.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field

import numpy as np

from . import native
from .config import Config, x_positions


@dataclass
class Stroke:
    index: int
    kind: str          # "infeed" or "spark-out"
    x_mm: float
    depth_mm: float    # commanded depth of the wheel's lowest point below the top face
    cut_mm: float      # depth added by this stroke at this X (0 for spark-out)
    direction: int     # +1 or -1 along Y


def programme(cfg: Config) -> list[Stroke]:
    """Strokes in machine order: each infeed level crosses the workpiece in X, then the
    spark-out strokes repeat the last level's X positions at the final depth."""
    p = cfg["programme"]
    xs = x_positions(cfg)
    strokes: list[Stroke] = []
    direction = 1

    def add(kind: str, x: float, depth: float, cut: float) -> None:
        nonlocal direction
        strokes.append(Stroke(len(strokes), kind, x, depth, cut, direction))
        if p["alternate"]:
            direction = -direction

    for level in range(1, p["passes"] + 1):
        for x in xs:
            add("infeed", x, level * p["infeed_mm"], p["infeed_mm"])
    for _ in range(p["spark_out_passes"]):
        for x in xs:
            add("spark-out", x, p["passes"] * p["infeed_mm"], 0.0)
    return strokes


@dataclass
class PassResult:
    stroke: Stroke
    t0_s: float
    steps: int                         # the cutting stroke's steps
    window: tuple[int, int]            # steady-state step range [k0, k1) within the pass
    means: dict[str, float] = field(default_factory=dict)
    profile_m: np.ndarray | None = None  # heights along Y under the wheel's centre, after
    return_steps: int = 0              # the return after the stroke (0: none)
    return_t0_s: float | None = None   # its first step's time


# Columns of Result.records: the library's record, then what the simulator adds (the
# stroke's index, the §4.2 low-pass view, 1 on the rows of a return between strokes).
COLUMNS = native.REC_COLS + ["pass", "fn_lowpass_N", "ft_lowpass_N", "returning"]


@dataclass
class Result:
    cfg: Config
    si: dict
    tau_s: float
    eq11_ratio: float
    records: np.ndarray                # rows of COLUMNS
    passes: list[PassResult]
    heights_m: np.ndarray              # [nx, ny]
    removed_volume_m3: float
    warnings: list[int]
    return_time_s: float = 0.0         # the return between strokes, as stepped (0: none)


def steady_window(si: dict, stroke: Stroke, steps: int, y_start: float, tau_s: float,
                  infeed_mm: float) -> tuple[int, int]:
    """Steps during which the whole contact arc is on the workpiece and the output filter
    has settled: the wheel's lowest point at least 5 filter time constants of travel past
    the entry edge, and the arc's front (l_c = sqrt(2 R a) ahead of it) not yet at the
    exit edge.  Returns (0, 0) when the pass has no such part."""
    vw, dt, L, dy = si["table_speed_m_per_s"], si["dt_s"], si["workpiece_length_m"], si["dy_m"]
    R = si["wheel_diameter_m"] / 2
    lc = math.sqrt(2 * R * max(stroke.cut_mm, infeed_mm) * 1e-3)
    margin = 5 * tau_s * vw + 2 * dy
    if stroke.direction > 0:   # arc ahead of the lowest point, towards +Y
        lo, hi = margin, L - lc - 2 * dy
        k0, k1 = (lo - y_start) / (vw * dt), (hi - y_start) / (vw * dt)
    else:                      # arc towards -Y; y falls with k
        lo, hi = lc + 2 * dy, L - margin
        k0, k1 = (y_start - hi) / (vw * dt), (y_start - lo) / (vw * dt)
    k0, k1 = max(0, math.ceil(k0)), min(steps, math.floor(k1))
    return (k0, k1) if k1 > k0 else (0, 0)


class Recorder:
    """What every stroke's record goes through, in the offline simulator and in the
    co-simulation alike: its steady-state window and means, the paper's §4.2 low-pass view
    of the raw forces (first order at view.lowpass_hz, discretised exactly for a held
    input, continuous over the programme, returns included) and the decimation for
    forces.csv.  A return's rows (add_return) join the time series with the stroke's
    index and returning = 1, and nothing else: the per-stroke figures are the cut's."""

    MEANS = ("fn_N", "ft_N", "fy_N", "fz_N", "torque_Nm", "mrr_m3_per_s", "fn_raw_N",
             "ft_raw_N", "contact_deflection_m", "disp_z_m")

    def __init__(self, cfg: Config, si: dict, tau: float):
        self.cfg, self.si, self.tau = cfg, si, tau
        self.alpha = -math.expm1(-2 * math.pi * cfg["view"]["lowpass_hz"] * si["dt_s"])
        self.zi = {"fn_raw_N": 0.0, "ft_raw_N": 0.0}
        self.blocks: list[np.ndarray] = []
        self.passes: list[PassResult] = []

    def add(self, s: Stroke, y0: float, t0: float, rec_pass: np.ndarray) -> PassResult:
        n = len(rec_pass)
        win = steady_window(self.si, s, n, y0, self.tau, self.cfg["programme"]["infeed_mm"])
        pr = PassResult(s, t0, n, win)
        if win[1] > win[0]:
            seg = rec_pass[win[0]:win[1]]
            for name in self.MEANS:
                pr.means[name] = float(seg[:, native.REC_COLS.index(name)].mean())
        every = self.cfg["output"]["record_every"]
        blk = np.column_stack([rec_pass, np.full(n, s.index), *self._views(rec_pass), np.zeros(n)])
        self.blocks.append(blk[::every].copy() if every > 1 else blk)   # a view would keep all
        self.passes.append(pr)
        return pr

    def add_return(self, pr: PassResult, rows: np.ndarray) -> None:
        """Rows of the return after pr's stroke, in order (in as many pieces as the run
        makes): the time series goes on, decimated from the return's first row."""
        n = len(rows)
        if n == 0:
            return
        if pr.return_steps == 0:
            pr.return_t0_s = float(rows[0, native.REC_COLS.index("t_s")])
        every = self.cfg["output"]["record_every"]
        start = -pr.return_steps % every
        blk = np.column_stack([rows, np.full(n, pr.stroke.index), *self._views(rows), np.ones(n)])
        self.blocks.append(blk[start::every].copy() if every > 1 else blk)
        pr.return_steps += n

    def _views(self, rows: np.ndarray) -> list[np.ndarray]:
        views = []
        for name in ("fn_raw_N", "ft_raw_N"):   # in C: no per-step Python
            v, self.zi[name] = native.lowpass1(rows[:, native.REC_COLS.index(name)],
                                               self.alpha, self.zi[name])
            views.append(v)
        return views

    def records(self) -> np.ndarray:
        """All rows, once: the blocks are let go (the run's memory estimate,
        memory.py, counts the records once beside them)."""
        out = np.vstack(self.blocks) if self.blocks else np.empty((0, len(COLUMNS)))
        self.blocks = [out]
        return out


def _mean_height(h: np.ndarray, si: dict, stroke: Stroke, y_lo: float, y_hi: float, cols: int) -> float:
    ix0 = int(round(stroke.x_mm * 1e-3 / si["dx_m"]))
    iy0, iy1 = int(y_lo / si["dy_m"]), int(y_hi / si["dy_m"])
    return float(h[ix0:ix0 + cols, iy0:iy1].mean())


def stroke_surface(pr: "PassResult", s: Stroke, y0: float, before: np.ndarray,
                   after: np.ndarray, si: dict, wheel_cols: int) -> None:
    """What a stroke did to the surface, from the heights before and after it: the profile
    along Y under the wheel's centre and the actual infeed under the steady part (shared
    by sim.run and the co-simulation, which gets the surfaces from its checkpoints)."""
    vdt = si["table_speed_m_per_s"] * si["dt_s"]
    centre = int((s.x_mm * 1e-3 + 0.5 * si["wheel_width_m"]) / si["dx_m"])
    pr.profile_m = after[min(centre, after.shape[0] - 1)].copy()
    win = pr.window
    if win[1] > win[0]:
        # Actual infeed: how far the surface under the steady part came down.
        ya, yb = sorted((y0 + s.direction * vdt * win[0], y0 + s.direction * vdt * win[1]))
        pr.means["actual_infeed_m"] = (_mean_height(before, si, s, ya, yb, wheel_cols)
                                       - _mean_height(after, si, s, ya, yb, wheel_cols))


def run(cfg: Config, progress: bool | None = None) -> Result:
    """The run cfg describes, in process: its one description (plan.make, the run
    configuration the daemons read too) parsed by the library, which makes the model, the
    structure with its effects, and the setpoint source (the programme's passes and the
    return between them) from it; the source's steps run through the loop stroke by
    stroke, each stroke's return after it."""
    from . import memory, plan
    every = cfg["output"]["record_every"]
    need = {}

    def budget(nx, ny, steps, longest):
        need.update(memory.estimate(nx, ny, steps, longest, every))
        memory.check(need, nx, ny, steps)
    text, info, heights = plan.make(cfg, budget)
    si, tau, ratio, jobs = info["si"], info["tau"], info["ratio"], info["jobs"]
    rc = native.RunConf.from_text(text, description_name(cfg))
    proc = native.Process.from_runconf(rc)
    loop = native.ClosedLoop(proc, rc)
    src = rc.source(proc.model)
    if heights is not None:
        native.set_heights(proc, heights)
    total = info["total_steps"]
    recorder = Recorder(cfg, si, tau)
    show = cfg["output"]["progress"] if progress is None else progress
    bar = None
    if show and total > 200_000:
        from tqdm import tqdm
        bar = tqdm(total=total, unit="step", unit_scale=True, desc="grinding",
                   file=sys.stderr, disable=not sys.stderr.isatty() and progress is None)
    chunk = 50_000
    step = 0                # the source's step: the programme's clock in steps
    t_col = native.REC_COLS.index("t_s")
    # the surface each stroke starts from (heights are absolute): a new state's z-buffer
    # is the top face, 0 (grind_state_reset), unless initial heights were set
    after = proc.heights() if heights is not None else np.zeros((proc.model.nx, proc.model.ny))
    try:
        for (s, p, n, y0), nret in zip(jobs, info["returns"]):
            before = after
            rec_pass = np.empty((n, len(native.REC_COLS)), dtype=np.float64)
            for k in range(0, n, chunk):   # the source rebases at the stroke's first step
                k1 = min(n, k + chunk)
                rec_pass[k:k1] = loop.run_source(src, step + k, step + k1)
                if bar:
                    bar.update(k1 - k)
            pr = recorder.add(s, y0, float(rec_pass[0, t_col]), rec_pass)
            step += n
            for k in range(0, nret, chunk):   # the return after it: same segment, no cut
                k1 = min(nret, k + chunk)
                recorder.add_return(pr, loop.run_source(src, step + k, step + k1))
                if bar:
                    bar.update(k1 - k)
            step += nret
            after = proc.heights()   # where the next stroke starts, as its checkpoint has it
            stroke_surface(pr, s, y0, before, after, si, proc.model.wheel_cols)
    finally:
        if bar:
            bar.close()
    st = proc.state
    # the heights after the last stroke and its return are the result's (no copy more)
    res = Result(cfg, si, tau, ratio, recorder.records(), recorder.passes, after,
                 proc.removed_volume_m3(), list(st.warnings), info["return_time_s"])
    res.memory_estimate = need
    res.structure = structure_of(cfg, loop.dyn_handle)
    res._loop = loop            # the structure's owner lives as long as the result
    res._source = src
    return res


def description_name(cfg: Config) -> str:
    """How the library's messages name the run configuration made from cfg: with the
    machine file, whose structure it carries."""
    path = cfg["machine"]["file"]
    return "the run configuration" + (f" (machine file {path})" if path else "")


def structure_of(cfg: Config, handle):
    """The machine file's figures (static compliance, states, method) for the summary, of
    the structure the library made (None for a rigid machine)."""
    if not handle:
        return None
    from . import machine
    return machine.Structure(machine.load(cfg["machine"]["file"]), handle)
