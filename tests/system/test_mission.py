"""Missions through the real processes (issue 10): a mission uploaded by a raw pymavlink client and a .plan uploaded
by `asmc-gcs mission upload` are flown waypoint by waypoint (MISSION_ITEM_REACHED for each, the path checked on
ground truth), download returns what was uploaded, bad inputs are refused with their MAV_MISSION_RESULT and change
nothing; the shipped waypoint scenario flies end to end in lockstep through `asmc-gcs fly`; and a mission that
ends leaves state mission (issue 13)."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import fly
from pymavlink import mavutil

from gcs.analysis.metrics import leg_metrics
from gcs.testkit import free_tcp_port

M = mavutil.mavlink
LAT0, LON0 = 47.397742, 8.545594
R = 6378137.0
MOCAP = "sensors.mocap.enabled=true"


def latlon(n: float, e: float) -> tuple[float, float]:
    return (LAT0 + math.degrees(n / R), LON0 + math.degrees(e / (R * math.cos(math.radians(LAT0)))))


def item_int(gcs, seq: int, cmd: int, n: float = 0.0, e: float = 0.0, alt: float = 0.6, hold: float = 0.0,
             frame: int = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
    lat, lon = latlon(n, e)
    return gcs.conn.mav.mission_item_int_encode(1, 1, seq, frame, cmd, 0, 1, hold, 0.0, 0.0, math.nan,
                                                int(round(lat * 1e7)), int(round(lon * 1e7)), alt)


def upload_raw(gcs, items, stop_after: int | None = None, timeout: float = 3.0):
    """MISSION_COUNT, then answer each MISSION_REQUEST_INT (stop answering after `stop_after` items); the ACK."""
    i0 = gcs.mark()
    gcs.send(gcs.conn.mav.mission_count_encode(1, 1, len(items), 0))
    since = i0
    sent = 0
    while True:
        m = None
        end = time.monotonic() + timeout
        while m is None and time.monotonic() < end:
            m = gcs.wait("MISSION_REQUEST_INT", timeout=0.05, since=since) or gcs.wait("MISSION_ACK", timeout=0.05,
                                                                                      since=since)
        if m is None:
            return None
        since = gcs.after
        if m.get_type() == "MISSION_ACK":
            return m
        if stop_after is not None and sent >= stop_after:
            continue  # silent from here: the vehicle resends its request, then gives up
        gcs.send(items[m.seq])
        sent += 1


def download_raw(gcs):
    i = gcs.mark()
    gcs.send(gcs.conn.mav.mission_request_list_encode(1, 1, 0))
    c = gcs.wait("MISSION_COUNT", timeout=3, since=i)
    assert c is not None
    out = []
    for seq in range(c.count):
        i = gcs.mark()
        gcs.send(gcs.conn.mav.mission_request_int_encode(1, 1, seq, 0))
        it = gcs.wait("MISSION_ITEM_INT", lambda m, s=seq: m.seq == s, timeout=3, since=i)
        assert it is not None
        out.append(it)
    gcs.send(gcs.conn.mav.mission_ack_encode(1, 1, M.MAV_MISSION_ACCEPTED, 0))
    return out


def truth_path(v) -> dict:
    from gcs.analysis.telemetry import join_logs

    return join_logs(v.onboard, v.truth)


def test_raw_pymavlink_mission_flown_item_by_item_with_refusals_and_download(vehicle_gcs):
    v, gcs = vehicle_gcs(MOCAP)
    good = [item_int(gcs, 0, M.MAV_CMD_NAV_TAKEOFF), item_int(gcs, 1, M.MAV_CMD_NAV_WAYPOINT, 0.6, 0.0),
            item_int(gcs, 2, M.MAV_CMD_NAV_WAYPOINT, 0.6, 0.6, hold=0.5),
            item_int(gcs, 3, M.MAV_CMD_NAV_LAND, 0.6, 0.6, alt=0.0)]
    # refusals: each a definite result and reason, the (empty) mission unchanged
    for bad, result, words in (
            (item_int(gcs, 1, 999), M.MAV_MISSION_UNSUPPORTED, "command 999"),
            (item_int(gcs, 1, M.MAV_CMD_NAV_WAYPOINT, frame=M.MAV_FRAME_BODY_FRD), M.MAV_MISSION_UNSUPPORTED_FRAME,
             "frame"),
            (item_int(gcs, 1, M.MAV_CMD_NAV_WAYPOINT, 0.5, 0.0, alt=3.5), M.MAV_MISSION_INVALID_PARAM7, "geofence"),
            (item_int(gcs, 1, M.MAV_CMD_NAV_WAYPOINT, 11.0, 0.0), M.MAV_MISSION_INVALID_PARAM5_X, "geofence radius")):
        i = gcs.mark()
        ack = upload_raw(gcs, [good[0], bad])
        assert ack is not None and ack.type == result, (words, ack)
        assert gcs.statustext(words, since=i) is not None
        assert download_raw(gcs) == []
    # an upload that stops half way: requests resent, then MISSION_ERROR after the timeout, old mission kept
    assert upload_raw(gcs, good).type == M.MAV_MISSION_ACCEPTED
    i = gcs.mark()
    ack = upload_raw(gcs, [good[0], good[1], good[1]], stop_after=1, timeout=8.0)
    assert ack is not None and ack.type == M.MAV_MISSION_ERROR
    assert len([m for m in gcs.collect("MISSION_REQUEST_INT", i) if m.seq == 1]) >= 3
    assert gcs.statustext("timed out at item 1 of 3, old kept", since=i) is not None
    got = download_raw(gcs)
    assert [(m.seq, m.command, m.frame, m.x, m.y, round(m.z, 5)) for m in got] == \
        [(m.seq, m.command, m.frame, m.x, m.y, round(m.z, 5)) for m in good]  # (z is a float32 on the wire)
    cur = gcs.wait("MISSION_CURRENT", timeout=3)
    assert (cur.total, cur.mission_state) == (4, M.MISSION_STATE_NOT_STARTED)
    # fly it
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    i = gcs.mark()
    assert gcs.command(M.MAV_CMD_MISSION_START, 0, 0).result == M.MAV_RESULT_ACCEPTED
    assert gcs.wait("MISSION_CURRENT", lambda m: m.mission_state == M.MISSION_STATE_ACTIVE, timeout=3) is not None
    reached = []
    for seq in range(4):
        m = gcs.wait("MISSION_ITEM_REACHED", lambda m, s=seq: m.seq == s, timeout=40, since=i)
        assert m is not None, (seq, reached, v.ctrl_log.read_text()[-2000:])
        reached.append(m.seq)
    assert gcs.wait("HEARTBEAT", lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, timeout=20) is not None
    v.stop()
    from conftest import read_stats

    st = read_stats(v.ctrl_log)  # every refusal and the half-way upload counted
    assert (st["mission_refused"], st["mission_timeouts"], st["mission_uploads"]) == (4, 1, 1), st
    tel = truth_path(v)
    legs = leg_metrics(tel["t_s"], tel["true_x_m"], tel["true_y_m"], [(0.0, 0.0), (0.6, 0.0), (0.6, 0.6)])
    assert [lg["reached"] for lg in legs] == [True, True]
    assert all(lg["cross_track_max_m"] < 0.1 for lg in legs), legs
    assert math.hypot(tel["true_x_m"][-1] - 0.6, tel["true_y_m"][-1] - 0.6) < 0.15  # landed at the last point
    assert tel["true_z_m"][-1] < 0.05


def _plan(tmp: Path, items: list[tuple[int, int, list]], name: str = "m.plan") -> Path:
    doc = {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
           "mission": {"version": 2, "plannedHomePosition": [LAT0, LON0, 488.0],
                       "items": [{"type": "SimpleItem", "command": c, "frame": f, "params": p, "autoContinue": True}
                                 for c, f, p in items]}}
    p = tmp / name
    p.write_text(json.dumps(doc))
    return p


def test_cli_plan_upload_download_refusal_and_mission_end_leaves_state_mission(asmc_fleet, tmp_path):
    (v,) = asmc_fleet(1, overrides=(MOCAP,))
    wp = latlon(0.5, 0.0)
    good = _plan(tmp_path, [(22, 3, [0, 0, 0, None, LAT0, LON0, 0.6]), (16, 3, [0.5, 0, 0, None, *wp, 0.6])])
    bad_file = _plan(tmp_path, [(16, 3, [0, 0, 0, None, "north", LON0, 0.6])], "bad.plan")
    r = v.cli("mission", "upload", str(bad_file))
    assert r.returncode == 2 and "mission.items[0].params[4]: expected a number" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = v.cli("mission", "upload", str(good), "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["reply"]["result_name"] == "ACCEPTED"
    fenced = _plan(tmp_path, [(22, 3, [0, 0, 0, None, LAT0, LON0, 3.5])], "high.plan")
    r = v.cli("mission", "upload", str(fenced))
    assert r.returncode == 1 and "INVALID_PARAM7" in r.stderr and "geofence" in r.stderr, r.stderr
    out = tmp_path / "down.plan"
    r = v.cli("mission", "download", str(out))
    assert r.returncode == 0, r.stderr
    from gcs.station.plan import read_plan

    got, _ = read_plan(out)
    sent, _ = read_plan(good)
    assert [(i["command"], i["frame"], i["x"], i["y"], i["z"], i["param1"]) for i in got] == \
        [(i["command"], i["frame"], i["x"], i["y"], i["z"], i["param1"]) for i in sent]
    st = v.wait_for("status", lambda s: (s.get("mission") or {}).get("total") == 2, timeout=5)
    assert st["mission"]["state"] == "NOT_STARTED"
    r = v.cli("vehicles", "--json", vehicle=False)
    assert json.loads(r.stdout)["vehicles"][0]["mission"]["total"] == 2
    v.command("arm")
    r = v.cli("mission", "start", "--wait", "--wait-timeout", "60")
    assert r.returncode == 0 and "Mission complete" in r.stdout, r.stderr
    st = v.wait_for("status", lambda s: s.get("flight_state") == "flying", timeout=3)
    assert (st["mission"] or {}).get("reached") == 1
    pos = v.latest("position") or {}
    assert pos and math.hypot(pos["north_m"] - 0.5, pos["east_m"]) < 0.2, pos  # holds at the last waypoint
    # issue 13: with no uploaded mission the scenario's schedule (hover-short, 8 s) ends, says so, and holds
    assert v.cli("mission", "clear").returncode == 0
    t0 = time.monotonic()
    r = v.cli("mission", "start", "--wait", "--wait-timeout", "30")
    assert r.returncode == 0 and "Mission complete" in r.stdout, r.stderr
    assert time.monotonic() - t0 < 20
    v.wait_for("status", lambda s: s.get("flight_state") == "flying", timeout=3)


def test_cli_download_writes_the_vehicles_home_as_planned_home(asmc_fleet, tmp_path):
    """plannedHomePosition comes from the vehicle's HOME_POSITION (here not the packaged default the CLI would load)."""
    home = (46.5, 7.25, 1200.0)
    (v,) = asmc_fleet(1, overrides=(MOCAP, f"links.home.latitude_deg={home[0]}", f"links.home.longitude_deg={home[1]}",
                                    f"links.home.altitude_amsl_m={home[2]}"))
    plan = _plan(tmp_path, [(22, 3, [0, 0, 0, None, home[0], home[1], 0.6])])
    assert v.cli("mission", "upload", str(plan)).returncode == 0
    out = tmp_path / "down.plan"
    r = v.cli("mission", "download", str(out))
    assert r.returncode == 0, r.stderr
    planned = json.loads(out.read_text())["mission"]["plannedHomePosition"]
    assert planned == pytest.approx(list(home), abs=1e-6), planned


