"""The simulated world of one vehicle: plant, disturbances and sensors stepped at the control rate, spoken to
the controller over the HIL link. Ground truth goes to the simulator's own log at every step."""

from __future__ import annotations

import math
import sys
import time
from typing import NamedTuple

import numpy as np

from asmc_link.common import config as cfgmod
from asmc_link.common.binlog import BinLogWriter
from asmc_link.common.fastframe import layout, pack_message
from asmc_link.common.geometry import ned_to_geodetic
from asmc_link.common.mavio import mavlink as mavlink_consts
from asmc_link.common.protocol import BARO_BIT, MAG_BITS
from sitl import battery as batmod
from sitl import disturbances, mocap, sensor_faults, sensors
from sitl.clock import RealTimeClock
from sitl.faults import hil_faults_from_config
from sitl.link import SimLink
from sitl.plant import AeroParams, Plant

ACC_GYRO_BITS = 0b111111
BARO_FIELDS = BARO_BIT | (1 << 11) | (1 << 12)  # abs pressure, pressure altitude, temperature
HIL_SENSOR = layout("HIL_SENSOR")  # every step: packed lean (common/fastframe.py), byte for byte pymavlink's frame

TRUTH_COLUMNS = [
    "t_s", "x_m", "y_m", "z_ned_m", "vx_m_s", "vy_m_s", "vz_ned_m_s", "qw", "qx", "qy", "qz",
    "p_rad_s", "q_rad_s", "r_rad_s", "w1_rad_s", "w2_rad_s", "w3_rad_s", "w4_rad_s",
    "w1_cmd", "w2_cmd", "w3_cmd", "w4_cmd", "on_ground", "f_dist_z_ned_n", "tq_dist_x_n_m", "tq_dist_y_n_m",
    "tq_dist_z_n_m",
]


def _every(rate_hz: float, sensor_hz: float, key: str) -> int:
    """Control steps per sample of a sensor whose rate must divide the control rate."""
    r = rate_hz / float(sensor_hz)
    n = int(round(r))
    if n < 1 or abs(r - n) > 1e-9 * r:
        raise ValueError(f"{key} = {sensor_hz!r} must divide run.control_rate_hz = {rate_hz!r}")
    return n


class SensorSample(NamedTuple):
    time_usec: int
    imu: tuple  # ax, ay, az (m/s^2), gx, gy, gz (rad/s), FRD
    mag: tuple  # gauss, FRD
    baro: tuple | None  # pressure_pa, temperature_c, pressure_alt_m (when sampled this step)
    sonar: tuple | None  # distance_m, valid (when sampled this step)
    truth_due: bool  # HIL_STATE_QUATERNION goes out this step
    flow: tuple | None = None  # vx_body_m_s, vy_body_m_s, ground_distance_m, quality (when sampled this step)
    missing: int = 0  # HIL_SENSOR fields_updated bits NOT set this step (a sensor fault's IMU / mag dropout)
    battery: tuple | None = None  # voltage_v, current_a as the battery sensor reads them (when sampled this step)


