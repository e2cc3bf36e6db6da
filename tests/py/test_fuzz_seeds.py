"""The Python fuzz targets (tests/fuzz/py, tests/fuzz/README.md) on their committed seeds
and on the inputs of the bugs they found (tests/fuzz/regressions/TARGET): each input is
read or refused with a message naming the file, never an unexpected exception.  (The
long runs are `./grind fuzz TARGET`; this is their regression check.)"""

from __future__ import annotations

import importlib
import os
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
FUZZ = ROOT / "tests" / "fuzz"
sys.path.insert(0, str(FUZZ / "py"))

TARGETS = ["identify_csv", "lcm_log"]


def _grindmsg_dir() -> str | None:
    """Where the lcm-gen Python bindings are ($GRIND_BUILD, else build/)."""
    for b in ([Path(os.environ["GRIND_BUILD"])] if os.environ.get("GRIND_BUILD") else []) + [ROOT / "build"]:
        if (b / "lcmtypes" / "python" / "grindmsg").is_dir():
            return str(b / "lcmtypes" / "python")
    return None


COSIM_PY = _grindmsg_dir()


def _inputs(target: str) -> list[Path]:
    out = []
    for d in (FUZZ / "corpus" / target, FUZZ / "regressions" / target):
        if d.is_dir():
            out += sorted(p for p in d.iterdir() if p.is_file())
    return out


CASES = [(t, p) for t in TARGETS for p in _inputs(t)]


def test_every_target_has_seeds():
    for t in TARGETS:
        assert _inputs(t), f"no seeds for {t} in {FUZZ / 'corpus' / t}"


@pytest.mark.parametrize("target,path", CASES, ids=[f"{t}/{p.parent.name}/{p.name}" for t, p in CASES])
def test_fuzz_input(target, path):
    mod = importlib.import_module(f"fuzz_{target}")
    mod.test_one(path.read_bytes())


BIG_STEP_SCRIPT = r"""
import resource, struct, sys
from pathlib import Path
resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))   # 2 GiB: a span-sized set fails
sys.path.insert(0, sys.argv[2])
from make_seeds import axis, event, force
from grindtools import lcmlog
ev, num = [], 0
for step in list(range(12)) + [2 ** 62]:
    for ch, m in (("GRIND_AXIS_STATE", axis(step, 0, 1e-5 * min(step, 12), -1e-5)),
                  ("GRIND_PROCESS_FORCE", force(step, 0, 100.0))):
        ev.append(event(num, ch, m.encode()))
        num += 1
p = Path(sys.argv[1]) / "cosim.lcmlog"
p.write_bytes(b"".join(ev))
log = lcmlog.read(p, 1e-4)
print([w for w in log.warnings if "not contiguous" in w][0])
"""


