"""Sensor faults injected by the simulator (config ``faults.sensors``), applied to each step's `SensorSample`.

An event ``{t_s, duration_s, sensor, kind, value}`` is active on the steps k with t_s <= k dt < t_s + duration_s.
Sensors: sonar, baro, gyro, accel, mag, flow. Kinds, and what the controller receives over MAVLink:

    dropout       no sample: sonar/baro/flow send nothing that step (no DISTANCE_SENSOR / OPTICAL_FLOW, no baro
                  bits); gyro/accel/mag clear their bits of HIL_SENSOR.fields_updated (the message itself must
                  still go out: it is the lockstep's clock), see `SensorSample.missing`
    out_of_range  sonar: (max_range_m, invalid), i.e. current_distance = max + 1 cm and signal_quality 1, what
                  a sonar without an echo reports; flow: quality 0
    outlier       every axis replaced by value (a number, or a list per axis), or without a value by a uniform
                  random one in the sensor's range (OUTLIER_RANGE; sonar: [min_range_m, max_range_m], reported
                  valid: what the estimator's gate must catch)
    bias          value added to every axis (a number) or per axis (a list: 3 for gyro/accel/mag, 2 for flow);
                  baro in Pa, sonar in m. A gyro bias step is value rad/s on each axis from t_s on.
    nan           every axis NaN (HIL_SENSOR and OPTICAL_FLOW carry float32 NaN as is). DISTANCE_SENSOR's
                  distance is a uint16 in cm and cannot be NaN: the sonar sends UINT16_MAX (65535 cm, "unknown"
                  in the MAVLink spec, beyond max_distance, so the controller sees an invalid reading)
    absurd        every axis = value (default 1e6, in the sensor's units; the sonar's is clamped to 65535 cm)
    freeze        stuck at the last sample before the event (reported at the sensor's rate, unchanged)

The barometer's pressure altitude is recomputed from the faulted pressure, so both fields stay consistent.
Events on the same sensor apply in list order. Random outliers draw from the Generator handed in (from
SeedSequence(faults.seed) with its own spawn key: neither the world's sensor noise nor the HIL link faults'
streams move), and only when such an outlier is active: a flight without sensor faults is bit-for-bit the same,
and the simulator does not even build this object then.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from sitl.sensors import pressure_to_altitude_m

NAN = float("nan")
ABSURD = 1.0e6
SONAR_UNKNOWN_M = 655.35  # UINT16_MAX cm: DISTANCE_SENSOR's "unknown"
# fields_updated bits of HIL_SENSOR that a dropout clears (xacc..zacc, xgyro..zgyro, xmag..zmag)
MISSING_BITS = {"accel": 0b111, "gyro": 0b111 << 3, "mag": 0b111 << 6}
# uniform range of a random outlier, per axis (sonar: the sensor's own range; baro: as an altitude in m)
OUTLIER_RANGE = {"baro": (-20.0, 20.0), "gyro": (-5.0, 5.0), "accel": (-30.0, 30.0), "mag": (-1.0, 1.0),
                 "flow": (-3.0, 3.0)}
SEED_SPAWN_KEY = (0x5E50,)  # SeedSequence(faults.seed, spawn_key=this): a stream of its own


@dataclass(frozen=True)
class SensorFault:
    """One event of ``faults.sensors``, in control steps: active for k_start <= k < k_end."""

    k_start: int
    k_end: int
    sensor: str
    kind: str
    value: float | tuple[float, ...] | None

    @classmethod
    def from_dict(cls, d: dict[str, Any], dt_s: float) -> SensorFault:
        v = d.get("value")
        t0 = float(d["t_s"])
        t1 = t0 + float(d["duration_s"])
        return cls(int(math.ceil(t0 / dt_s - 1e-9)), int(math.ceil(t1 / dt_s - 1e-9)), str(d["sensor"]),
                   str(d["kind"]), tuple(float(x) for x in v) if isinstance(v, (list, tuple)) else
                   (None if v is None else float(v)))


class SensorFaults:
    """Applies the active events to a SensorSample (a NamedTuple of sitl.sim; returned changed with _replace)."""

    def __init__(self, events: list[SensorFault], rng: np.random.Generator, sonar_range_m: tuple[float, float],
                 ground_pressure_pa: float):
        self.events = sorted(events, key=lambda e: e.k_start)
        self.rng = rng
        self.sonar_range_m = sonar_range_m
        self.p0_pa = ground_pressure_pa
        self._k0 = min((e.k_start for e in events), default=0)
        self._k1 = max((e.k_end for e in events), default=0)
        self._freeze = any(e.kind == "freeze" for e in events)
        self._last: dict[str, Any] = {}  # last sample of each sensor, for freeze
        self.applied = {e: 0 for e in ("sonar", "baro", "gyro", "accel", "mag", "flow")}  # faulted samples

    @classmethod
    def from_config(cls, cfg: dict[str, Any]) -> SensorFaults | None:
        """None when there is no event (then the simulator skips this entirely)."""
        f = cfg.get("faults", {})
        evs = f.get("sensors") or []
        if not evs:
            return None
        dt = 1.0 / float(cfg["run"]["control_rate_hz"])
        rng = np.random.default_rng(np.random.SeedSequence(int(f.get("seed", 0)), spawn_key=SEED_SPAWN_KEY))
        s = cfg["sensors"]
        return cls([SensorFault.from_dict(e, dt) for e in evs], rng,
                   (float(s["sonar"]["min_range_m"]), float(s["sonar"]["max_range_m"])),
                   float(s["baro"]["ground_pressure_pa"]))

    # ---- per step --------------------------------------------------------------------------------------
    def apply(self, k: int, s):
        """The sample of step k with every active event applied."""
        if self._freeze:
            self._remember(k, s)
        if k < self._k0 or k >= self._k1:
            return s
        vals: dict[str, Any] = {"gyro": list(s.imu[3:]), "accel": list(s.imu[:3]), "mag": list(s.mag),
                "baro": None if s.baro is None else [s.baro[0]],
                "sonar": None if s.sonar is None else [s.sonar[0]],
                "flow": None if s.flow is None else [s.flow[0], s.flow[1]]}
        sonar_valid = s.sonar[1] if s.sonar is not None else False
        flow_q = s.flow[3] if s.flow is not None else 0
        missing = s.missing
        touched = False
        for e in self.events:
            if e.k_start > k:
                break
            if k >= e.k_end:
                continue
            name, kind = e.sensor, e.kind
            v = vals[name]
            if v is None:  # not sampled this step (or already dropped)
                continue
            touched = True
            self.applied[name] += 1
            if kind == "dropout":
                if name in MISSING_BITS:
                    missing |= MISSING_BITS[name]
                else:
                    vals[name] = None
            elif kind == "out_of_range":
                if name == "sonar":
                    v[0] = self.sonar_range_m[1]
                    sonar_valid = False
                else:
                    v[:] = [0.0, 0.0]
                    flow_q = 0
            elif kind == "outlier":
                self._outlier(name, v, e.value)
                if name == "sonar":
                    sonar_valid = True
            elif kind == "bias":
                b = e.value
                if isinstance(b, tuple):
                    for i in range(len(v)):
                        v[i] += b[i]
                else:
                    for i in range(len(v)):
                        v[i] += b
            elif kind == "nan":
                if name == "sonar":
                    v[0] = SONAR_UNKNOWN_M
                    sonar_valid = True
                else:
                    v[:] = [NAN] * len(v)
            elif kind == "absurd":
                a = ABSURD if e.value is None else e.value
                v[:] = list(a) if isinstance(a, tuple) else [a] * len(v)
                if name == "sonar":
                    sonar_valid = True
            elif kind == "freeze":
                last = self._last.get(name)
                if last is not None:
                    v[:] = last
                    if name == "sonar":
                        sonar_valid = self._last["sonar_valid"]
                    elif name == "flow":
                        flow_q = self._last["flow_q"]
        if not touched:
            return s
        g, a = vals["gyro"], vals["accel"]
        baro = s.baro
        if vals["baro"] is None:
            baro = None
        elif baro is not None:
            p = vals["baro"][0]
            alt = pressure_to_altitude_m(p, self.p0_pa) if math.isfinite(p) and p > 0.0 else NAN
            baro = (p, baro[1], alt)
        sonar = None if vals["sonar"] is None else (vals["sonar"][0], sonar_valid)
        flow = None if vals["flow"] is None else (vals["flow"][0], vals["flow"][1], s.flow[2], flow_q)
        return s._replace(imu=(a[0], a[1], a[2], g[0], g[1], g[2]), mag=tuple(vals["mag"]), baro=baro,
                          sonar=sonar, flow=flow, missing=missing)

    def _outlier(self, name: str, v: list[float], value) -> None:
        if value is not None:
            v[:] = list(value) if isinstance(value, tuple) else [value] * len(v)
            return
        u = self.rng.random(len(v)).tolist()
        if name == "sonar":
            lo, hi = self.sonar_range_m
            v[0] = lo + (hi - lo) * u[0]
        elif name == "baro":
            lo, hi = OUTLIER_RANGE["baro"]
            h = lo + (hi - lo) * u[0]
            v[0] = self.p0_pa * (1.0 - 2.25577e-5 * h) ** 5.25588
        else:
            lo, hi = OUTLIER_RANGE[name]
            v[:] = [lo + (hi - lo) * x for x in u]

    def _remember(self, k: int, s) -> None:
        """Keep each sensor's last sample for freeze (before this step's faults, so a freeze repeats the
        last sample the sensor took before it started)."""
        frozen = {e.sensor for e in self.events if e.kind == "freeze" and e.k_start <= k < e.k_end}
        last = self._last
        if "gyro" not in frozen:
            last["gyro"] = list(s.imu[3:])
        if "accel" not in frozen:
            last["accel"] = list(s.imu[:3])
        if "mag" not in frozen:
            last["mag"] = list(s.mag)
        if s.baro is not None and "baro" not in frozen:
            last["baro"] = [s.baro[0]]
        if s.sonar is not None and "sonar" not in frozen:
            last["sonar"] = [s.sonar[0]]
            last["sonar_valid"] = s.sonar[1]
        if s.flow is not None and "flow" not in frozen:
            last["flow"] = [s.flow[0], s.flow[1]]
            last["flow_q"] = s.flow[3]
