"""ctypes binding to libgrind (the C library does all the numerics; Python only drives it).

The struct mirrors below follow libgrind/include/grind/grind.h field by field; on load
their sizes are checked against grind_sizeof_*(), so a header change that is not mirrored
here fails loudly instead of corrupting memory.
"""

from __future__ import annotations

import ctypes as C
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import ROOT


class GrindError(RuntimeError):
    """A libgrind call failed; the message is the library's own."""


class Config(C.Structure):
    _fields_ = [
        ("wheel_diameter_m", C.c_double),
        ("wheel_width_m", C.c_double),
        ("wheel_spin", C.c_int),
        ("workpiece_length_m", C.c_double),
        ("workpiece_width_m", C.c_double),
        ("dx_m", C.c_double),
        ("dy_m", C.c_double),
        ("max_grid_bytes", C.c_double),
        ("K_J_per_m3", C.c_double),
        ("n", C.c_double),
        ("mu", C.c_double),
        ("chip_thickness_ref_m", C.c_double),
        ("contact_stiffness_N_per_m", C.c_double),
        ("dt_s", C.c_double),
        ("filter_tau_s", C.c_double),
    ]


class Model(C.Structure):
    _fields_ = [
        ("cfg", Config),
        ("nx", C.c_int),
        ("ny", C.c_int),
        ("radius_m", C.c_double),
        ("wheel_cols", C.c_int),
        ("max_rows", C.c_int),
        ("eps", C.c_double),
        ("ec_scale", C.c_double),
        ("contact_compliance_m_per_N", C.c_double),
        ("filter_alpha", C.c_double),
    ]


class Pose(C.Structure):
    _fields_ = [("x_m", C.c_double), ("y_m", C.c_double), ("z_m", C.c_double),
                ("omega_rad_per_s", C.c_double)]


class Output(C.Structure):
    _fields_ = [(n, C.c_double) for n in (
        "fn_N", "ft_N", "fx_N", "fy_N", "fz_N", "torque_Nm", "mrr_m3_per_s",
        "contact_deflection_m", "engaged_cells")]


WARN_COUNT = 2


class State(C.Structure):
    _fields_ = [
        ("z", C.POINTER(C.c_float)),
        ("z_datum_m", C.c_double),
        ("z_top_m", C.c_double),
        ("wheel_z", C.c_void_p),
        ("w_sin", C.c_void_p),
        ("w_cos", C.c_void_p),
        ("strip_dv", C.c_void_p),
        ("strip_sin", C.c_void_p),
        ("strip_cos", C.c_void_p),
        ("strip_cells", C.c_void_p),
        ("raw", Output),
        ("out", Output),
        ("trail_valid", C.c_int),
        ("prev_dir", C.c_int),
        ("prev_x_m", C.c_double),
        ("prev_y_m", C.c_double),
        ("prev_zeff_m", C.c_double),
        ("prev_lift_m", C.c_double),
        ("prev2_lift_m", C.c_double),
        ("step", C.c_int64),
        ("cells_swept", C.c_int64),
        ("removed_m3", C.c_double),
        ("warnings", C.c_int64 * WARN_COUNT),
        ("cut_undo", C.c_void_p),
    ]


class Pass(C.Structure):
    _fields_ = [("x_m", C.c_double), ("z_m", C.c_double), ("table_speed_m_per_s", C.c_double),
                ("omega_rad_per_s", C.c_double), ("direction", C.c_int)]


class Return(C.Structure):
    """grind_return (grind/source.h): the return between strokes."""
    _fields_ = [("time_s", C.c_double), ("clear_z_m", C.c_double)]


REC_COLS = ["t_s", "y_m", "z_m", "fn_N", "ft_N", "fx_N", "fy_N", "fz_N", "torque_Nm",
            "mrr_m3_per_s", "engaged_cells", "contact_deflection_m", "fn_raw_N", "ft_raw_N",
            "disp_y_m", "disp_z_m"]


