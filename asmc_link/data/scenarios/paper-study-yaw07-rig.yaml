# paper-study-yaw07 on the test rig (issue 12, item 1): the same flight with vehicle.rig gimbal_rail, the body in a gimbal
# on a frictionless vertical rail (sitl/plant.py): it rotates freely and moves along the vertical only, so the
# held tilts of the study cannot run the vehicle away horizontally (in free flight paper-study-yaw07 ends ~1.5 km away).
# Eq. (5) has no translation: on the rig the tracked channels follow it (tests/unit/test_rig.py).
# The paper's simulation study, as printed: Sidi Brahim et al. 2023, Section V-A (docs/paper.md, section 6).
# This variant keeps the paper's yaw disturbance 0.7 sin(0.5 t), which exceeds the yaw authority.

vehicle:
  profile: paper              # Table 3
  rig: gimbal_rail

uncertainty:                  # Delta I_i = 0.5 I_i: the plant's inertia is 1.5x what the controller assumes
  mass_scale: 1.0
  inertia_scale: 1.5
  kt_scale: 1.0
  kd_scale: 1.0

disturbance:
  # d_i(t) = amplitude sin(omega t + phase), added to the channel accelerations (z in m/s^2, angles in rad/s^2).
  channels:
    z:     {amplitude: 0.7, omega_rad_s: 1.0, phase_rad: 0.0}    # paper: 0.7 sin(t)
    phi:   {amplitude: 0.7, omega_rad_s: 0.5, phase_rad: 0.0}    # paper: 0.7 sin(0.5 t)
    theta: {amplitude: 0.7, omega_rad_s: 0.5, phase_rad: 0.0}    # paper: 0.7 sin(0.5 t)
    # The paper says 0.7 sin(0.5 t) for yaw too, but the yaw authority is only
    # l/Iz * u_psi_max = 0.23 / 1e-4 * 1e-4 = 0.23 rad/s^2, and 0.15 rad/s^2 with the 1.5x plant inertia:
    # no controller can reject 0.7 rad/s^2 (docs/paper.md, section 7): expect yaw to drift with the disturbance.
    psi:   {amplitude: 0.7, omega_rad_s: 0.5, phase_rad: 0.0}    # paper, infeasible (see above)
  events: []

scenario:
  name: paper-study-yaw07-rig
  duration_s: 60.0
  # chi_0 = [0, 0, 0, -0.3]: z = phi = theta = 0, psi = -0.3 rad
  initial: {altitude_m: 0.0, roll_rad: 0.0, pitch_rad: 0.0, yaw_rad: -0.3}
  references:                 # piecewise constant, [[t_s, value], ...]
    z:     [[0.0, 0.5], [10.0, 1.0], [27.5, 0.6], [40.0, 0.2]]     # m
    phi:   [[0.0, 0.5], [20.0, -0.5], [35.0, 0.7]]                 # rad
    theta: [[0.0, -0.5], [40.0, 0.7]]                              # rad
    psi:   [[0.0, -0.5], [15.0, 0.7], [40.0, -0.5]]                # rad
