"""Where the results go (tools/grindtools/outputs.py): a run replaces its --out whole, an
empty or unsafe --out is refused before anything runs, a full disk or a read-only folder
and a non-UTF-8 file get one line naming the path and the cause, and an earlier result is
never touched by a run that fails."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from conftest import SKIP_MEMORY_IF_SANITIZED, grind_cli, sub_env

SHORT = ["--set", "workpiece.length_mm=8", "--set", "workpiece.width_mm=57", "--quiet"]


def test_a_run_replaces_the_earlier_result_whole(tmp_path):
    out = tmp_path / "r"
    assert grind_cli("sim", "--out", str(out), *SHORT).returncode == 0
    (out / "waviness.csv").write_text("from an earlier run\n")     # a file the next lacks
    r = grind_cli("sim", "--out", str(out), *SHORT, "--set", "workpiece.length_mm=6")
    assert r.returncode == 0, r.stderr
    assert not (out / "waviness.csv").exists()
    assert (out / "summary.json").exists() and (out / ".libgrind-result").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]   # no staging left


@pytest.mark.parametrize("bad, says", [("", "empty"), (".", "current"),
                                      ("/", "the root")])
def test_empty_or_unsafe_out_refused(bad, says):
    r = grind_cli("sim", "--out", bad, *SHORT)
    assert r.returncode == 2 and says in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_a_folder_of_other_files_is_refused_and_untouched(tmp_path):
    mine = tmp_path / "mine.txt"
    mine.write_text("keep me")
    r = grind_cli("sim", "--out", str(tmp_path), *SHORT)
    assert r.returncode == 2 and "not a libgrind result" in r.stderr, r.stderr
    assert mine.read_text() == "keep me" and sorted(p.name for p in tmp_path.iterdir()) == ["mine.txt"]


def test_non_utf8_config_named(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"[wheel]\nspeed_rpm = 1322 # \xff\n")
    r = grind_cli("sim", "--config", str(bad), "--out", str(tmp_path / "r"), *SHORT)
    assert r.returncode == 2 and str(bad) in r.stderr and "UTF-8" in r.stderr, r.stderr
    assert not (tmp_path / "r").exists()


def _tmpfs(path: Path, opts: str) -> bool:
    path.mkdir()
    return subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(path)],
                          capture_output=True).returncode == 0


@pytest.fixture
def mounts():
    made = []
    yield made
    for p in made:
        subprocess.run(["umount", str(p)], capture_output=True)


def test_full_disk_named_and_the_earlier_result_kept(tmp_path, mounts):
    fs = tmp_path / "small"
    if os.geteuid() != 0 or not _tmpfs(fs, "size=2m"):
        pytest.skip("needs root to mount a small tmpfs (a full disk)")
    mounts.append(fs)
    earlier = fs / "r"
    earlier.mkdir()
    (earlier / "summary.json").write_text('{"earlier": true}\n')
    (fs / "filler").write_bytes(b"\0" * (2 * 2**20 - 200 * 1024))   # 200 KiB left
    r = grind_cli("sim", "--out", str(earlier), *SHORT)
    assert r.returncode == 2, r.stderr
    assert "No space left on device" in r.stderr and str(earlier) in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    assert (earlier / "summary.json").read_text() == '{"earlier": true}\n'
    assert sorted(p.name for p in fs.iterdir()) == ["filler", "r"]   # no staging left


def test_read_only_folder_refused_before_the_run(tmp_path, mounts):
    fs = tmp_path / "ro"
    if os.geteuid() != 0 or not _tmpfs(fs, "ro,size=1m"):
        pytest.skip("needs root to mount a read-only tmpfs")
    mounts.append(fs)
    r = grind_cli("sim", "--out", str(fs / "r"), *SHORT)
    assert r.returncode == 2 and "read-only" in r.stderr and str(fs) in r.stderr, r.stderr


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGHUP", "SIGINT"])
def test_a_signal_stops_sim_cleanly_and_keeps_the_earlier_result(tmp_path, sig):
    import signal
    import sys
    import time
    from conftest import ROOT
    out = tmp_path / "r"
    assert grind_cli("sim", "--out", str(out), *SHORT).returncode == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    p = subprocess.Popen([sys.executable, "-m", "grindtools", "sim", "--out", str(out),
                          "--set", "workpiece.length_mm=260", "--set", "workpiece.width_mm=210",
                          "--passes", "30", "--quiet"], env=sub_env(),
                         stderr=subprocess.PIPE, text=True, cwd=ROOT,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(2.0)   # in the simulation: 30 passes take 5-6 s (six took 1.5-2 s at best)
    assert p.poll() is None
    p.send_signal(getattr(signal, sig))
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130 and "interrupted" in err and "Traceback" not in err, err
    assert {q.name: q.read_bytes() for q in out.iterdir()} == before
    assert sorted(q.name for q in tmp_path.iterdir()) == ["r"]      # nothing hidden left


# The process's own peak: VmHWM of /proc/self/status (the high-water mark of its memory
# map, new at exec).  Not getrusage's ru_maxrss: Linux carries that across fork and exec,
# so a child of a large pytest process reports pytest's size (300 MB late in a full run).
PEAK = """
import json, sys
from grindtools import cli
rc = cli.main(sys.argv[1:])
hwm = next(l for l in open("/proc/self/status") if l.startswith("VmHWM:")).split()[1]
print(json.dumps({"rc": rc, "maxrss": int(hwm) * 1024}))
"""


@pytest.mark.parametrize("case", [
    # cell-heavy: the reference pass on the whole 260 x 210 mm block (5.46 million cells)
    [],
    # step-heavy: a 57 x 30 mm workpiece at dt = 3 us (about 160,000 steps)
    ["--set", "workpiece.width_mm=57", "--set", "workpiece.length_mm=30", "--dt-s", "3e-6"],
], ids=["cells", "steps"])
@SKIP_MEMORY_IF_SANITIZED
def test_the_run_stays_within_its_memory_estimate(tmp_path, case):
    # The estimate (tools/grindtools/memory.py: every buffer of the run, summed) is in
    # summary.json; the process's measured peak (VmHWM) stays within 1.2 x of its part
    # (the estimate less the pictures' gnuplots, held by tests/py/test_pictures.py), and
    # that is no more than twice the peak (it refuses no run that would fit).
    import json
    import sys
    from conftest import ROOT
    out = tmp_path / "r"
    env = sub_env()
    r = subprocess.run([sys.executable, "-c", PEAK, "sim", "--out", str(out), "--quiet", *case],
                       capture_output=True, text=True, env=env, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    peak = json.loads(r.stdout.strip().splitlines()[-1])["maxrss"]
    summ = json.loads((out / "summary.json").read_text())
    est = summ["memory_estimate_bytes"] - summ["memory_estimate_pictures_bytes"]
    assert summ["memory_estimate_pictures_bytes"] > 0
    assert peak <= 1.2 * est, (peak, est)
    assert est <= 2.0 * peak, (peak, est)


def test_a_run_larger_than_the_memory_is_refused_before_it_starts(tmp_path):
    # dt = 1 ns: 3.2e9 steps, about 1,400 GiB of records; refused with the figures and the
    # keys to change, before anything is allocated or written (an earlier result kept)
    out = tmp_path / "r"
    assert grind_cli("sim", "--out", str(out), *SHORT).returncode == 0
    before = (out / "summary.json").read_bytes()
    r = grind_cli("sim", "--out", str(out), "--dt-s", "1e-9", "--quiet")
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and "GiB" in r.stderr and "grid.dt_s" in r.stderr, r.stderr
    assert r.stderr.count("\n") == 1, r.stderr                       # one line
    assert (out / "summary.json").read_bytes() == before


@pytest.mark.parametrize("size", ["1m", "6m"], ids=["daemons_fail", "log_merge_fails"])
def test_a_full_disk_during_a_cosimulation_says_why_in_one_place(tmp_path, mounts, size):
    # 1 MiB: the daemons' own records, logs and surface cannot be written (each says so on
    # its stderr, which reaches the terminal although its text file is on the same full
    # disk); 6 MiB: the daemons finish, and writing the merged log fails.  Either way: no
    # traceback, the cause named with the path, an earlier result untouched.
    import sys
    from conftest import COSIM_BUILD, cosim_env
    if COSIM_BUILD is None or os.geteuid() != 0:
        pytest.skip("needs the co-simulation daemons and root (a namespace, a tmpfs)")
    fs = tmp_path / "small"
    if not _tmpfs(fs, f"size={size}"):
        pytest.skip("cannot mount a tmpfs")
    mounts.append(fs)
    earlier = fs / "r"
    earlier.mkdir()
    (earlier / "summary.json").write_text('{"earlier": true}\n')
    (earlier / ".libgrind-result").write_text("libgrind result folder\n")
    r = subprocess.run([sys.executable, "-m", "grindtools", "cosim", "--out", str(earlier),
                        "--set", "workpiece.width_mm=57", "--set", "workpiece.length_mm=40",
                        "--no-pictures", "--quiet"], capture_output=True, text=True,
                       env=cosim_env(), timeout=300)
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr, r.stderr
    assert "No space left on device" in r.stderr or "disk full" in r.stderr, r.stderr
    if size == "1m":
        # the daemons' own words, each line once with its name
        assert "grind-dynamicsd: the record" in r.stderr and "incomplete" in r.stderr, r.stderr
        assert "grind-processd: error: cannot write" in r.stderr, r.stderr
        assert "grind-processd: grind-processd" not in r.stderr
    else:
        assert "cosim.lcmlog" in r.stderr and "untouched" in r.stderr, r.stderr
    assert (earlier / "summary.json").read_text() == '{"earlier": true}\n'


def test_the_librarys_csv_writer_writes_what_numpy_savetxt_writes(tmp_path):
    # forces.csv is formatted by libgrind (grind_table_write_csv); numpy's savetxt with the
    # same formats is the independent reference, byte for byte: signs, tiny and huge
    # magnitudes, exact integers, nan and infinities, integer columns
    import numpy as np
    from grindtools import native
    rng = np.random.default_rng(3)
    t = rng.normal(size=(5000, 6)) * 10.0 ** rng.integers(-30, 30, size=(5000, 6))
    t[:7, 2] = [np.nan, np.inf, -np.inf, 0.0, -0.0, 1e300, 5e-324]
    t[:, 4] = rng.integers(-10**6, 10**6, size=5000)
    t[:, 5] = np.round(t[:, 5])
    ints = [False, False, False, False, True, False]
    native.write_csv(tmp_path / "c.csv", "a,b,c,d,e,f\n", t, ints, 9)
    with (tmp_path / "n.csv").open("w") as f:
        f.write("a,b,c,d,e,f\n")
        np.savetxt(f, t, fmt=["%d" if i else "%.9g" for i in ints], delimiter=",")
    assert (tmp_path / "c.csv").read_bytes() == (tmp_path / "n.csv").read_bytes()


def test_the_csv_writer_names_the_file_it_cannot_write(tmp_path):
    import numpy as np
    from grindtools import native
    with pytest.raises(OSError) as e:
        native.write_csv(tmp_path / "missing" / "x.csv", "a\n", np.zeros((3, 1)))
    assert "missing/x.csv" in str(e.value) and "No such file" in str(e.value)


def test_no_pictures_writes_every_other_file(tmp_path):
    out = tmp_path / "r"
    r = grind_cli("sim", "--out", str(out), *SHORT, "--no-pictures")
    assert r.returncode == 0, r.stderr
    names = {p.name for p in out.iterdir()}
    assert not {n for n in names if n.endswith(".png")}, names
    assert {"forces.csv", "summary.json", "surface.gsf", "surface.x3p"} <= names, names