def lowpass1(x: np.ndarray, alpha: float, state: float) -> tuple[np.ndarray, float]:
    """grind_lowpass1 over x from state: (y, the state after it)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    y = np.empty_like(x)
    st = C.c_double(state)
    dp = C.POINTER(C.c_double)
    lib().grind_lowpass1(x.ctypes.data_as(dp), y.ctypes.data_as(dp),
                         len(x), alpha, C.byref(st))
    return y, st.value


def write_csv(path, header: str, table: np.ndarray, integer: list[bool] | None = None,
              digits: int = 9) -> None:
    """grind_table_write_csv: table (rows x columns of float64) to path as CSV, each value
    %.{digits}g or, in the integer columns, its integer part; OSError naming the path
    (a full disk, a read-only folder)."""
    t = np.ascontiguousarray(table, dtype=np.float64)
    if t.ndim != 2:
        raise ValueError("write_csv: a 2-D table")
    flags = (C.c_ubyte * t.shape[1])(*([int(bool(x)) for x in integer] if integer
                                       else [0] * t.shape[1]))
    err = C.create_string_buffer(1024)
    rc = lib().grind_table_write_csv(os.fsencode(path), header.encode(),
                                     t.ctypes.data_as(C.POINTER(C.c_double)), t.shape[0],
                                     t.shape[1], flags, digits, err, len(err))
    if rc != 0:
        msg = err.value.decode(errors="replace")
        what = msg.partition(": ")[2] or msg
        raise OSError(rc, what, str(path))


def _find_library() -> Path:
    env = os.environ.get("GRIND_LIB")
    candidates = [Path(env)] if env else []
    candidates += [ROOT / "build" / "libgrind" / "libgrind.so"]
    for c in candidates:
        if c.is_file():
            return c
    raise GrindError("libgrind.so not found (looked in: " + ", ".join(map(str, candidates))
                     + "); build it first with ./grind build")


class CheckpointInfo(C.Structure):
    """grind_checkpoint_info: where the run resumes, and the run configuration's hash."""
    _fields_ = [("step", C.c_int64), ("pass_index", C.c_int32), ("reserved", C.c_int32),
                ("tag", C.c_uint64)]


def _load() -> C.CDLL:
    lib = C.CDLL(str(_find_library()))
    P = C.POINTER
    sig = {
        "grind_config_default": (None, [P(Config)]),
        "grind_model_make": (C.c_int, [P(Config), P(Model), C.c_char_p, C.c_size_t]),
        "grind_state_make": (P(State), [P(Model), C.c_char_p, C.c_size_t]),
        "grind_state_free": (None, [P(State)]),
        "grind_state_reset": (None, [P(Model), P(State)]),
        "grind_step": (C.c_int, [P(Model), P(State), P(Pose)]),
        "grind_filter_tau_eq11": (C.c_int, [C.c_double, C.c_double, C.c_double, C.c_double,
                                            P(C.c_double), P(C.c_double)]),
        "grind_lowpass1": (None, [P(C.c_double), P(C.c_double), C.c_int64, C.c_double,
                                  P(C.c_double)]),
        "grind_table_write_csv": (C.c_int, [C.c_char_p, C.c_char_p, P(C.c_double), C.c_int64,
                                            C.c_int, P(C.c_ubyte), C.c_int, C.c_char_p,
                                            C.c_size_t]),
        "grind_zbuffer_rebase": (None, [P(Model), P(State), C.c_double]),
        "grind_zbuffer_heights": (None, [P(Model), P(State), P(C.c_double)]),
        "grind_zbuffer_removed_volume": (C.c_double, [P(Model), P(State)]),
        "grind_pass_steps": (C.c_int64, [P(Model), P(Pass)]),
        "grind_pass_y_start": (C.c_double, [P(Model), P(Pass)]),
        "grind_pass_run": (C.c_int64, [P(Model), P(State), P(Pass), C.c_int64, C.c_int64,
                                       C.c_double, P(C.c_double)]),
        "grind_return_steps": (C.c_int64, [P(Model), P(Return)]),
        "grind_strerror": (C.c_char_p, [C.c_int]),
        "grind_sizeof_config": (C.c_size_t, []),
        "grind_sizeof_model": (C.c_size_t, []),
        "grind_sizeof_state": (C.c_size_t, []),
        "grind_record_ncols": (C.c_size_t, []),
        "grind_checkpoint_read": (C.c_int, [P(Model), P(State), P(CheckpointInfo), C.c_char_p,
                                            C.c_char_p, C.c_size_t]),
        "grind_checkpoint_write": (C.c_int, [P(Model), P(State), P(CheckpointInfo), C.c_char_p,
                                             C.c_char_p, C.c_size_t]),
    }
    for name, (res, args) in sig.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = res, args
    if lib.grind_record_ncols() != len(REC_COLS):
        raise GrindError(f"native.py's REC_COLS has {len(REC_COLS)} columns, the library "
                         f"records {lib.grind_record_ncols()}: update REC_COLS")
    for struct, fn in ((Config, lib.grind_sizeof_config), (Model, lib.grind_sizeof_model),
                       (State, lib.grind_sizeof_state)):
        if C.sizeof(struct) != fn():
            raise GrindError(f"native.py's {struct.__name__} mirror has {C.sizeof(struct)} bytes, "
                             f"the library's has {fn()}: update the mirror")
    return lib


