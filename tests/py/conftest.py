"""Shared helpers for the Python tests: run the simulator on a configuration and compute
the paper's closed forms independently of the code under test."""

from __future__ import annotations

import itertools
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))

# Table 1 (the experimental plan) and Table 2 (identified parameters) of the paper.
INFEEDS_MM = [0.005, 0.01, 0.015, 0.02]
SPEEDS_M_PER_MIN = [5, 10, 15, 20]
WHEEL_RPM = [1277, 1322, 1490]
TABLE1 = list(itertools.product(INFEEDS_MM, SPEEDS_M_PER_MIN, WHEEL_RPM))
K_N_PER_MM2 = 25.99 * 1000.0   # 25.99 J/mm^3 = 25.99e3 N mm / mm^3
N_EXP = 0.11569
MU = 1.8572
D_MM, B_MM = 400.0, 57.0


def eq13_fn(a_mm: float, vw_m_per_min: float, rpm: float, b_mm: float = B_MM) -> float:
    """Eq. 13, Fn = K b (Vw a / Vs)^(1-n), in the paper's mm units."""
    vw = vw_m_per_min * 1000.0 / 60.0            # mm/s
    vs = math.pi * D_MM * rpm / 60.0              # mm/s
    return K_N_PER_MM2 * b_mm * (vw * a_mm / vs) ** (1.0 - N_EXP)


def run_sim(overrides: dict[str, object], files: list[str] = ()):
    from grindtools import config, sim
    cfg = config.load(list(files), [("test", k, v) for k, v in overrides.items()])
    return sim.run(cfg, progress=False)


def static_overrides(a_mm: float, vw: float, rpm: float, **extra) -> dict[str, object]:
    """A single rigid pass on a short workpiece exactly as wide as the wheel."""
    o = {"programme.infeed_mm": a_mm, "programme.table_speed_m_per_min": vw,
         "wheel.speed_rpm": rpm, "force.contact_stiffness_N_per_um": "inf",
         "workpiece.length_mm": 30.0, "workpiece.width_mm": B_MM}
    o.update(extra)
    return o


# What a test's subprocess keeps of this environment: which build it runs (GRIND_LIB,
# GRIND_BUILD) and, in the sanitizer run (./grind test --sanitize), the preloaded ASan
# runtime and the sanitizers' options, so that a subprocess loads the same library.
PASS_THROUGH = ("GRIND_LIB", "GRIND_BUILD", "LD_PRELOAD", "ASAN_OPTIONS", "UBSAN_OPTIONS",
                "GRIND_SANITIZED")
SANITIZED = os.environ.get("GRIND_SANITIZED") == "1"
# Tests that depend on wall-clock timing, skipped in the sanitized run: there the daemons
# and the library run several times slower (ASan + UBSan, and Python with ASan's
# allocator), so a real-time run at 1 kHz safe-stops on its stalls as its hold policy
# says, and a kill timed to land in a return lands elsewhere.  The same code paths (the
# receive path, the step, checkpoints and restarts) run sanitized in the lockstep tests.
SKIP_TIMING_IF_SANITIZED = pytest.mark.skipif(
    SANITIZED, reason="wall-clock timing: the sanitized build is several times slower "
                      "(./grind test --sanitize; its lockstep tests cover the same code)")

# Tests of a process's memory peak, skipped there too: AddressSanitizer's shadow memory,
# redzones and quarantine add about half again to a run's resident set (the whole
# sanitized suite, 2026-12-17: both cases of test_outputs' memory test over 1.2 x their
# estimate, the step-heavy one at 319 MB against 222 MB; the normal build's peaks stay
# within it).
SKIP_MEMORY_IF_SANITIZED = pytest.mark.skipif(
    SANITIZED, reason="memory peak: the sanitized build's runtime adds its own (shadow "
                      "memory, quarantine) to every allocation")


def sub_env(**extra: str) -> dict[str, str]:
    """A subprocess's minimal environment: the tools on PYTHONPATH, /usr/bin:/bin, and
    PASS_THROUGH."""
    env = {"PYTHONPATH": str(ROOT / "tools"), "PATH": "/usr/bin:/bin"}
    env.update({k: os.environ[k] for k in PASS_THROUGH if k in os.environ})
    env.update(extra)
    return env


def grind_cli(*args: str, check: bool = False) -> subprocess.CompletedProcess:
    """Runs the Python CLI (what ./grind sim runs) in a subprocess."""
    env = sub_env()
    return subprocess.run([sys.executable, "-m", "grindtools", *args], capture_output=True,
                          text=True, env=env, check=check, cwd=ROOT)


@pytest.fixture(scope="session")
def table1_rigid():
    """Every Table 1 combination simulated once at the default grid (shared by tests)."""
    return {c: run_sim(static_overrides(*c)) for c in TABLE1}


def _cosim_build() -> Path | None:
    """The build holding the co-simulation daemons: $GRIND_BUILD, else build/, else
    build-lcm/ (None if none has them)."""
    import os
    cands = [Path(os.environ["GRIND_BUILD"])] if os.environ.get("GRIND_BUILD") else []
    cands += [ROOT / "build", ROOT / "build-lcm"]
    for b in cands:
        if (b / "daemons" / "grind-processd").exists() and (b / "libgrind" / "libgrind.so").exists():
            return b
    return None


