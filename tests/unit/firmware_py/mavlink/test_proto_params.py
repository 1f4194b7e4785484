"""Parameter table, its persistence, and the PARAM_* protocol over an encoded link."""
from __future__ import annotations

import json
import math
import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from firmware_py.mavlink.params import ParamChanged, ParamDef, ParamProtocol, ParamTable

from mavlink_link import Link

VEHICLE = (1, 1)
GCS = (255, 190)

# Example table (the autopilot's real one is declared elsewhere).
EXAMPLE = [
    ParamDef("MPC_XY_VEL_MAX", "float", 12.0, 0.0, 20.0, "m/s", "Maximum horizontal speed"),
    ParamDef("MIS_TAKEOFF_ALT", "float", 2.5, 0.0, 100.0, "m", "Default takeoff altitude"),
    ParamDef("SMC_PHI_Z", "float", 0.05, 0.01, 0.1, "", "Boundary layer width, z channel"),
    ParamDef("FDI_PERSIST", "int32", 5, 1, 100, "samples", "Samples above threshold to declare a fault"),
    ParamDef("FDI_THRESHOLD_XY", "float", 0.3, 0.0, 1.0, "", "16-character name"),
    ParamDef("SYS_AUTOSTART", "int32", 4001, 0, 9999, "", "Airframe id"),
] + [ParamDef(f"TEST_P{i:02d}", "float", float(i), -100.0, 100.0) for i in range(20)]


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def make() -> tuple[ParamTable, ParamProtocol]:
    table = ParamTable(EXAMPLE)
    return table, ParamProtocol(table, *VEHICLE, burst=5, slice_s=0.1)


def exchange(proto: ParamProtocol, msgs: list, now: float = 0.0) -> list:
    for msg in Link(GCS).carry(msgs):
        proto.receive(msg, now)
    return Link(VEHICLE).carry(proto.messages_to_send(now))


def param_set(name: str, value: float, ptype: int = mavlink2.MAV_PARAM_TYPE_REAL32):
    return mavlink2.MAVLink_param_set_message(*VEHICLE, name.encode(), value, ptype)


def read(name: str = "", index: int = -1):
    return mavlink2.MAVLink_param_request_read_message(*VEHICLE, name.encode(), index)


def events(proto: ParamProtocol) -> list:
    out = []
    while (event := proto.next_event()) is not None:
        out.append(event)
    return out


# --- declaration and table ------------------------------------------------------------

