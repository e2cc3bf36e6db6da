"""Fuzz target: ./grind identify's LCM-log reader (tools/grindtools/identify.py,
read_lcm_input, on tools/grindtools/lcmlog.py) on any bytes as a cosim.lcmlog, with a
fixed run.conf beside it (tests/fuzz/corpus/runconf/default.conf: dt is known, so the
reader goes past the events into the strokes) (tests/fuzz/README.md).

A log either gives passes (equal-length, finite series) or is refused with
IdentifyError naming the file; any other exception is a bug.  Run with atheris
(./grind fuzz lcm_log), or `python fuzz_lcm_log.py --replay DIR...`."""

from __future__ import annotations

import math
import shutil
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[2] / "tools"))
sys.path.insert(0, str(HERE))
import fuzz_py  # noqa: E402

_dir = Path(tempfile.mkdtemp(prefix="fuzz-lcmlog-", dir="/dev/shm" if Path("/dev/shm").is_dir() else None))
_path = _dir / "cosim.lcmlog"
shutil.copy(HERE.parent / "corpus" / "runconf" / "default.conf", _dir / "run.conf")


def test_one(data: bytes) -> None:
    from grindtools import identify
    _path.write_bytes(data)
    rep = identify.Report()
    try:
        logs = identify.read_lcm_input(_path, None, 400.0, 57.0, rep)
    except identify.IdentifyError as e:
        fuzz_py.check_message(str(e), str(_path))
        return
    for lg in logs:
        n = len(lg.t_s)
        for name in ("fn_N", "ft_N", "table_speed_m_per_min", "wheel_speed_rpm"):
            v = getattr(lg, name)
            if len(v) != n:
                raise AssertionError(f"pass {lg.id!r}: {name} has {len(v)} rows, t_s {n}")
            if lg.problem is None and not all(math.isfinite(x) for x in v):
                raise AssertionError(f"pass {lg.id!r} (usable): {name} not finite")
    for w in rep.warnings:
        fuzz_py.check_message(w, str(_path))


if __name__ == "__main__":
    fuzz_py.main(test_one, ["grindtools.identify", "grindtools.lcmlog"])
