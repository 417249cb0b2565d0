"""Sensor health: per sensor the vehicle time of its last usable sample, counts of usable and unusable samples,
and lost/back transitions. Pure (no I/O, no clock of its own): the autopilot feeds it once per tick what the
estimator made of that tick's samples and turns the transitions into events (STATUSTEXT, asmc/<v>/event).

A sample is usable when the estimator fused it or could have (IMU: gyro and accelerometer both finite and in
range; sonar and baro: inside the innovation gate; mag: finite with a plausible norm; flow: finite, quality
> 0). A sensor is *lost* once no usable sample came for `timeout_s` (controller.failsafe.sensor_timeout_s);
it is *back* at its next usable sample. Why time and not a count of bad samples: sensors run at different
rates, and a dropout sends nothing to count. The failsafe conditions the autopilot acts on are
`imu_lost` and `altitude_lost` (sonar AND baro both lost: nothing measures the altitude any more).

Transitions of a sensor that is not in the `report` mask of a tick are tracked silently (on the ground; the
sonar and the flow below their minimum range during take-off and landing), so they do not flood the ground
station with expected events.
"""

from __future__ import annotations

IMU, BARO, SONAR, MAG, FLOW = range(5)
NAMES = ("IMU", "Baro", "Sonar", "Mag", "Flow")
ALL = (1 << len(NAMES)) - 1
_EPS_S = 1e-9  # vehicle times are multiples of the control period: k * 0.005 s compared with 0.2 s


class SensorHealth:
    """Health of the five sensors; `update` once per control tick, with vehicle time."""

    __slots__ = ("timeout_s", "last_good_s", "good", "bad", "lost", "n_lost", "lost_count", "_next_s", "_out")

    def __init__(self, timeout_s: float = 0.2, t0_s: float = 0.0) -> None:
        self.timeout_s = float(timeout_s)
        self.good = [0] * len(NAMES)  # usable samples
        self.bad = [0] * len(NAMES)  # samples that came but were not usable
        self.lost_count = [0] * len(NAMES)  # lost transitions
        self.restart(t0_s)

    def restart(self, t_s: float) -> None:
        """Every sensor counts as good at t_s (arming): a loss is measured from here. Counts are kept."""
        self.last_good_s = [t_s] * len(NAMES)
        self.lost = [False] * len(NAMES)
        self.n_lost = 0  # how many are lost now (0: the autopilot's failsafe check is skipped)
        self._next_s = t_s + self.timeout_s - _EPS_S  # no sensor can be lost before this

    def update(self, t_s: float, imu: bool, baro: bool | None, sonar: bool | None, mag: bool | None,
               flow: bool | None, report: int = ALL) -> list[str] | None:
        """One tick. Each sensor: True (usable sample), False (a sample, not usable), None (no sample this
        tick). Returns the reported transitions ("Sonar lost", "Sonar back", ...) or None (the usual case).
        Cheap on purpose (it runs in every 5 ms tick): unrolled, and the timeouts are scanned only once the
        earliest possible deadline has passed."""
        self._out: list[str] | None = None
        lg, good, lost = self.last_good_s, self.good, self.lost
        if imu:
            lg[0] = t_s
            good[0] += 1
            if lost[0]:
                self._back(0, report)
        else:
            self.bad[0] += 1
        if baro is not None:
            if baro:
                lg[1] = t_s
                good[1] += 1
                if lost[1]:
                    self._back(1, report)
            else:
                self.bad[1] += 1
        if sonar is not None:
            if sonar:
                lg[2] = t_s
                good[2] += 1
                if lost[2]:
                    self._back(2, report)
            else:
                self.bad[2] += 1
        if mag is not None:
            if mag:
                lg[3] = t_s
                good[3] += 1
                if lost[3]:
                    self._back(3, report)
            else:
                self.bad[3] += 1
        if flow is not None:
            if flow:
                lg[4] = t_s
                good[4] += 1
                if lost[4]:
                    self._back(4, report)
            else:
                self.bad[4] += 1
        if t_s >= self._next_s:
            self._scan(t_s, report)
        return self._out

    def _back(self, i: int, report: int) -> None:
        self.lost[i] = False
        self.n_lost -= 1
        self._next_s = min(self._next_s, self.last_good_s[i] + self.timeout_s - _EPS_S)
        if report >> i & 1:
            self._event(f"{NAMES[i]} back")

    def _scan(self, t_s: float, report: int) -> None:
        limit = t_s - self.timeout_s + _EPS_S
        nxt = None
        lg, lost = self.last_good_s, self.lost
        for i in range(len(NAMES)):
            if lost[i]:
                continue
            if lg[i] <= limit:
                lost[i] = True
                self.n_lost += 1
                self.lost_count[i] += 1
                if report >> i & 1:
                    self._event(f"{NAMES[i]} lost")
            elif nxt is None or lg[i] < nxt:
                nxt = lg[i]
        self._next_s = (nxt + self.timeout_s - _EPS_S) if nxt is not None else float("inf")

    def _event(self, text: str) -> None:
        if self._out is None:
            self._out = []
        self._out.append(text)

    @property
    def imu_lost(self) -> bool:
        return self.lost[IMU]

    @property
    def altitude_lost(self) -> bool:
        """Neither the sonar nor the barometer gave a usable sample for timeout_s."""
        return self.lost[SONAR] and self.lost[BARO]

    def silent_s(self, i: int, t_s: float) -> float:
        """Vehicle time since sensor i's last usable sample."""
        return t_s - self.last_good_s[i]

    @property
    def counts(self) -> dict[str, int]:
        """health_<sensor>_good / _bad / _lost, for the controller's stats line."""
        out = {}
        for i, n in enumerate(NAMES):
            k = n.lower()
            out[f"health_{k}_good"] = self.good[i]
            out[f"health_{k}_bad"] = self.bad[i]
            out[f"health_{k}_lost"] = self.lost_count[i]
        return out
