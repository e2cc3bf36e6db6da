"""The CNC emulator against the drives over the userspace bus (docs/cnc.md): grind-canbus
with grind-co-drives (the four C drive nodes of drives.h, ideal plant: actual = demand,
one drive period per SYNC) and the emulator's stock canopen master.

Expected values come from docs/canopen.md (the objects' values, the mappings, the
statusword table) and from what the emulator was told to do (the limits, the period),
never from the code under test: the configuration is read back by a second, independent
stock master after the run."""

from __future__ import annotations

import csv
import json
import logging
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import sub_env

can = pytest.importorskip("can")
canopen = pytest.importorskip("canopen")
pytest.importorskip("ruckig")
pytest.importorskip("gcodeparser")

# python-can's socketcand client warns each time TCP splits a line: normal on a stream
logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.ERROR)

ROOT = Path(__file__).resolve().parents[2]
BUILD = Path(os.environ.get("GRIND_BUILD") or ROOT / "build")
HUB = BUILD / "daemons" / "can" / "grind-canbus"
DRIVES = BUILD / "tests" / "c" / "grind-co-drives"
EDS = ROOT / "daemons" / "canopen" / "grind-drive.eds"
pytestmark = [pytest.mark.skipif(not (HUB.exists() and DRIVES.exists()),
                                 reason=f"grind-canbus / grind-co-drives not built in {BUILD}"),
              pytest.mark.timeout(120)]

from grindtools.cnc import CncFault, dry_run, fault_reset, run  # noqa: E402
from grindtools.cnc.testbus import DrivesOnBus  # noqa: E402

IDS = {"x": 1, "y": 2, "z": 3, "spindle": 4}
# grind-co-drives boots its axes at X 0, Y 0, Z 1 mm (10000 inc), the spindle at rest.
SHORT = """\
G90 G21
G0 X5 Y-10 Z2
M3 S1322
G1 Y40 F3000
G4 P0.1
G91 G1 X-2.5 Z-1.5 F600
G90 G0 Z3
M5
M30
"""


@pytest.fixture
def bus():
    with DrivesOnBus(BUILD) as b:
        yield b


