"""Every parameter set to extreme values over raw PARAM_SET against a running vehicle (real controller and
simulator processes, a pymavlink ground station), then arm and take off (issue 13, "What must be true").

Each value outside its range (the rule table's min/max, as the vehicle's parameter metadata has them) must be
refused with a reason: PARAM_VALUE with the old value and a STATUSTEXT "<NAME> unchanged: ...". A value inside
its range may be taken or refused by a cross-key check, but always with one of the two answers. Afterwards, with
whatever each parameter last took (nothing put back), the vehicle arms, takes off and holds its takeoff altitude,
checked on ground truth (the simulator's log). Real time: the fixture's vehicle; every wait is on a message."""

from __future__ import annotations

import math
import struct

import numpy as np
from conftest import SYSID, Gcs, ack_ok
from pymavlink import mavutil

from asmc_link.common.binlog import read_binlog
from asmc_link.onboard.params import ParamMeta, meta_by_name

M = mavutil.mavlink
EXTREMES = (-1e9, 1e-30, 1e9, 3.4e38, math.nan, math.inf)
TAKEOFF_M = 0.5


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def inside(meta: ParamMeta, v: float) -> bool:
    """Whether v is inside the parameter's range (NaN and inf never are)."""
    if not math.isfinite(v):
        return False
    v = f32(v)
    if meta.min is not None and (v < meta.min or (meta.min_open and v == meta.min)):
        return False
    return not (meta.max is not None and (v > meta.max or (meta.max_open and v == meta.max)))


def param_list(gcs: Gcs) -> dict[str, float]:
    i = gcs.mark()
    gcs.send(gcs.conn.mav.param_request_list_encode(SYSID, 1))
    first = gcs.wait("PARAM_VALUE", timeout=10, since=i)
    assert first is not None, "no PARAM_VALUE for PARAM_REQUEST_LIST"
    got: dict[str, float] = {}
    j = i
    while len(got) < first.param_count:
        m = gcs.wait("PARAM_VALUE", timeout=2.0, since=j)
        assert m is not None, f"list stopped at {len(got)} of {first.param_count}"
        j = gcs.after
        got[m.param_id] = m.param_value
    return got


def same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def test_extreme_values_are_refused_with_a_reason_and_the_vehicle_still_takes_off(vehicle_gcs):
    v, gcs = vehicle_gcs()
    meta = meta_by_name(v.cfg)
    values = param_list(gcs)
    assert len(values) > 40 and set(values) <= set(meta), sorted(set(values) - set(meta))
    refused_outside, accepted, refused_inside = 0, 0, 0
    taken: dict[str, float] = {}  # the extremes that were inside their range and stay set
    for x in EXTREMES:
        # one burst per value (every parameter, in list order), then every answer
        mark = gcs.mark()
        for name in values:
            gcs.send(gcs.conn.mav.param_set_encode(SYSID, 1, name.encode(), x, M.MAV_PARAM_TYPE_REAL32))
        for name, old in list(values.items()):
            echo = gcs.wait("PARAM_VALUE", lambda m, n=name: m.param_id == n, timeout=10, since=mark)
            assert echo is not None, f"PARAM_SET {name}={x:g}: no PARAM_VALUE"
            if inside(meta[name], x) and same(echo.param_value, f32(x)):
                accepted += 1
                taken[name] = echo.param_value
                values[name] = echo.param_value
                continue
            assert same(echo.param_value, old), \
                f"{name}={x:g} (range {meta[name].min}..{meta[name].max}): PARAM_VALUE {echo.param_value}, old {old}"
            assert gcs.statustext(f"{name} unchanged", mark, timeout=3) is not None, \
                f"{name}={x:g} refused without a STATUSTEXT reason"
            if inside(meta[name], x):
                refused_inside += 1
            else:
                refused_outside += 1
    assert refused_outside > 0.8 * len(values) * len(EXTREMES) - accepted - refused_inside
    # a parameter list after the attack is what the echoes said
    assert all(same(a, values[n]) for n, a in param_list(gcs).items())

    # Nothing is put back: the last value each parameter took is what flies. The extremes inside their range
    # (1e-30 for the geofence floor, the fence margin, the return altitude, the battery's resistance and critical
    # threshold, and every pi_bar: a fixed adaptive gain Pi = pi0) leave a takeoff to 0.5 m flyable; every other
    # gain's 1e-30 is below its floor (rules.py, measured by bench/gain_floors.py) and refused.
    gains = sorted(n for n in taken if n.startswith("ASMC_"))
    assert gains == sorted(f"ASMC_{ch}_PIBAR" for ch in ("Z", "PHI", "THE", "PSI")), f"gains taken: {gains}"
    assert same(values["TKO_ALT"], f32(TAKEOFF_M)), values["TKO_ALT"]  # 1e-30 refused: below its 0.15 m floor
    i = gcs.mark()
    assert ack_ok(gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)), "arm refused after the attack"
    # param7 NaN: the vehicle's own TKO_ALT, what the attack left it
    assert ack_ok(gcs.command(M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7))), "takeoff refused"
    reached = gcs.wait("ALTITUDE", lambda m: abs(m.altitude_relative - TAKEOFF_M) < 0.05, timeout=20, since=i)
    alts = [round(m.altitude_relative, 2) for m in gcs.collect("ALTITUDE", i)][::25]
    assert reached is not None, f"the estimate never reached the takeoff altitude: {alts}"
    held = gcs.wait("ALTITUDE", lambda m: m.time_usec > reached.time_usec + 2_000_000, timeout=10)  # 2 s, vehicle time
    assert held is not None and abs(held.altitude_relative - TAKEOFF_M) < 0.08
    v.stop()
    truth = read_binlog(v.truth)
    alt = -truth["z_ned_m"]
    top = float(np.max(alt))
    assert TAKEOFF_M - 0.08 < float(alt[-1]) < TAKEOFF_M + 0.08 and top < TAKEOFF_M + 0.25, \
        f"ground truth: last {alt[-1]:.3f} m, highest {top:.3f} m for a takeoff to {TAKEOFF_M} m"
    print(f"refused outside range {refused_outside}, accepted {accepted} ({sorted(taken)}), refused inside "
          f"(cross-key) {refused_inside} of {len(values) * len(EXTREMES)} sets")

