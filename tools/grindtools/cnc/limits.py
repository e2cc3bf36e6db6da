"""The machine's limits for the CNC emulator: each axis's velocity, acceleration and jerk
(the planner's bounds), its software limits (the planner's check and the drives' 0x607D),
the spindle's speed and ramp, and the drives' supervision (following-error window and
time-out, heartbeats).  One TOML file (``--limits FILE``) over the defaults below; every
key is checked, and a wrong one is reported with the file, the key, the value and what is
allowed, before anything is sent on the bus.

Units are in the keys (shop units at the edge, as in params/default.toml); inside the
emulator linear axes are in mm, mm/s, mm/s^2, mm/s^3 and the spindle in rpm, rpm/s, rpm/s^2.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import CncError

LINEAR = ("x", "y", "z")

# The defaults, as a limits file would write them (docs/cnc.md shows this table).
DEFAULTS: dict[str, dict[str, Any]] = {
    # X traverse: the wheel across the workpiece's width (0..210 mm)
    "x": {"v_m_per_s": 0.2, "a_m_per_s2": 1.0, "j_m_per_s3": 20.0,
          "min_mm": -10.0, "max_mm": 220.0},
    # Y table: the stroke along the workpiece's length (0..260 mm) with over-run
    "y": {"v_m_per_s": 0.5, "a_m_per_s2": 2.0, "j_m_per_s3": 50.0,
          "min_mm": -100.0, "max_mm": 400.0},
    # Z infeed: slow and stiff; z = 0 is the workpiece's top face
    "z": {"v_m_per_s": 0.02, "a_m_per_s2": 0.2, "j_m_per_s3": 5.0,
          "min_mm": -50.0, "max_mm": 100.0},
    "spindle": {"max_rpm": 3000.0, "a_rpm_per_s": 1500.0, "j_rpm_per_s2": 6000.0},
    "drives": {
        "following_error_window_mm": 0.1,     # 0x6065 (linear axes)
        "following_error_timeout_ms": 10,     # 0x6066
        "heartbeat_ms": 100,                  # 0x1017: each drive's heartbeat
        "master_id": 127,                     # the emulator's node id (its heartbeat 0x700+id)
        "master_heartbeat_ms": 50,            # the emulator's heartbeat period
        "master_heartbeat_timeout_ms": 250,   # 0x1016: the drives' watch of it
        "sync_watchdog": False,               # 0x1006 = the period (SYNC loss -> quick stop)
    },
}

# key -> (kind, check, allowed)
_POS = (float, lambda v: math.isfinite(v) and v > 0, "a finite number > 0")
_FIN = (float, math.isfinite, "a finite number")
_SCHEMA: dict[str, dict[str, tuple]] = {
    **{a: {"v_m_per_s": _POS, "a_m_per_s2": _POS, "j_m_per_s3": _POS,
           "min_mm": _FIN, "max_mm": _FIN} for a in LINEAR},
    "spindle": {"max_rpm": _POS, "a_rpm_per_s": _POS, "j_rpm_per_s2": _POS},
    "drives": {
        "following_error_window_mm": (float, lambda v: v > 0 and v <= 100_000,
                                      "a number > 0 and <= 100000"),
        "following_error_timeout_ms": (int, lambda v: 0 <= v <= 65535, "an integer 0..65535"),
        "heartbeat_ms": (int, lambda v: 1 <= v <= 65535, "an integer 1..65535"),
        "master_id": (int, lambda v: 1 <= v <= 127, "an integer 1..127 (not a drive's id)"),
        "master_heartbeat_ms": (int, lambda v: 1 <= v <= 10000, "an integer 1..10000"),
        "master_heartbeat_timeout_ms": (int, lambda v: 0 <= v <= 65535,
                                        "an integer 0..65535 (0: not watched)"),
        "sync_watchdog": (bool, lambda v: True, "true or false"),
    },
}


@dataclass(frozen=True)
class Axis:
    name: str
    v: float        # mm/s
    a: float        # mm/s^2
    j: float        # mm/s^3
    min_mm: float
    max_mm: float


@dataclass(frozen=True)
class Spindle:
    max_rpm: float
    a: float        # rpm/s
    j: float        # rpm/s^2


@dataclass(frozen=True)
class Drives:
    following_error_window_mm: float
    following_error_timeout_ms: int
    heartbeat_ms: int
    master_id: int
    master_heartbeat_ms: int
    master_heartbeat_timeout_ms: int
    sync_watchdog: bool


@dataclass(frozen=True)
class Limits:
    axes: tuple[Axis, Axis, Axis]   # X, Y, Z
    spindle: Spindle
    drives: Drives
    source: str                      # the file, or "defaults"
    table: dict                      # the merged TOML values (cnc.json writes them)

    def axis(self, name: str) -> Axis:
        return self.axes[LINEAR.index(name)]


def load(path: str | Path | None = None) -> Limits:
    """The defaults, overridden by the TOML file at path (if any); a CncError names the
    file, the key, the value and what is allowed."""
    table = {s: dict(v) for s, v in DEFAULTS.items()}
    source = "defaults"
    if path is not None:
        source = str(path)
        try:
            with open(path, "rb") as f:
                data = tomllib.load(f)
        except OSError as e:
            raise CncError(f"--limits {path}: cannot read: {e.strerror}") from None
        except tomllib.TOMLDecodeError as e:
            raise CncError(f"--limits {path}: not TOML: {e}") from None
        for sec, vals in data.items():
            if sec not in _SCHEMA or not isinstance(vals, dict):
                raise CncError(f"{path}: unknown section [{sec}] (known: "
                               f"{', '.join('[' + s + ']' for s in _SCHEMA)})")
            for key, v in vals.items():
                if key not in _SCHEMA[sec]:
                    raise CncError(f"{path}: [{sec}] unknown key {key!r} (known: "
                                   f"{', '.join(_SCHEMA[sec])})")
                table[sec][key] = v
    for sec, keys in _SCHEMA.items():
        for key, (kind, check, allowed) in keys.items():
            v = table[sec][key]
            ok_type = (isinstance(v, bool) if kind is bool else
                       isinstance(v, int) and not isinstance(v, bool) if kind is int else
                       isinstance(v, (int, float)) and not isinstance(v, bool))
            if not ok_type or not check(v):
                raise CncError(f"{source}: [{sec}] {key} = {v!r}: must be {allowed}")
            if kind is float:
                table[sec][key] = float(v)
    for a in LINEAR:
        if table[a]["min_mm"] >= table[a]["max_mm"]:
            raise CncError(f"{source}: [{a}] min_mm = {table[a]['min_mm']:g} must be below "
                           f"max_mm = {table[a]['max_mm']:g}")
    axes = tuple(Axis(a, table[a]["v_m_per_s"] * 1e3, table[a]["a_m_per_s2"] * 1e3,
                      table[a]["j_m_per_s3"] * 1e3, table[a]["min_mm"], table[a]["max_mm"])
                 for a in LINEAR)
    s = table["spindle"]
    return Limits(axes, Spindle(s["max_rpm"], s["a_rpm_per_s"], s["j_rpm_per_s2"]),
                  Drives(**table["drives"]), source, table)