COSIM_BUILD = _cosim_build()


def cosim_marks(timeout_s: int) -> list:
    """pytestmark for tests that run the daemons: skipped with a clear reason when they
    are not built or when a private network namespace cannot be made (needs root)."""
    import os
    import shutil
    return [
        pytest.mark.skipif(COSIM_BUILD is None, reason="co-simulation daemons not built"),
        pytest.mark.skipif(os.geteuid() != 0 or shutil.which("unshare") is None,
                           reason="needs root and unshare for a private network namespace"),
        pytest.mark.timeout(timeout_s),
    ]


def cosim_env() -> dict[str, str]:
    """The environment of a co-simulation subprocess: the tools, and the daemons' build
    and its libgrind.so (GRIND_LIB), so that sim and daemons run the same library."""
    env = {"PATH": "/usr/sbin:/usr/bin:/sbin:/bin", "PYTHONPATH": str(ROOT / "tools"),
           "GRIND_LIB": str(COSIM_BUILD / "libgrind" / "libgrind.so"),
           "GRIND_BUILD": str(COSIM_BUILD)}
    # a sanitizer build (GRIND_SANITIZE) runs with its runtime preloaded and its options
    env.update({k: os.environ[k] for k in ("LD_PRELOAD", "ASAN_OPTIONS", "UBSAN_OPTIONS",
                                           "GRIND_SANITIZED") if k in os.environ})
    return env


def run_json_script(argv: list[str], timeout_s: float) -> dict:
    """Runs argv (a Python script that prints one JSON line last) with cosim_env(); the
    script must succeed; returns that JSON."""
    r = subprocess.run(argv, capture_output=True, text=True, env=cosim_env(), timeout=timeout_s,
                       cwd=ROOT)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


# What each daemon listens to on LCM (docs/cosim.md, "Messages"), and the reason each kind
# of hostile datagram (grindtools.cosim._hostile) is refused for (daemons/common/
# gd_udpm.h): the test's own statement of the protocol, not the code's tables.
LISTENS = {"grind-processd": {"GRIND_AXIS_STATE", "GRIND_STATUS", "GRIND_RUN_CONTROL"},
           "grind-dynamicsd": {"GRIND_PROCESS_FORCE", "GRIND_STATUS", "GRIND_RUN_CONTROL"}}
HOSTILE_REASON = {"crafted_fragment": "fragment", "fragments": "fragment",
                  "bad_magic": "bad_magic", "no_terminator": "no_terminator",
                  "oversize": "oversize", "truncated": "truncated",
                  "bad_channel": "bad_channel",
                  # well formed up to the payload: refused on a channel listened to,
                  # ignored on the others
                  "short_payload": "wrong_size", "other_fingerprint": "bad_fingerprint"}


def check_hostile_counts(report: dict, status: dict) -> dict:
    """Every hostile datagram the run's sender sent is counted by each daemon under its
    reason (or, on a channel it does not listen to, as ignored); the datagrams the kernel
    dropped for want of buffer (counted too) are the only allowance.  Returns the
    per-daemon refusal counts."""
    h = report["hostile"]
    assert h["all_while_running"], h            # every datagram went out during the run
    sent = h["sent"]
    assert set(sent) == set(HOSTILE_REASON) and all(min(v.values()) > 0 for v in sent.values())
    assert sent["crafted_fragment"]["GRIND_AXIS_STATE"] > 0
    counts = {}
    for name, listens in LISTENS.items():
        u = status[name]["udpm"]
        want = {r: 0 for r in u["refused"]}
        ignored = 0
        for kind, per_channel in sent.items():
            for ch, n in per_channel.items():
                if kind in ("short_payload", "other_fingerprint") and ch not in listens:
                    ignored += n
                else:
                    want[HOSTILE_REASON[kind]] += n
        drop = u["kernel_dropped"]
        for reason, n in want.items():
            assert n - drop <= u["refused"][reason] <= n, (name, reason, u, want)
        assert u["ignored"] >= ignored - drop, (name, u, ignored)
        assert sum(u["refused"].values()) == status[name]["rx_bad_decode"], (name, u)
        counts[name] = {"refused": u["refused"], "ignored": u["ignored"],
                        "kernel_dropped": drop, "want": want}
    return counts


# The sanitized run (./grind test --sanitize) records each test file's time and outcome
# in $GRIND_BUILD/pytest-times.json: what the choice of CI's sanitized subset is made from.
_TIMES: dict[str, dict] = {}


def pytest_runtest_logreport(report):
    if not SANITIZED:
        return
    f = report.nodeid.split("::")[0]
    t = _TIMES.setdefault(f, {"seconds": 0.0, "passed": 0, "failed": 0, "skipped": 0})
    t["seconds"] += report.duration
    if report.when == "call" or report.outcome != "passed":
        t[report.outcome] = t.get(report.outcome, 0) + 1


def pytest_sessionfinish(session, exitstatus):
    if SANITIZED and _TIMES and os.environ.get("GRIND_BUILD"):
        out = Path(os.environ["GRIND_BUILD"]) / "pytest-times.json"
        try:
            out.write_text(json.dumps(dict(sorted(_TIMES.items(), key=lambda kv: -kv[1]["seconds"])),
                                      indent=1) + "\n")
        except OSError:
            pass
