"""The one rule table of the configuration's values: what the loader, the parameter protocol and the bridge check.

Each ``Rule`` names a dotted key (``*`` matches one level, or the rest of one level after a prefix such as
``u_max_*``), its kind (number, integer, choice, text, flag), its bounds (inclusive unless ``*_open``), its units,
a one-line description, and the REASON for the range (a physical limit, a stability bound, the paper's condition).
A key's rule is the FIRST rule that matches it: specific keys come before the patterns that also cover them.

Two renderings of a failed check, from the same rule:

- the loader's: ``expected a number in (0.5, 200] 1/s (eq. 17 needs alpha > 1/2; ...)`` (``expectation``);
- the parameter protocol's: ``must be in (0.5, 200] 1/s, got 1e+09 (eq. 17 ...)`` (``param_reason``; NaN and
  inf: ``must be a finite number in ...``).

Cross-key conditions (a ceiling above its floor, a rate that divides the control rate) are a rule's ``check``,
evaluated on a ``Ctx``: the configuration as a nested mapping (the loader's dict, or the live parameters in the
same shape) and the key's path. Units may hold ``{pos}``, ``{rate}``, ``{acc}``: m, m/s, m/s^2 on channel z,
rad, rad/s, rad/s^2 on the attitude channels.

Stability bounds assume the default 200 Hz control rate (dt = 5 ms) and the paper's / the Mambo's airframe:
m = 0.063 kg, u_max_z = 1.2 N (weight 0.618 N: 9 m/s^2 of climb authority), motor lag 15 ms (67 1/s).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

__all__ = [
    "Ctx", "Rule", "RULES", "rule_for", "expectation", "param_reason", "bounds_text", "units_of", "violation",
    "CONTROLLER_TYPES", "BUILTIN_CONTROLLERS", "FAILSAFE_ACTIONS", "SENSOR_FAILSAFE_ACTIONS", "BATTERY_ACTIONS",
]

# The controller types: the single list of names. config.register_controller_type and
# onboard.control.factory.register extend it; the factory checks at import that it has a builder for each.
BUILTIN_CONTROLLERS = ("asmc", "smc", "pid", "fts")
CONTROLLER_TYPES: set[str] = set(BUILTIN_CONTROLLERS)
FAILSAFE_ACTIONS = ("none", "land")  # FS_GCS_ACTION, FS_FENCE_ACTION value = index
# COM_LOW_BAT_ACT value = index, PX4's numbering (0 warning, 1 return, 2 land); rtl: home, or land without mocap
BATTERY_ACTIONS = ("warn", "rtl", "land")
SENSOR_FAILSAFE_ACTIONS = ("land", "cut")  # FS_SNS_ACTION value = index

_MISSING = object()


@dataclass(frozen=True)
class Ctx:
    """Where a value sits: the whole configuration (nested mappings) and the value's key path."""

    cfg: Mapping[str, Any]
    path: tuple[str, ...]

    def sib(self, key: str) -> Any:
        """The sibling ``key`` of the checked value (same mapping)."""
        node: Any = self.cfg
        for k in self.path[:-1]:
            node = node[k]
        return node[key]

    def get(self, dotted: str, default: Any = _MISSING) -> Any:
        """The value at a dotted key path; ``default`` (if given) when the path is absent."""
        node: Any = self.cfg
        for k in dotted.split("."):
            if not isinstance(node, Mapping) or k not in node:
                if default is _MISSING:
                    raise KeyError(dotted)
                return default
            node = node[k]
        return node


Check = Callable[[Any, Ctx], bool]
Text = str | Callable[[Ctx], str]


@dataclass(frozen=True)
class Rule:
    """One key's type, bounds, units, meaning and the reason for its range."""

    key: str
    kind: str  # number | integer | choice | text | flag
    reason: str
    description: str = ""
    units: str = ""
    min: float | None = None
    max: float | None = None
    min_open: bool = False
    max_open: bool = False
    choices: tuple[Any, ...] = ()
    check: Check | None = None  # an extra (often cross-key) condition
    expect: Text = ""  # what the check wants ("expected ..."); default: the bounds' text

    def __post_init__(self) -> None:
        if self.kind not in ("number", "integer", "choice", "text", "flag"):
            raise ValueError(f"rule {self.key}: unknown kind {self.kind!r}")


def _g(x: float) -> str:
    return f"{x:g}"


def bounds_text(rule: Rule) -> str:
    """``in (0.5, 200]``, ``> 0``, ``>= 0`` or ``""``."""
    lo, hi = rule.min, rule.max
    if lo is not None and hi is not None:
        return f"in {'(' if rule.min_open else '['}{_g(lo)}, {_g(hi)}{')' if rule.max_open else ']'}"
    if lo is not None:
        return f"{'>' if rule.min_open else '>='} {_g(lo)}"
    if hi is not None:
        return f"{'<' if rule.max_open else '<='} {_g(hi)}"
    return ""


def units_of(rule: Rule, path: tuple[str, ...] | str = ()) -> str:
    """The rule's units for this key (``{rate}`` etc. resolved by the channel named in the path)."""
    if "{" not in rule.units:
        return rule.units
    parts = path.split(".") if isinstance(path, str) else path
    z = "z" in parts
    return rule.units.format(pos="m" if z else "rad", rate="m/s" if z else "rad/s", acc="m/s^2" if z else "rad/s^2")


def in_bounds(rule: Rule, v: Any) -> bool:
    """v within [min, max] (open ends exclusive); NaN never is."""
    if rule.kind in ("number", "integer"):
        if rule.min is not None and not (v > rule.min if rule.min_open else v >= rule.min):
            return False
        if rule.max is not None and not (v < rule.max if rule.max_open else v <= rule.max):
            return False
        if isinstance(v, float) and math.isnan(v):
            return False
    if rule.kind == "choice" and rule.choices and v not in rule.choices:
        return False
    return True


def violation(rule: Rule, v: Any, ctx: Ctx) -> str | None:
    """None if v passes the rule, else what was expected (``expected ...``, without the reason)."""
    if not in_bounds(rule, v):
        return _wanted(rule, ctx, bounds=True)
    if rule.check is not None and not rule.check(v, ctx):
        return _wanted(rule, ctx, bounds=False)
    return None


