"""Where the results go (tools/grindtools/outputs.py): a run replaces its --out whole, an
empty or unsafe --out is refused before anything runs, a full disk or a read-only folder
and a non-UTF-8 file get one line naming the path and the cause, and an earlier result is
never touched by a run that fails."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from conftest import grind_cli, sub_env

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
                          "--quiet"], env=sub_env(),
                         stderr=subprocess.PIPE, text=True, cwd=ROOT)
    time.sleep(2.0)                      # in the simulation (a full pass takes longer)
    assert p.poll() is None
    p.send_signal(getattr(signal, sig))
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130 and "interrupted" in err and "Traceback" not in err, err
    assert {q.name: q.read_bytes() for q in out.iterdir()} == before
    assert sorted(q.name for q in tmp_path.iterdir()) == ["r"]      # nothing hidden left
