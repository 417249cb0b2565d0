# hover-push with a push the size of the thrust headroom (issue 12, item 6): the variant that reproduces the
# paper's ~20 cm drop. Why hover-push's pushes barely move the vehicle (3.8 cm, back within 2 cm in 0.55 s,
# ASMC seed 1, in-process): its push (0.15 N = 23 % of m g for 0.3 s, an impulse of 0.045 N s) is well inside
# the altitude channel's headroom u_max_z - m g = 1.2 - 0.649 = 0.551 N, so the ASMC rejects it within its
# stiffness; a longer 23 % push only reaches the sliding mode's steady error (5.5 cm for 1 s, 5.9 cm for 3 s).
# A drop of 20 cm needs a push that overpowers the rotors for a moment: here 0.55 N (85 % of m g, the whole
# headroom: while it lasts the controller cannot reject it) for 0.3 s, a firm hand push, gives 20.0 cm.
# Recovery stays ~0.7 s: the paper's ~4 s belongs to its vehicle and tuning, not to the push.
# Experiment scenario 01 of the paper (Section V-B, Figs. 20-22; docs/paper.md, section 6), in the simulator:
# climb to 1.1 m and hover; a vertical push at t = 20 s and t = 32 s.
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
  # The pushes: downward, -0.55 N for 0.3 s = the altitude channel's headroom u_max_z - m g (m g = 0.649 N).
  events:
    - {t_s: 20.0, duration_s: 0.3, force_up_n: -0.55, force_ned_n: [0.0, 0.0, 0.0], torque_body_n_m: [0.0, 0.0, 0.0]}
    - {t_s: 32.0, duration_s: 0.3, force_up_n: -0.55, force_ned_n: [0.0, 0.0, 0.0], torque_body_n_m: [0.0, 0.0, 0.0]}

scenario:
  name: hover-push-headroom
  duration_s: 45.0
  initial: {altitude_m: 0.0, roll_rad: 0.0, pitch_rad: 0.0, yaw_rad: 0.0}
  references:
    z:     [[0.0, 1.1]]       # m
    phi:   [[0.0, 0.0]]
    theta: [[0.0, 0.0]]
    psi:   [[0.0, 0.0]]
