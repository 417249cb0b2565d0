"""LOCAL_POSITION_NED per link (issue 10): PX4 sends it only with a valid horizontal position (xy_valid: mocap, or
flow dead reckoning), and MAVSDK's is_local_position_ok follows every one that arrives; the bridge needs it always.
`Streams.emit_due` sends it to the bridge's link alone (`send_onboard`) while `VehicleStatus.local_position_ok` is
false, and to every link otherwise; the frames keep their sequence order. Flown in process, mocap off."""

from __future__ import annotations

from dataclasses import replace

from asmc_link.common.mavio import mavlink as M
from asmc_link.onboard.mavlink.streams import LinkCounts, Streams
from tests.unit.test_mavlink_commands import Wire
from tests.unit.test_position_hold import Flight

HOME = (47.0, 8.0, 400.0)
LPN = M.MAVLINK_MSG_ID_LOCAL_POSITION_NED


def _rig(*overrides: str):
    """Flight, the frames to every link (wire.sent), to the bridge alone, and both in the order sent."""
    f = Flight("sensors.mocap.enabled=false", "disturbance.wind.enabled=false", *overrides)
    wire, onboard, order = Wire(), [], []
    port = replace(wire.port, send=lambda b: (wire.sent.append(b), order.append(b)))
    st = Streams(port, f.ap.status, f.ap.prearm_ok, lambda: LinkCounts(0, 0, 0, 0, 0, 0), HOME, 1)
    st.send_onboard = lambda b: (onboard.append(b), order.append(b))
    return f, wire, onboard, order, st


def _ids(datagrams: list[bytes]) -> list[tuple[int, int]]:
    """(sequence, message id) of the unsigned MAVLink 2 frames in datagrams (a tick's frames share one)."""
    out = []
    for d in datagrams:
        i = 0
        while i < len(d):
            out.append((d[i + 4], int.from_bytes(d[i + 7:i + 10], "little")))
            i += 12 + d[i + 1]  # header 10, payload, CRC 2
    return out


def _emit(f: Flight, st: Streams, seconds: float) -> None:
    for _ in range(int(seconds * 10)):
        f.run(0.1)
        st.emit_due(f.ap.status().t_us)


def test_local_position_goes_to_every_link_while_valid_and_to_the_bridge_alone_without():
    f, wire, onboard, order, st = _rig("faults.sensors=[{t_s: 6, duration_s: 3, sensor: flow, kind: dropout}]")
    f.run(0.5)
    f.cm.arm()
    f.cm.takeoff(0.5)
    _emit(f, st, 5.0)  # t = 5.5 s: flying on the flow's dead reckoning
    assert f.ap.status().local_position_ok and not f.ap.status().position_ok
    assert any(mid == LPN for _, mid in _ids(wire.sent)) and onboard == []
    wire.clear()
    order.clear()
    f.run(1.0)  # t = 6.5 s: the flow out for 0.5 s
    assert not f.ap.status().local_position_ok
    _emit(f, st, 2.0)
    assert not any(mid == LPN for _, mid in _ids(wire.sent))  # the GCS and API links: none
    got = _ids(onboard)
    assert len(got) >= 15 and all(mid == LPN for _, mid in got)  # the bridge: every one (10 Hz)
    seqs = [s for s, _ in _ids(order)]
    assert all((b - a) % 256 == 1 for a, b in zip(seqs, seqs[1:], strict=False))  # in sequence, none twice
    assert len(wire.messages("ALTITUDE")) >= 15  # the rest of the telemetry goes on
    f.run(1.0)  # the flow back at 9 s
    onboard.clear()
    wire.clear()
    _emit(f, st, 1.0)
    assert f.ap.status().local_position_ok
    assert any(mid == LPN for _, mid in _ids(wire.sent)) and onboard == []
