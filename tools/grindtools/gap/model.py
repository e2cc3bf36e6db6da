"""The gap workflow's simulator: a dataset's nominal model, and the same passes simulated.

A measured dataset's meta.json (docs/gapdata.md) states the operating point, the passes,
the wheel, the workpiece and the nominal model (force law, machine modes, contact
stiffness).  ``config_layer`` turns it into a ``./grind sim`` configuration layer (TOML
keys, shop units) and ``machine_toml`` into a machine file; ``simulate`` runs the passes
with the library (sim.run: every step in C) on one wheel-wide strip of the workpiece,
since every candidate effect is uniform across the wheel, and returns each pass's forces
in the dataset's frame:

  fn_N   the normal force on the workpiece, > 0 pressing it down: the library's fz_N (the
         force of the workpiece on the wheel, machine frame, eq. 7), what a dynamometer
         under the workpiece measures;
  ft_N   the tangential force on the workpiece along the wheel's cutting velocity:
         -spin * fy_N (force.c: fy = -fn sin b - spin ft cos b on the wheel).

The process-frame forces (fn, ft of eq. 1) differ from these by a few per mille to per
cent; comparing the wrong frame with a dynamometer would be a false finding.
"""

from __future__ import annotations

import functools
import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

@dataclass
class SimPass:
    index: int                 # 1-based
    t_s: np.ndarray            # the simulation's campaign clock
    y_mm: np.ndarray           # wheel centre relative to the workpiece
    fn_N: np.ndarray           # dataset frame (see the module's docstring)
    ft_N: np.ndarray
    fn_process_N: np.ndarray   # process frame (eq. 1)
    ft_process_N: np.ndarray
    torque_Nm: np.ndarray
    extra: dict[str, Any] = field(default_factory=dict)


def _get(meta: dict, *keys: str, default: Any = None) -> Any:
    d: Any = meta
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return default
        d = d[k]
    return d


def machine_toml(meta: dict) -> str | None:
    """The machine file of the dataset's nominal model (its radial mode along Z, its
    tangential mode along Y, both of the wheel), or None for a rigid machine."""
    modes = _get(meta, "nominal_model", "machine_modes")
    if not modes:
        return None
    lines = ["# the nominal machine of a measured dataset's meta.json (grindtools.gap.model)",
             "[machine]", 'description = "nominal machine of a measured dataset"',
             'method = "zoh"', "diverge_limit_mm = 1.0", ""]
    for name, direction in (("radial", "[0.0, 1.0]"), ("tangential", "[1.0, 0.0]")):
        md = modes.get(name)
        if not md:
            continue
        lines += ["[[mode]]", f'name = "{name}"', 'body = "wheel"',
                  f"frequency_hz = {float(md['f_Hz'])!r}", f"damping_ratio = {float(md['zeta'])!r}",
                  f"modal_stiffness_N_per_um = {float(md['k_N_per_um'])!r}",
                  f"direction_yz = {direction}", ""]
    return "\n".join(lines)


def spin_of(meta: dict) -> int:
    """+1 when the wheel's lowest point moves towards +Y.  Up (conventional) grinding with
    the wheel travelling along +y over the work: the wheel's surface at the contact moves
    against the work's motion relative to the wheel, i.e. along +y."""
    g = str(_get(meta, "wheel", "grinding", default="up")).lower()
    direction = -1 if str(_get(meta, "passes", "direction", default="+y")).strip().startswith("-") else 1
    up = not g.startswith("down")
    return direction if up else -direction


def config_layer(meta: dict, *, dy_mm: float = 0.01, effects: dict | None = None,
                 machine_file: str = "", strip: bool = True,
                 return_stroke_s: float | None = None, keep_hz: float = 200.0) -> dict:
    """A ./grind sim configuration layer (TOML tables, shop units) for the dataset's
    passes on its nominal model, with `effects` ({name: {key: value}}) enabled."""
    op, nm = meta["operating_point"], meta["nominal_model"]
    wheel, wp = meta["wheel"], meta["workpiece"]
    npass = int(_get(meta, "passes", "n_passes", default=1))
    width = float(wheel["width_mm"])
    layer: dict[str, Any] = {
        "wheel": {"diameter_mm": float(wheel["diameter_mm"]), "width_mm": width,
                  "speed_rpm": float(op["wheel_rpm"]), "spin": spin_of(meta)},
        "workpiece": {"length_mm": float(wp["length_y_mm"]),
                      "width_mm": width if strip else float(wp["width_mm"]),
                      "height_mm": float(wp.get("height_mm", 40.0))},
        "machine": {"file": machine_file},
        # one column as wide as the wheel: every candidate effect is uniform across it
        "grid": {"dx_mm": width if strip else 1.0, "dy_mm": float(dy_mm), "dt_s": 0.0},
        "force": {"K_J_per_mm3": float(nm["K_J_per_mm3"]), "n": float(nm["n"]),
                  "mu": float(nm["mu_Fn_over_Ft"]),
                  "contact_stiffness_N_per_um": float(nm.get("contact_stiffness_N_per_um",
                                                             math.inf))},
        "filter": {"enabled": True, "keep_hz": float(keep_hz)},
        "programme": {"infeed_mm": float(op["infeed_mm"]),
                      "table_speed_m_per_min": float(op["table_speed_m_per_min"]),
                      "passes": npass, "spark_out_passes": 0, "cross_feed_mm": 0.0,
                      "x_start_mm": 0.0, "alternate": False},
        "output": {"record_every": 1, "progress": False},
        "effects": {},
    }
    if return_stroke_s is not None and npass > 1:
        layer["programme"]["return_stroke_s"] = float(return_stroke_s)
    unb = float(nm.get("wheel_unbalance_um", 0.0) or 0.0)
    eff = {k: dict(v) for k, v in (effects or {}).items()}
    if unb and "unbalance" not in eff:
        eff["unbalance"] = {"eccentricity_um": unb}
    for name, keys in eff.items():
        layer["effects"][name] = {"enabled": True, **keys}
    _merge_layer(layer, meta.get("_override", {}).get("layer", {}))
    if machine_file_of(meta):
        layer["machine"]["file"] = machine_file_of(meta)
    return layer


