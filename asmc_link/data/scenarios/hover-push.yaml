# Experiment scenario 01 of the paper (Section V-B, Figs. 20-22; docs/paper.md, section 6), in the simulator:
# climb to 1.1 m and hover; a vertical push of more than 20 % of the thrust at t = 20 s and t = 32 s.
# The paper reports a drop of about 20 cm, recovery in about 4 s with a slight overshoot, and the adaptive
# gain rising at the start and at each push, then decreasing.

vehicle:
  profile: mambo              # the measured Parrot Mambo (the experiments flew a real one)

uncertainty:                  # a real vehicle's mismatch: 5 % heavier than its nominal model, inertia as modelled
  mass_scale: 1.05
  inertia_scale: 1.0
  kt_scale: 1.0
  kd_scale: 1.0

disturbance:
  channels:                   # no channel disturbances in the experiments
    z:     {amplitude: 0.0, omega_rad_s: 1.0, phase_rad: 0.0}
    phi:   {amplitude: 0.0, omega_rad_s: 0.5, phase_rad: 0.0}
    theta: {amplitude: 0.0, omega_rad_s: 0.5, phase_rad: 0.0}
    psi:   {amplitude: 0.0, omega_rad_s: 0.5, phase_rad: 0.0}
  # The pushes: downward, -0.15 N for 0.3 s. Hover thrust m g = 0.063 * 1.05 * 9.81 = 0.649 N, so 0.15 N is 23 %.
  events:
    - {t_s: 20.0, duration_s: 0.3, force_up_n: -0.15, force_ned_n: [0.0, 0.0, 0.0], torque_body_n_m: [0.0, 0.0, 0.0]}
    - {t_s: 32.0, duration_s: 0.3, force_up_n: -0.15, force_ned_n: [0.0, 0.0, 0.0], torque_body_n_m: [0.0, 0.0, 0.0]}

scenario:
  name: hover-push
  duration_s: 45.0
  initial: {altitude_m: 0.0, roll_rad: 0.0, pitch_rad: 0.0, yaw_rad: 0.0}
  references:
    z:     [[0.0, 1.1]]       # m
    phi:   [[0.0, 0.0]]
    theta: [[0.0, 0.0]]
    psi:   [[0.0, 0.0]]