class Simulator:
    """Everything of the world that is not I/O: one `step(w_cmd)` per control period."""

    def __init__(self, cfg: dict):
        run = cfg["run"]
        self.cfg = cfg
        self.params = cfgmod.plant_params(cfg)
        self.rate_hz = float(run["control_rate_hz"])
        home = cfg["links"]["home"]  # the same origin the controller reports (GLOBAL_POSITION_INT, HOME_POSITION)
        self.home = (float(home["latitude_deg"]), float(home["longitude_deg"]), float(home["altitude_amsl_m"]))
        self.dt_s = 1.0 / self.rate_hz
        self.step_us = int(round(1e6 / self.rate_hz))
        # navigation (issue #10): free-flight aerodynamics, wind and motion capture, all off by default (then
        # the plant is the original model and no random stream changes). Their seeds: children 5 and 6 of
        # run.seed's SeedSequence (the sensors below use children 0..4).
        aero = AeroParams.from_dict(cfg.get("aero"))
        wind_cfg = disturbances.WindConfig.from_dict(cfg["disturbance"].get("wind"))
        mocap_cfg = mocap.MocapConfig.from_dict(cfg["sensors"].get("mocap"))
        nav_seeds = np.random.SeedSequence(int(run["seed"])).spawn(7)[5:]
        self.wind = (disturbances.Wind(wind_cfg, np.random.default_rng(nav_seeds[0]), self.dt_s)
                     if wind_cfg.enabled else None)
        self.mocap = (mocap.Mocap(mocap_cfg, np.random.default_rng(nav_seeds[1]), self.rate_hz)
                      if mocap_cfg.enabled else None)
        self.mocap_sample: mocap.MocapSample | None = None  # delivered at the current step (sample())
        self.last_mocap: mocap.MocapSample | None = None  # the newest delivered
        self.plant = Plant(self.params, self.dt_s, int(run["physics_rate_multiple"]),
                           aero=aero if (not aero.is_zero or self.wind is not None) else None,
                           rig=cfg["vehicle"].get("rig", "free"))
        init = cfg["scenario"]["initial"]
        self.plant.reset(altitude_m=init["altitude_m"], roll_rad=init["roll_rad"],
                         pitch_rad=init["pitch_rad"], yaw_rad=init["yaw_rad"])
        # the 5th child (flow) leaves the first four, and so the other sensors' sequences, as they were
        seeds = np.random.SeedSequence(int(run["seed"])).spawn(5)
        s = cfg["sensors"]
        self.imu = sensors.Imu(sensors.ImuConfig.from_dict(s["imu"]), np.random.default_rng(seeds[0]), self.rate_hz)
        self.mag = sensors.Mag(sensors.MagConfig.from_dict(s["mag"]), np.random.default_rng(seeds[1]))
        self.sonar = sensors.Sonar(sensors.SonarConfig.from_dict(s["sonar"]), np.random.default_rng(seeds[2]))
        self.baro = sensors.Baro(sensors.BaroConfig.from_dict(s["baro"]), np.random.default_rng(seeds[3]))
        self.flow = sensors.Flow(sensors.FlowConfig.from_dict(s["flow"]), np.random.default_rng(seeds[4]))
        self.sonar_every = int(round(self.rate_hz / s["sonar"]["rate_hz"]))
        self.baro_every = int(round(self.rate_hz / s["baro"]["rate_hz"]))
        self.flow_every = _every(self.rate_hz, s["flow"]["rate_hz"], "sensors.flow.rate_hz")
        self.truth_every = int(round(self.rate_hz / run["truth_rate_hz"]))
        self.sonar_min_cm = int(round(s["sonar"]["min_range_m"] * 100))
        self.sonar_max_cm = int(round(s["sonar"]["max_range_m"] * 100))
        self.disturbance = disturbances.Disturbance(
            disturbances.DisturbanceConfig.from_dict(cfg["disturbance"]), self.params)
        self.w_max = self.params.w_max_rad_s
        self.k = 0
        self.last_dist = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        self.bad_commands = 0  # actuator commands that were NaN or outside [0, 1]
        self.sensor_faults = sensor_faults.SensorFaults.from_config(cfg)  # None without faults.sensors events
        # battery (sitl/battery.py): the cell's state is stepped with the motors; its sensor (voltage, current)
        # goes out as BATTERY_STATUS at battery.rate_hz. Seed: child 7 of run.seed's SeedSequence (the noise
        # only; the others are untouched). The motors feel it only with battery.limit_motors (off by default).
        self.battery_cfg = batmod.BatteryConfig.from_dict(cfg.get("battery"))
        self.battery = batmod.initial_state(self.battery_cfg)
        self.battery_every = (_every(self.rate_hz, self.battery_cfg.rate_hz, "battery.rate_hz")
                              if self.battery_cfg.enabled else 0)
        self._battery_rng = (np.random.default_rng(np.random.SeedSequence(int(run["seed"])).spawn(8)[7])
                             if self.battery_cfg.enabled else None)

    @property
    def t_s(self) -> float:
        return self.k * self.dt_s

    def sample(self) -> SensorSample:
        """Sensors of the current step (they see the state before this step's integration)."""
        k, plant = self.k, self.plant
        sonar = self.sonar.sample(plant) if k % self.sonar_every == 0 else None
        baro = self.baro.sample(plant) if k % self.baro_every == 0 else None
        imu = self.imu.sample(plant)
        flow = self.flow.sample(plant) if k % self.flow_every == 0 else None
        if self.mocap is not None:  # sent in this step's datagram (encode) and kept for the caller
            self.mocap_sample = m = self.mocap.sample(plant.state, k * self.dt_s)
            if m is not None:
                self.last_mocap = m
        bat = None
        if self.battery_every and k % self.battery_every == 0:
            bat = self.battery_sample()
        s = SensorSample(k * self.step_us, imu, self.mag.sample(plant), baro, sonar, k % self.truth_every == 0,
                         flow, battery=bat)
        return s if self.sensor_faults is None else self.sensor_faults.apply(k, s)

    def battery_sample(self) -> tuple[float, float]:
        """(voltage_v, current_a) the battery sensor reads now: the cell's terminal voltage and current, noisy."""
        c, b, rng = self.battery_cfg, self.battery, self._battery_rng
        assert rng is not None
        nv, ni = rng.standard_normal(2)
        return max(0.0, b.voltage_v + c.voltage_noise_v * nv), max(0.0, b.current_a + c.current_noise_a * ni)

    def encode(self, mav, s: SensorSample) -> bytes:
        """One HIL datagram: DISTANCE_SENSOR, HIL_STATE_QUATERNION, OPTICAL_FLOW and ATT_POS_MOCAP (a motion-capture
        sample delivered at this step, stamped with its capture time) and BATTERY_STATUS (the sensor's voltage and
        current only: what is left is the controller's estimate) when due, then HIL_SENSOR."""
        t_us = s.time_usec
        out = []
        m = self.mocap_sample
        if m is not None and self.mocap is not None:
            x, y, z = m.position_ned_m
            out.append(pack_message(mav, mav.att_pos_mocap_encode(int(round(m.t_capture_s * 1e6)), list(m.q), x, y, z)))
        if s.sonar is not None:
            d, valid = s.sonar
            cm = min(65535, max(0, int(round(d * 100.0)))) if valid else self.sonar_max_cm + 1
            out.append(pack_message(mav, mav.distance_sensor_encode(
                t_us // 1000, self.sonar_min_cm, self.sonar_max_cm, cm,
                mavlink_consts.MAV_DISTANCE_SENSOR_ULTRASOUND, 0, mavlink_consts.MAV_SENSOR_ROTATION_PITCH_270,
                255, 0.0, 0.0, [0.0, 0.0, 0.0, 0.0], 0 if valid else 1)))
        if s.truth_due:
            out.append(self._truth_msg(mav, t_us))
        if s.flow is not None:
            vx, vy, dist, quality = s.flow  # flow_comp_m_x/y (m/s); the raw pixel flow is not simulated
            out.append(pack_message(mav, mav.optical_flow_encode(t_us, 0, 0, 0, vx, vy, quality, dist)))
        if s.battery is not None:
            out.append(self._battery_msg(mav, s.battery))
        ax, ay, az, gx, gy, gz = s.imu
        mx, my, mz = s.mag
        fields = (ACC_GYRO_BITS | MAG_BITS) & ~s.missing
        p_hpa = alt = temp = 0.0
        if s.baro is not None:
            p_pa, temp, alt = s.baro
            p_hpa = p_pa * 0.01
            fields |= BARO_FIELDS
        out.append(HIL_SENSOR.pack(mav, t_us, ax, ay, az, gx, gy, gz, mx, my, mz, p_hpa, 0.0, alt, temp, fields, 0))
        return b"".join(out)

    def _battery_msg(self, mav, sample: tuple[float, float]) -> bytes:
        """BATTERY_STATUS of the 1S cell: cell 1's voltage (mV; the other cells UINT16_MAX: absent), the current
        (cA); consumed, energy, remaining and time remaining unknown (-1, 0): the controller estimates them."""
        v, i = sample
        cells = [min(65534, int(round(v * 1000.0)))] + [65535] * 9
        return pack_message(mav, mav.battery_status_encode(
            0, mavlink_consts.MAV_BATTERY_FUNCTION_ALL, mavlink_consts.MAV_BATTERY_TYPE_LIPO, 32767, cells,
            min(32767, int(round(i * 100.0))), -1, -1, -1, 0, mavlink_consts.MAV_BATTERY_CHARGE_STATE_UNDEFINED))

    def _truth_msg(self, mav, t_us: int) -> bytes:
        st = self.plant.state
        lat0, lon0, alt0 = self.home
        lat, lon = ned_to_geodetic(st[0], st[1], lat0, lon0)
        fx, fy, fz = self.plant.specific_force_body()

        def i16(v: float) -> int:
            return max(-32768, min(32767, int(round(v))))

        return pack_message(mav, mav.hil_state_quaternion_encode(
            t_us, [st[6], st[7], st[8], st[9]], st[10], st[11], st[12],
            int(lat * 1e7), int(lon * 1e7), int(round((alt0 - st[2]) * 1000)),
            i16(st[3] * 100), i16(st[4] * 100), i16(st[5] * 100), 0, 0,
            i16(fx / 9.80665 * 1000), i16(fy / 9.80665 * 1000), i16(fz / 9.80665 * 1000)))

    def step(self, controls: tuple[float, float, float, float], armed: bool) -> tuple:
        """Integrate one control period with motor commands controls * w_max (0 when disarmed)."""
        w_max = self.w_max
        if armed:
            c0, c1, c2, c3 = controls
            if not (0.0 <= c0 <= 1.0 and 0.0 <= c1 <= 1.0 and 0.0 <= c2 <= 1.0 and 0.0 <= c3 <= 1.0):
                self.bad_commands += 1  # NaN or outside [0, 1]: clip; NaN stops that motor
                c0, c1, c2, c3 = (min(1.0, max(0.0, c)) if c == c else 0.0 for c in controls)
            w_cmd = (c0 * w_max, c1 * w_max, c2 * w_max, c3 * w_max)
        else:
            w_cmd = (0.0, 0.0, 0.0, 0.0)
        force, torque = self.disturbance.at(self.k * self.dt_s, self.plant)
        w_run = w_cmd
        bc = self.battery_cfg
        if bc.enabled and bc.limit_motors:  # a sagging cell caps the rotors' speed (sitl/battery.py)
            top = w_max * batmod.motor_scale(bc, self.battery)
            w_run = tuple(min(w, top) for w in w_cmd)  # type: ignore[assignment]
        if self.wind is None:
            self.plant.step(w_run, force, torque)
        else:
            self.plant.step(w_run, force, torque, self.wind.step())
        if bc.enabled:
            self.battery = batmod.step(bc, self.battery,
                                       batmod.rotor_power_w(self.params.kd_n_m_s2, self.plant.state[13:17]), self.dt_s)
        self.k += 1
        self.last_dist = (force, torque)
        return w_cmd

    def truth_row(self, w_cmd) -> list[float]:
        force, torque = self.last_dist
        return [self.t_s, *self.plant.state, *w_cmd, 1.0 if self.plant.on_ground else 0.0, force[2], *torque]


