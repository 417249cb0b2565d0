"""The parameter protocol over the real ParamTable of a real Autopilot, no socket: PARAM_VALUE replies, pacing of
PARAM_REQUEST_LIST, validation of PARAM_SET and its effect on the vehicle."""

from __future__ import annotations

import pytest
from test_mavlink_commands import Wire, _gcs, from_gcs, vehicle

from asmc_link.common.mavio import mavlink as M
from asmc_link.onboard.mavlink.parameters import PARAM_BURST, ParamProtocol
from asmc_link.onboard.params import ParamTable, f32


def protocol():
    ap = vehicle()
    table = ParamTable(ap.cfg["controller"]["type"], ap.controller, ap.settings, ap.apply_settings)
    wire = Wire()
    return ap, table, wire, ParamProtocol(wire.port, table)


def test_request_list_streams_every_parameter_paced_with_index_and_count():
    ap, table, wire, proto = protocol()
    proto.on_request_list(from_gcs(_gcs.param_request_list_encode(1, 0)))
    assert len(wire.messages("PARAM_VALUE")) == PARAM_BURST and proto.streaming
    proto.stream()  # same wall time: not yet
    assert len(wire.messages("PARAM_VALUE")) == PARAM_BURST
    while proto.streaming:
        wire.now_s += 0.002
        proto.stream()
    values = wire.messages("PARAM_VALUE")
    assert [v.param_index for v in values] == list(range(len(table)))
    assert {v.param_count for v in values} == {len(table)}
    assert [v.param_id for v in values] == table.names
    assert "ASMC_Z_LAM" in table.names and "FS_GCS_TIMEOUT" in table.names


def test_request_read_by_name_and_by_index():
    ap, table, wire, proto = protocol()
    proto.on_request_read(from_gcs(_gcs.param_request_read_encode(1, 1, b"GF_ALT_MAX", -1)))
    i = table.index_of("FS_GCS_TIMEOUT")
    proto.on_request_read(from_gcs(_gcs.param_request_read_encode(1, 1, b"", i)))
    got = [(v.param_id, v.param_value, v.param_type) for v in wire.messages("PARAM_VALUE")]
    assert got == [("GF_ALT_MAX", 3.0, M.MAV_PARAM_TYPE_REAL32), ("FS_GCS_TIMEOUT", 3.0, M.MAV_PARAM_TYPE_REAL32)]
    assert wire.texts == []


def test_unknown_parameter_gets_a_warning_and_no_value():
    ap, table, wire, proto = protocol()
    proto.on_request_read(from_gcs(_gcs.param_request_read_encode(1, 1, b"NO_SUCH", -1)))
    proto.on_request_read(from_gcs(_gcs.param_request_read_encode(1, 1, b"", 999)))
    assert wire.messages("PARAM_VALUE") == []
    assert wire.texts == [(M.MAV_SEVERITY_WARNING, "Unknown parameter NO_SUCH"),
                          (M.MAV_SEVERITY_WARNING, "Unknown parameter #999")]


def test_param_set_sets_echoes_and_reaches_the_vehicle():
    ap, table, wire, proto = protocol()
    proto.on_set(from_gcs(_gcs.param_set_encode(1, 1, b"TKO_CLIMB_RATE", 0.8, M.MAV_PARAM_TYPE_REAL32)))
    (v,) = wire.messages("PARAM_VALUE")
    assert v.param_id == "TKO_CLIMB_RATE" and v.param_value == pytest.approx(0.8)
    assert ap.settings.climb_rate_m_s == f32(0.8) and ap.climb_rate_m_s == f32(0.8)
    assert wire.texts == []


def test_param_set_refused_echoes_the_value_in_force_and_says_why():
    ap, table, wire, proto = protocol()
    proto.on_set(from_gcs(_gcs.param_set_encode(1, 1, b"GF_ALT_MIN", 5.0, M.MAV_PARAM_TYPE_REAL32)))
    (v,) = wire.messages("PARAM_VALUE")
    assert v.param_id == "GF_ALT_MIN" and v.param_value == pytest.approx(0.1)
    assert ap.settings.min_altitude_m == 0.1
    (sev, text), = wire.texts
    assert sev == M.MAV_SEVERITY_WARNING and text.startswith("GF_ALT_MIN unchanged: would make GF_ALT_MAX = 3 invalid")
    wire.clear()
    proto.on_set(from_gcs(_gcs.param_set_encode(1, 1, b"FS_GCS_ACTION", 7.0, M.MAV_PARAM_TYPE_REAL32)))
    assert wire.texts == [(M.MAV_SEVERITY_WARNING, "FS_GCS_ACTION unchanged: must be 0 (none) or 1 (land), got 7 "
                                                   "(what GCS loss does while flying)")]
    assert ap.settings.failsafe_action == "land"


def test_the_reply_goes_to_everyone_from_component_1():
    ap, table, wire, proto = protocol()
    proto.on_request_read(from_gcs(_gcs.param_request_read_encode(1, 1, b"TKO_ALT", -1)))
    (v,) = wire.messages("PARAM_VALUE")
    assert (v.get_srcSystem(), v.get_srcComponent()) == (1, M.MAV_COMP_ID_AUTOPILOT1)


def test_names_are_exact_and_only_real32_is_taken():
    """MAVLink param ids are exact: bytes after the terminating NUL make another name (pymavlink alone would cut
    ``TKO_ALT\\0junk`` to TKO_ALT); lower case is another name; a PARAM_SET of another type is refused."""
    ap, table, wire, proto = protocol()
    before = table.value_at(table.index_of("TKO_ALT"))
    for pid in (b"TKO_ALT\x00junk", b"tko_alt"):
        proto.on_set(from_gcs(_gcs.param_set_encode(1, 1, pid, 0.6, M.MAV_PARAM_TYPE_REAL32)))
    proto.on_request_read(from_gcs(_gcs.param_request_read_encode(1, 1, b"TKO_ALT\x00x", -1)))
    assert wire.messages("PARAM_VALUE") == []
    assert [t for _, t in wire.texts] == ["Unknown parameter TKO_ALT", "Unknown parameter tko_alt",
                                          "Unknown parameter TKO_ALT"]
    proto.on_set(from_gcs(_gcs.param_set_encode(1, 1, b"TKO_ALT", 0.6, M.MAV_PARAM_TYPE_INT32)))
    (v,) = wire.messages("PARAM_VALUE")  # the value in force, unchanged, and the reason
    assert v.param_value == before and "param_type" in wire.texts[-1][1]
    assert table.value_at(table.index_of("TKO_ALT")) == before