@pytest.mark.parametrize("kwargs", [
    dict(name="A" * 17, type="float", default=0.0, min=0.0, max=1.0),
    dict(name="", type="float", default=0.0, min=0.0, max=1.0),
    dict(name="BAD NAME\n", type="float", default=0.0, min=0.0, max=1.0),
    dict(name="X", type="double", default=0.0, min=0.0, max=1.0),
    dict(name="X", type="float", default=2.0, min=0.0, max=1.0),
    dict(name="X", type="float", default=math.nan, min=0.0, max=1.0),
    dict(name="X", type="float", default=0.0, min=0.0, max=math.inf),
    dict(name="X", type="int32", default=0.5, min=0, max=1),
    dict(name="X", type="int32", default=0, min=0, max=2 ** 25),
])
def test_bad_declarations_refused(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        ParamDef(**kwargs)


def test_duplicate_names_refused() -> None:
    with pytest.raises(ValueError):
        ParamTable([EXAMPLE[0], EXAMPLE[0]])


@pytest.mark.parametrize("name, value, reason", [
    ("MPC_XY_VEL_MAX", math.nan, "NaN"),
    ("MPC_XY_VEL_MAX", math.inf, "infinite"),
    ("MPC_XY_VEL_MAX", 20.5, "out of range [0, 20]"),
    ("MPC_XY_VEL_MAX", -0.1, "out of range [0, 20]"),
    ("MPC_XY_VEL_MAX", 1e39, "beyond float32 range"),
    ("FDI_PERSIST", 2.5, "not an integer"),
    ("FDI_PERSIST", 0, "out of range [1, 100]"),
    ("FDI_PERSIST", True, "not a number"),
    ("NOPE", 1.0, "unknown parameter"),
])
def test_table_refuses_with_reason(name: str, value: float, reason: str) -> None:
    table = ParamTable(EXAMPLE)
    before = table.values()
    assert table.set(name, value) == reason
    assert table.values() == before


def test_table_accepts_and_rounds_to_float32() -> None:
    table = ParamTable(EXAMPLE)
    assert table.set("FDI_PERSIST", 42.0) is None and table["FDI_PERSIST"] == 42
    assert isinstance(table["FDI_PERSIST"], int)
    assert table.set("SMC_PHI_Z", f32(0.1)) is None          # max as the wire carries it
    assert table["SMC_PHI_Z"] == f32(0.1)
    assert table["MIS_TAKEOFF_ALT"] == 2.5 and table.index("MIS_TAKEOFF_ALT") == 1


# --- persistence ------------------------------------------------------------------------

def test_persistence_round_trip(tmp_path) -> None:
    path = tmp_path / "params.json"
    table = ParamTable(EXAMPLE)
    table.set("MPC_XY_VEL_MAX", 7.25)
    table.set("SYS_AUTOSTART", 13)
    table.save(path)
    table.set("SYS_AUTOSTART", 14)
    table.save(path)                                          # overwrite in place
    assert [p.name for p in tmp_path.iterdir()] == ["params.json"]   # no temp file left
    fresh = ParamTable(EXAMPLE)
    assert fresh.load(path) == []
    assert fresh.values() == table.values()
    assert fresh["SYS_AUTOSTART"] == 14 and isinstance(fresh["SYS_AUTOSTART"], int)


def test_load_missing_file_is_first_start(tmp_path) -> None:
    table = ParamTable(EXAMPLE)
    assert table.load(tmp_path / "absent.json") == []
    assert table.values() == ParamTable(EXAMPLE).values()


@pytest.mark.parametrize("content", ['{"version": 1, "params": {"MPC_XY', "\x00\xff\xfe", "[1, 2]",
                                     '{"version": 99, "params": {}}'])
def test_load_corrupted_file_keeps_defaults(tmp_path, content: str) -> None:
    path = tmp_path / "params.json"
    path.write_bytes(content.encode("latin-1"))
    table = ParamTable(EXAMPLE)
    warnings = table.load(path)
    assert len(warnings) == 1
    assert table.values() == ParamTable(EXAMPLE).values()


def test_load_skips_unknown_and_invalid_entries(tmp_path) -> None:
    path = tmp_path / "params.json"
    path.write_text(json.dumps({"version": 1, "params": {
        "NOPE": 1.0, "MPC_XY_VEL_MAX": 99.0, "FDI_PERSIST": 2.5, "SYS_AUTOSTART": "x",
        "MIS_TAKEOFF_ALT": 5.0}}))
    table = ParamTable(EXAMPLE)
    warnings = table.load(path)
    assert len(warnings) == 4
    assert any("NOPE" in w for w in warnings) and any("out of range" in w for w in warnings)
    assert table["MIS_TAKEOFF_ALT"] == 5.0
    assert table["MPC_XY_VEL_MAX"] == 12.0 and table["FDI_PERSIST"] == 5


# --- protocol ----------------------------------------------------------------------------

def test_request_list_streams_all_values_paced() -> None:
    table, proto = make()
    [request] = Link(GCS).carry([mavlink2.MAVLink_param_request_list_message(*VEHICLE)])
    proto.receive(request, 0.0)
    down = Link(VEHICLE)
    first = down.carry(proto.messages_to_send(0.0))
    assert len(first) == 5                                  # burst
    assert proto.messages_to_send(0.05) == []               # same 0.1 s slice
    assert proto.get_timer() == pytest.approx(0.1)
    seen = {m.param_index: m for m in first}
    for _ in range(100):                                    # bounded
        if not proto.streaming:
            break
        batch = down.carry(proto.messages_to_send(proto.get_timer()))
        assert 0 < len(batch) <= 5
        seen.update((m.param_index, m) for m in batch)
    assert proto.get_timer() is None
    assert sorted(seen) == list(range(len(table)))
    for index, msg in seen.items():
        d = table.definition(index)
        assert msg.param_id == d.name and msg.param_count == len(table)
        assert msg.param_value == table[d.name]
        assert msg.param_type == (mavlink2.MAV_PARAM_TYPE_INT32 if d.type == "int32"
                                  else mavlink2.MAV_PARAM_TYPE_REAL32)
    assert seen[4].param_id == "FDI_THRESHOLD_XY"          # 16 chars: no terminator on the wire


def test_request_list_repeated_does_not_starve_tail() -> None:
    table, proto = make()
    request = mavlink2.MAVLink_param_request_list_message(*VEHICLE)
    got = []
    now = 0.0
    for _ in range(40):                    # a GCS re-requesting the list every slice
        got += [m.param_index for m in exchange(proto, [request], now)]
        now += 0.1
        if set(got) == set(range(len(table))):
            break
    assert set(got) == set(range(len(table)))


def test_list_with_loss_completed_by_reads() -> None:
    """The list is best effort; a GCS fills the gaps with PARAM_REQUEST_READ by index."""
    table, proto = make()
    up, down = Link(GCS, 0.2, 3), Link(VEHICLE, 0.2, 4)
    got: dict[int, float] = {}
    pending = up.carry([mavlink2.MAVLink_param_request_list_message(*VEHICLE)])
    now = 0.0
    for _ in range(500):                   # bounded
        for msg in pending:
            proto.receive(msg, now)
        for msg in down.carry(proto.messages_to_send(now)):
            got[msg.param_index] = msg.param_value
        if len(got) == len(table):
            break
        now += 0.1
        missing = [i for i in range(len(table)) if i not in got]
        pending = [] if proto.streaming else up.carry([read(index=i) for i in missing[:3]])
    assert len(got) == len(table)


def test_request_read_by_name_and_index() -> None:
    table, proto = make()
    [by_name] = exchange(proto, [read("SYS_AUTOSTART")])
    assert (by_name.param_id, by_name.param_value, by_name.param_index) == ("SYS_AUTOSTART", 4001.0, 5)
    assert by_name.param_type == mavlink2.MAV_PARAM_TYPE_INT32
    [by_index] = exchange(proto, [read("ignored", 1)])
    assert by_index.param_id == "MIS_TAKEOFF_ALT"
    assert exchange(proto, [read("NOPE")]) == []
    assert exchange(proto, [read(index=len(table))]) == []


def test_param_set_accepted_is_echoed_and_reported() -> None:
    table, proto = make()
    [echo] = exchange(proto, [param_set("MPC_XY_VEL_MAX", 8.5)])
    assert (echo.param_id, echo.param_value, echo.param_index) == ("MPC_XY_VEL_MAX", 8.5, 0)
    assert echo.param_count == len(table)
    assert table["MPC_XY_VEL_MAX"] == 8.5
    assert events(proto) == [ParamChanged("MPC_XY_VEL_MAX", 8.5)]
    [echo] = exchange(proto, [param_set("MPC_XY_VEL_MAX", 8.5)])      # resend: no change
    assert echo.param_value == 8.5 and events(proto) == []


def test_param_set_int32_c_cast() -> None:
    table, proto = make()
    [echo] = exchange(proto, [param_set("FDI_PERSIST", 42.0, mavlink2.MAV_PARAM_TYPE_INT32)])
    assert (echo.param_value, echo.param_type) == (42.0, mavlink2.MAV_PARAM_TYPE_INT32)
    assert table["FDI_PERSIST"] == 42


@pytest.mark.parametrize("name, value, word", [
    ("MPC_XY_VEL_MAX", math.nan, "NaN"),
    ("MPC_XY_VEL_MAX", math.inf, "infinite"),
    ("MPC_XY_VEL_MAX", 25.0, "out of range"),
    ("FDI_PERSIST", 3.5, "not an integer"),
])
def test_param_set_refused_echoes_old_value_and_warns(name: str, value: float, word: str) -> None:
    table, proto = make()
    old = table[name]
    echo, text = exchange(proto, [param_set(name, value)])
    assert echo.get_type() == "PARAM_VALUE"
    assert (echo.param_id, echo.param_value) == (name, old)
    assert text.get_type() == "STATUSTEXT" and text.severity == mavlink2.MAV_SEVERITY_WARNING
    assert name in text.text and word in text.text
    assert table[name] == old and events(proto) == []


def test_param_set_unknown_name_warns_without_value() -> None:
    _, proto = make()
    [text] = exchange(proto, [param_set("NO_SUCH_PARAM", 1.0)])
    assert text.get_type() == "STATUSTEXT" and "NO_SUCH_PARAM" in text.text


def test_not_addressed_to_us_ignored() -> None:
    _, proto = make()
    other = mavlink2.MAVLink_param_set_message(7, 1, b"MPC_XY_VEL_MAX", 3.0, 9)
    assert exchange(proto, [other, mavlink2.MAVLink_param_request_list_message(1, 99)]) == []
    assert not proto.streaming
