"""The servo EDS: loads in canopen without a warning, and holds what a CiA-402 servo's EDS holds."""
import logging
import warnings
from pathlib import Path

import canopen
import pytest

import drives
from drives.od import OdError, OdLookupError, OdModel

EDS = Path(drives.__path__[0]) / "eds" / "servo.eds"


def test_canopen_imports_without_warning(caplog):
    caplog.set_level(logging.DEBUG)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        od = canopen.import_od(str(EDS), 4)
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert od[0x1800][1].default == 0x40000184          # $NODEID resolved by canopen too
    assert od.device_information.nr_of_RXPDO == 4 and od.device_information.nr_of_TXPDO == 4


@pytest.fixture(scope="module")
def od():
    return OdModel.from_eds(EDS)


@pytest.mark.parametrize("index,sub,dt,access,pdo", [
    (0x1000, 0, 0x07, "ro", False), (0x603F, 0, 0x06, "ro", True), (0x6040, 0, 0x06, "rww", True),
    (0x6041, 0, 0x06, "ro", True), (0x605A, 0, 0x03, "rw", False), (0x6060, 0, 0x02, "rww", True),
    (0x6061, 0, 0x02, "ro", True), (0x6064, 0, 0x04, "ro", True), (0x6065, 0, 0x07, "rw", True),
    (0x6066, 0, 0x06, "rw", True), (0x606C, 0, 0x04, "ro", True), (0x6071, 0, 0x03, "rww", True),
    (0x6072, 0, 0x06, "rw", True), (0x6076, 0, 0x07, "rw", False), (0x6077, 0, 0x03, "ro", True),
    (0x607A, 0, 0x04, "rww", True), (0x607D, 1, 0x04, "rw", True), (0x607D, 2, 0x04, "rw", True),
    (0x608F, 1, 0x07, "rw", False), (0x6091, 1, 0x07, "rw", False), (0x6091, 2, 0x07, "rw", False),
    (0x6098, 0, 0x02, "rw", True), (0x60B1, 0, 0x04, "rww", True), (0x60B2, 0, 0x03, "rww", True),
    (0x60C2, 1, 0x05, "rw", False), (0x60C2, 2, 0x02, "rw", False), (0x60F4, 0, 0x04, "ro", True),
    (0x60FD, 0, 0x07, "ro", True), (0x60FF, 0, 0x04, "rww", True), (0x6502, 0, 0x07, "ro", True),
    (0x2000, 0, 0x08, "rw", False), (0x2007, 0, 0x08, "rw", False), (0x2010, 1, 0x08, "ro", False),
])
def test_objects(od, index, sub, dt, access, pdo):
    e = od.entry(index, sub)
    assert (e.data_type, e.access, e.pdo_mappable) == (dt, access, pdo)


def test_defaults_and_limits(od):
    assert od.entry(0x1000).default == 0x00020192
    assert od.entry(0x605A).default == 2 and (od.entry(0x605A).low, od.entry(0x605A).high) == (0, 8)
    assert (od.entry(0x60C2, 1).default, od.entry(0x60C2, 2).default) == (1, -3)
    assert od.entry(0x2000).low == 0.0 and od.entry(0x2000).high > 0      # REAL limits read (canopen drops them)
    assert len(od.entry(0x1008).default) > 4                            # device name needs a segmented upload
    assert od.entry(0x1800, 1).default_for(7) == 0x40000187
    assert od.entry(0x1801, 1).default_for(7) & 0x80000000               # TPDO2 disabled by default
    assert od.entry(0x1400, 1).default_for(7) == 0x207
    assert od.entry(0x1600, 1).default == 0x60400010 and od.entry(0x1600, 2).default == 0x607A0020
    assert od.entry(0x1A00, 1).default == 0x60410010 and od.entry(0x1A00, 2).default == 0x60640020
    assert od.entry(0x1800, 2).default == 1
    assert od.entry(0x1601, 2).default == 0x60FF0020 and od.entry(0x1602, 2).default == 0x60710010


def test_find(od):
    assert od.find("Controlword").key == (0x6040, 0)
    assert od.find("controlword").key == (0x6040, 0)
    assert od.find("0x6040").key == (0x6040, 0)
    assert od.find("6040:00").key == (0x6040, 0)
    assert od.find("0x6060:0").key == (0x6060, 0)
    assert od.find("Identity object.Serial number").key == (0x1018, 4)
    assert od.find("Gear ratio.Motor revolutions").key == (0x6091, 1)
    with pytest.raises(OdLookupError, match="record"):
        od.find("0x1018")
    with pytest.raises(OdLookupError, match="no object"):
        od.find("Flux capacitor")
    with pytest.raises(OdLookupError, match="0x6040:05"):
        od.entry(0x6040, 5)


def test_model_is_cached(od):
    assert OdModel.from_eds(EDS) is od


def test_bad_eds_is_one_line_error(tmp_path):
    bad = tmp_path / "bad.eds"
    bad.write_text("[1000]\nParameterName=Device type\nObjectType=0x7\nDataType=0x0007\nAccessType=sometimes\n")
    with pytest.raises(OdError, match="AccessType") as exc, warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)    # canopen's own logger.warn on the bad file
        OdModel.from_eds(bad)
    assert "\n" not in str(exc.value)
    with pytest.raises(OdError, match="cannot read"):
        OdModel.from_eds(tmp_path / "missing.eds")
