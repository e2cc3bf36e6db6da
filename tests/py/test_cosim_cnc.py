"""./grind cosim --cnc PROGRAM.nc as a new user runs it: the CNC emulator (stock canopen)
boots and drives the four CiA 402 drives of grind-dynamicsd over the userspace CAN bus,
the process daemon grinds, and DIR gets sim's files plus the CAN log, the commanded
trajectory and the drives' motion.  Checked against independent references:
- the drives' demand, period by period, is the emulator's commanded increments (the
  trajectory), exactly, for every cycle of the programme;
- the records and surface equal an offline run of that motion (the front end's own check,
  and again through ./grind sim --motion, a separate path);
- rigid contact: the removed volume is 20 um x 57 mm x 40 mm (two passes of 10 um over
  the 40 mm workpiece, the 57 mm wheel inside the 60 mm width);
- the CAN log reads back with python-can's can.LogReader, one SYNC a period."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import COSIM_BUILD, ROOT, cosim_env, cosim_marks

pytestmark = cosim_marks(400)
SETS = ["--set", "workpiece.length_mm=40", "--set", "workpiece.width_mm=60",
        "--set", "grid.dt_s=1e-4", "--set", "force.contact_stiffness_N_per_um=inf"]


def grind(*args):
    return subprocess.run([sys.executable, "-m", "grindtools", *args], capture_output=True,
                          text=True, env=cosim_env(), cwd=ROOT, timeout=380)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("cnc") / "r"
    r = grind("cosim", "--cnc", str(ROOT / "tests" / "cnc" / "short.nc"), "--out", str(out),
              *SETS, "--no-pictures")
    assert r.returncode == 0, r.stderr[-3000:] + r.stdout[-2000:]
    return out, r


def test_outputs_and_the_offline_check(run):
    out, r = run
    for f in ("forces.csv", "summary.json", "surface.gsf", "can.log", "trajectory.csv",
              "cnc.json", "cnc_periods.csv", "status.json", "run.conf"):
        assert (out / f).exists(), f
    s = json.loads((out / "summary.json").read_text())
    off = s["cnc"]["offline"]
    assert off["record_doubles_differing"] == 0 and off["surface_cells_differing"] == 0
    assert off["steps_offline"] == off["steps_cosim"] == s["steps"]
    assert "the same, bit for bit" in r.stdout
    assert s["removed_volume_mm3"] == pytest.approx(0.020 * 57 * 40, rel=2e-3)
    d = s["cnc"]["drives"]
    assert d["master_lost"] is False and d["emcy"] == 0 and d["unknown"] == 0


def test_the_drives_followed_what_the_cnc_commanded(run):
    out, _ = run
    from grindtools import motion
    rows = motion.read(out / "cnc_periods.csv")[1:]          # the periods, power-up left out
    demand = np.column_stack([np.rint(rows[:, 3:6] / 1e-7),
                              np.rint(rows[:, 6] * 65536 / (2 * math.pi))]).astype(np.int64)
    tr = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True)
    sent = np.column_stack([tr["x_inc"], tr["y_inc"], tr["z_inc"], tr["spindle_inc_s"]]).astype(np.int64)
    n = len(sent)
    assert n > 1000
    # the programme's cycles are a contiguous run of the drives' periods (the ones before
    # are the enabling's): exactly one offset makes every cycle equal
    full = [i for i in range(len(demand) - n + 1) if (demand[i:i + n] == sent).all()]
    assert len(full) == 1, f"offsets where the drives followed the commanded trajectory: {full}"


def test_sim_motion_reproduces_the_surface(run, tmp_path):
    out, _ = run
    r = grind("sim", "--motion", str(out / "cnc_periods.csv"), "--out", str(tmp_path / "m"),
              *SETS, "--quiet")
    assert r.returncode == 0, r.stderr
    from grindtools import outputs
    _, h0 = outputs.read_gsf(out / "surface.gsf")
    _, h1 = outputs.read_gsf(tmp_path / "m" / "surface.gsf")
    assert np.array_equal(h0, h1)


def test_the_can_log_reads_back(run):
    out, _ = run
    import can
    frames = list(can.LogReader(str(out / "can.log")))
    s = json.loads((out / "summary.json").read_text())
    syncs = sum(1 for f in frames if f.arbitration_id == 0x080 and not f.is_extended_id)
    assert syncs == s["cnc"]["drives"]["syncs"] > 1000
    assert s["cnc"]["canbus"]["logged"] == len(frames)
    tpdo2 = [f for f in frames if f.arbitration_id == 0x282]       # Y's position actual
    assert len(tpdo2) == syncs and all(f.dlc == 8 for f in tpdo2)