def _wanted(rule: Rule, ctx: Ctx, bounds: bool) -> str:
    # a bounds failure of a rule with a cross-key check is told by the bounds; everything else by `expect`
    if rule.expect and not (bounds and rule.check is not None):
        return rule.expect(ctx) if callable(rule.expect) else rule.expect
    if rule.kind == "choice":
        return f"expected one of {', '.join(str(c) for c in rule.choices)}"
    noun = "an integer" if rule.kind == "integer" else "a number"
    units = units_of(rule, ctx.path)
    return f"expected {noun} {bounds_text(rule)}" + (f" {units}" if units else "")


def expectation(rule: Rule, v: Any, ctx: Ctx) -> str | None:
    """The loader's text: ``expected ... (reason)`` (the reason for numbers, when not already said), or None."""
    w = violation(rule, v, ctx)
    if w is None:
        return None
    if rule.kind in ("number", "integer") and rule.reason not in w:
        return f"{w} ({rule.reason})"
    return w


def param_reason(rule: Rule, v: float, ctx: Ctx) -> str | None:
    """The parameter protocol's text: ``must be in (0, 50] 1/s, got 1e+09 (reason)``, or None when v passes."""
    w = violation(rule, v, ctx)
    if w is None:
        return None
    w = re.sub(r"^expected (a number |an integer )?", "must be " if math.isfinite(v) else "must be a finite number ", w)
    return f"{w}, got {_g(v)} ({rule.reason})"


# ---------------------------------------------------------------------------------------------------------------
# Cross-key checks


def _divides(rate: float, control: float) -> bool:
    if rate <= 0 or control <= 0:
        return False
    r = control / rate
    return round(r) >= 1 and abs(r - round(r)) <= 1e-9 * r


def _rate(key: str, what: str) -> Rule:
    return Rule(key, "number", "an integer number of control steps per sample", what, "Hz",
                check=lambda v, c: _divides(v, c.get("run.control_rate_hz")),
                expect=lambda c: f"expected a rate > 0 that divides run.control_rate_hz = "
                                 f"{c.get('run.control_rate_hz')!r} (an integer number of control steps per sample)")


def _above(sib: str) -> tuple[Check, Callable[[Ctx], str]]:
    return (lambda v, c: v > c.sib(sib)), (lambda c: f"expected a number > {sib} = {c.sib(sib)!r}")


def _port_ok(v: Any, c: Ctx, add_instance: bool) -> bool:
    top = v + (c.get("links.instance") if add_instance else 0)
    return 1 <= v <= 65535 and top <= 65535


def _name(rx: str) -> Check:
    return lambda v, c: bool(re.fullmatch(rx, v))


_W_ABOVE = _above("w_min_rad_s")
_SONAR_ABOVE = _above("min_range_m")
_FLOW_ABOVE = _above("min_altitude_m")
_ALT_ABOVE = (lambda v, c: v > c.sib("min_altitude_m"),
              "expected a number > controller.limits.min_altitude_m")
_PI0 = ((lambda v, c: v >= c.sib("pi_min")), (lambda c: f"expected a number >= pi_min = {c.sib('pi_min')!r}"))
_PROB = "a probability"
_SD = "a standard deviation or noise density"
_POS_ONLY = "the model divides by it"
_FTS = "controller.fts.channels.*."
_PID = "controller.pid.channels.*."
_ASMC = "controller.asmc.channels.*."
_LIM = "controller.limits."
_FS = "controller.failsafe."
_BAT = "controller.battery."
_CELL = "battery."
_TILT = "expected an angle in (-pi/2, pi/2)"
_PORT_I = "expected a port 1..65535 (links.instance added)"
_AUTH = "z: (u_max_z - m g) / m = 9 m/s^2; phi, theta 2.6 rad/s^2; psi 0.15 rad/s^2"

# ---- ASMC gains' lower bounds (issue 13) ---------------------------------------------------------------------
# Measured with bench/gain_floors.py: the takeoff the parameter test flies (hover-short, arm, MAV_CMD_NAV_TAKEOFF to
# 0.5 m, ground truth within 5 cm in 8 s, within 8 cm at the end, tilt < 0.2 rad), in process, seeds 1 and 2.
# One gain alone flies down to 1e-6 of its default (all but z's beta: 0.48 flies, 0.15 settles at 0.39 m), but
# every ASMC gain at 1e-30 at once stays on the ground, every gain at 3 % of its default at once climbs in 7 s, at
# 1 % it settles at 0.32 m. So the floors are chosen together, at the tuner's search box floors
# (gcs/campaign/tune.py SPACES), and `bench/gain_floors.py --corner` flies every gain at its floor at once: the
# takeoff reaches 0.5 m +- 5 cm (seeds 1, 2: 0.47 m at the end, reached in 2.4 s before the z pair below).
# Channel tags: z, phi and theta (tied, as the tuning ties them), psi.
_MEASURED = "bench/gain_floors.py --corner: every ASMC gain at its floor at once still takes off to 0.5 m"
_ASMC_FLOORS: dict[str, dict[str, float]] = {
    "z": dict(lam=0.5, beta=6.0, pi0=0.1),
    "phi": dict(lam=0.3, beta=1.0, pi0=0.1),
    "theta": dict(lam=0.3, beta=1.0, pi0=0.1),
    "psi": dict(lam=0.1, beta=0.3, pi0=0.02),
}
_Z_ALPHA_MIN = 6.0  # with beta_z >= 6: alpha beta >= 36 (below)
_KAPPA_MIN = 0.03
_PI_MIN_MIN = 0.001
_BL_MIN = 0.01


