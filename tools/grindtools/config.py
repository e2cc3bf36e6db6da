"""Configuration: the one place that knows every key, its type, unit and allowed range.

A run's configuration is built in layers: the shipped defaults (params/default.toml), then
each ``--config FILE`` in order, then command-line flags.  Every layer is checked against
the schema below, so a mistyped key, a wrong type or an out-of-range value is reported
with the file (or flag), the key, the value and what is allowed, before anything runs or
is written.  Keys carry shop units in their names (``infeed_mm``); :func:`to_si` converts
once, at this edge, to the SI values the C library takes.
"""

from __future__ import annotations

import math
import os
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

ROOT = Path(__file__).resolve().parents[2]
DEFAULTS = ROOT / "params" / "default.toml"


class ConfigError(ValueError):
    """A configuration problem a user can act on: where, which key, what value, what is allowed."""


@dataclass(frozen=True)
class Key:
    kind: type  # float, int, bool
    check: Callable[[Any], bool]
    allowed: str


def _num(lo: float | None = None, hi: float | None = None, lo_open: bool = True,
         inf_ok: bool = False) -> Key:
    def check(v: float) -> bool:
        if math.isnan(v):
            return False
        if math.isinf(v):
            return inf_ok and v > 0
        if lo is not None and (v <= lo if lo_open else v < lo):
            return False
        return hi is None or v <= hi

    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {lo:g}")
    if hi is not None:
        parts.append(f"<= {hi:g}")
    text = "a number " + " and ".join(parts) if parts else "a finite number"
    if inf_ok:
        text += " (or inf)"
    return Key(float, check, text)


def _int(lo: int, hi: int | None = None) -> Key:
    return Key(int, lambda v: v >= lo and (hi is None or v <= hi),
               f"an integer >= {lo}" + (f" and <= {hi}" if hi is not None else ""))


def _choice(*values: int) -> Key:
    return Key(int, lambda v: v in values, "one of " + ", ".join(str(v) for v in values))


BOOL = Key(bool, lambda v: True, "true or false")
PATH = Key(str, lambda v: True, "a file path (empty: none)")

SCHEMA: dict[str, dict[str, Key]] = {
    "wheel": {
        "diameter_mm": _num(0, 2000),
        "width_mm": _num(0, 1000),
        "speed_rpm": _num(0, 20000),
        "spin": _choice(1, -1),
    },
    "workpiece": {
        "length_mm": _num(0, 10000),
        "width_mm": _num(0, 10000),
        "height_mm": _num(0, 10000),
        "initial_waviness_um": _num(0, 1000, lo_open=False),
        "initial_waviness_wavelength_mm": _num(0, 10000),
    },
    "machine": {
        "file": PATH,
    },
    "surface": {
        "lambda_c_mm": _num(0, 1000),
        "lambda_f_mm": _num(0, 10000),
    },
    "view": {
        "lowpass_hz": _num(0, 1e5),
    },
    "grid": {
        "dx_mm": _num(0, 100),
        "dy_mm": _num(0, 10),
        "dt_s": _num(0, 1, lo_open=False),
    },
    "force": {
        "K_J_per_mm3": _num(0, 1e4),
        "n": _num(0, 1, lo_open=False),
        "mu": _num(0, 100),
        "contact_stiffness_N_per_um": _num(0, inf_ok=True),
    },
    "filter": {
        "enabled": BOOL,
        "keep_hz": _num(0, 1e6),
        "min_ratio": _num(1, 1e6, lo_open=False),
    },
    "programme": {
        "infeed_mm": _num(0, 10, lo_open=False),
        "table_speed_m_per_min": _num(0, 200),
        "passes": _int(1, 100000),
        "spark_out_passes": _int(0, 100000),
        "cross_feed_mm": _num(0, 10000, lo_open=False),
        "x_start_mm": _num(0, 10000, lo_open=False),
        "alternate": BOOL,
        "return_stroke_s": _num(0, 3600, lo_open=False),
        "return_clearance_mm": _num(0, 100),
    },
    "output": {
        "record_every": _int(1),
        "progress": BOOL,
    },
}
# n must stay below 1 (eps = 1 - n > 0 in eq. 13).
SCHEMA["force"]["n"] = Key(float, lambda v: math.isfinite(v) and 0 <= v < 1,
                           "a number >= 0 and < 1 (eps = 1 - n must be positive)")

