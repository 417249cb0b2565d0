"""`asmc-controller` / `python -m asmc_link.onboard.controller`: the onboard autopilot process.

One loop, driven by the simulator's sensor steps: HIL_SENSOR in -> Autopilot.tick -> HIL_ACTUATOR_CONTROLS
out -> onboard log row -> GCS link (telemetry by vehicle time, incoming commands). When no sensor step arrives
for a while the GCS link is still serviced, on the wall clock, so ground stations keep seeing the vehicle.
SIGTERM and SIGINT end the loop cleanly: the logs are closed and the sockets freed.

Each iteration (control law, answer, log row, GCS link) is timed (`TickStats`): the exit `stats` line carries
tick_mean_us, tick_p99_us, tick_max_us and tick_over (iterations longer than the control period), and
SYS_STATUS.load the longest iteration of the last second over the period.

A log that cannot be written (full disk, EIO, `--log /dev/full`) never stops the loop: the writer stops, counts
the rows it lost (stats `log_errors`, `log_rows_lost`) and the controller says it once by a STATUSTEXT warning
("Onboard log failed: ..."); the vehicle flies on. Telemetry that cannot be encoded is counted in the stats
line too (`encode_clamped`, `encode_dropped`: mavlink/streams.py).
"""

from __future__ import annotations

import argparse
import signal
import sys
import time

from asmc_link.common import config as cfgmod
from asmc_link.common.binlog import BinLogWriter
from asmc_link.common.cli import add_config_args, config_from_args
from asmc_link.common.mavio import mavlink
from asmc_link.onboard.autopilot import LOG_COLUMNS, Autopilot
from asmc_link.onboard.hil_link import HilLink
from asmc_link.onboard.mavlink import GcsLink

IDLE_POLL_S = 0.05
M_WARNING = mavlink.MAV_SEVERITY_WARNING


class TickStats:
    """Wall time of the control loop's iterations: mean, max, over-period count and a p99 from a histogram of
    10 us bins (cheap enough for every tick: a few additions)."""

    BIN_S = 10e-6
    BINS = 1000  # up to 10 ms; longer ones land in the last bin

    def __init__(self, period_s: float):
        self.period_s = period_s
        self.n = 0
        self.total_s = 0.0
        self.max_s = 0.0
        self.over = 0
        self.window_max_s = 0.0
        self.hist = [0] * self.BINS

    def add(self, dt: float) -> None:
        self.n += 1
        self.total_s += dt
        if dt > self.window_max_s:
            self.window_max_s = dt
            if dt > self.max_s:
                self.max_s = dt
        if dt > self.period_s:
            self.over += 1
        self.hist[min(self.BINS - 1, int(dt / self.BIN_S))] += 1

    def take_window_max(self) -> float:
        """The longest iteration since the last call (SYS_STATUS.load)."""
        m, self.window_max_s = self.window_max_s, 0.0
        return m

    def p99_s(self) -> float:
        want, acc = 0.99 * self.n, 0
        for i, c in enumerate(self.hist):
            acc += c
            if acc >= want:
                return (i + 1) * self.BIN_S
        return 0.0

    def as_dict(self) -> dict[str, float | int]:
        us = 1e6
        return {"tick_mean_us": round(self.total_s / self.n * us, 1) if self.n else 0.0,
                "tick_p99_us": round(self.p99_s() * us, 1), "tick_max_us": round(self.max_s * us, 1),
                "tick_over": self.over}


class _Stop(BaseException):
    """SIGINT/SIGTERM: raised from the signal handler wherever the loop is. A BaseException, like
    KeyboardInterrupt, so that no `except Exception` on the way (the datagram parser's guard against pymavlink
    raising on malformed input) can swallow it and leave the controller running."""


def _raise_stop(signum, frame):  # noqa: ARG001
    raise _Stop()


