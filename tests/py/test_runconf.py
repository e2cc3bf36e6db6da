"""The run configuration file through libgrind (grind/runconf.h) from Python: native.RunConf
and lcmlog.read_run_conf read it with the daemons' parser.  Expected values are computed
here: numbers with float.fromhex, the hash with FNV-1a-64 from its published constants,
line numbers counted in the texts.  Needs only libgrind.so (no root, no daemons)."""

from __future__ import annotations

import math
import re
import struct
from pathlib import Path

import pytest

from grindtools import config, cosim, lcmlog, native, plan

TEXT = ("# a comment\n"
        "cfg.dt_s = 0x1.4f8b588e368f1p-17\n"
        "cfg.wheel_spin = -1\n"
        "pass = 0x0p+0 -0x1.47ae147ae147bp-7 0x1.5555555555555p-4 0x1.14d5d4d2d3e1cp+7 1\n"
        "\n"
        "cfg.contact_stiffness_N_per_m = inf\n"
        "pass = 0 -0.02 0.08333 138.4 -1\n")


def fnv1a64(data: bytes) -> int:
    h = 14695981039346656037
    for b in data:
        h = ((h ^ b) * 1099511628211) % 2**64
    return h


def bits(x: float) -> bytes:
    return struct.pack("<d", x)


def test_fnv_reference_matches_the_published_vectors():
    assert fnv1a64(b"") == 0xcbf29ce484222325
    assert fnv1a64(b"a") == 0xaf63dc4c8601ec8c
    assert fnv1a64(b"foobar") == 0x85944171f73967e8


def test_text_and_file_read_the_same(tmp_path):
    path = tmp_path / "run.conf"
    path.write_bytes(TEXT.encode())
    a = native.RunConf.from_text(TEXT, "run.conf")
    b = native.RunConf.from_file(path)
    assert a.hash == b.hash == fnv1a64(TEXT.encode())
    for key in ("cfg.dt_s", "cfg.wheel_spin", "pass", "cfg.contact_stiffness_N_per_m", "none"):
        assert a.values(key) == b.values(key)
    # repeated keys in file order; get is the first
    assert a.values("pass") == ["0x0p+0 -0x1.47ae147ae147bp-7 0x1.5555555555555p-4 "
                                "0x1.14d5d4d2d3e1cp+7 1", "0 -0.02 0.08333 138.4 -1"]
    assert a.get("pass") == a.values("pass")[0]
    assert a.get("absent") is None and a.values("absent") == []


def test_numbers_bit_exact():
    m = native.RunConf.from_text(TEXT).model()
    assert bits(m.cfg.dt_s) == bits(float.fromhex("0x1.4f8b588e368f1p-17"))
    assert m.cfg.wheel_spin == -1 and math.isinf(m.cfg.contact_stiffness_N_per_m)
    assert m.nx > 0 and m.ny > 0


def test_what_cosim_writes_reads_back_exactly():
    cfg = config.load([], [("t", "workpiece.length_mm", 30.0), ("t", "workpiece.width_mm", 57.0),
                           ("t", "filter.enabled", True)])
    text, info, _ = plan.make(cfg)
    m = native.RunConf.from_text(text, "run.conf").model()
    assert (m.nx, m.ny) == (info["nx"], info["ny"])
    assert bits(m.cfg.filter_tau_s) == bits(info["tau"]) and info["tau"] > 0
    for name, _ in native.Config._fields_:
        if name in info["si"]:
            assert bits(float(getattr(m.cfg, name))) == bits(float(info["si"][name])), name


def test_the_structure_of_a_run_conf_is_the_loops_with_the_extra_mode():
    """What ./grind cosim's summary describes (RunConf.structure) is the structure the run
    makes, the extra mode's two states in it, as ./grind sim's loop has it."""
    from grindtools import machine, sim
    mf = str(Path(__file__).resolve().parents[2] / "examples" / "machine_paper.toml")
    cfg = config.load([], [("t", "workpiece.length_mm", 30.0), ("t", "workpiece.width_mm", 57.0),
                           ("t", "machine.file", mf), ("t", "effects.mode.enabled", True)])
    text, _, _ = plan.make(cfg)
    rc = native.RunConf.from_text(text, "run.conf")
    dyn = rc.structure(rc.model())
    got = machine.Structure(machine.load(mf), dyn.handle)
    loop = native.ClosedLoop(native.Process.from_runconf(rc), rc)
    want = sim.structure_of(cfg, loop.dyn_handle)
    assert got.info.nstates == want.info.nstates == 2 * 2 + 2
    assert list(got.info.static_compliance) == list(want.info.static_compliance)


def test_refusals_name_file_line_and_key(tmp_path):
    with pytest.raises(native.GrindError, match=r"^t\.conf:3: 'no equals here'"):
        native.RunConf.from_text("a = 1\n\nno equals here\n", "t.conf")
    rc = native.RunConf.from_text("cfg.dt_s = 1e-5\ncfg.dx_m = -1\n", "t.conf")
    rc.config()                                   # the numbers alone are fine
    with pytest.raises(native.GrindError, match=r"^t\.conf:2: cfg\.dx_m = -1: must be"):
        rc.model()
    with pytest.raises(native.GrindError, match=r"t\.conf:1: cfg\.mu = 'x'.*finite number"):
        native.RunConf.from_text("cfg.mu = x\n", "t.conf").config()
    missing = tmp_path / "absent.conf"
    with pytest.raises(native.GrindError, match="absent.conf: cannot open"):
        native.RunConf.from_file(missing)


def test_read_run_conf(tmp_path):
    path = tmp_path / "run.conf"
    path.write_text(TEXT)
    conf = lcmlog.read_run_conf(path)
    assert set(conf) == {"dt_s", "wheel_spin", "contact_stiffness_N_per_m"}   # what it has
    assert bits(conf["dt_s"]) == bits(float.fromhex("0x1.4f8b588e368f1p-17"))
    assert conf["wheel_spin"] == -1.0 and conf["contact_stiffness_N_per_m"] == math.inf
    # a bad file: LogError naming it and the line (the library's message)
    path.write_text("cfg.dt_s = 1e-5\ncfg.dt_s = 2e-5\n")
    where = re.escape(str(path))
    with pytest.raises(lcmlog.LogError, match=rf"^{where}:2: cfg\.dt_s given again"):
        lcmlog.read_run_conf(path)
    path.write_text("cfg.dt_s = 0x1p-13 # a trailing comment is not a number\n")
    with pytest.raises(lcmlog.LogError, match=rf"^{where}:1: cfg\.dt_s"):
        lcmlog.read_run_conf(path)