Config = dict[str, dict[str, Any]]

# Sections that became effects (grind/effect.h): a config still using them is told where.
MOVED = {"unbalance": "effects.unbalance", "runout": "effects.runout", "drives": "effects.servo"}

_SCHEMA: dict[str, dict[str, Key]] | None = None


def schema() -> dict[str, dict[str, Key]]:
    """SCHEMA and, derived from the library's effect registry, one section effects.NAME per
    effect: enabled (false by default) and its parameters, with the ranges of the C
    descriptors (grind/effect.h; the library is asked, nothing is written again here)."""
    global _SCHEMA
    if _SCHEMA is None:
        from . import native
        full = dict(SCHEMA)
        for e in native.effects():
            keys = {"enabled": BOOL}
            for q in e.params:
                ok = (lambda name, key: lambda v: native.effect_key_ok(name, key, v))(e.name, q.key)
                keys[q.key] = Key(str if q.choices else float, ok, q.allowed())
            full[f"effects.{e.name}"] = keys
        _SCHEMA = full
    return _SCHEMA


def effect_defaults() -> Config:
    """The effects' sections with the registry's defaults, every effect off."""
    from . import native
    return {f"effects.{e.name}": {"enabled": False, **{q.key: default_of(q) for q in e.params}}
            for e in native.effects()}


def default_of(q) -> Any:
    """A parameter's default as the configuration writes it (a choice by its name)."""
    return q.choices[int(q.default)] if q.choices else float(q.default)


def effect_values(e, sec: dict[str, Any]) -> list[float]:
    """An effect section's values as the library takes them (a choice as its index)."""
    return [float(q.choices.index(sec[q.key])) if q.choices else float(sec[q.key])
            for q in e.params]


def effect_lines(cfg: Config) -> list[str]:
    """The enabled effects as the run configuration carries them, "NAME KEY=VALUE ...", in
    the registry's order, values as hexadecimal floats (exact): the one serialised form
    that ./grind sim hands to the library and ./grind cosim writes for the daemons."""
    from . import native
    out = []
    for e in native.effects():
        sec = cfg[f"effects.{e.name}"]
        if sec["enabled"]:
            vals = effect_values(e, sec)
            out.append(" ".join([e.name] + [f"{q.key}={v.hex()}" for q, v in zip(e.params, vals)]))
    return out


def _coerce(where: str, section: str, key: str, value: Any) -> Any:
    spec = schema()[section][key]
    name = f"{section}.{key}"
    if spec.kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: {name} = {value!r}: expected {spec.allowed}")
        return value
    if spec.kind is bool:
        if isinstance(value, str) and value.lower() in ("true", "false"):
            value = value.lower() == "true"
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: {name} = {value!r}: expected {spec.allowed}")
        return value
    if spec.kind is int:
        if isinstance(value, str):
            try:
                value = int(value)
            except ValueError:
                raise ConfigError(f"{where}: {name} = {value!r}: expected {spec.allowed}") from None
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: {name} = {value!r}: expected {spec.allowed}")
    else:
        if isinstance(value, str):
            try:
                value = float(value)
            except ValueError:
                raise ConfigError(f"{where}: {name} = {value!r}: expected {spec.allowed}") from None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: {name} = {value!r}: expected {spec.allowed}")
        value = float(value)
    if not spec.check(value):
        raise ConfigError(f"{where}: {name} = {value!r} is out of range: allowed is {spec.allowed}")
    return value


def _tables(layer: dict[str, Any], where: str):
    """(section, table) of a layer, [effects.NAME] tables as section "effects.NAME"."""
    for section, table in layer.items():
        if section == "effects" and isinstance(table, dict):
            known = [s.partition(".")[2] for s in schema() if s.startswith("effects.")]
            for name, sub in table.items():
                if f"effects.{name}" not in schema():
                    raise ConfigError(f"{where}: unknown effect [effects.{name}]; this library "
                                      "has: " + ", ".join(known))
                yield f"effects.{name}", sub
        else:
            yield section, table