def rows(path: Path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


class Reader:
    """A second, independent stock master (canopen RemoteNode on the EDS) for SDO reads."""

    def __init__(self, b: DrivesOnBus):
        self.net = canopen.Network()
        self.net.connect(interface="socketcand", host="127.0.0.1", port=b.port,
                         channel=b.bus, tcp_tune=True)
        self.hb: dict[int, int] = {}
        for nid in IDS.values():
            self.net.subscribe(0x700 + nid, self._on_hb)
        self.nodes = {a: self.net.add_node(canopen.RemoteNode(nid, str(EDS)))
                      for a, nid in IDS.items()}
        time.sleep(0.05)

    def _on_hb(self, can_id, data, ts):
        self.hb[can_id - 0x700] = data[0]

    def __getitem__(self, axis):
        return self.nodes[axis].sdo

    def close(self):
        self.net.disconnect()


def test_boot_configure_enable_run_drives_clock(bus, tmp_path):
    prog = tmp_path / "short.nc"
    prog.write_text(SHORT)
    out = tmp_path / "out"
    s = run(prog, bus.url, out, period_ms=2.0, clock="drives", progress=False)
    assert s["ok"] and s["faults"] == [] and s["emcy"] == []
    assert s["cycles_sent"] == s["cycles"] > 100
    # what the drives are (docs/canopen.md: 0x1000, 0x6502, 0x2000)
    for a, d in s["drives"].items():
        assert d["device_type"] == "0x00020192" and d["supported_modes"] == "0x180"
        assert d["role"] == list(IDS).index(a) and d["node"] == IDS[a]
    assert all(v == "SWITCH ON DISABLED" for v in s["end_states"].values())
    assert all(v == 0 for v in s["end_velocity_inc_s"].values())

    r = Reader(bus)
    try:
        for a, sdo in r.nodes.items():
            sdo = sdo.sdo
            assert sdo[0x1000].raw == 0x00020192
            assert sdo[0x6502].raw == 0x180          # CSP (bit 7) and CSV (bit 8)
            assert (sdo[0x60C2][1].raw, sdo[0x60C2][2].raw) == (2, -3)   # 2 ms
            assert sdo[0x1017].raw == 100
            assert sdo[0x1016][1].raw == 0           # released at the end
            assert sdo[0x6007].raw == 3
            assert sdo[0x6060].raw == (9 if a == "spindle" else 8)
            assert sdo[0x6041].raw & 0x4F == 0x40    # Switch on disabled
            # the PDOs as written: TPDO1 statusword + mode display, TPDO2 position +
            # velocity, both every SYNC; RPDO1 controlword, RPDO2 mode, on reception
            assert sdo[0x1A00][0].raw == 2
            assert (sdo[0x1A00][1].raw, sdo[0x1A00][2].raw) == (0x60410010, 0x60610008)
            assert (sdo[0x1A01][1].raw, sdo[0x1A01][2].raw) == (0x60640020, 0x606C0020)
            assert sdo[0x1800][2].raw == 1 and sdo[0x1801][2].raw == 1
            assert sdo[0x1800][1].raw & 0x7FF == 0x180 + IDS[a]
            assert sdo[0x1800][1].raw & (1 << 30)     # no RTR
            assert sdo[0x1A02][0].raw == 0 and sdo[0x1802][1].raw & (1 << 31)
            assert sdo[0x1600][1].raw == 0x60400010 and sdo[0x1400][2].raw == 255
            assert sdo[0x1601][1].raw == 0x60600008 and sdo[0x1401][2].raw == 255
            if a == "spindle":
                assert sdo[0x1603][1].raw == 0x60FF0020 and sdo[0x1403][2].raw == 1
                assert sdo[0x1402][1].raw & (1 << 31)          # RPDO3 off
            else:
                assert sdo[0x1602][1].raw == 0x607A0020 and sdo[0x1402][2].raw == 1
                assert sdo[0x1403][1].raw & (1 << 31)          # RPDO4 off
                assert sdo[0x6065].raw == 1000                  # 0.1 mm
                assert sdo[0x6066].raw == 10
        # software limits from the default limits (mm x 10000)
        assert (r["x"][0x607D][1].raw, r["x"][0x607D][2].raw) == (-100_000, 2_200_000)
        assert (r["y"][0x607D][1].raw, r["y"][0x607D][2].raw) == (-1_000_000, 4_000_000)
        assert (r["z"][0x607D][1].raw, r["z"][0x607D][2].raw) == (-500_000, 1_000_000)
        time.sleep(0.25)                             # a heartbeat (100 ms) from each
        assert r.hb == {nid: 0x05 for nid in IDS.values()}   # NMT stays Operational
    finally:
        r.close()

    t = rows(out / "trajectory.csv")
    assert len(t) == s["cycles"]
    # the start: where grind-co-drives put the axes; the end: the programme's last point
    assert (t[0]["x_inc"], t[0]["y_inc"], t[0]["z_inc"]) == ("0", "0", "10000")
    assert (t[-1]["x_inc"], t[-1]["y_inc"], t[-1]["z_inc"]) == ("25000", "400000", "30000")
    assert t[-1]["spindle_inc_s"] == "0"
    assert max(int(r_["spindle_inc_s"]) for r_ in t) == round(1322 * 65536 / 60)
    # the drives report (TPDO2 answering SYNC k) what was sent before SYNC k: the ideal
    # plant's actual is the demand the SYNC latched
    for r_ in t:
        for a in ("x", "y", "z"):
            assert r_[f"{a}_fb_inc"] == r_[f"{a}_inc"], (r_["k"], a)
        assert r_["spindle_fb_inc_s"] == r_["spindle_inc_s"], r_["k"]
    j = json.loads((out / "cnc.json").read_text())
    assert j["clock"] == "drives" and j["period_ms"] == 2.0 and j["cycles"] == len(t)
    tm = j["timing"]
    assert tm["tpdo_missing"] == 0 and tm["tpdo_before_sync"] == 0 and tm["syncs"] == len(t)
    for key in ("sync_interval_ms", "sync_jitter_ms", "tpdo_latency_ms", "cycle_latency_ms"):
        assert set(tm[key]) >= {"p50", "p99", "max"}
        assert 0 <= tm[key]["p50"] <= tm[key]["p99"] <= tm[key]["max"]
    assert j["limits"]["y"]["v_m_per_s"] == 0.5


def test_same_setpoints_in_both_clocks(tmp_path):
    prog = tmp_path / "short.nc"
    prog.write_text(SHORT)
    cols = ("x_inc", "y_inc", "z_inc", "spindle_inc_s")
    got = {}
    for clock in ("wall", "drives"):
        with DrivesOnBus(BUILD) as b:        # each from the fixture's home
            run(prog, b.url, tmp_path / clock, clock=clock, progress=False)
        got[clock] = [tuple(r[c] for c in cols) for r in rows(tmp_path / clock / "trajectory.csv")]
    assert got["wall"] == got["drives"]
    # and what the plan alone gives from the same start (no bus)
    dry_run(prog, tmp_path / "dry", start_mm=(0.0, 0.0, 1.0))
    assert got["drives"] == [tuple(r[c] for c in cols)
                             for r in rows(tmp_path / "dry" / "trajectory.csv")]
    wall = json.loads((tmp_path / "wall" / "cnc.json").read_text())["timing"]
    # wall clock: SYNC every 2 ms by the monotonic clock (the median interval is the period)
    assert abs(wall["sync_interval_ms"]["p50"] - 2.0) < 0.2


def test_compact_pdos(bus, tmp_path):
    """--pdos compact: TPDO1 statusword + position actual (spindle: velocity actual),
    TPDO2 off; the feedback is still the increments sent."""
    prog = tmp_path / "short.nc"
    prog.write_text(SHORT)
    s = run(prog, bus.url, tmp_path / "out", clock="drives", pdos="compact", progress=False)
    assert s["ok"] and s["timing"]["tpdo_missing"] == 0
    r = Reader(bus)
    try:
        for a, node in r.nodes.items():
            sdo = node.sdo
            second = 0x606C0020 if a == "spindle" else 0x60640020
            assert (sdo[0x1A00][0].raw, sdo[0x1A00][1].raw, sdo[0x1A00][2].raw) == \
                (2, 0x60410010, second)
            assert sdo[0x1800][2].raw == 1 and sdo[0x1801][1].raw & (1 << 31)
    finally:
        r.close()
    t = rows(tmp_path / "out" / "trajectory.csv")
    assert len(t) == s["cycles"]
    for r_ in t:
        assert [r_[f"{a}_fb_inc"] for a in "xyz"] == [r_[f"{a}_inc"] for a in "xyz"], r_["k"]
        assert r_["spindle_fb_inc_s"] == r_["spindle_inc_s"], r_["k"]


def _sdo_write_u16(b: can.BusABC, nid: int, index: int, sub: int, value: int) -> bytes:
    """An expedited SDO download of 2 bytes, by hand (CiA 301): 0x2B, index, sub, data."""
    b.send(can.Message(arbitration_id=0x600 + nid, is_extended_id=False,
                       data=[0x2B, index & 0xFF, index >> 8, sub, value & 0xFF, value >> 8, 0, 0]))
    end = time.monotonic() + 2
    while time.monotonic() < end:
        m = b.recv(0.1)
        if m is not None and m.arbitration_id == 0x580 + nid:
            return bytes(m.data)
    raise AssertionError("no SDO answer")


def test_fault_injected_stops_and_fault_reset_recovers(bus, tmp_path):
    prog = tmp_path / "long.nc"
    prog.write_text("G90\nG0 Y-10\nM3 S1322\nG1 Y250 F3000\nG1 Y-10\nM5\nM30\n")
    out = tmp_path / "out"
    env = sub_env()
    p = subprocess.Popen([sys.executable, "-m", "grindtools", "cnc", str(prog), "--bus", bus.url,
                          "--clock", "wall", "--out", str(out)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    inj = can.Bus(interface="socketcand", host="127.0.0.1", port=bus.port, channel=bus.bus,
                  tcp_tune=True)
    try:
        bus.wait_members(3)
        # until the emulator is in its cycle (the drives enabled: TPDO1 of node 2 shows
        # Operation enabled, statusword & 0x6F = 0x27)
        end = time.monotonic() + 20
        while True:
            m = inj.recv(0.5)
            assert time.monotonic() < end and p.poll() is None, "the emulator never ran"
            if m is not None and m.arbitration_id == 0x182 and (m.data[0] & 0x6F) == 0x27:
                break
        time.sleep(0.3)
        ans = _sdo_write_u16(inj, 2, 0x2003, 0, 0x5000)    # docs/canopen.md: inject fault
        assert ans[0] == 0x60, ans.hex()
    finally:
        inj.shutdown()
    stdout, stderr = p.communicate(timeout=30)
    assert p.returncode == 1, stderr
    assert "EMCY node 2 (Y table): code 0x5000" in stderr
    assert "stopped" in stderr and "0x5000" in stderr.splitlines()[-1]
    j = json.loads((out / "cnc.json").read_text())
    assert not j["ok"] and j["faults"] and "0x5000" in j["faults"][0]
    assert any(e["code"] == "0x5000" and e["node"] == 2 and e["register"] == "0x81"
               for e in j["emcy"])
    assert 0 < j["cycles_sent"] < j["cycles"]
    r = Reader(bus)
    try:
        assert r["y"][0x6041].raw & 0x4F == 0x08            # Fault
        assert r["y"][0x603F].raw == 0x5000
        for a in ("x", "z", "spindle"):                     # quick-stopped, disabled
            assert r[a][0x6041].raw & 0x4F == 0x40
    finally:
        r.close()
    sw = fault_reset(url=bus.url, node_id=2)
    assert sw & 0x4F == 0x40                                # Switch on disabled
    r = Reader(bus)
    try:
        assert r["y"][0x6041].raw & 0x4F == 0x40
        assert r["y"][0x603F].raw == 0                      # cleared by the reset
    finally:
        r.close()


def test_drives_clock_names_the_silent_node(bus, tmp_path):
    prog = tmp_path / "long.nc"
    prog.write_text("G90\nG0 Y-10\nG1 Y250 F600\nM30\n")     # 26 s of motion
    result = {}
    moving = threading.Event()

    def go():
        try:
            result["s"] = run(prog, bus.url, tmp_path / "out", clock="drives", timeout_s=0.5,
                              progress=False, log=lambda s: None,
                              hook=lambda what: moving.set() if what == "motion" else None)
        except Exception as e:
            result["fault"] = e
    th = threading.Thread(target=go)
    th.start()
    assert moving.wait(20), result
    time.sleep(0.3)
    bus.drives.kill()                # every node silent at once, mid-programme
    bus.drives.wait()
    th.join(30)
    e = result.get("fault")
    assert isinstance(e, CncFault), result
    assert "drives clock: no answer to SYNC" in e.cause and "within 0.5 s" in e.cause
    # the host sends each SYNC's TPDOs node by node (X, Y, Z, spindle; TPDO1, TPDO2), so
    # a kill can fall inside one SYNC's answers: the silent ones named are a non-empty
    # tail of that order, each with its axis's name
    order = [(nid, name, pdo) for nid, name in ((1, "X traverse"), (2, "Y table"),
                                                (3, "Z infeed"), (4, "spindle"))
             for pdo in (1, 2)]
    named = [f"node {nid} ({name}) TPDO{pdo}" in e.cause for nid, name, pdo in order]
    assert any(named) and named == sorted(named), e.cause
    assert not e.summary["ok"] and 0 < e.summary["cycles_sent"] < e.summary["cycles"]


@pytest.mark.parametrize("watchdog, first, period_ms", [(False, 0x8130, 2), (True, 0x8100, 10)])
def test_emulator_killed_drives_quick_stop(bus, tmp_path, watchdog, first, period_ms):
    """The master's side of a lost master: the emulator writes 0x1016 (its heartbeat,
    id 127, watched for 250 ms), 0x6007 = 3 (quick stop) and, with sync_watchdog, 0x1006 =
    the period; killed mid-programme, its heartbeat and SYNC stop, and the drives send
    EMCY 0x8130 (heartbeat lost) within the consumer time, or 0x8100 (SYNC lost: none for
    3 x 0x1006) first, quick-stop and end in Switch on disabled.  The watchdog case runs at
    10 ms (30 ms without SYNC is a loss): 6 ms at 2 ms is within a loaded machine's
    scheduling tail for a Python master in wall clock (docs/cnc.md, "Timing")."""
    prog = tmp_path / "long.nc"
    prog.write_text("G90\nG0 Y-10\nG1 Y250 F1500\nM30\n")
    lim = tmp_path / "lim.toml"
    lim.write_text(f"[drives]\nsync_watchdog = {'true' if watchdog else 'false'}\n")
    env = sub_env()
    p = subprocess.Popen([sys.executable, "-m", "grindtools", "cnc", str(prog), "--bus", bus.url,
                          "--clock", "wall", "--limits", str(lim), "--out", str(tmp_path / "o"),
                          "--period-ms", str(period_ms)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env,
                         cwd=ROOT)
    lis = can.Bus(interface="socketcand", host="127.0.0.1", port=bus.port, channel=bus.bus,
                  tcp_tune=True)
    try:
        end = time.monotonic() + 20
        before = []
        while True:                       # the drives enabled and the table moving
            m = lis.recv(0.5)
            assert time.monotonic() < end and p.poll() is None, "the emulator never ran"
            if m is not None and m.arbitration_id == 0x182 and (m.data[0] & 0x6F) == 0x27:
                break
        t_end = time.monotonic() + 0.3
        while time.monotonic() < t_end:
            m = lis.recv(0.05)
            if m is not None and 0x81 <= m.arbitration_id <= 0x84:
                before.append((hex(m.arbitration_id), bytes(m.data).hex()))
        assert p.poll() is None and not before, (before, p.stderr.read() if p.poll() else "")
        p.kill()
        t_kill = time.monotonic()
        p.wait()
        emcy = {}
        end = t_kill + 2.0
        while time.monotonic() < end and len(emcy) < 4:
            m = lis.recv(0.1)
            if m is not None and 0x81 <= m.arbitration_id <= 0x84 and m.arbitration_id not in emcy:
                emcy[m.arbitration_id] = (int.from_bytes(m.data[:2], "little"),
                                          time.monotonic() - t_kill)
    finally:
        lis.shutdown()
    assert set(emcy) == {0x81, 0x82, 0x83, 0x84}, emcy
    for code, dt in emcy.values():
        assert code == first, emcy
        # within the consumer time (250 ms after the last heartbeat, <= 250 ms before the
        # kill) or 3 periods of SYNC, plus a loaded machine's scheduling
        assert dt < (0.25 if first == 0x8130 else 3 * period_ms / 1000) + 0.3, emcy
    r = Reader(bus)
    try:
        for a in IDS:
            # quick stop taken: Switch on disabled once its ramp is done (the axes at rest),
            # Quick stop active while the ramp waits: grind-co-drives' drive clock moves
            # one period per SYNC, and there is none any more (the Y table was moving)
            sw = r[a][0x6041].raw
            assert sw & 0x4F == 0x40 or sw & 0x6F == 0x07, (a, hex(sw))
            if a != "y":
                assert sw & 0x4F == 0x40, (a, hex(sw))
    finally:
        r.close()


def test_setup_errors_name_the_cause(tmp_path):
    """Exit 3, nothing moved: no bus at the address, a bus name the hub has not, no drive
    on the bus, node ids that do not match the drives' axis roles (0x2000)."""
    env = sub_env()
    prog = ROOT / "tests" / "cnc" / "surface.nc"

    def cnc(url: str, *extra: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "grindtools", "cnc", str(prog), "--bus", url,
                               "--out", str(tmp_path / "o"), *extra], capture_output=True,
                              text=True, env=env, cwd=ROOT, timeout=60)
    with DrivesOnBus(BUILD, drives=False) as b:
        r = cnc(b.url)
        assert r.returncode == 3 and "node 1 (X traverse): read 0x1000: no SDO answer" in r.stderr
        r = cnc(b.url.replace("/cnc", "/other"))
        assert r.returncode == 3 and "no such bus" in r.stderr, r.stderr
        b.start_drives()
        r = cnc(b.url, "--ids", "2,1,3,4")
        assert r.returncode == 3, r.stderr
        assert "node 2 (X traverse): axis role 0x2000 = 1, expected 0" in r.stderr, r.stderr
        port = b.port
    r = cnc(f"socketcand:127.0.0.1:{port}/cnc")          # the hub has gone
    assert r.returncode == 3 and "cannot connect to 127.0.0.1" in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()