def _asmc_gain_rules() -> Iterator[Rule]:
    """The ASMC's gain rules per channel: the paper's conditions and the stability bounds above, the measured
    floors below (_ASMC_FLOORS)."""
    for ch, f in _ASMC_FLOORS.items():
        k = f"controller.asmc.channels.{ch}."
        if ch == "z":
            yield Rule(k + "alpha", "number",
                       "eq. 17 needs alpha > 1/2; on z the tanh saturation leaves Delta u != 0 at hover and delta1 "
                       "settles at -b Delta u / (alpha beta) (b Delta u = 1.0 m/s^2 at hover, measured): alpha, beta "
                       ">= 6 keep that altitude offset under 3 cm (alpha beta = 9: 11 cm, 30: 3.4 cm, measured); "
                       "above 1/dt = 200 1/s the Euler step of eq. 18 overshoots", "auxiliary system pole, eq. (18)",
                       "1/s", _Z_ALPHA_MIN, 200.0)
        else:
            yield Rule(k + "alpha", "number",
                       "eq. 17 needs alpha > 1/2; above 1/dt = 200 1/s the Euler step of eq. 18 overshoots",
                       "auxiliary system pole, eq. (18)", "1/s", 0.5, 200.0, True)
        why_beta = ("eq. 17 needs beta > 0; z: alpha beta >= 36 bounds delta1's hover offset (see alpha)" if ch == "z"
                    else f"eq. 17 needs beta > 0; {_MEASURED}")
        yield Rule(k + "beta", "number", f"{why_beta}; above 1/dt = 200 1/s the Euler step of eq. 19 overshoots",
                   "auxiliary system pole, eq. (19)", "1/s", f["beta"], 200.0)
        yield Rule(k + "pi_bar", "number",
                   "eq. 34 needs pi_bar > 0; near 0 Pi stays at pi0, a fixed gain (the compare's fixed-gain "
                   "ablation), which the floors of pi0 make flyable (--corner: with every other gain at its floor "
                   "and pi_bar 1e-30 the takeoff is within 5 cm after 6.2 s); at 1000 a unit |s| adds 5 units of Pi "
                   "per 5 ms tick, already a channel's full authority",
                   "adaptation rate of Pi, eq. (34)", "1/s^2", 0.0, 1000.0, True)
        yield Rule(k + "kappa", "number",
                   f"eq. 33 needs kappa > 0: Pi settles near |s| / kappa, and below 0.03 s (6 control periods) it "
                   f"follows the noise of s ({_MEASURED}); above 10 s it is pinned at pi_min",
                   "adaptation threshold, eq. (33)", "s", _KAPPA_MIN, 10.0)
        yield Rule(k + "pi_min", "number",
                   f"eq. 34 needs a small pi_min > 0, the floor Pi restarts from ({_MEASURED}); above 1 it exceeds "
                   "the yaw authority (0.15 rad/s^2) 7x and the channel stays saturated",
                   "floor of the adaptive gain Pi, eq. (34)", "{acc}", _PI_MIN_MIN, 1.0)
        yield Rule(k + "pi0", "number",
                   f"Pi(0) > 0 and >= pi_min (eq. 34); the switching gain the takeoff starts with ({_MEASURED}); "
                   f"beyond 20 (twice the largest authority, {_AUTH}) it only saturates",
                   "initial adaptive gain Pi(0)", "{acc}", f["pi0"], 20.0, check=_PI0[0], expect=_PI0[1])
        yield Rule(k + "lam", "number",
                   f"the surface's pole: on s = 0 the error decays as exp(-lam t), and below the floor it takes "
                   f"{1 / f['lam']:g} s or more ({_MEASURED}); faster than 50 1/s outruns the motors "
                   "(1/motor_tau = 67 1/s) and lam dt nears 1", "sliding surface slope, s = e' + lam e (eq. 28)",
                   "1/s", f["lam"], 50.0)
        yield Rule(k + "boundary_layer", "number",
                   "tanh(s / boundary_layer) divides by it; below 0.01 it is sign(s), which chatters at 200 Hz "
                   f"(docs/paper.md section 7; {_MEASURED}); wider than 10 no switching action is left",
                   "width of the tanh switching", "{rate}", _BL_MIN, 10.0)


_ASMC_GAIN_RULES = tuple(_asmc_gain_rules())

