"""Writes the seed corpora of tests/fuzz/corpus/ that are not hand-written (README.md):
lcm_datagram/ (one well-formed datagram per channel and a few refused kinds), lcm_log/
(small cosim.lcmlog-style logs) and identify_csv/ (small CSV imports).  The messages are
built from the LCM types' own Python bindings (lcm-gen), the datagram and log framing from
their specifications (daemons/common/gd_udpm.h; tools/grindtools/lcmlog.py's docstring),
independently of the readers under test.  runconf/ comes from grindtools.plan (see the
README); checkpoint/ from fuzz_checkpoint itself (GRIND_FUZZ_WRITE_SEED).

usage: PYTHONPATH=BUILD/lcmtypes/python python tests/fuzz/make_seeds.py"""

from __future__ import annotations

import struct
from pathlib import Path

from grindmsg import (axis_state_t, daemon_status_t, process_force_t, run_control_t,
                      surface_snapshot_t)

CORPUS = Path(__file__).resolve().parent / "corpus"


def datagram(ch: str, payload: bytes, seq: int = 1) -> bytes:
    return struct.pack(">II", 0x4C433032, seq) + ch.encode() + b"\0" + payload


def axis(step: int, seg: int, y: float, z: float) -> axis_state_t:
    a = axis_state_t()
    a.step, a.seq, a.segment_start, a.segment_end = step, step, seg, -1
    a.x_m, a.y_m, a.z_m, a.omega_rad_per_s, a.energy_scale = 0.0, y, z, 139.0, 1.0
    a.cmd_y_m, a.cmd_z_m, a.ref_step, a.ref_y_m, a.ref_z_m = y, z, seg, y, z
    return a


def force(step: int, seg: int, fn: float) -> process_force_t:
    f = process_force_t()
    f.step, f.segment_start = step, seg
    f.out = [fn, fn / 1.86] + [0.0] * 7
    f.raw = list(f.out)
    return f


def lcm_datagrams(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    a = axis(10, 0, 0.001, -1e-5)
    f = force(10, 0, 100.0)
    s = daemon_status_t()
    s.name = list(b"grind-processd".ljust(32, b"\0"))
    s.state = 2
    s.message = list(b"ok".ljust(160, b"\0"))
    c = run_control_t()
    c.step, c.command, c.config_hash, c.session = 5, 4, 123, 7
    z = surface_snapshot_t()
    z.n, z.ny, z.dy_m, z.z_m = 3, 3, 1e-5, [0.0] * 256
    for name, ch, m in [("axis", "GRIND_AXIS_STATE", a), ("force", "GRIND_PROCESS_FORCE", f),
                        ("status", "GRIND_STATUS", s), ("control", "GRIND_RUN_CONTROL", c),
                        ("surface", "GRIND_SURFACE", z)]:
        (out / f"{name}.bin").write_bytes(datagram(ch, m.encode()))
    # issue 12's crafted fragment, shortened; and refused kinds
    (out / "fragment.bin").write_bytes(struct.pack(">IIIIHH", 0x4C433033, 1, 1000, 0xFFFFFF00, 0, 2)
                                       + b"GRIND_STATUS\0" + b"x" * 40)
    (out / "bad_magic.bin").write_bytes(b"LC01\0\0\0\1GRIND_STATUS\0")
    (out / "wrong_size.bin").write_bytes(datagram("GRIND_AXIS_STATE", a.encode()[:-3]))
    (out / "other_fp.bin").write_bytes(datagram("GRIND_AXIS_STATE", f.encode()[:8] + a.encode()[8:]))


def event(num: int, ch: str, data: bytes) -> bytes:
    return struct.pack(">IqqII", 0xEDA1DA01, num, 1_000_000 + num, len(ch), len(data)) + ch.encode() + data


def lcm_logs(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    ev, num = [], 0
    # two strokes of 12 steps: Y advancing 1e-5 m a step, the second 10 um deeper
    for seg, z in ((0, -1e-5), (12, -2e-5)):
        for k in range(12):
            step = seg + k
            for ch, m in (("GRIND_AXIS_STATE", axis(step, seg, 1e-5 * k, z)),
                          ("GRIND_PROCESS_FORCE", force(step, seg, 100.0 + k))):
                ev.append(event(num, ch, m.encode()))
                num += 1
    (out / "two_strokes.lcmlog").write_bytes(b"".join(ev))
    (out / "cut_short.lcmlog").write_bytes(b"".join(ev[:8]) + ev[8][:30])
    (out / "garbage_between.lcmlog").write_bytes(b"".join(ev[:6]) + b"\x00garbage\xff" + b"".join(ev[6:12]))


def csvs(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    rows = ["t_s,fn_N,ft_N,table_speed_m_per_min,wheel_speed_rpm,pass,nominal_infeed_mm"]
    for p in (1, 2):
        for k in range(8):
            rows.append(f"{k * 0.01:g},{100 + k},{54 + k},10,1322,{p},{0.01 * p:g}")
    (out / "two_passes.csv").write_text("\n".join(rows) + "\n")
    (out / "one_pass.csv").write_text("t_s,fn_N,ft_N,table_speed_m_per_min,wheel_speed_rpm\n"
                                      "0,1,2,10,1322\n0.01,1,2,10,1322\n0.02,1,2,10,13")
    (out / "bad_value.csv").write_text("t_s,fn_N,ft_N,table_speed_m_per_min,wheel_speed_rpm,pass\n"
                                       "0,1,2,10,1322,a\n0.01,x,2,10,1322,a\n0,1,2,10,1322,b\n"
                                       "0.01,nan,2,10,1322,b\n")


if __name__ == "__main__":
    lcm_datagrams(CORPUS / "lcm_datagram")
    lcm_logs(CORPUS / "lcm_log")
    csvs(CORPUS / "identify_csv")
