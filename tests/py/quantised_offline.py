"""An offline run of libgrind whose exchanged values are quantised as the CAN transport's
frame layout states (docs/cantransport.md): the reference for a lockstep run over CAN.

It makes the calls the daemons make, in their order, in one process (the setpoint source,
a rebase at each segment's first step, grind_loop_begin, grind_step_scaled,
grind_loop_end, the record row: grind_source_run's loop split as the daemons split it),
and between them rounds every value the frames carry to its field's resolution with the
test's own arithmetic -- the integer nearest x / 2^-e (ties to even), times 2^-e -- and
sets what the frames do not carry as the layout says.  Nothing of the transport's code is
used, so a lockstep run over CAN that equals this bit for bit decodes exactly the stated
layout and nothing else.
"""

from __future__ import annotations

import ctypes as C

import numpy as np

from grindtools import native, plan

# The layout's resolutions 2^-e (docs/cantransport.md), by exponent e.
POSITION_E = 30           # x, y, z, datum: 2^-30 m
OMEGA_E = 19              # rad/s
COMPLIANCE_E = 50         # m/N
ENERGY_E = 20             # the energy scale
FORCE_E = 10              # N (fn, ft, fx, fy, fz)
TORQUE_E = 12             # N m
MRR_E = 40                # m^3/s
DEFLECTION_E = 34         # m


def q(x: float, e: int) -> float:
    """x as the frames carry it: the integer n nearest x * 2^e (ties to even), n * 2^-e."""
    return float(int(np.rint(x * 2.0 ** e))) * 2.0 ** -e


class Setpoint(C.Structure):
    """grind_setpoint (grind/source.h)."""
    _fields_ = [("cmd", native.Pose), ("t_s", C.c_double), ("segment_start", C.c_int64),
                ("segment_end", C.c_int64), ("datum_z_m", C.c_double), ("ref_step", C.c_int64),
                ("ref_y_m", C.c_double), ("ref_z_m", C.c_double), ("dref_y_m", C.c_double),
                ("dref_z_m", C.c_double)]


class Seen(C.Structure):
    """grind_seen (grind/effect.h)."""
    _fields_ = [("pose", native.Pose), ("compliance_m_per_N", C.c_double),
                ("energy_scale", C.c_double)]


NEXT = C.CFUNCTYPE(C.c_int, C.c_void_p, C.c_int64, C.POINTER(Setpoint))


class Source(C.Structure):
    """The head of grind_source: its name, self and next()."""
    _fields_ = [("name", C.c_char_p), ("self", C.c_void_p), ("next", NEXT)]


def _received(o: native.Output, raw: bool) -> native.Output:
    """A process output as the force frames deliver it: the filtered one whole; of the raw
    one fn, ft, fy, fz, torque and MRR (fx, deflection and cells are not carried: 0)."""
    r = native.Output()
    names = ("fn_N", "ft_N", "fy_N", "fz_N") if raw else ("fn_N", "ft_N", "fx_N", "fy_N", "fz_N")
    for n in names:
        setattr(r, n, q(getattr(o, n), FORCE_E))
    r.torque_Nm = q(o.torque_Nm, TORQUE_E)
    r.mrr_m3_per_s = q(o.mrr_m3_per_s, MRR_E)
    if not raw:
        r.contact_deflection_m = q(o.contact_deflection_m, DEFLECTION_E)
        r.engaged_cells = q(o.engaged_cells, 0)
    return r


def _bind() -> C.CDLL:
    L = native._bind_loop()
    P = C.POINTER
    L.grind_loop_begin.argtypes = [C.c_void_p, C.c_void_p, P(native.Pose), P(Seen)]
    L.grind_loop_begin.restype = None
    L.grind_loop_end.argtypes = [C.c_void_p, C.c_void_p, P(native.Output)]
    L.grind_loop_end.restype = C.c_int
    L.grind_step_scaled.argtypes = [P(native.Model), P(native.State), P(native.Pose),
                                    C.c_double, C.c_double]
    L.grind_step_scaled.restype = C.c_int
    L.grind_loop_record_row.argtypes = [C.c_void_p, C.c_double, P(native.Output),
                                        P(native.Output), P(C.c_double)]
    L.grind_loop_record_row.restype = None
    L.grind_zbuffer_rebase.argtypes = [P(native.Model), P(native.State), C.c_double]
    L.grind_zbuffer_rebase.restype = None
    return L


def run(cfg) -> tuple[np.ndarray, np.ndarray]:
    """The records (rows of native.REC_COLS) and final heights of cfg's run with the
    exchanged values quantised as the CAN frames carry them."""
    text, _, heights = plan.make(cfg)
    rc = native.RunConf.from_text(text, "quantised-offline")
    proc = native.Process.from_runconf(rc)
    loop = native.ClosedLoop(proc, rc)
    src = rc.source(proc.model)
    if heights is not None:
        native.set_heights(proc, heights)
    L = _bind()
    s = Source.from_address(src.ptr.value)
    sp, seen, pose = Setpoint(), Seen(), native.Pose()
    row = (C.c_double * len(native.REC_COLS))()
    rows = []
    st, model = proc._state, C.byref(proc.model)
    k = 0
    while True:
        r = s.next(s.self, k, C.byref(sp))
        if r == 0:
            break
        if r < 0:
            raise RuntimeError(f"the source failed at step {k}: {r}")
        if sp.segment_start == k:                 # the process daemon's rebase
            L.grind_zbuffer_rebase(model, st, q(sp.datum_z_m, POSITION_E))
        L.grind_loop_begin(loop._lm, loop._ld, C.byref(sp.cmd), C.byref(seen))
        pose.x_m = q(seen.pose.x_m, POSITION_E)     # the axis state as it arrives
        pose.y_m = q(seen.pose.y_m, POSITION_E)
        pose.z_m = q(seen.pose.z_m, POSITION_E)
        pose.omega_rad_per_s = q(seen.pose.omega_rad_per_s, OMEGA_E)
        if L.grind_step_scaled(model, st, C.byref(pose), q(seen.compliance_m_per_N, COMPLIANCE_E),
                               q(seen.energy_scale, ENERGY_E)) != 0:
            raise RuntimeError(f"the process refused step {k}")
        out, raw = _received(st.contents.out, False), _received(st.contents.raw, True)
        if L.grind_loop_end(loop._lm, loop._ld, C.byref(raw)) != 0:
            raise RuntimeError(f"the structure diverged at step {k}")
        L.grind_loop_record_row(loop._ld, sp.t_s, C.byref(out), C.byref(raw), row)
        rows.append(np.frombuffer(row, dtype=np.float64).copy())
        k += 1
    rec = np.array(rows)
    h = proc.heights()
    loop.close()
    src.close()
    return rec, h
