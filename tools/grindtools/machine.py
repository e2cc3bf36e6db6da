"""Machine files: the machine-workpiece relative dynamics an engineer measured.

A machine file (TOML) describes the wheel-workpiece relative compliance in the contact
frame (Y feed/tangential, Z infeed/normal) either by modes, as a modal identification of a
hammer test gives them, or directly as a state-space model; see docs/machine.md and
examples/machine_paper.toml.  This module checks the file (naming the entry at fault);
plan.make writes what it holds into the run configuration, which libgrind parses into
its structure (grind_runconf_loop, which also applies the effects' structure hooks: the
extra mode) for ./grind sim and the daemons alike.
"""

from __future__ import annotations

import ctypes as C
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import native
from .config import ConfigError, read_toml

BODIES = {"wheel": 0, "workpiece": 1}
METHODS = {"auto": 0, "zoh": 1, "sundials": 2, "arkode-fixed": 3}


class Info(C.Structure):
    _fields_ = [("nstates", C.c_int), ("method", C.c_int), ("dt_s", C.c_double),
                ("D", C.c_double * 4), ("static_compliance", C.c_double * 4),
                ("max_real_eig", C.c_double), ("rtol", C.c_double), ("atol", C.c_double)]


@dataclass
class MachineFile:
    """A checked machine file, in SI."""
    path: str
    method: str = "auto"
    diverge_limit_m: float = 1e-3
    modes: list[dict[str, Any]] = field(default_factory=list)
    D: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))
    A: np.ndarray | None = None            # dense
    A_csr: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    B: np.ndarray | None = None
    Cm: np.ndarray | None = None


def _err(path: str, entry: str, value: Any, allowed: str) -> ConfigError:
    return ConfigError(f"{path}: {entry} = {value!r}: {allowed}")


def _number(path: str, entry: str, v: Any, lo: float | None = None, lo_open: bool = True) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise _err(path, entry, v, "expected a finite number")
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise _err(path, entry, v, f"must be {'>' if lo_open else '>='} {lo:g}")
    return float(v)


def _matrix(path: str, entry: str, v: Any, shape: tuple[int | None, int | None]) -> np.ndarray:
    try:
        a = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise _err(path, entry, "...", "expected a matrix of numbers (a list of rows)") from None
    if a.ndim != 2 or any(s is not None and a.shape[i] != s for i, s in enumerate(shape)):
        want = " x ".join("n" if s is None else str(s) for s in shape)
        raise ConfigError(f"{path}: {entry} has shape {' x '.join(map(str, a.shape))}: "
                          f"expected {want}")
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{path}: {entry} has a non-finite entry")
    return a


MACHINE_KEYS = {"description", "method", "diverge_limit_mm"}
MODE_KEYS = {"body", "frequency_hz", "damping_ratio", "modal_mass_kg",
             "modal_stiffness_N_per_um", "direction_yz", "residue_m_per_N_rad2_per_s2", "name"}