RULES: tuple[Rule, ...] = (
    # ---- autopilot limits and failsafe: the MAVLink parameters GF_*, LIM_*, TKO_*, LND_*, FS_* --------------------
    Rule(_LIM + "min_altitude_m", "number", "the ground is at 0; the floor stays below GF_ALT_MAX (<= 50 m)",
         "geofence floor for takeoff and altitude setpoints", "m", 0.0, 50.0),
    Rule(_LIM + "max_altitude_m", "number",
         "above the floor; 50 m is far beyond the 4 m sonar and any line-of-sight flight of a 63 g Mambo "
         "(3.4e38 would switch the fence off)", "geofence ceiling for setpoints (breach: GF_ALT_MARGIN above)",
         "m", 0.0, 50.0, True, check=_ALT_ABOVE[0], expect=_ALT_ABOVE[1]),
    Rule(_LIM + "max_tilt_rad", "number",
         "full thrust holds the altitude only up to acos(m g / u_max_z) = acos(0.618 N / 1.2 N) = 1.03 rad; not "
         "below controller.position.max_tilt_rad (0.35), the tilt the position loop commands (1e-30 refused every "
         "tilted attitude setpoint while the position loop tilts on)", "largest commanded |roll| and |pitch|", "rad",
         0.0, 1.0, True),
    Rule(_LIM + "takeoff_altitude_m", "number",
         "a takeoff must end inside the geofence and in the air: below 0.15 m the sonar and the flow are under "
         "their range (autopilot QUIET_ALT_M) and 1e-30 m is a takeoff that never leaves the ground",
         "takeoff altitude when MAV_CMD_NAV_TAKEOFF gives none", "m", 0.15, 50.0,
         check=lambda v, c: c.sib("min_altitude_m") <= v <= c.sib("max_altitude_m"),
         expect="expected an altitude inside [min_altitude_m, max_altitude_m]"),
    Rule(_LIM + "rtl_altitude_m", "number",
         "the geofence's range (GF_ALT_MAX <= 50 m); the return flies at most at GF_ALT_MAX, so a lower fence "
         "needs no change of it", "return to launch: climb to this altitude first if lower, then fly home, land",
         "m", 0.0, 50.0),
    Rule(_LIM + "climb_rate_m_s", "number",
         "below 0.05 m/s a takeoff to 0.5 m takes 10 s (1e-30 never ends); 9 m/s^2 of climb authority and the "
         "z loops' tuned climb (PID rate_max 1.7 m/s) follow a ramp up to 3 m/s", "takeoff ramp rate", "m/s",
         0.05, 3.0),
    Rule(_LIM + "descent_rate_m_s", "number",
         "the ramp's rate is the touchdown speed: above 1 m/s a 63 g frame lands hard (PX4 MPC_LAND_SPEED 0.7); "
         "below 0.05 m/s landing from 3 m takes a minute (1e-30 never lands)", "landing ramp rate", "m/s",
         0.05, 1.0),
    Rule(_FS + "gcs_timeout_s", "number",
         "at least one period of the 1 Hz GCS HEARTBEAT; beyond 120 s a lost link flies on unattended",
         "GCS heartbeat loss timeout, vehicle time", "s", 1.0, 120.0),
    Rule(_FS + "action", "choice", "what the autopilot implements", "what GCS loss does while flying",
         choices=FAILSAFE_ACTIONS),
    Rule(_FS + "require_gcs_heartbeat", "flag", "a switch", "arm the GCS failsafe only after a GCS heartbeat"),
    Rule(_FS + "sensor_timeout_s", "number",
         "at least 5 samples of the slowest health source (sonar, baro: 50 Hz) and 20 control periods, so one "
         "late sample does not flap the health; beyond 10 s the vehicle is lost before the failsafe acts",
         "sensor loss timeout (no IMU, or neither sonar nor baro), vehicle time", "s", 0.1, 10.0),
    Rule(_FS + "sensor_action", "choice", "what the autopilot implements", "what sensor loss does in the air",
         choices=SENSOR_FAILSAFE_ACTIONS),
    Rule(_FS + "fence_margin_m", "number", "an overshoot allowance: 10 m is more than the whole indoor range",
         "geofence breach: estimated altitude above GF_ALT_MAX + this", "m", 0.0, 10.0),
    Rule(_FS + "fence_action", "choice", "what the autopilot implements", "what a geofence breach does",
         choices=FAILSAFE_ACTIONS),
    # ---- battery monitor and low-battery failsafe: BAT1_CAPACITY, BAT1_R_INTERNAL, BAT_LOW_THR, BAT_CRIT_THR,
    # COM_LOW_BAT_ACT (PX4's names) -------------------------------------------------------------------------------
    Rule(_BAT + "capacity_mah", "number",
         "coulomb counting divides by it; 20 Ah is beyond any pack a small multirotor lifts",
         "battery capacity for coulomb counting", "mAh", 1.0, 20000.0),
    Rule(_BAT + "r_internal_ohm", "number", "a resistance; 1 ohm would sag a 1S cell by 4 V at 4 A",
         "internal resistance: the voltage seed adds r i (the load drop)", "ohm", 0.0, 1.0),
    Rule(_BAT + "low_threshold", "number", "a fraction of the capacity (the critical threshold below it)",
         "remaining charge below this: low-battery warning", "", 0.0, 1.0, True, True),
    Rule(_BAT + "critical_threshold", "number", "a fraction of the capacity, below the low threshold",
         "remaining charge below this: the low-battery action; arming refused", "", 0.0, 1.0, True, True,
         check=lambda v, c: v < c.sib("low_threshold"),
         expect=lambda c: f"expected a fraction in (0, 1) below low_threshold = {c.sib('low_threshold')!r}"),
    Rule(_BAT + "action", "choice", "what the autopilot implements (rtl: home with an absolute position, else land)",
         "what a critical battery does in flight", choices=BATTERY_ACTIONS),
    Rule(_BAT + "voltage_filter_s", "number", "a filter time constant; 0 passes the samples through",
         "battery voltage filter time constant", "s", 0.0, 60.0),
    Rule(_BAT + "current_filter_s", "number", "a filter time constant; 0 passes the samples through",
         "battery current filter time constant", "s", 0.0, 60.0),

    # ---- ASMC gains, eq. (17)-(34) (parameters ASMC_<CH>_<GAIN>) --------------------------------------------------
    *_ASMC_GAIN_RULES,
    # ---- ASMC and SMC: the sliding surface ------------------------------------------------------------------------
    Rule("controller.*.channels.*.lam", "number",
         "the surface's pole: faster than 50 1/s outruns the motors (1/motor_tau = 67 1/s) and lam dt nears 1",
         "sliding surface slope, s = e' + lam e (eq. 28)", "1/s", 0.0, 50.0, True),
    Rule("controller.smc.channels.*.k", "number",
         f"must exceed the disturbance bound; beyond 100 (10x the largest authority, {_AUTH}) it only saturates",
         "switching gain", "{acc}", 0.0, 100.0, True),
    # ---- FTS: adaptive backstepping fast terminal SMC (control/fts.py) --------------------------------------------
    Rule(_FTS + "q", "number", "the terminal term's exponent (terminal term)", "terminal exponent", "",
         0.0, 1.0, True, True),
    Rule(_FTS + "r", "number", "the power-rate reaching law's exponent (reaching law)", "reaching exponent", "",
         0.0, 1.0, True, True),
    Rule(_FTS + "c1", "number", "a backstepping pole, like lam: faster than the motors (67 1/s) is not followed",
         "virtual control slope (B2)", "1/s", 0.0, 50.0),
    Rule(_FTS + "a", "number", "a surface pole, like lam: faster than the motors (67 1/s) is not followed",
         "surface slope (B3)", "1/s", 0.0, 50.0, True),
    Rule(_FTS + "b", "number", "the terminal term's weight, bounded like the slopes", "terminal weight (B3)", "",
         0.0, 50.0, True),
    Rule(_FTS + "eps", "number", "non-singular region of the terminal term; wider than 1 it is linear throughout",
         "non-singular region (N)", "{pos}", 0.0, 1.0, True),
    Rule(_FTS + "k1", "number", "s' = -k1 s: its Euler step overshoots above 1/dt = 200 1/s; 100 keeps margin",
         "linear reaching gain (B4)", "1/s", 0.0, 100.0),
    Rule(_FTS + "k2", "number", "the power-rate reaching gain, bounded like k1", "power-rate reaching gain (B4)",
         "", 0.0, 100.0),
    Rule(_FTS + "gamma", "number", "0: no adaptation; with sigma <= 1, gamma sigma dt <= 1 at 200 Hz (B5)",
         "adaptation rate of rho (B5)", "", 0.0, 200.0),
    Rule(_FTS + "sigma", "number", "0: no leakage; rho <= max|s| / sigma, and gamma sigma dt <= 1 (B5)",
         "leakage of rho (B5)", "", 0.0, 1.0),
    Rule(_FTS + "rho0", "number", f"rho(0); beyond 20 (twice the largest authority, {_AUTH}) it only saturates",
         "initial disturbance bound rho(0)", "{acc}", 0.0, 20.0),
    # ---- PID (control/pid.py) -------------------------------------------------------------------------------------
    Rule(_PID + "k_outer", "number", "the outer loop's pole, like lam: faster than the motors (67 1/s) overshoots",
         "outer P gain, position error -> rate setpoint", "1/s", 0.0, 50.0),
    Rule(_PID + "rate_max", "number", "a rate setpoint limit: 10 is beyond any rate the vehicle reaches",
         "rate setpoint limit", "{rate}", 0.0, 10.0, True),
    Rule(_PID + "kp", "number", "inner-loop bandwidth: beyond the motor lag (67 1/s) and kp dt = 0.5 it oscillates",
         "inner P gain, rate error -> acceleration", "1/s", 0.0, 100.0),
    Rule(_PID + "ki", "number", "an integrator much faster than the inner loop (kp <= 100) only overshoots",
         "inner I gain", "1/s^2", 0.0, 500.0),
    Rule(_PID + "kd", "number", "D on the measured rate: kd / dt = 200 x kd amplifies the rate noise",
         "inner D gain (on measurement)", "s", 0.0, 1.0),
    Rule(_PID + "i_max", "number", f"beyond twice the largest authority ({_AUTH}) the integrator only winds up",
         "integrator limit", "{acc}", 0.0, 20.0),
    Rule(_PID + "d_lpf_hz", "number", "a low-pass above the Nyquist frequency of the 200 Hz loop (100 Hz) filters "
         "nothing", "derivative low-pass cutoff", "Hz", 0.0, 100.0, True),
    # ---- every switched controller --------------------------------------------------------------------------------
    Rule("controller.*.channels.*.boundary_layer", "number",
         "tanh(s / boundary_layer) divides by it; wider than 10 no switching action is left",
         "width of the tanh switching", "{rate}", 0.0, 10.0, True),
    Rule("controller.type", "choice", "a registered controller", "the flying controller",
         check=lambda v, c: v in CONTROLLER_TYPES,
         expect=lambda c: f"expected one of {', '.join(sorted(CONTROLLER_TYPES))}"),
    Rule("controller.saturation", "choice",
         "the plant's saturation and the auxiliary system's Delta u, paired four ways (saturation.py)",
         "actuator saturation pairing", choices=("tanh", "hard", "paper", "delivered")),
    Rule("controller.*.switching", "choice", "sign: eq. (32) as written; tanh: its smooth form",
         "switching function", choices=("sign", "tanh")),
    Rule("controller.asmc.auxiliary", "flag", "an ablation switch", "the auxiliary system of eq. (17)-(19) on"),

    # ---- vehicle profiles -----------------------------------------------------------------------------------------
    Rule("vehicle.profiles.*.mass_kg", "number", _POS_ONLY, "mass", "kg", 0.0, None, True),
    Rule("vehicle.profiles.*.i??_kg_m2", "number", _POS_ONLY + " (b = l / I)", "moment of inertia", "kg m^2",
         0.0, None, True),
    Rule("vehicle.profiles.*.jr_kg_m2", "number", "0: no gyroscopic term", "rotor inertia", "kg m^2", 0.0),
    Rule("vehicle.profiles.*.*arm_m", "number", "0 leaves the channel without authority", "lever arm", "m",
         0.0, None, True),
    Rule("vehicle.profiles.*.kt_n_s2", "number", "0 leaves no thrust", "thrust coefficient", "N s^2", 0.0, None,
         True),
    Rule("vehicle.profiles.*.kd_n_m_s2", "number", "0 leaves no yaw authority", "drag torque coefficient",
         "N m s^2", 0.0, None, True),
    Rule("vehicle.profiles.*.kfa_*", "number", "0: no friction", "aerodynamic friction", "", 0.0),
    Rule("vehicle.profiles.*.drag_lin_*", "number", "0: no drag", "linear drag", "N s/m", 0.0),
    Rule("vehicle.profiles.*.w_min_rad_s", "number", "a rotor speed", "slowest rotor speed", "rad/s", 0.0),
    Rule("vehicle.profiles.*.w_max_rad_s", "number", "the rotor speed range must not be empty",
         "fastest rotor speed", "rad/s", check=_W_ABOVE[0], expect=_W_ABOVE[1]),
    Rule("vehicle.profiles.*.motor_tau_s", "number", "a time constant; the motor model divides by it",
         "motor time constant", "s", 0.0, None, True),
    Rule("vehicle.profiles.*.u_max_*", "number", "g(u) = u_max tanh(u / u_max) divides by it",
         "channel input limit", "", 0.0, None, True),
    Rule("vehicle.profiles.*.g_m_s2", "number", "gravity points down", "gravity", "m/s^2", 0.0, None, True),
    Rule("vehicle.rig", "choice", "free flight, or the gimbal-and-rail test stand (vertical motion only)",
         "test rig of the simulator", choices=("free", "gimbal_rail")),
    Rule("vehicle.profile", "choice", "a profile that exists", "the flying profile",
         check=lambda v, c: v in c.get("vehicle.profiles"),
         expect=lambda c: "expected the name of a profile in vehicle.profiles "
                          f"({', '.join(c.get('vehicle.profiles'))})"),
    Rule("links.home.latitude_deg", "number", "a latitude", "home latitude", "deg", -90.0, 90.0,
         expect="expected a latitude in [-90, 90]"),
    Rule("links.home.longitude_deg", "number", "a longitude", "home longitude", "deg", -180.0, 180.0,
         expect="expected a longitude in [-180, 180]"),
    # ---- uncertainty, disturbance, sensors, estimator -------------------------------------------------------------
    Rule("uncertainty.*", "number", "plant = nominal * scale", "plant / nominal ratio", "", 0.0, None, True),
    Rule("disturbance.channels.*.omega_rad_s", "number", "a frequency; above the 200 Hz loop's Nyquist rate "
         "(628 rad/s) it aliases", "disturbance frequency", "rad/s", 0.0, 628.0),
    Rule("disturbance.channels.*.amplitude", "number",
         "an acceleration added to the channel; 100 m/s^2 or rad/s^2 is ten times any channel's authority "
         "(1e300 overflowed the plant)", "disturbance amplitude", "{acc}", -100.0, 100.0),
    Rule("disturbance.channels.*.phase_rad", "number", "a phase", "disturbance phase", "rad", -10.0, 10.0),
    Rule("disturbance.wind.enabled", "flag", "a switch", "wind on (acts through the airspeed of the aero model)"),
    Rule("disturbance.wind.gust_time_constant_s", "number", "the Dryden filter's L / V divides by it",
         "gust correlation time", "s", 0.0, 600.0, True),
    Rule("aero.*", "number", "a drag coefficient: 0 turns that term off, a negative one would feed energy in",
         "free-flight drag of the plant (RotorPy's model)", "", 0.0, 1.0),
    # ---- the simulated cell (sitl/battery.py) ------------------------------------------------------------------
    Rule(_CELL + "enabled", "flag", "a switch", "simulated battery and its BATTERY_STATUS on"),
    Rule(_CELL + "capacity_mah", "number", "the state of charge divides by it; 20 Ah is beyond any small pack",
         "simulated cell capacity", "mAh", 0.0, 20000.0, True),
    Rule(_CELL + "initial_soc", "number", "a state of charge", "charge at the start", "", 0.0, 1.0),
    Rule(_CELL + "r0_ohm", "number", "a resistance; 1 ohm would sag a 1S cell by 4 V at 4 A",
         "ohmic resistance", "ohm", 0.0, 1.0),
    Rule(_CELL + "r1_ohm", "number", "a resistance; 1 ohm would sag a 1S cell by 4 V at 4 A",
         "polarisation resistance (RC branch)", "ohm", 0.0, 1.0),
    Rule(_CELL + "tau1_s", "number", "a time constant; 0 makes the RC branch instantaneous",
         "RC branch time constant", "s", 0.0, 3600.0),
    Rule(_CELL + "efficiency", "number", "the electrical power is the shaft power over it: (0, 1]",
         "rotor shaft power / electrical power", "", 0.0, 1.0, True),
    Rule(_CELL + "avionics_current_a", "number", "a current draw; 10 A would empty the pack in minutes on the ground",
         "current of everything but the motors", "A", 0.0, 10.0),
    _rate(_CELL + "rate_hz", "BATTERY_STATUS rate in the HIL stream"),
    Rule(_CELL + "voltage_noise_v", "number", _SD, "battery voltage sensor noise", "V", 0.0, 1.0),
    Rule(_CELL + "current_noise_a", "number", _SD, "battery current sensor noise", "A", 0.0, 10.0),
    Rule(_CELL + "limit_motors", "flag", "a switch", "the rotors' top speed follows the loaded voltage"),
    Rule(_CELL + "nominal_voltage_v", "number", "a 1S cell's voltage range", "voltage at which the rotors reach "
         "w_max", "V", 2.5, 4.35),
    Rule("sensors.imu.*", "number", _SD, "IMU noise", "", 0.0),
    Rule("sensors.mag.noise_gauss", "number", _SD, "magnetometer noise", "gauss", 0.0),
    _rate("sensors.sonar.rate_hz", "sonar sample rate"),
    Rule("sensors.sonar.noise_m", "number", _SD, "sonar noise", "m", 0.0),
    Rule("sensors.sonar.min_range_m", "number", "a distance", "sonar minimum range", "m", 0.0),
    Rule("sensors.sonar.max_range_m", "number", "the range must not be empty", "sonar maximum range", "m",
         check=_SONAR_ABOVE[0], expect=_SONAR_ABOVE[1]),
    Rule("sensors.sonar.outlier_prob", "number", _PROB, "sonar outlier probability", "", 0.0, 1.0,
         expect="expected a probability in [0, 1]"),
    Rule("sensors.sonar.mount_offset_m", "number", "a height above the ground", "sonar mount height", "m", 0.0),
    _rate("sensors.baro.rate_hz", "barometer sample rate"),
    Rule("sensors.baro.noise_pa", "number", _SD, "barometer noise", "Pa", 0.0),
    Rule("sensors.baro.bias_init_pa", "number", _SD, "barometer bias std", "Pa", 0.0),
    Rule("sensors.baro.ground_pressure_pa", "number", "an absolute pressure", "ground pressure", "Pa", 0.0, None,
         True),
    _rate("sensors.flow.rate_hz", "optical flow sample rate"),
    Rule("sensors.flow.noise_m_s", "number", _SD, "optical flow noise", "m/s", 0.0),
    Rule("sensors.flow.min_altitude_m", "number", "a height above the ground", "flow valid from", "m", 0.0),
    Rule("sensors.flow.max_altitude_m", "number", "the valid band must not be empty", "flow valid up to", "m",
         check=_FLOW_ABOVE[0], expect=_FLOW_ABOVE[1]),
    Rule("sensors.mocap.enabled", "flag", "a switch", "motion capture on"),
    _rate("sensors.mocap.rate_hz", "motion capture sample rate"),
    Rule("sensors.mocap.position_noise_m", "number", _SD, "mocap position noise per axis", "m", 0.0, 1.0),
    Rule("sensors.mocap.attitude_noise_rad", "number", _SD, "mocap attitude noise per angle", "rad", 0.0, 1.0),
    Rule("sensors.mocap.latency_steps", "integer", "a delay in control steps; 100 is half a second at 200 Hz",
         "mocap latency", "steps", 0, 100),
    Rule("sensors.mocap.dropout_prob", "number", _PROB, "chance a mocap sample is lost", "", 0.0, 1.0),
    Rule("sensors.flow.quality", "integer", "OPTICAL_FLOW.quality is a uint8", "reported quality", "", 0, 255),
    Rule("estimator.*.*", "number", "a standard deviation or a gate; the filter divides by it",
         "estimator noise model", "", 0.0, None, True),
    Rule("controller.position.kp_pos_1_s", "number", "a gain; above 10 1/s the outer loop outruns the attitude loop",
         "position error -> velocity setpoint", "1/s", 0.0, 10.0),
    Rule("controller.position.kp_vel_1_s", "number", "a gain; above 20 1/s the outer loop outruns the attitude loop",
         "velocity error -> acceleration setpoint", "1/s", 0.0, 20.0),
    Rule("controller.position.ki_vel_1_s2", "number", "0 turns the integral off", "velocity error integral gain",
         "1/s^2", 0.0, 20.0),
    Rule("controller.position.max_speed_m_s", "number", "a 63 g vehicle at full tilt reaches a few m/s",
         "horizontal speed limit", "m/s", 0.0, 20.0, True),
    Rule("controller.position.max_accel_m_s2", "number", "g tan(tilt) at the 1 rad tilt limit is 15 m/s^2",
         "horizontal acceleration limit", "m/s^2", 0.0, 20.0, True),
    Rule("controller.position.max_tilt_rad", "number", "the outer loop may not ask for more than the autopilot's limit",
         "tilt the outer loop may command", "rad", 0.0, 1.0, True,
         check=lambda v, c: v <= c.get("controller.limits.max_tilt_rad"),
         expect=lambda c: f"expected a tilt <= controller.limits.max_tilt_rad = "
                          f"{c.get('controller.limits.max_tilt_rad')!r} rad"),
    Rule("controller.position.yaw_rate_max_rad_s", "number", "a slew rate; the yaw authority is 0.15 rad/s^2",
         "yaw reference slew limit", "rad/s", 0.0, 10.0, True),
    Rule("controller.position.max_distance_m", "number", "a horizontal geofence around home; a lab is a few metres",
         "position setpoint radius from home", "m", 0.0, 1000.0, True),
    Rule("controller.mission.speed_m_s", "number", "a lab mission; the position loop's speed limit caps it anyway",
         "mission speed along a leg", "m/s", 0.0, 20.0, True),
    Rule("controller.mission.acceptance_radius_m", "number", "the mocap estimate is good to millimetres; a lab is a "
         "few metres", "default acceptance radius of an item", "m", 0.0, 10.0, True),
    Rule("controller.mission.alt_acceptance_m", "number", "the altitude estimate is good to centimetres",
         "altitude acceptance of an item", "m", 0.0, 10.0, True),
    # ---- scenario -------------------------------------------------------------------------------------------------
    Rule("scenario.mission_plan", "text", "a file name or path", "QGC .plan flown by `asmc-gcs fly`"),
    Rule("scenario.name", "text", "it names the run directory", "scenario name",
         check=_name(r"[A-Za-z0-9_][A-Za-z0-9_.-]*"),
         expect="expected a name of letters, digits, '_', '-', '.' (it names the run directory)"),
    Rule("scenario.duration_s", "number",
         "a flight lasts some time; a day of simulated flight is 17 million steps (1e308 would run for ever)",
         "scenario length", "s", 0.0, 86400.0, True),
    Rule("scenario.initial.altitude_m", "number", "the ground is at 0", "initial altitude", "m", 0.0),
    Rule("scenario.initial.roll_rad", "number", "beyond pi/2 the vehicle is upside down", "initial roll", "rad",
         -math.pi / 2, math.pi / 2, True, True, expect=_TILT),
    Rule("scenario.initial.pitch_rad", "number", "beyond pi/2 the vehicle is upside down", "initial pitch", "rad",
         -math.pi / 2, math.pi / 2, True, True, expect=_TILT),
    # ---- links ----------------------------------------------------------------------------------------------------
    Rule("links.instance", "integer", "sysid = instance + 1", "vehicle instance", "",
         0, 254, expect="expected an integer in 0..254 (sysid = instance + 1)"),
    Rule("links.name", "text", "it is a Zenoh key chunk", "vehicle name on the bus",
         check=lambda v, c: v == "" or bool(re.fullmatch(r"[A-Za-z0-9_-]+", v)),
         expect="expected empty (mambo<i+1>) or a name of letters, digits, '_', '-' (it is a Zenoh key chunk)"),
    Rule("links.host", "text", "something to bind and send to", "host", check=lambda v, c: v != "",
         expect="expected a host name or address"),
    Rule("links.hil_port", "integer", "a UDP port, instance added", "HIL port base", "",
         check=lambda v, c: _port_ok(v, c, True), expect=_PORT_I),
    Rule("links.gcs_port", "integer", "a UDP port", "GCS port", "",
         check=lambda v, c: _port_ok(v, c, False), expect="expected a port 1..65535"),
    Rule("links.api_port", "integer", "a UDP port, instance added", "API port base", "",
         check=lambda v, c: _port_ok(v, c, True), expect=_PORT_I),
    Rule("links.onboard_port", "integer", "a UDP port, instance added", "onboard (bridge) port base", "",
         check=lambda v, c: _port_ok(v, c, True), expect=_PORT_I),
    Rule("links.signing_key_env", "text", "an environment variable name", "signing key variable",
         check=lambda v, c: v == "" or bool(re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", v)),
         expect="expected empty (no key from the environment) or an environment variable name"),
    # ---- zenoh and the bridge (replaces the bridge's own validate) ------------------------------------------------
    Rule("zenoh.mode", "choice", "Zenoh's three modes", "Zenoh session mode", choices=("peer", "client", "router")),
    Rule("zenoh.tls.key", "text", "a certificate and its key go together", "TLS private key",
         check=lambda v, c: bool(v) == bool(c.sib("cert")),
         expect="expected a key file exactly when zenoh.tls.cert is set (a certificate and its key go together)"),
    Rule("zenoh.user", "text", "user:password syntax", "Zenoh user name",
         check=lambda v, c: v == "" or bool(re.fullmatch(r"[^\s:]+", v)),
         expect="expected empty or a user name without spaces or ':'"),
    Rule("zenoh.state_rates_hz.*", "number", "a rate; 0 publishes every sample", "state topic rate", "Hz", 0.0),
    Rule("zenoh.command_timeout_s", "number", "a wait before resending; 0 would resend at once, forever",
         "COMMAND_ACK / PARAM_VALUE wait", "s", 0.0, None, True),
    Rule("zenoh.command_retries", "integer", "a count of resends", "resends after the first attempt", "", 0),
    Rule("zenoh.in_progress_timeout_s", "number", "a wait; 0 would give up at once",
         "wait after COMMAND_ACK IN_PROGRESS", "s", 0.0, None, True),
    Rule("zenoh.heartbeat_timeout_s", "number", "a wait; 0 would count every link as lost",
         "vehicle link loss timeout", "s", 0.0, None, True),
    Rule("zenoh.gcs_sysid", "integer", "a MAVLink system id (0 is broadcast)", "the bridge's system id", "",
         1, 255),
    # ---- run ------------------------------------------------------------------------------------------------------
    Rule("run.mode", "choice", "the two clocks the simulator has", "lockstep or real time",
         choices=("lockstep", "realtime")),
    Rule("run.speed", "number",
         "real-time speed factor; 0 would stop the clock; the clock's step is 5 ms / speed, and at 1000x that is "
         "5 us, an eighth of one Python control step (~40 us per process): beyond it only the late-step count "
         "grows (100x already draws the speed warning here; --lockstep flies as fast as the machine can)",
         "real-time speed factor", "", 0.0, 1000.0, True),
    Rule("run.seed", "integer", "a random seed; campaigns store it as a 64-bit SQLite INTEGER",
         "the world's random seed", "", 0, 2**63 - 1),
    Rule("run.duration_s", "number", "0: the scenario's length; a day of simulated flight is 17 million steps "
         "(1e308 overflowed the step count)", "simulated time to run", "s", 0.0, 86400.0),
    Rule("run.output_dir", "text", "somewhere to write", "output directory", check=lambda v, c: v != "",
         expect="expected a directory name"),
    Rule("run.control_rate_hz", "number",
         "the loop the gains were tuned for runs at 200 Hz; below 20 Hz the 15 ms motor lag is unresolved, above "
         "2 kHz a Python step (~40 us per process) cannot keep its period in real time", "control loop rate", "Hz",
         20.0, 2000.0),
    Rule("run.physics_rate_multiple", "integer",
         "whole RK4 steps per control step; 20 already resolves the motor lag 100x, more only costs time",
         "physics steps per control", "", 1, 20),
    Rule("run.actuator_delay_steps", "integer", "the Mambo's one-sample delay, or none", "actuator delay", "steps",
         0, 1, expect="expected 0 or 1"),
    Rule("run.hil_timeout_ms", "number", "a wait before resending", "lockstep resend timeout", "ms", 0.0, None, True),
    Rule("run.actuator_timeout_s", "number", "simulated seconds without an actuator message",
         "motor stop timeout", "s", 0.0, None, True),
    _rate("run.truth_rate_hz", "ground truth rate"),
    # ---- faults: HIL link fault injection (sitl/faults.py) --------------------------------------------------------
    Rule("faults.seed", "integer", "a random seed", "the faults' random seed", "", 0),
    Rule("faults.hil.loss", "number", _PROB, "datagram loss", "", 0.0, 1.0, expect="expected a probability in [0, 1]"),
    Rule("faults.hil.duplicate", "number", _PROB, "datagram duplication", "", 0.0, 1.0,
         expect="expected a probability in [0, 1]"),
    Rule("faults.hil.reorder", "number", _PROB, "datagram reordering", "", 0.0, 1.0,
         expect="expected a probability in [0, 1]"),
    Rule("faults.hil.delay_ms", "number", "a latency", "extra latency", "ms", 0.0),
    Rule("faults.hil.jitter_ms", "number", "a latency", "latency jitter", "ms", 0.0),
)


def _seg_rx(seg: str) -> re.Pattern[str] | str:
    if "*" not in seg and "?" not in seg:
        return seg
    return re.compile("^" + re.escape(seg).replace(r"\*", "[^.]*").replace(r"\?", ".") + "$")


_COMPILED = [(r, [_seg_rx(s) for s in r.key.split(".")]) for r in RULES]
_CACHE: dict[tuple[str, ...], Rule | None] = {}
# The first match without scanning the whole table for every key (a configuration has hundreds: every process
# validates its own at start-up): the first exact rule of each key, and the wildcard rules by path length, in
# table order. The first match is then the earlier of the exact rule and the first matching wildcard before it.
_EXACT: dict[tuple[str, ...], int] = {}
_WILD: dict[int, list[tuple[int, list[Any]]]] = {}
for _i, (_r, _segs) in enumerate(_COMPILED):
    if all(isinstance(_s, str) for _s in _segs):
        _EXACT.setdefault(tuple(_r.key.split(".")), _i)
    else:
        _WILD.setdefault(len(_segs), []).append((_i, _segs))


def _matches(segs: list[Any], path: tuple[str, ...]) -> bool:
    if len(segs) != len(path):
        return False
    for s, p in zip(segs, path, strict=True):
        if isinstance(s, str):
            if s != p:
                return False
        elif not s.match(p):
            return False
    return True


def rule_for(path: tuple[str, ...] | str) -> Rule | None:
    """The rule of a key path (the first that matches), or None."""
    key = tuple(path.split(".")) if isinstance(path, str) else tuple(path)
    try:
        return _CACHE[key]
    except KeyError:
        pass
    first = _EXACT.get(key, len(RULES))
    for i, segs in _WILD.get(len(key), ()):
        if i > first:
            break
        if _matches(segs, key):
            first = i
            break
    found = RULES[first] if first < len(RULES) else None
    _CACHE[key] = found
    return found


def leaves(node: Mapping[str, Any], skip: frozenset[tuple[str, ...]] = frozenset(),
           path: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], Any]]:
    """(path, value) of every scalar under node (mappings walked, lists and ``skip`` paths left out)."""
    for k, v in node.items():
        p = (*path, k)
        if p in skip:
            continue
        if isinstance(v, Mapping):
            yield from leaves(v, skip, p)
        elif not isinstance(v, list):
            yield p, v
