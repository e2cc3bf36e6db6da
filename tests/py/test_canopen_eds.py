"""The drive's EDS (daemons/canopen/grind-drive.eds) loaded by the stock `canopen` master
(canopen.import_od) equals, entry by entry, the dictionary of a live C node (co-eds
--dump): data type, access, PDO mapping, default value (the node's value after boot,
$NODEID resolved), limits, name; and nothing is in one and not the other.  What the stock
master needs of it (docs/canopen.md): the statusword in a SYNC-cyclic TPDO, the
controlword in an event-driven RPDO, 0x6060/0x6061 mapped, CSP and CSV in 0x6502."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from conftest import COSIM_BUILD, ROOT

canopen = pytest.importorskip("canopen")

EDS = ROOT / "daemons" / "canopen" / "grind-drive.eds"
TOOL = Path(COSIM_BUILD) / "daemons" / "co-eds"
pytestmark = pytest.mark.skipif(not TOOL.exists(), reason=f"{TOOL} not built")
VSTR = 0x0009


def dump(node_id: int, axis: str) -> dict[tuple[int, int], dict]:
    out = subprocess.run([str(TOOL), "--dump", str(node_id), axis], capture_output=True,
                         text=True, check=True).stdout
    rows = {}
    for line in out.splitlines():
        index, sub, dtype, access, pdo, value, low, high, name = line.split("\t")
        dtype = int(dtype, 16)
        rows[(int(index, 16), int(sub))] = {
            "type": dtype, "access": access, "pdo": pdo == "1", "name": name,
            "value": value if dtype == VSTR else int(value),
            "low": None if low == "-" else int(low), "high": None if high == "-" else int(high)}
    return rows


def eds_vars(od) -> dict[tuple[int, int], object]:
    out = {}
    for index in od.keys():
        obj = od[index]
        if isinstance(obj, canopen.objectdictionary.ODVariable):
            out[(index, 0)] = obj
        else:
            for sub in obj.subindices:
                out[(index, sub)] = obj[sub]
    return out


@pytest.mark.parametrize("node_id", [1, 5, 127])
def test_eds_equals_the_c_dictionary(node_id):
    od = canopen.import_od(str(EDS), node_id)
    eds = eds_vars(od)
    c = dump(node_id, "x")
    assert set(eds) == set(c), (sorted(set(eds) ^ set(c)))
    for key, row in c.items():
        var = eds[key]
        where = f"0x{key[0]:04X}:{key[1]}"
        assert var.data_type == row["type"], where
        assert var.access_type == row["access"], where
        assert var.pdo_mappable == row["pdo"], where
        assert var.name == row["name"], where
        assert var.default == row["value"], where
        assert var.min == row["low"] and var.max == row["high"], where


def test_eds_device_info_and_what_the_master_needs():
    od = canopen.import_od(str(EDS), 5)
    assert od.device_information.product_name == "grind-drive"
    assert od.device_information.nr_of_RXPDO == 4 and od.device_information.nr_of_TXPDO == 4
    assert od[0x1000].default == 0x00020192          # CiA 402, servo drive
    assert od[0x1018][2].default == od.device_information.product_number
    assert od[0x6502].default & 0x180 == 0x180        # CSP (bit 7), CSV (bit 8)
    # statusword + mode display in TPDO1, SYNC-cyclic (transmission type 1 <= 0xF0)
    assert od[0x1800][1].default == 0x40000185 and od[0x1800][2].default == 1
    assert [od[0x1A00][i].default for i in (0, 1, 2)] == [2, 0x60410010, 0x60610008]
    # controlword alone in RPDO1, event-driven (255 > 0xF0: the master sends it at once)
    assert od[0x1400][1].default == 0x205 and od[0x1400][2].default == 255
    assert [od[0x1600][i].default for i in (0, 1)] == [1, 0x60400010]
    assert [od[0x1601][i].default for i in (0, 1)] == [1, 0x60600008]
    assert od[0x1402][2].default == 1 and od[0x1602][1].default == 0x607A0020


def test_spindle_differs_only_where_documented():
    x, s = dump(9, "x"), dump(9, "spindle")
    differ = {k for k in x if x[k]["value"] != s[k]["value"]}
    assert differ == {(0x2000, 0), (0x2002, 0), (0x6060, 0), (0x6061, 0), (0x607D, 1),
                      (0x607D, 2)}
    assert s[(0x6060, 0)]["value"] == 9 and s[(0x2002, 0)]["value"] == 65536