def load(path: str | Path) -> MachineFile:
    """Reads and checks a machine file; ConfigError names the file and the entry."""
    path = str(path)
    doc = read_toml(path)
    for section in doc:
        if section not in ("machine", "mode", "residual", "state_space"):
            raise ConfigError(f"{path}: unknown section [{section}]; known: [machine], [[mode]], "
                              "[residual], [state_space]")
    mf = MachineFile(path)
    m = doc.get("machine", {})
    for k in m:
        if k not in MACHINE_KEYS:
            raise ConfigError(f"{path}: unknown key machine.{k}; keys: {', '.join(sorted(MACHINE_KEYS))}")
    mf.method = m.get("method", "auto")
    if mf.method not in METHODS:
        raise _err(path, "machine.method", mf.method, "allowed: " + ", ".join(METHODS))
    mf.diverge_limit_m = _number(path, "machine.diverge_limit_mm", m.get("diverge_limit_mm", 1.0), 0) * 1e-3

    if "state_space" in doc and ("mode" in doc or "residual" in doc):
        raise ConfigError(f"{path}: give either [[mode]] (+ [residual]) or [state_space], not both")
    if "state_space" in doc:
        _load_state_space(path, doc["state_space"], mf)
        return mf
    res = doc.get("residual", {})
    for k in res:
        if k != "compliance_um_per_N":
            raise ConfigError(f"{path}: unknown key residual.{k}; keys: compliance_um_per_N")
    if "compliance_um_per_N" in res:
        mf.D = _matrix(path, "residual.compliance_um_per_N", res["compliance_um_per_N"], (2, 2)) * 1e-6
    modes = doc.get("mode", [])
    if not isinstance(modes, list):
        raise ConfigError(f"{path}: modes are given as [[mode]] tables")
    for i, md in enumerate(modes):
        where = f"mode {i}" + (f" ({md['name']})" if "name" in md else "")
        for k in md:
            if k not in MODE_KEYS:
                raise ConfigError(f"{path}: {where}: unknown key {k}; keys: {', '.join(sorted(MODE_KEYS))}")
        body = md.get("body", "wheel")
        if body not in BODIES:
            raise _err(path, f"{where}: body", body, "allowed: wheel, workpiece")
        f = _number(path, f"{where}: frequency_hz", md.get("frequency_hz"), 0)
        zeta = _number(path, f"{where}: damping_ratio", md.get("damping_ratio"), 0, lo_open=False)
        entry: dict[str, Any] = {"body": body, "f_hz": f, "zeta": zeta}
        if "residue_m_per_N_rad2_per_s2" in md:
            entry["residue"] = _matrix(path, f"{where}: residue_m_per_N_rad2_per_s2",
                                       md["residue_m_per_N_rad2_per_s2"], (2, 2))
        else:
            if ("modal_mass_kg" in md) == ("modal_stiffness_N_per_um" in md):
                raise ConfigError(f"{path}: {where}: give exactly one of modal_mass_kg, "
                                  "modal_stiffness_N_per_um or residue_m_per_N_rad2_per_s2")
            if "modal_mass_kg" in md:
                mass = _number(path, f"{where}: modal_mass_kg", md["modal_mass_kg"], 0)
            else:
                k = _number(path, f"{where}: modal_stiffness_N_per_um", md["modal_stiffness_N_per_um"], 0)
                mass = k * 1e6 / (2 * math.pi * f) ** 2
            d = md.get("direction_yz", [0.0, 1.0])
            if (not isinstance(d, list) or len(d) != 2
                    or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in d)
                    or math.hypot(*d) == 0):
                raise _err(path, f"{where}: direction_yz", d, "expected [y, z], not both zero")
            n = math.hypot(*d)
            entry.update(mass_kg=mass, dir=(d[0] / n, d[1] / n))
        mf.modes.append(entry)
    if not mf.modes and not np.any(mf.D):
        raise ConfigError(f"{path}: no [[mode]] and no [residual] compliance: the machine "
                          "would be rigid; leave --machine out for that")
    return mf


def _load_state_space(path: str, ss: dict[str, Any], mf: MachineFile) -> None:
    if "file" in ss:
        f = Path(ss["file"])
        if not f.is_absolute():
            f = Path(path).parent / f
        try:
            z = np.load(f)
        except (OSError, ValueError) as e:
            raise ConfigError(f"{path}: state_space.file = {str(f)!r}: cannot read: {e}") from None
        arrays = {k: z[k] for k in z.files}
        where = f"{f}"
    else:
        arrays, where = ss, path
    def get(k: str):
        if k not in arrays:
            raise ConfigError(f"{where}: state_space lacks {k}")
        return arrays[k]
    if "A_indptr" in arrays:
        ip, ix, vals = (np.asarray(get(k)) for k in ("A_indptr", "A_indices", "A_data"))
        n = len(ip) - 1
        mf.A_csr = (ip.astype(np.int32), ix.astype(np.int32), vals.astype(float))
    else:
        A = _matrix(where, "state_space.A", get("A"), (None, None))
        if A.shape[0] != A.shape[1]:
            raise ConfigError(f"{where}: state_space.A is {A.shape[0]} x {A.shape[1]}: must be square")
        mf.A, n = A, A.shape[0]
    mf.B = _matrix(where, "state_space.B", get("B"), (n, 2))
    mf.Cm = _matrix(where, "state_space.C", get("C"), (2, n))
    D = arrays.get("D_um_per_N", None)
    mf.D = np.zeros((2, 2)) if D is None else _matrix(where, "state_space.D_um_per_N", D, (2, 2)) * 1e-6


def _bind() -> C.CDLL:
    L = native.lib()
    if not getattr(L, "_dyn_bound", False):
        L.grind_dyn_get_info.restype = None
        L.grind_dyn_get_info.argtypes = [C.c_void_p, C.POINTER(Info)]
        L.grind_dyn_method_name.restype, L.grind_dyn_method_name.argtypes = C.c_char_p, [C.c_int]
        L._dyn_bound = True
    return L


class Structure:
    """The figures of a structure libgrind made from a machine file (the run
    configuration's loop, grind_runconf_loop, the effects' extra mode in it), for the
    summary."""

    def __init__(self, mf: MachineFile, handle):
        self.mf = mf
        self.info = Info()
        _bind().grind_dyn_get_info(handle, C.byref(self.info))

    def method_name(self) -> str:
        return _bind().grind_dyn_method_name(self.info.method).decode()

    def static_compliance(self) -> np.ndarray:
        return np.array(self.info.static_compliance[:]).reshape(2, 2)