def run(cfg: dict, log_path: str | None) -> int:
    ports = cfgmod.instance_ports(cfg)
    run_cfg = cfg["run"]
    lockstep = run_cfg["mode"] == "lockstep"
    host = cfg["links"]["host"]
    ap = Autopilot(cfg)
    hil = HilLink(host, ports["hil_port"], ports["sysid"], lockstep,
                  spin_s=run_cfg["hil_spin_us"] * 1e-6 if lockstep else 0.0)
    hil.expect_step_us(int(round(1e6 / run_cfg["control_rate_hz"])))
    gcs = GcsLink(cfg, ap, hil)
    ticks = TickStats(1.0 / run_cfg["control_rate_hz"])
    gcs.tick_stats = ticks
    flush_rows = max(1, int(run_cfg["log_flush_ms"] / 1000.0 * run_cfg["control_rate_hz"]))
    log = BinLogWriter(log_path, LOG_COLUMNS, flush_rows, who="asmc-controller") if log_path else None
    log_reported = log is None
    if log is not None:  # SYS_STATUS: the LOGGING health bit and errors_count4 (mavlink/streams.py)
        gcs.streams.log_status = lambda: (not log.failed, log.errors)
    signal.signal(signal.SIGTERM, _raise_stop)
    signal.signal(signal.SIGINT, _raise_stop)
    print(f"asmc-controller: {ports['name']} sysid {ports['sysid']} HIL udp:{host}:{hil.port} "
          f"GCS udp:{host}:{ports['gcs_port']} API udp:{host}:{ports['api_port']}", file=sys.stderr, flush=True)
    receive, tick, answer, on_tick = hil.receive, ap.tick, hil.answer, gcs.on_tick
    write = log.write_row if log is not None else None
    clock, add_tick = time.perf_counter, ticks.add
    silent_since: float | None = None  # wall time since which no sensor step came (real time)
    speed = float(run_cfg["speed"])
    try:
        while True:
            step = receive(IDLE_POLL_S)
            if step is None:
                now = time.monotonic()
                if not lockstep:  # no HIL_SENSOR at all: the sensor-loss failsafe on the wall clock
                    if silent_since is None:
                        silent_since = now - IDLE_POLL_S  # receive waited that long for nothing
                    ap.sensors_silent(now - silent_since, speed)
                gcs.idle(now)
                continue
            silent_since = None
            t0 = clock()
            motors = tick(step)
            answer(step.time_usec, motors, ap.armed)
            if write is not None:
                write(ap.log_row())
                if not log_reported and log.error is not None:  # type: ignore[union-attr]
                    log_reported = True
                    gcs.statustext(f"Onboard log failed: {log.error.strerror or log.error}"[:100],  # type: ignore
                                   M_WARNING)
            on_tick(step)
            add_tick(clock() - t0)
    except _Stop:
        return 0
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        if log is not None:
            log.close()
        gcs.close()
        hil.close()
        gcs_counts = {"gcs_datagrams": gcs.rx.datagrams, "gcs_bad_frames": gcs.rx.bad_frames,
                      "gcs_foreign_frames": gcs.rx.foreign_frames, "gcs_poll_deferred": gcs.poll_deferred}
        if gcs.signing is not None:  # what MAVLink signing let in and kept out, by cause
            gcs_counts.update(gcs.signing.stats.as_dict("signing_"))
        counts = {**hil.stats.as_dict(), **hil.rx.as_dict(), **gcs_counts, **ticks.as_dict(),
                  **ap.estimator.counters, **ap.health.counts, "coasted_steps": ap.coasted_steps,
                  "encode_clamped": gcs.streams.encode_clamped, "encode_dropped": gcs.streams.encode_dropped,
                  **gcs.mission.counters(),  # mission uploads, refusals, timeouts (mavlink/mission.py)
                  **(log.as_dict() if log is not None else {})}
        print("stats " + " ".join(f"{k}={v}" for k, v in counts.items()), file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="asmc-controller", description=__doc__.splitlines()[0])
    add_config_args(ap)
    ap.add_argument("--log", help="write the onboard log (control rate) to this binary log")
    args = ap.parse_args(argv)
    cfg = config_from_args(args)
    try:
        return run(cfg, args.log)
    except cfgmod.ConfigError as e:  # a bad signing key, read when the GCS link starts
        cfgmod.config_error_exit(e)
        return 2


if __name__ == "__main__":
    sys.exit(main())
