"""Ports as PX4 SITL (issue 10, item 1): the controller sends to the API port 14540+i but nothing of ours listens
there, so a MAVSDK/MAVProxy program (``udpin://0.0.0.0:14540``) can bind it; the bridge has its own link on the
onboard port 14030+i and the bus keeps working."""

from __future__ import annotations

import time

from pymavlink import mavutil


def test_api_port_is_free_for_a_mavsdk_like_program_while_the_bus_works(asmc_vehicle):
    v = asmc_vehicle
    assert v.onboard_port != v.api_port
    # a plain pymavlink udpin socket binds the vehicle's API port (it would fail with EADDRINUSE were the bridge there)
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{v.api_port}", source_system=250)
    try:
        hb = None
        end = time.monotonic() + 10
        while time.monotonic() < end:
            m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
            if m is not None and m.get_srcSystem() == v.sysid and m.get_srcComponent() == 1:
                hb = m
                break
        assert hb is not None, "no HEARTBEAT of the vehicle on its API port"
        assert hb.type == mavutil.mavlink.MAV_TYPE_QUADROTOR
        # the program can command the vehicle from there, as MAVSDK does (the vehicle answers the sender)
        conn.mav.command_long_send(v.sysid, 1, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                   mavutil.mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=5,
                              condition="COMMAND_ACK.command==512")
        assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
        # and the bridge (on the onboard port) still carries the bus: a command answered, telemetry flowing
        assert v.command("arm")["ok"] and v.command("disarm")["ok"]
        st = v.wait_for("status", lambda s: s["link"]["frames"] > 0, timeout=5)
        assert st["link"]["udp"].endswith(f":{v.onboard_port}")
    finally:
        conn.close()