def test_waypoint_scenario_flies_end_to_end_in_lockstep(tmp_path, run_dir_of):
    proc, result = fly(tmp_path, "--scenario", "waypoints", "--lockstep", "--zenoh",
                       f"tcp/127.0.0.1:{free_tcp_port()}")
    assert proc.returncode == 0, proc.stderr
    run = run_dir_of(result)
    ms = result["metrics"]["mission"]
    assert ms["legs_reached"] == 4 and len(ms["legs"]) == 4
    assert ms["cross_track_max_m"] < 0.05, ms
    assert all(1.5 < lg["time_s"] < 5.0 for lg in ms["legs"]), ms["legs"]
    # the leg profile's acceleration feedforward: 0.016-0.018 m past a corner (seeds 1-3; 0.10 m without it)
    assert max(lg["overshoot_m"] for lg in ms["legs"]) < 0.04, ms["legs"]
    mlog = mavutil.mavlink_connection(str(run / "flight.tlog"))
    reached = []
    while (m := mlog.recv_match(type="MISSION_ITEM_REACHED")) is not None:
        reached.append(m.seq)
    assert reached == [0, 1, 2, 3, 4, 5]
    from conftest import read_csv

    tel = read_csv(run / "telemetry.csv")
    assert np.hypot(tel["true_x_m"][-1], tel["true_y_m"][-1]) < 0.1 and tel["true_z_m"][-1] < 0.05
    assert tel["state"][-1] == 0  # landed at home and disarmed
    from gcs.analysis.report import report

    out = report([run])
    assert any(p.endswith("trajectory.png") for p in out["runs"][str(run)])


@pytest.mark.parametrize("flag", ["--no-bus"])
def test_fly_refuses_a_mission_scenario_without_the_bus(tmp_path, flag):
    proc, _ = fly(tmp_path, "--scenario", "waypoints", "--lockstep", flag)
    assert proc.returncode == 2 and "drop --no-bus" in proc.stderr