_lib: C.CDLL | None = None


def lib() -> C.CDLL:
    global _lib
    if _lib is None:
        _lib = _load()
    return _lib


class Process:
    """A libgrind model and state, made once; steps run in C."""

    def __init__(self, si: dict[str, float] | None = None, filter_tau_s: float = 0.0,
                 model: Model | None = None):
        L = lib()
        err = C.create_string_buffer(512)
        if model is None:
            cfg = Config()
            L.grind_config_default(C.byref(cfg))
            for name, _ in Config._fields_:
                if name in (si or {}):
                    setattr(cfg, name, si[name])
            cfg.filter_tau_s = filter_tau_s
            model = Model()
            if L.grind_model_make(C.byref(cfg), C.byref(model), err, len(err)) != 0:
                raise GrindError(err.value.decode())
        self.model = model
        self._state = L.grind_state_make(C.byref(self.model), err, len(err))
        if not self._state:
            raise GrindError(err.value.decode())

    @classmethod
    def from_runconf(cls, rc: "RunConf") -> "Process":
        """The model of a run configuration (grind_runconf_model) and a fresh state."""
        return cls(model=rc.model())

    def close(self) -> None:
        if getattr(self, "_state", None):
            lib().grind_state_free(self._state)
            self._state = None

    def __del__(self) -> None:
        self.close()

    @property
    def state(self) -> State:
        return self._state.contents

    def pass_steps(self, p: Pass) -> int:
        return int(lib().grind_pass_steps(C.byref(self.model), C.byref(p)))

    def run_pass(self, p: Pass, k0: int, k1: int, t0: float) -> np.ndarray:
        rec = np.empty((k1 - k0, len(REC_COLS)), dtype=np.float64)
        n = lib().grind_pass_run(C.byref(self.model), self._state, C.byref(p), k0, k1, t0,
                                 rec.ctypes.data_as(C.POINTER(C.c_double)))
        if n < 0:
            raise GrindError(f"grind_pass_run: {lib().grind_strerror(int(n)).decode()}")
        return rec

    def rebase(self, datum_m: float) -> None:
        lib().grind_zbuffer_rebase(C.byref(self.model), self._state, datum_m)

    def heights(self) -> np.ndarray:
        """Absolute heights (m) as an array [nx, ny] (X traverse, Y feed)."""
        m = self.model
        out = np.empty((m.nx, m.ny), dtype=np.float64)
        lib().grind_zbuffer_heights(C.byref(m), self._state,
                                    out.ctypes.data_as(C.POINTER(C.c_double)))
        return out

    def read_checkpoint(self, path: str | Path) -> CheckpointInfo:
        """Loads a checkpoint (grind_checkpoint_read) into this state; GrindError with the
        library's message (naming the file) when it is damaged or made for another grid."""
        info = CheckpointInfo()
        err = C.create_string_buffer(1024)
        rc = lib().grind_checkpoint_read(C.byref(self.model), self._state, C.byref(info),
                                         str(path).encode(), err, len(err))
        if rc != 0:
            raise GrindError(err.value.decode())
        return info

    def write_checkpoint(self, path: str | Path, step: int = 0, pass_index: int = 0,
                         tag: int = 0) -> None:
        info = CheckpointInfo(step=step, pass_index=pass_index, tag=tag)
        err = C.create_string_buffer(1024)
        rc = lib().grind_checkpoint_write(C.byref(self.model), self._state, C.byref(info),
                                          str(path).encode(), err, len(err))
        if rc != 0:
            raise GrindError(err.value.decode())

    def removed_volume_m3(self) -> float:
        return float(lib().grind_zbuffer_removed_volume(C.byref(self.model), self._state))