def merge(base: Config, layer: dict[str, Any], where: str) -> Config:
    """Returns base updated by layer, every key of layer checked against the schema."""
    out = {s: dict(v) for s, v in base.items()}
    sch = schema()
    for section, table in _tables(layer, where):
        if section in MOVED:
            raise ConfigError(f"{where}: section [{section}] is now [{MOVED[section]}] (effects "
                              "are switched on with enabled = true; ./grind effects lists them)")
        if section not in sch:
            raise ConfigError(f"{where}: unknown section [{section}]; known sections: "
                              + ", ".join(sch))
        if not isinstance(table, dict):
            raise ConfigError(f"{where}: [{section}] must be a table of keys")
        for key, value in table.items():
            if key not in sch[section]:
                raise ConfigError(f"{where}: unknown key {section}.{key}; keys of [{section}]: "
                                  + ", ".join(sch[section]))
            out.setdefault(section, {})[key] = _coerce(where, section, key, value)
    return out


def read_toml(path: str | os.PathLike[str]) -> dict[str, Any]:
    p = Path(path)
    try:
        with p.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such config file") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{p}: not valid TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"{p}: not UTF-8 text (byte 0x{e.object[e.start]:02x} at offset "
                          f"{e.start}); TOML files are UTF-8") from None
    except OSError as e:
        raise ConfigError(f"{p}: cannot read: {e.strerror}") from None


def load(files: list[str] = (), overrides: list[tuple[str, str, Any]] = ()) -> Config:
    """Defaults, then each file, then (where, 'section.key', value) overrides; checked."""
    cfg = merge(effect_defaults(), read_toml(DEFAULTS), str(DEFAULTS))
    missing = [f"{s}.{k}" for s in SCHEMA for k in SCHEMA[s] if k not in cfg.get(s, {})]
    if missing:
        raise ConfigError(f"{DEFAULTS}: the shipped defaults lack keys: {', '.join(missing)}")
    for f in files:
        cfg = merge(cfg, read_toml(f), str(f))
    for where, dotted, value in overrides:
        section, _, key = dotted.rpartition(".")
        if section.startswith("effects."):
            cfg = merge(cfg, {"effects": {section[8:]: {key: value}}}, where)
        else:
            cfg = merge(cfg, {section: {key: value}}, where)
    check_consistency(cfg)
    return cfg


def check_consistency(cfg: Config) -> None:
    """Checks that involve more than one key (each message names all of them)."""
    w, wp, g, p = cfg["wheel"], cfg["workpiece"], cfg["grid"], cfg["programme"]
    from . import native
    msg = native.model_refusal(to_si(cfg))  # the grid's and the wheel's rules: model.c's
    if msg:
        raise ConfigError(in_keys(msg))
    depth = p["infeed_mm"] * p["passes"]
    if depth > wp["height_mm"]:
        raise ConfigError(f"programme.infeed_mm x programme.passes = {depth:g} mm exceeds "
                          f"workpiece.height_mm = {wp['height_mm']:g}")
    if p["x_start_mm"] + w["width_mm"] > wp["width_mm"] + 1e-9:
        raise ConfigError(f"programme.x_start_mm = {p['x_start_mm']:g}: the wheel "
                          f"({w['width_mm']:g} mm wide) must fit on the workpiece "
                          f"({wp['width_mm']:g} mm); allowed is <= "
                          f"{wp['width_mm'] - w['width_mm']:g}")
    for e in native.effects():   # the effects' own cross-parameter rules, from the library
        sec = cfg[f"effects.{e.name}"]
        if sec["enabled"]:
            msg = native.effect_check(e.name, effect_values(e, sec))
            if msg:
                raise ConfigError(msg)
    s = cfg["surface"]
    if s["lambda_c_mm"] >= s["lambda_f_mm"]:
        raise ConfigError(f"surface.lambda_c_mm = {s['lambda_c_mm']:g} must be shorter than "
                          f"surface.lambda_f_mm = {s['lambda_f_mm']:g}")
    if cfg["filter"]["enabled"]:   # eq. 11's rule is the library's (grind_filter_tau_eq11)
        f, si = cfg["filter"], to_si(cfg)
        try:
            native.filter_tau_eq11(si["table_speed_m_per_s"], si["dy_m"], f["keep_hz"],
                                   f["min_ratio"])
        except native.GrindError:
            ratio = (si["table_speed_m_per_s"] / si["dy_m"]) / f["keep_hz"]
            raise ConfigError(
                f"eq. 11 is not met: (table speed / grid.dy_mm) / filter.keep_hz = {ratio:.3g} is "
                f"below filter.min_ratio = {f['min_ratio']:g}; refine grid.dy_mm, raise the "
                "table speed or lower filter.keep_hz") from None