def _merge_layer(dst: dict, src: dict) -> None:
    """dst's sections updated key by key from src ([effects.NAME] one effect at a time)."""
    for sec, keys in src.items():
        if sec == "effects":
            for name, kv in keys.items():
                dst.setdefault("effects", {}).setdefault(name, {}).update(kv)
        else:
            dst.setdefault(sec, {}).update(keys)


def machine_file_of(meta: dict) -> str | None:
    """A machine file that stands for the metadata's modes: --machine, or the one a
    simulator run or co-simulation was made with (its derived meta)."""
    f = meta.get("_override", {}).get("machine_file")
    if f:
        return f
    nm = meta.get("nominal_model", {})
    if not nm.get("machine_modes") and nm.get("machine_file"):
        return str(Path(nm["machine_file"]).resolve())
    return None


#: the sections of a --config file that may change the nominal model (the passes, the
#: strip and the grid are the dataset's)
OVERRIDE_SECTIONS = ("force", "machine", "effects", "filter")


def with_overrides(meta: dict, config_files=(), machine_file: str | None = None) -> dict:
    """The dataset's meta with a user's nominal model over its own: --config files
    (./grind sim configs; their [force], [machine], [effects], [filter] sections) and
    --machine (a machine file instead of the metadata's modes).  ConfigError names the
    file and the section or entry at fault."""
    import copy
    from .. import config as cfgmod
    out = copy.deepcopy(meta)
    layer: dict = {}
    for f in config_files or ():
        doc = cfgmod.read_toml(f)
        for sec, keys in doc.items():
            if sec not in OVERRIDE_SECTIONS:
                raise cfgmod.ConfigError(
                    f"{f}: [{sec}]: ./grind gap takes the nominal model's sections only "
                    f"({', '.join('[' + s + ']' for s in OVERRIDE_SECTIONS)}); the passes, "
                    "the workpiece and the grid are the dataset's")
        _merge_layer(layer, doc)
    mfile = machine_file or layer.get("machine", {}).get("file")
    if mfile:
        from .. import machine
        machine.load(mfile)                  # checked now, with the file's own messages
        mfile = str(Path(mfile).resolve())
    out["_override"] = {"layer": layer, "machine_file": mfile or None}
    return out


_MACHINE_DIR: tempfile.TemporaryDirectory | None = None
_MACHINE_FILES: dict[str, str] = {}


def _machine_path(text: str) -> str:
    """A machine file holding text, written once per process and text (the fits simulate
    hundreds of times on the same machine), removed when the process ends."""
    global _MACHINE_DIR
    if text not in _MACHINE_FILES:
        if _MACHINE_DIR is None:
            _MACHINE_DIR = tempfile.TemporaryDirectory(prefix="grind-gap-")
        path = Path(_MACHINE_DIR.name) / f"machine-{len(_MACHINE_FILES)}.toml"
        path.write_text(text)
        _MACHINE_FILES[text] = str(path)
    return _MACHINE_FILES[text]


@functools.lru_cache(maxsize=1)
def _defaults():
    """The shipped defaults, read once (merge copies what it changes)."""
    from .. import config as cfgmod
    return cfgmod.load()


def simulate(meta: dict, effects: dict | None = None, *, dy_mm: float = 0.01,
             return_stroke_s: float | None = None, keep_hz: float = 200.0,
             grit: dict | None = None) -> list[SimPass]:
    """The dataset's passes simulated on its nominal model plus `effects`
    ({name: {key: value}}, the library's [effects.NAME] keys) and, if given, grit noise
    (the library's [effects.grit] keys: sigma, tau_s, seed); one SimPass per pass."""
    if grit:
        effects = {**(effects or {}), "grit": dict(grit)}
    from .. import config as cfgmod
    from .. import sim
    text = None if machine_file_of(meta) else machine_toml(meta)
    mfile = _machine_path(text) if text is not None else ""
    layer = config_layer(meta, dy_mm=dy_mm, effects=effects, machine_file=mfile,
                         return_stroke_s=return_stroke_s, keep_hz=keep_hz)
    cfg = cfgmod.merge(_defaults(), layer, "the dataset's nominal model")
    cfgmod.check_consistency(cfg)
    return passes_of(sim.run(cfg, progress=False), cfg)


def passes_of(res, cfg) -> list[SimPass]:
    """A sim.run result's cutting strokes as SimPasses in the dataset's frame (the return
    strokes between them left out: the wheel is lifted, nothing is measured)."""
    from .. import sim
    rec = res.records
    col = sim.COLUMNS.index
    spin = int(cfg["wheel"]["spin"])
    out = []
    for k, pr in enumerate(res.passes):
        r = rec[(rec[:, col("pass")] == pr.stroke.index) & (rec[:, col("returning")] == 0)]
        out.append(SimPass(index=k + 1, t_s=r[:, col("t_s")], y_mm=r[:, col("y_m")] * 1e3,
                           fn_N=r[:, col("fz_N")], ft_N=-spin * r[:, col("fy_N")],
                           fn_process_N=r[:, col("fn_N")], ft_process_N=r[:, col("ft_N")],
                           torque_Nm=r[:, col("torque_Nm")],
                           extra={"actual_infeed_m": pr.means.get("actual_infeed_m"),
                                  "window": pr.window}))
    return out