def run(cfg: dict, log_path: str | None, progress: bool, duration_s: float | None = None,
        publish_truth: bool = False) -> int:
    """The simulator process: returns an exit status."""
    run_cfg = cfg["run"]
    sim = Simulator(cfg)
    ports = cfgmod.instance_ports(cfg)
    lockstep = run_cfg["mode"] == "lockstep"
    link = SimLink((cfg["links"]["host"], ports["hil_port"]), ports["sysid"], sim.step_us,
                   run_cfg["hil_timeout_ms"] / 1000.0,
                   spin_s=run_cfg["hil_spin_us"] * 1e-6 if lockstep else 0.0,
                   faults=hil_faults_from_config(cfg),
                   budget_s=None if lockstep else sim.dt_s / float(run_cfg["speed"]))  # one control period
    # real-time actuator-loss failsafe: steps without a fresh HIL_ACTUATOR_CONTROLS before the motors stop
    # (lockstep waits for the answers instead, so simulated time cannot run on without them)
    loss_steps = max(1, int(round(float(run_cfg["actuator_timeout_s"]) * sim.rate_hz)))
    last_answer_k = -1  # the step of the last fresh answer (-1: none yet; until then the motors are off)
    motors_stopped = False
    actuator_stops = actuator_stopped_steps = 0
    delay = int(run_cfg["actuator_delay_steps"])
    if duration_s is None:
        duration_s = run_cfg["duration_s"] or cfg["scenario"]["duration_s"]
    n_steps = int(round(duration_s * sim.rate_hz)) if math.isfinite(duration_s) else -1
    flush_rows = max(1, int(run_cfg["log_flush_ms"] / 1000.0 * sim.rate_hz))
    log = BinLogWriter(log_path, TRUTH_COLUMNS, flush_rows) if log_path else None
    if log is not None:
        log.write_row(sim.truth_row((0.0, 0.0, 0.0, 0.0)))  # the state the first sensor step sees
    progress_every = int(sim.rate_hz)
    truth_pub = None
    if publish_truth:
        from sitl.truth import TruthPublisher

        truth_pub = TruthPublisher(cfg["zenoh"], ports["name"])
    clock = None if lockstep else RealTimeClock(sim.dt_s, float(run_cfg["speed"]))  # after any slow start-up
    wall0 = time.perf_counter()
    mav = link.mav
    try:
        k = 0
        while n_steps < 0 or k < n_steps:
            if clock is not None:
                if link.faulty:
                    link.send_due_until(clock.t0 + k * clock.period_s)
                clock.wait_for(k)
            link.send_step(k, sim.encode(mav, sim.sample()))
            j = k - delay
            if j < 0:
                controls, armed = (0.0, 0.0, 0.0, 0.0), False
            elif lockstep:
                controls = link.wait_answer(j)
                armed = link.armed
            else:
                answers = link.stats.answers
                controls = link.poll(j)
                armed = link.armed
                if link.stats.answers != answers:
                    last_answer_k = k
                    if motors_stopped:
                        motors_stopped = False
                        print(f"actuator loss: answers back at t={sim.t_s:.3f}", file=sys.stderr, flush=True)
                elif last_answer_k >= 0 and k - last_answer_k >= loss_steps:
                    controls = (0.0, 0.0, 0.0, 0.0)  # the motor lag spins them down
                    actuator_stopped_steps += 1
                    if not motors_stopped:
                        motors_stopped = True
                        actuator_stops += 1
                        print(f"actuator loss: motors stopped at t={sim.t_s:.3f} (no HIL_ACTUATOR_CONTROLS "
                              f"since t={last_answer_k * sim.dt_s:.3f})", file=sys.stderr, flush=True)
            if truth_pub is not None and k % sim.truth_every == 0:
                truth_pub.publish(k * sim.step_us, sim.plant.state, sim.plant.on_ground,
                                  {"steps": k, "missed": link.stats.missed,
                                   "late_steps": clock.late_steps if clock is not None else 0})
            w_cmd = sim.step(controls, armed)
            if log is not None:
                log.write_row(sim.truth_row(w_cmd))
            k += 1
            if progress and k % progress_every == 0:
                print(f"progress {sim.t_s:.3f}", flush=True)
        if lockstep and delay and k > 0:
            # the answer to the last step is not integrated, but waiting for it (resending if it was lost)
            # makes sure the controller ran every step: its log ends where the truth log does, faults or not
            link.wait_answer(k - 1)
        return 0
    except KeyboardInterrupt:
        return 130
    finally:
        if log is not None:
            log.close()
        if truth_pub is not None:
            truth_pub.close()
        wall = time.perf_counter() - wall0
        stats = {"sim_time_s": sim.t_s, "wall_s": wall, **link.stats.as_dict(), **link.rx.as_dict(),
                 "bad_commands": sim.bad_commands, **link.fault_stats()}
        if not lockstep:
            stats["actuator_stops"] = actuator_stops
            stats["actuator_stopped_steps"] = actuator_stopped_steps
        if clock is not None:
            stats["late_steps"] = clock.late_steps
        print("stats " + " ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}"
                                  for k, v in stats.items()), file=sys.stderr, flush=True)
        link.close()