def model_refusal(si: dict[str, float]) -> str | None:
    """None when grind_model_make takes the configuration (the grid's and the wheel's rules
    live there, once), else its message (naming the grind_config fields)."""
    L = lib()
    cfg = Config()
    L.grind_config_default(C.byref(cfg))
    for name, _ in Config._fields_:
        if name in si:
            setattr(cfg, name, si[name])
    m = Model()
    err = C.create_string_buffer(512)
    if L.grind_model_make(C.byref(cfg), C.byref(m), err, len(err)) != 0:
        return err.value.decode()
    return None


def filter_tau_eq11(vw: float, dy: float, keep_hz: float, min_ratio: float) -> tuple[float, float]:
    tau, ratio = C.c_double(), C.c_double()
    rc = lib().grind_filter_tau_eq11(vw, dy, keep_hz, min_ratio, C.byref(tau), C.byref(ratio))
    if rc != 0:
        raise GrindError(f"eq. 11 not met: cell frequency / keep_hz = {ratio.value:.3g} "
                         f"< {min_ratio:g}")
    return tau.value, ratio.value


# ---- effects (grind/effect.h): the registry, read from the library ----

class EffectParam(C.Structure):
    _fields_ = [("key", C.c_char_p), ("unit", C.c_char_p), ("to_si", C.c_double),
                ("lo", C.c_double), ("hi", C.c_double), ("lo_open", C.c_int),
                ("hi_open", C.c_int), ("dflt", C.c_double), ("help", C.c_char_p),
                ("choices", C.c_char_p)]


class EffectDesc(C.Structure):
    """The head of grind_effect_desc up to its hooks (which Python never calls)."""
    _fields_ = [("name", C.c_char_p), ("summary", C.c_char_p), ("order", C.c_int),
                ("nparams", C.c_int), ("params", C.POINTER(EffectParam)),
                ("state_bytes", C.c_size_t)]


MAX_EFFECT_PARAMS = 8


@dataclass(frozen=True)
class ParamInfo:
    key: str
    unit: str
    to_si: float
    lo: float
    hi: float
    lo_open: bool
    hi_open: bool
    default: float
    help: str
    choices: tuple[str, ...] | None = None   # the key names one; the library takes its index

    def allowed(self) -> str:
        if self.choices:
            return "one of " + ", ".join(self.choices)
        return (f"a number {'>' if self.lo_open else '>='} {self.lo:g} and "
                f"{'<' if self.hi_open else '<='} {self.hi:g} ({self.unit})")


@dataclass(frozen=True)
class EffectInfo:
    name: str
    summary: str
    order: int
    params: tuple[ParamInfo, ...]
    state_bytes: int


