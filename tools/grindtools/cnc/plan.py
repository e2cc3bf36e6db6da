"""Jerk-limited interpolation of the programme, block by block, sampled at the period.

Each motion block is a straight line from P0 to P1 (G0, G1, and every move of the G178
cycle).  It is planned as ONE degree of freedom, the path parameter s (mm along the line,
0..L), with ruckig (offline, from rest to rest: the free ruckig plans intermediate
waypoints only through an online service, so every block is its own plan), and mapped
onto the line: p(t) = P0 + s(t) u, u = (P1 - P0) / L.  The axes then stay on the line
exactly (not only at the samples) and each axis's velocity, acceleration and jerk is
|u_i| times the path's, so the path's limits are

    v = min(F/60 (G1 only), min_i v_i / |u_i|),  a = min_i a_i / |u_i|,  j = min_i j_i / |u_i|

over the axes that move: the fastest straight line within every axis's limits.  G0 is
straight too (at the axes' limits, no F).  ruckig's Discrete duration makes each block a
whole number of periods, so every block starts and ends on a sample, and its last sample
is the end point exactly (written, not evaluated).  Each block ends at rest (exact stop):
the over-run of a stroke is where its table decelerates.

The spindle (CSV) ramps with ruckig's velocity interface within its acceleration and
jerk; M3/M5 wait until the wheel is at speed (the axes hold meanwhile), as a grinder does.

The setpoint of SYNC k is the plan at t = k T (k = 0: the start position).  Increments:
linear axes round(mm x 10000) (1 inc = 0.1 um), the spindle round(rpm x 65536 / 60) inc/s;
round half away from zero.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import ruckig

from .errors import ProgrammeError
from .gcode import Command
from .limits import LINEAR, Limits

INC_PER_MM = 10_000            # docs/canopen.md: 0x2002 of the linear axes
SPINDLE_INC_PER_REV = 65_536   # 0x2002 of the spindle
TAIL_CYCLES = 3                # hold cycles after the last block (at rest, spindle stopped)


def round_half_away(x: np.ndarray | float) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    return np.where(x >= 0, np.floor(x + 0.5), -np.floor(-x + 0.5)).astype(np.int64)


def mm_to_inc(mm) -> np.ndarray:
    return round_half_away(np.asarray(mm, dtype=float) * INC_PER_MM)


def rpm_to_inc_s(rpm) -> np.ndarray:
    return round_half_away(np.asarray(rpm, dtype=float) * SPINDLE_INC_PER_REV / 60.0)


@dataclass
class Block:
    """One planned block: samples k0+1 .. k1 of the plan are its own (k1 - k0 periods)."""
    line: int
    kind: str                   # "rapid", "linear", "stroke" (a G178 table stroke), "infeed",
                                # "cross-feed", "lift", "return", "dwell", "spindle", "hold"
    k0: int
    k1: int
    start: tuple[float, float, float]
    end: tuple[float, float, float]
    rpm0: float = 0.0
    rpm1: float = 0.0
    path_limits: tuple[float, float, float] | None = None   # v, a, j of s (mm, s)


@dataclass
class Stroke:
    """A table stroke of a G178 cycle (for the summary and the tests)."""
    line: int
    kind: str                   # "infeed" or "spark-out"
    level: int                  # infeed level 1..n (spark-out: n)
    x_mm: float
    z_mm: float
    y_from_mm: float
    y_to_mm: float


@dataclass
class Plan:
    period_s: float
    pos_mm: np.ndarray          # [N, 3] X, Y, Z at t = k T
    rpm: np.ndarray             # [N]
    line: np.ndarray            # [N] the source line of the block a sample belongs to
    blocks: list[Block]
    strokes: list[Stroke]
    warnings: list[str] = field(default_factory=list)

    @property
    def cycles(self) -> int:
        return len(self.rpm)

    @property
    def t_s(self) -> np.ndarray:
        return np.arange(self.cycles) * self.period_s

    def pos_inc(self) -> np.ndarray:
        return mm_to_inc(self.pos_mm)

    def spindle_inc_s(self) -> np.ndarray:
        return rpm_to_inc_s(self.rpm)


def _t(p) -> tuple[float, float, float]:
    return tuple(float(v) for v in p)


class _Planner:
    def __init__(self, start_mm, limits: Limits, period_s: float, source: str,
                 start_rpm: float = 0.0):
        self.L, self.T, self.source = limits, period_s, source
        self.pos = tuple(float(v) for v in start_mm)
        self.rpm = float(start_rpm)
        self.samples_pos: list[np.ndarray] = [np.array([self.pos])]
        self.samples_rpm: list[np.ndarray] = [np.array([self.rpm])]
        self.samples_line: list[np.ndarray] = [np.array([0])]
        self.k = 0
        self.blocks: list[Block] = []
        self.strokes: list[Stroke] = []
        self.warnings: list[str] = []
        self.otg = ruckig.Ruckig(1, period_s)

    # -- checks -----------------------------------------------------------------------
    def check_target(self, line: int, word: str, p) -> None:
        for i, name in enumerate(LINEAR):
            ax = self.L.axes[i]
            if not ax.min_mm <= p[i] <= ax.max_mm:
                raise ProgrammeError(
                    self.source, line, word,
                    f"{name.upper()} = {p[i]:.4f} mm is beyond the {name.upper()} axis's "
                    f"software limits {ax.min_mm:g} .. {ax.max_mm:g} mm (limits: {self.L.source})")

    # -- ruckig -----------------------------------------------------------------------
    def _plan1(self, target: float, v: float, a: float, j: float, velocity: bool,
               current: float = 0.0):
        inp = ruckig.InputParameter(1)
        if velocity:
            inp.control_interface = ruckig.ControlInterface.Velocity
            inp.current_velocity, inp.target_velocity = [current], [target]
            inp.current_position = [0.0]
        else:
            inp.current_position, inp.target_position = [0.0], [target]
            inp.current_velocity, inp.target_velocity = [0.0], [0.0]
        inp.current_acceleration, inp.target_acceleration = [0.0], [0.0]
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = [v], [a], [j]
        inp.duration_discretization = ruckig.DurationDiscretization.Discrete
        traj = ruckig.Trajectory(1)
        res = self.otg.calculate(inp, traj)
        if res not in (ruckig.Result.Working, ruckig.Result.Finished):
            raise RuntimeError(f"ruckig refused a block: {res}")
        n = int(round(traj.duration / self.T))
        return traj, n

    # -- blocks -----------------------------------------------------------------------
    def _append(self, pos: np.ndarray, rpm: np.ndarray, line: int) -> None:
        self.samples_pos.append(pos)
        self.samples_rpm.append(rpm)
        self.samples_line.append(np.full(len(rpm), line))
        self.k += len(rpm)

    def move(self, line: int, kind: str, target, feed_mm_per_min: float | None = None) -> None:
        """A straight line from the current position to target (mm), from rest to rest."""
        p0 = np.array(self.pos)
        p1 = np.array([float(v) for v in target])
        d = p1 - p0
        length = float(np.linalg.norm(d))
        if length == 0.0:
            return
        u = d / length
        moving = [i for i in range(3) if u[i] != 0.0]
        v = min(self.L.axes[i].v / abs(u[i]) for i in moving)
        a = min(self.L.axes[i].a / abs(u[i]) for i in moving)
        j = min(self.L.axes[i].j / abs(u[i]) for i in moving)
        if feed_mm_per_min is not None:
            f = feed_mm_per_min / 60.0
            if f > v * (1 + 1e-12):
                self.warnings.append(
                    f"{self.source}:{line}: F{feed_mm_per_min:g} mm/min is above what the axes "
                    f"allow on this line ({v * 60:.6g} mm/min): the feed is {v * 60:.6g}")
            v = min(v, f)
        traj, n = self._plan1(length, v, a, j, velocity=False)
        s = np.empty(n)
        for m in range(1, n + 1):
            s[m - 1] = traj.at_time(m * self.T)[0][0]
        pos = p0[None, :] + s[:, None] * u[None, :]
        for i in range(3):            # an axis that does not move keeps its value exactly
            if u[i] == 0.0:
                pos[:, i] = p0[i]
        pos[-1] = p1                  # the block's end point, exactly
        self.blocks.append(Block(line, kind, self.k, self.k + n, _t(p0), _t(p1),
                                 self.rpm, self.rpm, (v, a, j)))
        self._append(pos, np.full(n, self.rpm), line)
        self.pos = _t(p1)

    def spindle(self, line: int, rpm: float) -> None:
        if rpm == self.rpm:
            return
        sp = self.L.spindle
        traj, n = self._plan1(rpm, sp.max_rpm, sp.a, sp.j, velocity=True, current=self.rpm)
        w = np.empty(n)
        for m in range(1, n + 1):
            w[m - 1] = traj.at_time(m * self.T)[1][0]
        w[-1] = rpm
        self.blocks.append(Block(line, "spindle", self.k, self.k + n, self.pos, self.pos,
                                 self.rpm, rpm))
        self._append(np.tile(np.array(self.pos), (n, 1)), w, line)
        self.rpm = rpm

    def hold(self, line: int, kind: str, n: int) -> None:
        if n <= 0:
            return
        self.blocks.append(Block(line, kind, self.k, self.k + n, self.pos, self.pos,
                                 self.rpm, self.rpm))
        self._append(np.tile(np.array(self.pos), (n, 1)), np.full(n, self.rpm), line)

    # -- the grinding cycle -----------------------------------------------------------
    def cycle(self, c: Command) -> None:
        """G178 (docs/cnc.md): infeed levels, each a row of table strokes across X, then
        spark-out levels at the final depth."""
        w, line = c.words, c.line
        x0, _, z0 = self.pos
        u_y, v_y, zf = w["U"], w["V"], w["Z"]
        depth = z0 - zf
        if depth <= 0:
            raise ProgrammeError(self.source, line, f"Z{zf:g}",
                                 f"the final depth must be below the Z where the cycle starts "
                                 f"({z0:g} mm)")
        if "L" in w:
            n = int(w["L"])
            if "I" in w and abs(n * w["I"] - depth) > 1e-9:
                raise ProgrammeError(self.source, line, f"L{n}",
                                     f"L{n} passes of I{w['I']:g} make {n * w['I']:g} mm, not the "
                                     f"depth {depth:g} mm from Z{z0:g} to Z{zf:g}")
            levels = [z0 - depth * (l + 1) / n for l in range(n - 1)] + [zf]
        else:
            inc = w["I"]
            n = max(1, math.ceil(depth / inc - 1e-9))
            levels = [z0 - inc * (l + 1) for l in range(n - 1)] + [zf]
        # the X positions of one level: steps of Q toward X, the last flush with X
        xs = [x0]
        q = w.get("Q", 0.0)
        if q > 0:
            xe = w["X"]
            sgn = 1.0 if xe >= x0 else -1.0
            while abs(xe - xs[-1]) > 1e-9:
                nxt = xs[-1] + sgn * q
                xs.append(xe if sgn * (nxt - xe) >= -1e-9 else nxt)
        one_way = w.get("D", 0) == 1
        lift = w.get("R")
        feed = c.feed_mm_per_min
        spark = int(w.get("P", 0))
        rows = [("infeed", l + 1, z) for l, z in enumerate(levels)]
        rows += [("spark-out", len(levels), zf)] * spark
        for x in xs:
            for z in levels:
                self.check_target(line, "G178", (x, u_y, z))
                self.check_target(line, "G178", (x, v_y, z))
        if lift is not None:
            self.check_target(line, f"R{lift:g}", (x0, u_y, levels[0] + lift))
        # to the stroke's start at the current X and Z (the user has placed Z safely)
        self.move(line, "rapid", (x0, u_y, z0))
        y_at = u_y
        for kind, level, z in rows:
            for x in xs:
                if x != self.pos[0]:
                    self.move(line, "cross-feed", (x, self.pos[1], self.pos[2]))
                if z != self.pos[2]:
                    self.move(line, "infeed", (x, self.pos[1], z))
                y_to = v_y if y_at == u_y else u_y
                self.strokes.append(Stroke(line, kind, level, float(x), float(z), y_at, y_to))
                self.move(line, "stroke", (x, y_to, z), feed)
                y_at = y_to
                if one_way:
                    self.move(line, "lift", (x, y_at, z + lift))
                    self.move(line, "return", (x, u_y, z + lift))
                    y_at = u_y
        if lift is not None and not one_way:
            self.move(line, "lift", (self.pos[0], self.pos[1], self.pos[2] + lift))


def make(commands: list[Command], start_mm, limits: Limits, period_s: float,
         source: str = "<programme>", start_rpm: float = 0.0) -> Plan:
    """The sampled plan of commands from start_mm (X, Y, Z in mm, the drives' 0x6064), or
    a ProgrammeError (a target beyond the software limits, a spindle speed beyond the
    spindle's) before anything moves."""
    if not (period_s > 0):
        raise ValueError("period_s must be > 0")
    pl = _Planner(start_mm, limits, period_s, source, start_rpm)
    pl.check_target(0, "start position", pl.pos)
    for c in commands:
        if c.code in ("G0", "G1"):
            tgt = list(pl.pos)
            for i, name in enumerate("XYZ"):
                if name in c.words:
                    tgt[i] = c.words[name] if c.absolute else pl.pos[i] + c.words[name]
            word = " ".join(f"{k}{v:g}" for k, v in c.words.items() if k in "XYZ") or c.code
            pl.check_target(c.line, word, tgt)
            if c.code == "G0":
                pl.move(c.line, "rapid", tgt)
            else:
                pl.move(c.line, "linear", tgt, c.feed_mm_per_min)
        elif c.code == "G4":
            pl.hold(c.line, "dwell", math.ceil(c.words["P"] / period_s - 1e-9))
        elif c.code == "M3":
            if c.rpm > limits.spindle.max_rpm:
                raise ProgrammeError(source, c.line, f"S{c.rpm:g}",
                                     f"above the spindle's {limits.spindle.max_rpm:g} rpm "
                                     f"(limits: {limits.source})")
            pl.spindle(c.line, c.rpm)
        elif c.code == "M5":
            pl.spindle(c.line, 0.0)
        elif c.code == "G178":
            pl.cycle(c)
        elif c.code == "M30":
            pl.spindle(c.line, 0.0)
            pl.hold(c.line, "hold", TAIL_CYCLES)
    return Plan(period_s, np.concatenate(pl.samples_pos), np.concatenate(pl.samples_rpm),
                np.concatenate(pl.samples_line), pl.blocks, pl.strokes, pl.warnings)