@pytest.mark.skipif(COSIM_PY is None, reason="the LCM message bindings are not built")
def test_a_log_step_number_of_2_62_is_judged_without_a_set_of_its_span(tmp_path):
    """Found by the lcm_log fuzz target: one event whose step is 2**62 (a corrupted or
    hostile log) made the contiguity check build set(range(2**62 + 1)), out of memory.
    Steps 0..11 and 2**62 are present: 2**62 + 1 - 13 of steps 0..2**62 are missing, the
    first is step 12 (counted here from the construction, not by the reader)."""
    import subprocess
    from conftest import sub_env
    env = sub_env()
    for k in ("LD_PRELOAD", "GRIND_LIB"):      # ASan cannot run under RLIMIT_AS; no ctypes here
        env.pop(k, None)
    env["PYTHONPATH"] = f"{ROOT / 'tools'}:{COSIM_PY}" if COSIM_PY else str(ROOT / "tools")
    r = subprocess.run([sys.executable, "-c", BIG_STEP_SCRIPT, str(tmp_path), str(FUZZ)],
                       capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    n = 2 ** 62
    assert (f"not contiguous: {n + 1 - 13} of steps 0..{n} lack an axis state or a process "
            f"force (the first: step 12; {n + 1 - 13} without an axis state, {n + 1 - 13} "
            "without a force)") in r.stdout


def test_a_log_channel_with_escape_sequences_is_named_escaped(tmp_path):
    """Found by the lcm_log fuzz target: a channel name is the file's bytes, and the
    message that lists the log's channels printed them raw (an ESC [2J clears the user's
    terminal).  Only axis states, on GRIND_AXIS_STATE and on a channel "X" ESC "[2J": the
    log is refused, the second channel shown as X\\x1b[2J."""
    if COSIM_PY is None:
        pytest.skip("the LCM message bindings are not built")
    sys.path.insert(0, COSIM_PY)
    sys.path.insert(0, str(FUZZ))
    from make_seeds import axis, event
    from grindtools import identify
    m = axis(0, 0, 0.0, -1e-5).encode()
    p = tmp_path / "cosim.lcmlog"
    p.write_bytes(event(0, "GRIND_AXIS_STATE", m) + event(1, "X\x1b[2J", m))
    with pytest.raises(identify.IdentifyError) as e:
        identify.read_lcm_input(p, 1e-4, 400.0, 57.0, identify.Report())
    msg = str(e.value)
    assert "\x1b" not in msg
    assert "X\\x1b[2J (1)" in msg and "GRIND_AXIS_STATE (1)" in msg


def test_a_resent_step_naming_another_segment_is_not_a_crash(tmp_path):
    """Found by the lcm_log fuzz target: an axis state sent again for step 5 naming
    segment 5 (its first copy, kept, names segment 0) ended identify with a KeyError.
    Steps 0..11 of one stroke: read as that one stroke of 12 steps."""
    if COSIM_PY is None:
        pytest.skip("the LCM message bindings are not built")
    sys.path.insert(0, COSIM_PY)
    sys.path.insert(0, str(FUZZ))
    from make_seeds import axis, event, force
    from grindtools import lcmlog
    ev = []
    for step in range(12):
        ev.append(event(len(ev), "GRIND_AXIS_STATE", axis(step, 0, 1e-5 * step, -1e-5).encode()))
        ev.append(event(len(ev), "GRIND_PROCESS_FORCE", force(step, 0, 100.0).encode()))
    ev.append(event(len(ev), "GRIND_AXIS_STATE", axis(5, 5, 5e-5, -1e-5).encode()))
    p = tmp_path / "cosim.lcmlog"
    p.write_bytes(b"".join(ev))
    log = lcmlog.read(p, 1e-4)
    assert len(log.strokes) == 1 and len(log.strokes[0].t_s) == 12


def test_a_position_whose_speed_overflows_leaves_the_pass_out(tmp_path):
    """Found by the lcm_log fuzz target: finite positions whose step-to-step difference
    overflows (cmd_y_m of +1e308 then -1e308: a speed of inf m/min) gave a usable pass with
    an infinite table speed.  Such a pass is left out with the reason; the other pass of
    the log (the same programme, sane) is kept."""
    if COSIM_PY is None:
        pytest.skip("the LCM message bindings are not built")
    sys.path.insert(0, COSIM_PY)
    sys.path.insert(0, str(FUZZ))
    from make_seeds import axis, event, force
    from grindtools import lcmlog
    ev = []
    for seg, crazy in ((0, False), (12, True)):
        for k in range(12):
            y = (1e308 if k % 2 else -1e308) if crazy else 1e-5 * k
            ev.append(event(len(ev), "GRIND_AXIS_STATE", axis(seg + k, seg, y, -1e-5).encode()))
            ev.append(event(len(ev), "GRIND_PROCESS_FORCE", force(seg + k, seg, 100.0).encode()))
    p = tmp_path / "cosim.lcmlog"
    p.write_bytes(b"".join(ev))
    log = lcmlog.read(p, 1e-4)
    assert [s.problem is None for s in log.strokes] == [True, False]
    assert "table speed is not finite" in log.strokes[1].problem
    # the sane pass: 1e-5 m a step of 1e-4 s is 0.1 m/s = 6 m/min
    assert np.allclose(log.strokes[0].table_speed_m_per_min, 6.0)