def _bind_effects() -> C.CDLL:
    L = lib()
    if not getattr(L, "_effects_bound", False):
        P = C.POINTER
        L.grind_sizeof_effect_param.restype, L.grind_sizeof_effect_param.argtypes = C.c_size_t, []
        if C.sizeof(EffectParam) != L.grind_sizeof_effect_param():
            raise GrindError("native.py's EffectParam mirror does not match grind_effect_param")
        L.grind_effect_count.restype, L.grind_effect_count.argtypes = C.c_int, []
        L.grind_effect_at.restype, L.grind_effect_at.argtypes = P(EffectDesc), [C.c_int]
        L.grind_effect_params_si.restype = C.c_int
        L.grind_effect_params_si.argtypes = [P(EffectDesc), P(C.c_double), P(C.c_double),
                                             C.c_char_p, C.c_size_t]
        L._effects_bound = True
    return L


_EFFECTS: list[EffectInfo] | None = None


def effects() -> list[EffectInfo]:
    """Every effect the library was built with, in the order the loop applies them."""
    global _EFFECTS
    if _EFFECTS is None:
        L = _bind_effects()
        out = []
        for i in range(L.grind_effect_count()):
            d = L.grind_effect_at(i).contents
            ps = tuple(ParamInfo(q.key.decode(), q.unit.decode(), q.to_si, q.lo, q.hi,
                                 bool(q.lo_open), bool(q.hi_open), q.dflt, q.help.decode(),
                                 tuple(q.choices.decode().split("|")) if q.choices else None)
                       for q in (d.params[k] for k in range(d.nparams)))
            out.append(EffectInfo(d.name.decode(), d.summary.decode(), d.order, ps,
                                  int(d.state_bytes)))
        _EFFECTS = out
    return _EFFECTS


def effect_key_ok(name: str, key: str, value: float) -> bool:
    """Whether the library allows value for one key of an effect (the others at their
    defaults): the range rule is the descriptor's, applied in C (grind_effect_params_si)."""
    e = next(e for e in effects() if e.name == name)
    q = next(q for q in e.params if q.key == key)
    if q.choices:
        return value in q.choices
    values = [value if p.key == key else p.default for p in e.params]
    return effect_check(name, values) is None


def effect_check(name: str, key_values: list[float]) -> str | None:
    """The library's verdict on an effect's key values (its ranges and its own rules): None
    when they are allowed, else its message."""
    L = _bind_effects()
    i = [e.name for e in effects()].index(name)
    v = (C.c_double * MAX_EFFECT_PARAMS)(*key_values)
    si = (C.c_double * MAX_EFFECT_PARAMS)()
    err = C.create_string_buffer(512)
    if L.grind_effect_params_si(L.grind_effect_at(i), v, si, err, len(err)) != 0:
        return err.value.decode()
    return None


# ---- the closed loop (grind/loop.h) ----

class LoopDataHead(C.Structure):
    """The head of grind_loop_data: the loop's step and time, for messages."""
    _fields_ = [("step", C.c_int64), ("t_s", C.c_double)]


def _bind_loop() -> C.CDLL:
    L = _bind_effects()
    if not getattr(L, "_loop_bound", False):
        P = C.POINTER
        for f in ("grind_sizeof_loop_model", "grind_sizeof_loop_data"):
            getattr(L, f).restype, getattr(L, f).argtypes = C.c_size_t, []
        L.grind_loop_reset.restype, L.grind_loop_reset.argtypes = None, [C.c_void_p, C.c_void_p]
        L.grind_loop_run_pass.restype = C.c_int64
        L.grind_loop_run_pass.argtypes = [C.c_void_p, C.c_void_p, P(State), P(Pass), C.c_int64,
                                          C.c_int64, C.c_double, P(C.c_double)]
        L.grind_source_run.restype = C.c_int64
        L.grind_source_run.argtypes = [C.c_void_p, C.c_void_p, P(State), C.c_void_p, C.c_int64,
                                       C.c_int64, P(C.c_double)]
        L.grind_loop_effect_state.restype = P(C.c_double)
        L.grind_loop_effect_state.argtypes = [C.c_void_p, C.c_void_p, C.c_char_p]
        L.grind_zbuffer_set_heights.restype = None
        L.grind_zbuffer_set_heights.argtypes = [P(Model), P(State), P(C.c_double)]
        L._loop_bound = True
    return L


