# Experiment scenario 02 of the paper (Section V-B, Figs. 24-26; docs/paper.md, section 6), in the simulator:
# altitude steps z_d = 1.0, 0.5, 0.8 m from z_0 = 0, changing at about t = 15 s and 32 s. The paper reports
# no overshoot and u_z inside its limits except short saturation at the steps.

vehicle:
  profile: mambo              # the measured Parrot Mambo (the experiments flew a real one)

uncertainty:                  # the same real-vehicle mismatch as hover-push.yaml (not stated by the paper)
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
  events: []

scenario:
  name: altitude-steps
  duration_s: 50.0
  initial: {altitude_m: 0.0, roll_rad: 0.0, pitch_rad: 0.0, yaw_rad: 0.0}
  references:
    z:     [[0.0, 1.0], [15.0, 0.5], [32.0, 0.8]]     # m
    phi:   [[0.0, 0.0]]
    theta: [[0.0, 0.0]]
    psi:   [[0.0, 0.0]]
