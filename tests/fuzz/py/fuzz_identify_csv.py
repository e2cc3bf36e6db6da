"""Fuzz target: ./grind identify's CSV import (tools/grindtools/identify.py,
read_csv_import) on any bytes as the file's content (tests/fuzz/README.md).

A file either gives passes (each with equal-length, finite series) or is refused with
IdentifyError naming the file; any other exception is a bug.  Run with atheris
(coverage-guided, libFuzzer's options: ./grind fuzz identify_csv), or
`python fuzz_identify_csv.py --replay DIR...` to run files once without atheris."""

from __future__ import annotations

import math
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "tools"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import fuzz_py  # noqa: E402

_dir = Path(tempfile.mkdtemp(prefix="fuzz-csv-", dir="/dev/shm" if Path("/dev/shm").is_dir() else None))
_path = _dir / "pass.csv"


def test_one(data: bytes) -> None:
    from grindtools import identify
    _path.write_bytes(data)
    rep = identify.Report()
    try:
        logs = identify.read_csv_import(_path, 400.0, 57.0, rep)
    except identify.IdentifyError as e:
        fuzz_py.check_message(str(e), str(_path))
        return
    if not logs:
        raise AssertionError("read_csv_import gave no pass and no error")
    for lg in logs:
        n = len(lg.t_s)
        if n == 0:
            raise AssertionError(f"pass {lg.id!r} has no rows")
        for name in ("fn_N", "ft_N", "table_speed_m_per_min", "wheel_speed_rpm"):
            v = getattr(lg, name)
            if len(v) != n:
                raise AssertionError(f"pass {lg.id!r}: {name} has {len(v)} rows, t_s {n}")
            if not all(math.isfinite(x) for x in v):
                raise AssertionError(f"pass {lg.id!r}: {name} not finite")
    for w in rep.warnings:
        fuzz_py.check_message(w, str(_path))


if __name__ == "__main__":
    fuzz_py.main(test_one, ["grindtools.identify"])