def _aligned(nbytes: int):
    return (C.c_double * ((nbytes + 7) // 8))()


class ClosedLoop:
    """The closed loop a run configuration describes (grind_runconf_loop: the structure,
    its divergence limit, the effect lines in order) around a process, stepped by libgrind;
    it owns the structure (dyn_handle, NULL for a rigid machine)."""

    def __init__(self, proc: Process, rc: "RunConf"):
        L = _bind_loop()
        _bind_runconf()
        self.proc = proc
        self._lm = _aligned(L.grind_sizeof_loop_model())
        self._ld = _aligned(L.grind_sizeof_loop_data())
        self.dyn_handle = C.c_void_p()
        err = C.create_string_buffer(1024)
        if L.grind_runconf_loop(rc._h, C.byref(proc.model), self._lm, C.byref(self.dyn_handle),
                                err, len(err)):
            raise GrindError(_text(err.value))
        L.grind_loop_reset(self._lm, self._ld)

    def close(self) -> None:
        if getattr(self, "dyn_handle", None):
            lib().grind_dyn_free(self.dyn_handle)
            self.dyn_handle = None

    def __del__(self) -> None:
        self.close()

    def _check(self, n: int) -> None:
        """A negative count from the loop: where it stopped and why."""
        if n < 0:
            head = LoopDataHead.from_buffer(self._ld)
            raise GrindError(f"closed loop stopped at t = {head.t_s:.6f} s (loop step "
                             f"{head.step}): {lib().grind_strerror(int(n)).decode()}; "
                             "the structure's displacement left machine.diverge_limit_mm or "
                             "was not finite: the coupling went unstable")

    def run_pass(self, p: Pass, k0: int, k1: int, t0: float) -> np.ndarray:
        rec = np.empty((k1 - k0, len(REC_COLS)), dtype=np.float64)
        n = _bind_loop().grind_loop_run_pass(self._lm, self._ld, self.proc._state, C.byref(p),
                                             k0, k1, t0, rec.ctypes.data_as(C.POINTER(C.c_double)))
        self._check(n)
        return rec


    def run_source(self, src: "Source", k0: int, k1: int) -> np.ndarray:
        """Steps k0..k1 of the run configuration's setpoint source through the loop
        (grind_source_run: a rebase at each segment's first step, as the process daemon
        does), one record row a step."""
        rec = np.empty((k1 - k0, len(REC_COLS)), dtype=np.float64)
        n = _bind_loop().grind_source_run(self._lm, self._ld, self.proc._state, src.ptr, k0, k1,
                                          rec.ctypes.data_as(C.POINTER(C.c_double)))
        self._check(n)
        if n != k1 - k0:
            raise GrindError(f"the setpoint source ended at step {k0 + n}, before step {k1}")
        return rec

    def effect_state(self, name: str) -> np.ndarray | None:
        """A copy of the changing state of the loop's effect `name` (its descriptor's state
        as doubles: thermal's delta_m, droop's speed deficit, wear's removed volume ...),
        None when the loop does not have it (grind_loop_effect_state)."""
        p = _bind_loop().grind_loop_effect_state(self._lm, self._ld, name.encode())
        if not p:
            return None
        nbytes = next(e.state_bytes for e in effects() if e.name == name)
        return np.ctypeslib.as_array(p, shape=(nbytes // 8,)).copy()


def set_heights(proc: Process, heights_m: np.ndarray) -> None:
    h = np.ascontiguousarray(heights_m, dtype=np.float64)
    assert h.shape == (proc.model.nx, proc.model.ny)
    _bind_loop().grind_zbuffer_set_heights(C.byref(proc.model), proc._state,
                                           h.ctypes.data_as(C.POINTER(C.c_double)))


# ---- the run configuration file (grind/runconf.h) ----

class RunConfKV(C.Structure):
    """grind_runconf_kv: one key = value line of a run configuration."""
    _fields_ = [("key", C.c_char_p), ("value", C.c_char_p), ("line", C.c_int)]


def _bind_runconf() -> C.CDLL:
    L = lib()
    if not getattr(L, "_runconf_bound", False):
        P, H = C.POINTER, C.c_void_p        # H: the opaque grind_runconf*
        sig = {
            "grind_sizeof_runconf_kv": (C.c_size_t, []),
            "grind_runconf_new": (H, []),
            "grind_runconf_delete": (None, [H]),
            "grind_runconf_read": (C.c_int, [H, C.c_char_p, C.c_char_p, C.c_size_t]),
            "grind_runconf_parse": (C.c_int, [H, C.c_char_p, C.c_size_t, C.c_char_p,
                                              C.c_char_p, C.c_size_t]),
            "grind_runconf_get": (C.c_char_p, [H, C.c_char_p]),
            "grind_runconf_nth": (P(RunConfKV), [H, C.c_char_p, C.c_int]),
            "grind_runconf_count": (C.c_int, [H, C.c_char_p]),
            "grind_runconf_hash": (C.c_uint64, [H]),
            "grind_runconf_config": (C.c_int, [H, P(Config), C.c_char_p, C.c_size_t]),
            "grind_runconf_model": (C.c_int, [H, P(Model), C.c_char_p, C.c_size_t]),
            "grind_runconf_loop": (C.c_int, [H, P(Model), C.c_void_p, P(C.c_void_p),
                                             C.c_char_p, C.c_size_t]),
            "grind_runconf_structure": (C.c_int, [H, P(Model), P(C.c_void_p), P(C.c_double),
                                                  C.c_char_p, C.c_size_t]),
            "grind_dyn_free": (None, [C.c_void_p]),
            "grind_sizeof_runconf_source": (C.c_size_t, []),
            "grind_runconf_source_make": (C.c_int, [H, P(Model), C.c_void_p, C.c_char_p,
                                                    C.c_size_t]),
            "grind_runconf_source_free": (None, [C.c_void_p]),
            "grind_runconf_return": (C.c_int, [H, P(Return), C.c_char_p, C.c_size_t]),
        }
        for name, (res, args) in sig.items():
            fn = getattr(L, name)
            fn.restype, fn.argtypes = res, args
        if C.sizeof(RunConfKV) != L.grind_sizeof_runconf_kv():
            raise GrindError(f"native.py's RunConfKV mirror has {C.sizeof(RunConfKV)} bytes, "
                             f"the library's has {L.grind_sizeof_runconf_kv()}: update the mirror")
        L._runconf_bound = True
    return L


def _text(b: bytes) -> str:
    return b.decode("utf-8", errors="surrogateescape")


class OwnedDyn:
    """A grind_dyn the library made for us; freed with this object."""

    def __init__(self, handle: C.c_void_p):
        self._lib = _bind_runconf()
        self.handle = handle

    def __del__(self) -> None:
        if getattr(self, "handle", None):
            self._lib.grind_dyn_free(self.handle)
            self.handle = None


class Source:
    """The setpoint source a run configuration describes (grind_runconf_source_make: the
    programme of its passes with the return between them, or a table of poses), kept
    opaque; ptr is its grind_source.  Holds the run configuration and model it was made
    from as long as it lives."""

    def __init__(self, rc: "RunConf", model: Model):
        self._lib = _bind_runconf()
        self._rc, self._model = rc, model
        self._buf = _aligned(self._lib.grind_sizeof_runconf_source())
        err = C.create_string_buffer(1024)
        if self._lib.grind_runconf_source_make(rc._h, C.byref(model), self._buf, err, len(err)):
            self._buf = None
            raise GrindError(_text(err.value))
        self.ptr = C.cast(self._buf, C.c_void_p)

    def close(self) -> None:
        if getattr(self, "_buf", None) is not None:
            self._lib.grind_runconf_source_free(self._buf)
            self._buf = None

    def __del__(self) -> None:
        self.close()


class RunConf:
    """A run configuration file ("run.conf", docs/cosim.md) parsed by libgrind, the parser
    the daemons use: from_file(path) or from_text(text, name).  Refusals raise GrindError
    with the library's message (naming the file:line, the key, the value, what is allowed)."""

    def __init__(self) -> None:
        self._lib = _bind_runconf()          # kept: __del__ may run at interpreter exit
        self._h = self._lib.grind_runconf_new()
        if not self._h:
            raise GrindError("grind_runconf_new: out of memory")

    @classmethod
    def from_file(cls, path: str | Path) -> RunConf:
        rc = cls()
        err = C.create_string_buffer(1024)
        if rc._lib.grind_runconf_read(rc._h, os.fsencode(path), err, len(err)) != 0:
            raise GrindError(_text(err.value))
        return rc

    @classmethod
    def from_text(cls, text: str | bytes, name: str = "(text)") -> RunConf:
        data = text.encode("utf-8") if isinstance(text, str) else bytes(text)
        rc = cls()
        err = C.create_string_buffer(1024)
        if rc._lib.grind_runconf_parse(rc._h, data, len(data), os.fsencode(name), err,
                                       len(err)) != 0:
            raise GrindError(_text(err.value))
        return rc

    def close(self) -> None:
        if getattr(self, "_h", None):
            self._lib.grind_runconf_delete(self._h)
            self._h = None

    def __del__(self) -> None:
        self.close()

    def get(self, key: str) -> str | None:
        """The value of the first line with key (None if there is none)."""
        v = self._lib.grind_runconf_get(self._h, key.encode())
        return None if v is None else _text(v)

    def values(self, key: str) -> list[str]:
        """The values of every line with key, in file order (pass, mode, effect repeat)."""
        k = key.encode()
        n = self._lib.grind_runconf_count(self._h, k)
        return [_text(self._lib.grind_runconf_nth(self._h, k, i).contents.value)
                for i in range(n)]

    @property
    def hash(self) -> int:
        """FNV-1a-64 of the bytes (what the daemons put in run_control_t.config_hash)."""
        return int(self._lib.grind_runconf_hash(self._h))

    def _fill(self, fn, out):
        """Calls a grind_runconf_X(c, &out, err, errsz) reader; GrindError with its message."""
        err = C.create_string_buffer(1024)
        if fn(self._h, C.byref(out), err, len(err)) != 0:
            raise GrindError(_text(err.value))
        return out

    def config(self) -> Config:
        """The cfg.* keys over the defaults, as numbers (no model validation)."""
        return self._fill(self._lib.grind_runconf_config, Config())

    def structure(self, model: Model) -> "OwnedDyn | None":
        """The machine's structure as the run makes it (grind_runconf_loop: the file's
        structure as its effects' structure hooks change it, the extra mode's), None for a
        rigid machine."""
        lm = _aligned(_bind_loop().grind_sizeof_loop_model())
        h = C.c_void_p()
        err = C.create_string_buffer(1024)
        if self._lib.grind_runconf_loop(self._h, C.byref(model), lm, C.byref(h), err,
                                        len(err)) != 0:
            raise GrindError(_text(err.value))
        return OwnedDyn(h) if h else None

    def source(self, model: Model) -> Source:
        """The setpoint source the daemons run (grind_runconf_source_make)."""
        return Source(self, model)

    def return_between_strokes(self) -> Return:
        """return.time_s and return.clear_z_m (grind_runconf_return; {0, 0}: none)."""
        return self._fill(self._lib.grind_runconf_return, Return())

    def model(self) -> Model:
        """The model the daemons run (grind_runconf_model: config, then grind_model_make)."""
        return self._fill(self._lib.grind_runconf_model, Model())