# The library's config fields (SI) as the configuration's keys (shop units): to_si's
# conversions the other way, for the library's messages.
_FIELD_KEYS = {"wheel_diameter_m": ("wheel.diameter_mm", 1e3),
               "wheel_width_m": ("wheel.width_mm", 1e3),
               "workpiece_length_m": ("workpiece.length_mm", 1e3),
               "workpiece_width_m": ("workpiece.width_mm", 1e3),
               "dx_m": ("grid.dx_mm", 1e3), "dy_m": ("grid.dy_mm", 1e3),
               "K_J_per_m3": ("force.K_J_per_mm3", 1e-9),
               "contact_stiffness_N_per_m": ("force.contact_stiffness_N_per_um", 1e-6),
               "dt_s": ("grid.dt_s", 1.0), "n": ("force.n", 1.0), "mu": ("force.mu", 1.0)}


def in_keys(msg: str) -> str:
    """A library message about grind_config fields, said in the configuration's keys:
    "wheel_width_m = 0.3" becomes "wheel.width_mm = 300"."""
    def sub(m: re.Match) -> str:
        key, f = _FIELD_KEYS[m.group(1)]
        v = m.group(2)
        return f"{key} = {float(v) * f:g}" if v else key
    names = "|".join(sorted(_FIELD_KEYS, key=len, reverse=True))
    return re.sub(rf"\b({names})\b(?: = ([-+0-9.eE]+|inf))?", sub, msg)


def x_positions(cfg: Config) -> list[float]:
    """Left-face X (mm) of each stroke of one infeed level: cross-feed steps until the
    wheel has covered the workpiece, the last one flush with the far edge."""
    p, w, wp = cfg["programme"], cfg["wheel"], cfg["workpiece"]
    x0, step, last = p["x_start_mm"], p["cross_feed_mm"], wp["width_mm"] - w["width_mm"]
    if step <= 0:
        return [x0]
    xs = [x0]
    while xs[-1] < last - 1e-9:
        xs.append(min(xs[-1] + step, last))
    return xs


def to_si(cfg: Config) -> dict[str, Any]:
    """The SI values the C library takes (grind_config), plus the programme in SI."""
    w, wp, g, f, p = (cfg[k] for k in ("wheel", "workpiece", "grid", "force", "programme"))
    vw = p["table_speed_m_per_min"] / 60.0
    dy = g["dy_mm"] * 1e-3
    dt = g["dt_s"] if g["dt_s"] > 0 else dy / vw
    return {
        "wheel_diameter_m": w["diameter_mm"] * 1e-3,
        "wheel_width_m": w["width_mm"] * 1e-3,
        "wheel_spin": int(w["spin"]),
        "workpiece_length_m": wp["length_mm"] * 1e-3,
        "workpiece_width_m": wp["width_mm"] * 1e-3,
        "dx_m": g["dx_mm"] * 1e-3,
        "dy_m": dy,
        "K_J_per_m3": f["K_J_per_mm3"] * 1e9,
        "n": f["n"],
        "mu": f["mu"],
        "chip_thickness_ref_m": 1e-3,  # the paper's K is in mm units (Table 2)
        "contact_stiffness_N_per_m": f["contact_stiffness_N_per_um"] * 1e6,
        "dt_s": dt,
        "table_speed_m_per_s": vw,
        "omega_rad_per_s": w["speed_rpm"] * 2 * math.pi / 60.0,
    }
