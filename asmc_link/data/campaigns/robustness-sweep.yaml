# Robustness sweep, one factor at a time (issue 12, item 4): each factor's level L multiplies its keys' values in
# paper-study-rig (the study on the gimbal-and-rail rig), every other key as the scenario has it; the nominal
# point (every level 1) is flown once and shared. 4 controllers x 3 seeds x 26 points = 312 in-process flights
# (about 10-15 min on two workers of this shared 2-core machine). `campaign report` draws, per factor, the
# success rate and the RMSE against the level, a line per controller (where each breaks).
#   asmc-gcs campaign run robustness-sweep --in-process --workers 2
#   asmc-gcs campaign report campaigns/robustness-sweep --metrics z_rmse,phi_rmse,theta_rmse,psi_rmse,attitude_rmse
# Levels are relative to the scenario: inertia 1 is already the paper's 1.5x plant inertia (level 2/3 would be
# the controller's own model); mass and thrust coefficient 1 are the nominal vehicle; disturbance 1 is the
# paper's 0.7 sin(t) on z, 0.7 sin(0.5 t) on roll and pitch and paper-study's feasible 0.1 sin(0.5 t) on yaw;
# noise 1 is the default sensor noise of every simulated sensor (IMU white noise, sonar, barometer, flow, magnetometer).
name: robustness-sweep
scenarios: [paper-study-rig]
controllers: [asmc, smc, fts, pid]
seeds: [1, 2, 3]
keep_worst: 3
rank_metric: attitude.rmse
sweep:
  mass:
    keys: [uncertainty.mass_scale]
    levels: [0.5, 0.75, 1.0, 1.25, 1.5, 2.0]
  inertia:
    keys: [uncertainty.inertia_scale]
    levels: [0.5, 0.75, 1.0, 1.25, 1.5, 2.0]
  thrust_coefficient:
    keys: [uncertainty.kt_scale]
    levels: [0.5, 0.75, 1.0, 1.25, 1.5, 2.0]
  disturbance:
    keys: [disturbance.channels.z.amplitude, disturbance.channels.phi.amplitude,
           disturbance.channels.theta.amplitude, disturbance.channels.psi.amplitude]
    levels: [0.0, 0.5, 1.0, 2.0, 3.0, 4.0]
  noise:
    keys: [sensors.imu.gyro_noise_density_rad_s_rthz, sensors.imu.accel_noise_density_m_s2_rthz,
           sensors.sonar.noise_m, sensors.baro.noise_pa, sensors.flow.noise_m_s, sensors.mag.noise_gauss]
    levels: [0.0, 0.5, 1.0, 2.0, 3.0, 4.0]
